// The linear kernels' epilogue, shared by linear.wgsl and linear_subgroup.wgsl: + addend,
// + row addend, the activation, then FiLM. The host (engine/ops/linear.rs) binds a small stand-in buffer for an
// addend or a FiLM the layer does not use.
//
// The shape (M, N, K) and the FiLM and row-addend periods come in a uniform, not as override
// constants, so one pipeline serves every layer with the same activation, epilogue and tile:
// with one pipeline per shape, the paper-size track+forecast compiled 19 linear pipelines at
// ~0.4 s each on lavapipe's first dispatch.
struct LinearShape {
    m: u32,
    n: u32,
    k: u32,
    film_t: u32,
    film_rows: u32,
    row_period: u32,
}
@group(0) @binding(8) var<uniform> shape: LinearShape;
//
// With HAS_ADDEND, y = act(x · Wᵀ + b + addend) for addend [M, N] (a residual, or a
// precomputed part of the input).
@group(0) @binding(5) var<storage, read> addend: array<f32>;
override HAS_ADDEND: bool = false;
// With HAS_FILM, y ← y · (1 + γ) + β after the activation (the denoiser's scene FiLM fused into
// the layer's last kernel), γβ [FILM_ROWS, 2N] = [γ | β] per sample, FILM_T rows per sample; one
// row shared by all samples when FILM_ROWS is 1. The same arithmetic as shaders/film.wgsl.
@group(0) @binding(6) var<storage, read> film_gb: array<f32>;
override HAS_FILM: bool = false;
// With HAS_ROW_ADDEND, + row_addend[m mod ROW_PERIOD] too (rows of N): a per-token term shared
// by every sample, such as the denoiser's timestep embedding + positional encoding of a step.
@group(0) @binding(7) var<storage, read> row_addend: array<f32>;
override HAS_ROW_ADDEND: bool = false;

fn epilogue(acc: f32, m: u32, n: u32) -> f32 {
    let N = shape.n;
    var v = acc;
    if (HAS_ADDEND) {
        v += addend[m * N + n];
    }
    if (HAS_ROW_ADDEND) {
        v += row_addend[(m % shape.row_period) * N + n];
    }
    v = activate(v);
    if (HAS_FILM) {
        let b = select(m / shape.film_t, 0u, shape.film_rows == 1u);
        v = fma(v, 1.0 + film_gb[b * 2u * N + n], film_gb[b * 2u * N + N + n]);
    }
    return v;
}
