// Counter-based normal random numbers: Philox4x32-10 (Salmon et al., SC'11) and Box–Muller.
//
// Element i of a fill draws from the Philox block with counter (i / 4, stream, 0, 0) and key
// (seed_lo, seed_hi); the four 32-bit words give two (u1, u2) pairs, each of which gives two
// normals: r = √(−2 ln u1), (r cos 2πu2, r sin 2πu2). So a (seed, stream) pair names a fixed
// infinite sequence, and the sampler needs no upload per step: each step uses its own stream.

struct Params {
    seed_lo: u32,
    seed_hi: u32,
    stream: u32,
    n: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;

// (hi, lo) of the 64-bit product a·b, from 16-bit halves (WGSL has no widening multiply).
fn mul_hi_lo(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

fn philox4x32_10(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = counter;
    var k = key;
    for (var round = 0u; round < 10u; round++) {
        let p0 = mul_hi_lo(0xD2511F53u, c.x);
        let p1 = mul_hi_lo(0xCD9E8D57u, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
        k = k + vec2<u32>(0x9E3779B9u, 0xBB67AE85u);
    }
    return c;
}

// A uniform in (0, 1): the top 24 bits, centred in their cell, so never 0 or 1.
fn unit_open(u: u32) -> f32 {
    return (f32(u >> 8u) + 0.5) * (1.0 / 16777216.0);
}

@compute @workgroup_size(64)
fn fill_normal(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let block = gid.x + gid.y * nwg.x * 64u;
    let first = block * 4u;
    if (first >= params.n) {
        return;
    }
    let bits = philox4x32_10(vec4<u32>(block, params.stream, 0u, 0u), vec2<u32>(params.seed_lo, params.seed_hi));
    let tau = 6.283185307179586;
    let r0 = sqrt(-2.0 * log(unit_open(bits.x)));
    let a0 = tau * unit_open(bits.y);
    let r1 = sqrt(-2.0 * log(unit_open(bits.z)));
    let a1 = tau * unit_open(bits.w);
    let z = vec4<f32>(r0 * cos(a0), r0 * sin(a0), r1 * cos(a1), r1 * sin(a1));
    for (var c = 0u; c < 4u; c++) {
        if (first + c < params.n) {
            y[first + c] = z[c];
        }
    }
}
