// Layer norm over the last dimension, optionally fused with a residual add:
//   layer_norm:      y = (x − μ)/√(σ² + ε) · g + b
//   add_layer_norm:  the same of (x + r), optionally then FiLM y ← y · (1 + γ) + β (HAS_FILM:
//                    the denoiser's scene FiLM fused into a post-norm layer's last kernel)
// One invocation per row; mean and variance in two passes (as PyTorch: biased variance).

override ROWS: u32;
override D: u32;
override EPS: f32 = 1e-5;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> beta: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
// γβ [FILM_ROWS, 2D] = [γ | β] per sample (FILM_T rows each), or one row for all samples; the
// same arithmetic as shaders/film.wgsl. Without HAS_FILM a stand-in buffer is bound.
@group(0) @binding(5) var<storage, read> film_gb: array<f32>;
override HAS_FILM: bool = false;
override FILM_T: u32 = 1u;
override FILM_ROWS: u32 = 1u;

fn row_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

@compute @workgroup_size(64)
fn layer_norm(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = row_index(gid, nwg);
    if (row >= ROWS) {
        return;
    }
    let o = row * D;
    var s = 0.0;
    for (var i = 0u; i < D; i++) {
        s += x[o + i];
    }
    let mean = s / f32(D);
    var v = 0.0;
    for (var i = 0u; i < D; i++) {
        let d = x[o + i] - mean;
        v = fma(d, d, v);
    }
    let inv = inverseSqrt(v / f32(D) + EPS);
    for (var i = 0u; i < D; i++) {
        y[o + i] = (x[o + i] - mean) * inv * gamma[i] + beta[i];
    }
}

@compute @workgroup_size(64)
fn add_layer_norm(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = row_index(gid, nwg);
    if (row >= ROWS) {
        return;
    }
    let o = row * D;
    var s = 0.0;
    for (var i = 0u; i < D; i++) {
        s += x[o + i] + residual[o + i];
    }
    let mean = s / f32(D);
    var v = 0.0;
    for (var i = 0u; i < D; i++) {
        let d = x[o + i] + residual[o + i] - mean;
        v = fma(d, d, v);
    }
    let inv = inverseSqrt(v / f32(D) + EPS);
    let b = select(row / FILM_T, 0u, FILM_ROWS == 1u);
    for (var i = 0u; i < D; i++) {
        var out = (x[o + i] + residual[o + i] - mean) * inv * gamma[i] + beta[i];
        if (HAS_FILM) {
            out = fma(out, 1.0 + film_gb[b * 2u * D + i], film_gb[b * 2u * D + D + i]);
        }
        y[o + i] = out;
    }
}
