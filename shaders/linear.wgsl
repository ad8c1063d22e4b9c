// Linear layer with fused bias and activation:  y[M,N] = act(x[M,K] · Wᵀ + b).
//
// W arrives in PyTorch's layout [N,K]; the host repacks it once at load into `w4`, K rows of
// ceil(N/4) vec4, so that w4[k*N4 + j] holds W[4j..4j+4, k]. One invocation computes a tile of
// ROWS rows × 4 columns in registers. The rows of a workgroup are the same for all its lanes, so
// the x loads are uniform (a broadcast), and each lane reads one vec4 of weights per k.
// No shared memory and no barriers: this is what runs best on lavapipe and is fine on GPUs at
// the small M (tokens × samples) of these models.

// M, N, K: the uniform `shape` of shaders/prelude/linear_epilogue.wgsl.
// 0 none, 1 ReLU, 2 GELU (erf), 3 GELU (tanh), 4 SiLU.
override ACT: u32 = 0u;
// `columns_in_lanes`: rows per invocation, 1..=8, and vec4 column groups per lane, 1..=2.
override ROWS: u32 = 4u;
override COLS4: u32 = 1u;


@group(0) @binding(0) var<storage, read> x: array<f32>;
// w4 (binding 1) and load_w(): shaders/prelude/weights_f32.wgsl or weights_f16.wgsl (f16
// storage, f32 arithmetic), joined by engine/shaders.rs.
@group(0) @binding(2) var<storage, read> bias4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
// The same x seen as vec4 along k, for K a multiple of 4 (`columns_in_lanes_k4`).
@group(0) @binding(4) var<storage, read> x4: array<vec4<f32>>;
// addend (binding 5), FiLM (binding 6) and epilogue(): shaders/prelude/linear_epilogue.wgsl.

// erf_approx, tanh_safe and activate(): shaders/prelude/activations.wgsl.

// Write an invocation's tile: + addend, activation, bounds-checked.
fn store_tile(acc: array<vec4<f32>, 16>, jbase: u32, m0: u32) {
    let M = shape.m;
    let N = shape.n;
    let n4_count = (N + 3u) / 4u;
    for (var c = 0u; c < COLS4; c++) {
        let j = jbase + c * 64u;
        if (j >= n4_count) {
            continue;
        }
        for (var r = 0u; r < ROWS; r++) {
            let m = m0 + r;
            if (m < M) {
                for (var e = 0u; e < 4u; e++) {
                    let n = j * 4u + e;
                    if (n < N) {
                        y[m * N + n] = epilogue(acc[r * 2u + c][e], m, n);
                    }
                }
            }
        }
    }
}

@compute @workgroup_size(64)
fn columns_in_lanes(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let M = shape.m;
    let N = shape.n;
    let K = shape.k;
    let n4_count = (N + 3u) / 4u;
    // Lane j owns vec4 column groups j, j + G, …, j + (COLS4 − 1)·G of this workgroup's span,
    // G = 64, so neighbouring lanes still read neighbouring weights.
    let span = 64u * COLS4;
    let lane = gid.x % 64u;
    let jbase = (gid.x / 64u) * span + lane;
    // From workgroup_id, not global_invocation_id: compilers (lavapipe's NIR among them) treat
    // every component of global_invocation_id as varying across lanes, and then a load indexed
    // by it is a per-lane gather instead of one broadcast load.
    let m0 = wid.y * ROWS;
    var acc: array<vec4<f32>, 16>;
    var base: array<u32, 8>;
    var col: array<u32, 2>;
    for (var c = 0u; c < COLS4; c++) {
        col[c] = min(jbase + c * 64u, n4_count - 1u);
    }
    for (var r = 0u; r < ROWS; r++) {
        base[r] = min(m0 + r, M - 1u) * K;
        for (var c = 0u; c < COLS4; c++) {
            acc[r * 2u + c] = bias4[col[c]];
        }
    }
    for (var k = 0u; k < K; k++) {
        var wv: array<vec4<f32>, 2>;
        for (var c = 0u; c < COLS4; c++) {
            wv[c] = load_w(k * n4_count + col[c]);
        }
        for (var r = 0u; r < ROWS; r++) {
            let xv = vec4<f32>(x[base[r] + k]);
            for (var c = 0u; c < COLS4; c++) {
                acc[r * 2u + c] = fma(xv, wv[c], acc[r * 2u + c]);
            }
        }
    }
    store_tile(acc, jbase, m0);
}

// columns_in_lanes for K a multiple of 4: x is read as vec4 along k, one load per row per four
// k, which on lavapipe costs about a quarter of four scalar loads.
@compute @workgroup_size(64)
fn columns_in_lanes_k4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let M = shape.m;
    let N = shape.n;
    let K = shape.k;
    let n4_count = (N + 3u) / 4u;
    let span = 64u * COLS4;
    let lane = gid.x % 64u;
    let jbase = (gid.x / 64u) * span + lane;
    let m0 = wid.y * ROWS;
    let k4_count = K / 4u;
    var acc: array<vec4<f32>, 16>;
    var base: array<u32, 8>;
    var col: array<u32, 2>;
    for (var c = 0u; c < COLS4; c++) {
        col[c] = min(jbase + c * 64u, n4_count - 1u);
    }
    for (var r = 0u; r < ROWS; r++) {
        base[r] = min(m0 + r, M - 1u) * k4_count;
        for (var c = 0u; c < COLS4; c++) {
            acc[r * 2u + c] = bias4[col[c]];
        }
    }
    for (var k4 = 0u; k4 < k4_count; k4++) {
        var w: array<vec4<f32>, 8>;
        for (var c = 0u; c < COLS4; c++) {
            let o = 4u * k4 * n4_count + col[c];
            w[c * 4u] = load_w(o);
            w[c * 4u + 1u] = load_w(o + n4_count);
            w[c * 4u + 2u] = load_w(o + 2u * n4_count);
            w[c * 4u + 3u] = load_w(o + 3u * n4_count);
        }
        for (var r = 0u; r < ROWS; r++) {
            let xv = x4[base[r] + k4];
            for (var c = 0u; c < COLS4; c++) {
                var a = acc[r * 2u + c];
                a = fma(vec4<f32>(xv.x), w[c * 4u], a);
                a = fma(vec4<f32>(xv.y), w[c * 4u + 1u], a);
                a = fma(vec4<f32>(xv.z), w[c * 4u + 2u], a);
                a = fma(vec4<f32>(xv.w), w[c * 4u + 3u], a);
                acc[r * 2u + c] = a;
            }
        }
    }
    store_tile(acc, jbase, m0);
}
