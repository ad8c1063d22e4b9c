// Multi-head self-attention core, fused scores → softmax → values, for short sequences.
//
// Input: the fused in-projection qkv[B·T, 3·D] (q | k | v, as PyTorch's in_proj), D = H·DH.
// Output: o[B·T, D], heads concatenated (the out-projection is a separate linear).
// One invocation per (batch, head, query); the softmax is computed online (running max and
// sum), so the sequence length has no limit; DH ≤ 128.
//
// The batch, the sequence length and the head dimension come in a uniform, not as override
// constants: with them constant, LLVM unrolls the loops over keys and over DH, and lavapipe's
// first dispatch of the paper-size denoiser's attention compiled for 3 s (1 s for the
// encoders'); at run time it is under 0.1 s, for ~20 ms more over a whole track+forecast.

override H: u32;

struct Shape {
    batch: u32,
    seq: u32,
    head_dim: u32,
}

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read_write> o: array<f32>;
@group(0) @binding(2) var<uniform> shape: Shape;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let B = shape.batch;
    let T = shape.seq;
    let DH = shape.head_dim;
    let idx = gid.x + gid.y * nwg.x * 64u;
    if (idx >= B * H * T) {
        return;
    }
    let i = idx % T;
    let h = (idx / T) % H;
    let b = idx / (T * H);
    let d_model = H * DH;
    let stride = 3u * d_model;
    let scale = inverseSqrt(f32(DH));
    var q: array<f32, 128>;
    var acc: array<f32, 128>;
    let qo = (b * T + i) * stride + h * DH;
    for (var d = 0u; d < DH; d++) {
        q[d] = qkv[qo + d] * scale;
    }
    // j = 0 starts the running max, so no −∞ is needed.
    let k0 = (b * T) * stride + d_model + h * DH;
    var m = 0.0;
    for (var d = 0u; d < DH; d++) {
        m = fma(q[d], qkv[k0 + d], m);
    }
    var l = 1.0;
    for (var d = 0u; d < DH; d++) {
        acc[d] = qkv[k0 + d_model + d];
    }
    for (var j = 1u; j < T; j++) {
        let kj = (b * T + j) * stride + d_model + h * DH;
        var s = 0.0;
        for (var d = 0u; d < DH; d++) {
            s = fma(q[d], qkv[kj + d], s);
        }
        let m_new = max(m, s);
        let corr = exp(m - m_new);
        let p = exp(s - m_new);
        l = l * corr + p;
        for (var d = 0u; d < DH; d++) {
            acc[d] = acc[d] * corr + p * qkv[kj + d_model + d];
        }
        m = m_new;
    }
    let oo = (b * T + i) * d_model + h * DH;
    let inv = 1.0 / l;
    for (var d = 0u; d < DH; d++) {
        o[oo + d] = acc[d] * inv;
    }
}
