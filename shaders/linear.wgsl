// Linear layer with fused bias and activation:  y[M,N] = act(x[M,K] · Wᵀ + b).
//
// W arrives in PyTorch's layout [N,K]; the host repacks it once at load into `w4`, K rows of
// ceil(N/4) vec4, so that w4[k*N4 + j] holds W[4j..4j+4, k]. One invocation computes a tile of
// ROWS rows × 4 columns in registers. The rows of a workgroup are the same for all its lanes, so
// the x loads are uniform (a broadcast), and each lane reads one vec4 of weights per k.
// No shared memory and no barriers: this is what runs best on lavapipe and is fine on GPUs at
// the small M (tokens × samples) of these models.

override M: u32;
override N: u32;
override K: u32;
// 0 none, 1 ReLU, 2 GELU (erf), 3 GELU (tanh), 4 SiLU.
override ACT: u32 = 0u;
// `columns_in_lanes`: rows per invocation, 1..=8.
override ROWS: u32 = 4u;
// `rows_in_lanes`: vec4 column groups per invocation, 1..=8, and lanes per workgroup.
override COLS4: u32 = 4u;
override WG: u32 = 32u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

// erf by Abramowitz & Stegun 7.1.26 (absolute error ≤ 1.5e-7).
fn erf_approx(v: f32) -> f32 {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let r = 1.0 - poly * exp(-a * a);
    return select(r, -r, v < 0.0);
}

fn tanh_safe(v: f32) -> f32 {
    let e = exp(-2.0 * abs(v));
    let r = (1.0 - e) / (1.0 + e);
    return select(r, -r, v < 0.0);
}

fn activate(v: f32) -> f32 {
    switch ACT {
        case 1u: { return max(v, 0.0); }
        case 2u: { return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752)); }
        case 3u: { return 0.5 * v * (1.0 + tanh_safe(0.7978845608028654 * (v + 0.044715 * v * v * v))); }
        case 4u: { return v / (1.0 + exp(-v)); }
        default: { return v; }
    }
}

@compute @workgroup_size(64)
fn columns_in_lanes(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n4_count = (N + 3u) / 4u;
    let j = gid.x;
    let m0 = gid.y * ROWS;
    if (j >= n4_count) {
        return;
    }
    var acc: array<vec4<f32>, 8>;
    var base: array<u32, 8>;
    let b = bias4[j];
    for (var r = 0u; r < ROWS; r++) {
        acc[r] = b;
        base[r] = min(m0 + r, M - 1u) * K;
    }
    for (var k = 0u; k < K; k++) {
        let wv = w4[k * n4_count + j];
        for (var r = 0u; r < ROWS; r++) {
            acc[r] = fma(vec4<f32>(x[base[r] + k]), wv, acc[r]);
        }
    }
    for (var r = 0u; r < ROWS; r++) {
        let m = m0 + r;
        if (m < M) {
            for (var c = 0u; c < 4u; c++) {
                let n = j * 4u + c;
                if (n < N) {
                    y[m * N + n] = activate(acc[r][c]);
                }
            }
        }
    }
}

@compute @workgroup_size(WG)
fn rows_in_lanes(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n4_count = (N + 3u) / 4u;
    let m = gid.x;
    let j0 = gid.y * COLS4;
    let row = min(m, M - 1u) * K;
    var acc: array<vec4<f32>, 8>;
    var col: array<u32, 8>;
    for (var c = 0u; c < COLS4; c++) {
        col[c] = min(j0 + c, n4_count - 1u);
        acc[c] = bias4[col[c]];
    }
    for (var k = 0u; k < K; k++) {
        let xv = vec4<f32>(x[row + k]);
        let wo = k * n4_count;
        for (var c = 0u; c < COLS4; c++) {
            acc[c] = fma(xv, w4[wo + col[c]], acc[c]);
        }
    }
    if (m >= M) {
        return;
    }
    for (var c = 0u; c < COLS4; c++) {
        for (var e = 0u; e < 4u; e++) {
            let n = (j0 + c) * 4u + e;
            if (n < N) {
                y[m * N + n] = activate(acc[c][e]);
            }
        }
    }
}
