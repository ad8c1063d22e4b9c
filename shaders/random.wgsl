// Counter-based normal random numbers: Philox4x32-10 (Salmon et al., SC'11) and Box–Muller.
//
// Element i of a fill draws from the Philox block with counter (i / 4, stream, 0, 0) and key
// (seed_lo, seed_hi); the four 32-bit words give two (u1, u2) pairs, each of which gives two
// normals: r = √(−2 ln u1), (r cos 2πu2, r sin 2πu2). So a (seed, stream) pair names a fixed
// infinite sequence, and the sampler needs no upload per step: each step uses its own stream.
// The logarithm and the turn's cosine and sine are computed here, not with builtins whose
// precision varies between devices, so every device draws the same numbers to ~1e-6.

struct Params {
    stream: u32,
    n: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
// [seed_lo, seed_hi]: a buffer, so a planned program draws new noise by rewriting 8 bytes.
@group(0) @binding(2) var<storage, read> seed: array<u32>;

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

// A uniform in (0, 1): the top 23 bits, centred in their cell, so never 0 or 1, and exact in
// f32 (k + 0.5 with k < 2^23 fits the 24-bit significand).
fn unit_open(u: u32) -> f32 {
    return (f32(u >> 9u) + 0.5) * (1.0 / 8388608.0);
}

// (cos 2πu, sin 2πu) for u in [0, 1) without the trigonometric builtins, whose precision Vulkan
// leaves at 2^-11 absolute: the quadrant comes from u exactly, and Taylor polynomials (error
// below 1e-7 on [0, π/2)) do the rest, so every device draws the same numbers.
fn cos_sin_turn(u: f32) -> vec2<f32> {
    let x = 4.0 * u;
    let q = u32(floor(x)) & 3u;
    let a = (x - floor(x)) * 1.5707963267948966;
    let a2 = a * a;
    let s = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0 + a2 * (1.0 / 362880.0 + a2 * (-1.0 / 39916800.0))))));
    let c = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40320.0 + a2 * (-1.0 / 3628800.0 + a2 * (1.0 / 479001600.0))))));
    switch q {
        case 0u: { return vec2<f32>(c, s); }
        case 1u: { return vec2<f32>(-s, c); }
        case 2u: { return vec2<f32>(-c, -s); }
        default: { return vec2<f32>(s, -c); }
    }
}

// ln v for v in (0, 1), accurate to a few ULP relative also near 1, where the builtin's
// absolute error (2^-21 on [0.5, 2] in Vulkan) would swamp the small result: on [0.5, 1),
// ln v = 2·atanh(s) with s = (v − 1)/(v + 1) in (−1/3, 0], v − 1 exact there.
fn ln_unit(v: f32) -> f32 {
    if (v < 0.5) {
        return log(v);
    }
    let s = (v - 1.0) / (v + 1.0);
    let s2 = s * s;
    return 2.0 * s * (1.0 + s2 * (1.0 / 3.0 + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0 + s2 * (1.0 / 11.0 + s2 * (1.0 / 13.0 + s2 / 15.0)))))));
}

@compute @workgroup_size(64)
fn fill_normal(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let block = gid.x + gid.y * nwg.x * 64u;
    let first = block * 4u;
    if (first >= params.n) {
        return;
    }
    let bits = philox4x32_10(vec4<u32>(block, params.stream, 0u, 0u), vec2<u32>(seed[0], seed[1]));
    let r0 = sqrt(-2.0 * ln_unit(unit_open(bits.x)));
    let r1 = sqrt(-2.0 * ln_unit(unit_open(bits.z)));
    let z = vec4<f32>(r0 * cos_sin_turn(unit_open(bits.y)), r1 * cos_sin_turn(unit_open(bits.w)));
    for (var c = 0u; c < 4u; c++) {
        if (first + c < params.n) {
            y[first + c] = z[c];
        }
    }
}
