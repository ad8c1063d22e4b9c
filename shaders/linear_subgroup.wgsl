// Linear layer, the subgroup variant of `linear.wgsl` (same bindings, same result), for adapters
// with subgroup operations: y[M,N] = act(x[M,K] · Wᵀ + b [+ addend]).
//
// Lanes run over vec4 column groups as in `columns_in_lanes`, ROWS rows per invocation. The x
// values, the same for every lane, are loaded once per subgroup instead of once per lane: lane
// l loads x[row][k0 + l] and the subgroup passes each value to all lanes with subgroupShuffle.
// On lavapipe, where every load inside a loop costs a per-lane gather, this divides the x loads
// by the subgroup size. No early return: every lane must reach the shuffles.
// (naga 30 takes subgroup operations without `enable subgroups;`, which it does not parse yet;
// the device must have the SUBGROUP feature.)

// M, N, K: the uniform `shape` of shaders/prelude/linear_epilogue.wgsl.
// 0 none, 1 ReLU, 2 GELU (erf), 3 GELU (tanh), 4 SiLU.
override ACT: u32 = 0u;
override ROWS: u32 = 8u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
// w4 (binding 1) and load_w(): shaders/prelude/weights_f32.wgsl or weights_f16.wgsl (f16
// storage, f32 arithmetic), joined by engine/shaders.rs.
@group(0) @binding(2) var<storage, read> bias4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
// addend (binding 5), FiLM (binding 6) and epilogue(): shaders/prelude/linear_epilogue.wgsl.

// erf_approx, tanh_safe and activate(): shaders/prelude/activations.wgsl.

@compute @workgroup_size(64)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
    @builtin(subgroup_size) sg: u32,
) {
    let M = shape.m;
    let N = shape.n;
    let K = shape.k;
    let n4_count = (N + 3u) / 4u;
    let j = gid.x;
    let col = min(j, n4_count - 1u);
    let m0 = wid.y * ROWS;
    var acc: array<vec4<f32>, 8>;
    var base: array<u32, 8>;
    let b = bias4[col];
    for (var r = 0u; r < ROWS; r++) {
        acc[r] = b;
        base[r] = min(m0 + r, M - 1u) * K;
    }
    for (var k0 = 0u; k0 < K; k0 += sg) {
        var xl: array<f32, 8>;
        let kl = k0 + lane;
        for (var r = 0u; r < ROWS; r++) {
            xl[r] = select(0.0, x[base[r] + min(kl, K - 1u)], kl < K);
        }
        let count = min(sg, K - k0);
        for (var i = 0u; i < count; i++) {
            let wv = load_w((k0 + i) * n4_count + col);
            for (var r = 0u; r < ROWS; r++) {
                acc[r] = fma(vec4<f32>(subgroupShuffle(xl[r], i)), wv, acc[r]);
            }
        }
    }
    if (j >= n4_count) {
        return;
    }
    for (var r = 0u; r < ROWS; r++) {
        let m = m0 + r;
        if (m < M) {
            for (var e = 0u; e < 4u; e++) {
                let n = j * 4u + e;
                if (n < N) {
                    y[m * N + n] = epilogue(acc[r][e], m, n);
                }
            }
        }
    }
}
