// Whole `nn.TransformerEncoderLayer`s (SPEC §2) in one dispatch: one workgroup per sample runs
// the in-projection, the attention core, the output projection with its residual, both layer
// norms, the feed-forward with its activation and residual, and the scene FiLM, with a barrier
// between phases, for `plan.layers.x` layers in a row (the denoiser's whole stack). With
// `plan.head` the denoiser's input projection runs first (x_t · W + the precomputed z_noisy part,
// timestep embedding and positional encoding); with `plan.tail` its output projection x̂0 and
// the DDPM posterior x_s = c_x0·x̂0 + c_xt·x_t + σ·ε (shaders/sampler.wgsl) run last: a whole
// denoising step is one dispatch. The activations of a sample live in its own slice of a storage scratch
// buffer (a sample's 12 × 2560 floats are far above a workgroup's memory), which stays in the
// caches between phases. The unfused path (engine/models/transformer.rs, seven dispatches per
// layer) is its tested reference.
//
// Weights: the four matrices of each layer in one buffer `w4` (binding 1, f32 or f16: the
// weights preludes), each transposed into K rows of N/4 vec4 as in shaders/linear.wgsl, at
// vec4 offsets W_QKV, W_OUT, W_L1, W_L2 within the layer's block (layer l's block starts at
// l·plan.layers.y), then the head's and the tail's matrices. Biases and the norms' γ, β in one
// f32 buffer `p4` at P_* within the layer's block (l·plan.layers.z). Every width is a multiple of 4 (the host falls back to the unfused
// path otherwise), so every activation row is whole vec4s.
//
// A phase's matrix product gives a lane one vec4 column group of ROWS rows at a time; the
// rows come from a uniform loop, so the activation loads are the same for every lane (one
// broadcast load on lavapipe) and each loaded weight vec4 serves ROWS rows.

// The shapes and offsets come from the uniform plan (copied into these at the start): as
// run-time values they keep LLVM from unrolling every loop of small layers, which made
// lavapipe's compile of this many-barrier kernel take minutes.
var<private> T: u32;
var<private> D: u32;
var<private> H: u32;
var<private> FF: u32;
// Width of the head's input and the tail's output (the latent), a multiple of 4, at most D
// and FF (its rows live in the scratch of the activations).
var<private> LATENT: u32;
var<private> W_QKV: u32;
var<private> W_OUT: u32;
var<private> W_L1: u32;
var<private> W_L2: u32;
var<private> P_QKV: u32;
var<private> P_OUT: u32;
var<private> P_L1: u32;
var<private> P_L2: u32;
var<private> P_N1G: u32;
var<private> P_N1B: u32;
var<private> P_N2G: u32;
var<private> P_N2B: u32;
override NORM_FIRST: bool;
// The feed-forward's activation: activate() of shaders/prelude/activations.wgsl.
override ACT: u32 = 0u;
override EPS: f32 = 1e-5;
// Rows per register tile, 1..=8.
override ROWS: u32 = 4u;
// FiLM after each layer: y ← y · (1 + γ) + β, γβ one row per sample or one for all
// (FILM_ROWS 1); layer l reads its γ at row·plan.layers.w + l·2D/4 (vec4) and β D/4 after
// it (the same arithmetic as shaders/film.wgsl).
override HAS_FILM: bool = false;
override FILM_ROWS: u32 = 1u;

struct Plan {
    // layers in this dispatch, vec4 of weights per layer, vec4 of vectors per layer, vec4 per
    // γβ row
    layers: vec4<u32>,
    // on (1), weights, bias (vec4 offsets), unused
    head: vec4<u32>,
    // on (1), weights, bias, add noise (1)
    tail: vec4<u32>,
    // c_x0, c_xt, σ, unused
    coef: vec4<f32>,
    // T, D, H, FF
    dims: vec4<u32>,
    // W_QKV, W_OUT, W_L1, W_L2
    w: vec4<u32>,
    // P_QKV, P_OUT, P_L1, P_L2, then P_N1G, P_N1B, P_N2G, P_N2B
    p0: vec4<u32>,
    p1: vec4<u32>,
    // LATENT, unused ×3
    misc: vec4<u32>,
}

const WG: u32 = 256u;
// No addend, no residual, no FiLM.
const NONE: u32 = 0xffffffffu;

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
// w4 (binding 1) and load_w(): shaders/prelude/weights_f32.wgsl or weights_f16.wgsl.
@group(0) @binding(2) var<storage, read> p4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> s: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> film_gb: array<vec4<f32>>;
// Head: z_noisy's projection (+ bias) [B·T, D] and the step's rows [T, D] (timestep embedding +
// positional encoding); tail: ε [B·T, LATENT] and x̂0 out. Stand-ins where unused.
@group(0) @binding(6) var<storage, read> head_add: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> row_add: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read> noise: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> x0_out: array<vec4<f32>>;
@group(0) @binding(10) var<uniform> plan: Plan;

// Scratch of one sample, in vec4: a [T, D] (the input, then x1), qkv [T, 3D], n [T, D] (norm
// output, attention output), m [T, D] (a projection before its residual norm), hid [T, FF],
// then the attention scores [H, T, T] (floats, rounded up to vec4).
fn d4() -> u32 { return D / 4u; }
fn off_a() -> u32 { return 0u; }
fn off_qkv() -> u32 { return T * d4(); }
fn off_n() -> u32 { return off_qkv() + 3u * T * d4(); }
fn off_m() -> u32 { return off_n() + T * d4(); }
fn off_hid() -> u32 { return off_m() + T * d4(); }
fn off_p() -> u32 { return off_hid() + T * (FF / 4u); }
fn per_sample() -> u32 { return off_p() + (H * T * T + 3u) / 4u; }

fn act4(v: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(activate(v.x), activate(v.y), activate(v.z), activate(v.w));
}

// dst[r, j] = act(b[j] + Σ_k src[r, k]·W[k, j] (+ add[r, j])) for the T rows of a sample, with
// n_in4 and n_out4 vec4 columns; offsets in vec4 (sample base included), `add` NONE for none,
// `film_l` the layer whose FiLM follows (NONE for none).
fn dense(w: u32, bias: u32, n_in4: u32, n_out4: u32, src: u32, dst: u32, add: u32, with_act: bool, film_l: u32, sample: u32, lid: u32) {
    for (var r0 = 0u; r0 < T; r0 += ROWS) {
        let rows = min(ROWS, T - r0);
        for (var j4 = lid; j4 < n_out4; j4 += WG) {
            var acc: array<vec4<f32>, 8>;
            let b = p4[bias + j4];
            for (var r = 0u; r < ROWS; r++) {
                acc[r] = b;
            }
            for (var k4 = 0u; k4 < n_in4; k4++) {
                let o = w + 4u * k4 * n_out4 + j4;
                let w0 = load_w(o);
                let w1 = load_w(o + n_out4);
                let w2 = load_w(o + 2u * n_out4);
                let w3 = load_w(o + 3u * n_out4);
                for (var r = 0u; r < ROWS; r++) {
                    // Rows past T read row T − 1 (never stored), so the loop stays branch-free.
                    let xv = s[src + min(r0 + r, T - 1u) * n_in4 + k4];
                    var a = acc[r];
                    a = fma(vec4<f32>(xv.x), w0, a);
                    a = fma(vec4<f32>(xv.y), w1, a);
                    a = fma(vec4<f32>(xv.z), w2, a);
                    a = fma(vec4<f32>(xv.w), w3, a);
                    acc[r] = a;
                }
            }
            for (var r = 0u; r < rows; r++) {
                let row = r0 + r;
                var v = acc[r];
                if (add != NONE) {
                    v += s[add + row * n_out4 + j4];
                }
                if (with_act) {
                    v = act4(v);
                }
                s[dst + row * n_out4 + j4] = film(v, sample, j4, film_l);
            }
        }
    }
    storageBarrier();
}

fn film(v: vec4<f32>, sample: u32, j4: u32, l: u32) -> vec4<f32> {
    if (!HAS_FILM || l == NONE) {
        return v;
    }
    let b = select(sample, 0u, FILM_ROWS == 1u);
    let at = b * plan.layers.w + l * 2u * d4();
    let g = film_gb[at + j4];
    let be = film_gb[at + d4() + j4];
    return fma(v, vec4<f32>(1.0) + g, be);
}

// dst = LN(src (+ res)) · γ + β row by row (one lane per row, two passes as PyTorch's biased
// variance); `res` NONE for none, `film_l` as in dense().
fn norm(src: u32, res: u32, dst: u32, g: u32, be: u32, film_l: u32, sample: u32, lid: u32) {
    for (var row = lid; row < T; row += WG) {
        let o = row * d4();
        var sum = vec4<f32>(0.0);
        for (var i = 0u; i < d4(); i++) {
            sum += row_value(src, res, o + i);
        }
        let mean = (sum.x + sum.y + sum.z + sum.w) / f32(D);
        var var4 = vec4<f32>(0.0);
        for (var i = 0u; i < d4(); i++) {
            let d = row_value(src, res, o + i) - vec4<f32>(mean);
            var4 = fma(d, d, var4);
        }
        let inv = inverseSqrt((var4.x + var4.y + var4.z + var4.w) / f32(D) + EPS);
        for (var i = 0u; i < d4(); i++) {
            let v = (row_value(src, res, o + i) - vec4<f32>(mean)) * inv * p4[g + i] + p4[be + i];
            s[dst + o + i] = film(v, sample, i, film_l);
        }
    }
    storageBarrier();
}

fn row_value(src: u32, res: u32, i: u32) -> vec4<f32> {
    if (res == NONE) {
        return s[src + i];
    }
    return s[src + i] + s[res + i];
}

// The attention core on qkv (q | k | v per token, heads concatenated) into dst [T, D]: the
// scores of every (head, query, key) first, then per (head, query, vec4 of the head) the
// softmax-weighted values.
fn attention(qkv: u32, scores: u32, dst: u32, lid: u32) {
    let dh4 = d4() / H;
    let row4 = 3u * d4();
    let scale = inverseSqrt(f32(D / H));
    for (var idx = lid; idx < H * T * T; idx += WG) {
        let j = idx % T;
        let i = (idx / T) % T;
        let h = idx / (T * T);
        let q = qkv + i * row4 + h * dh4;
        let k = qkv + j * row4 + d4() + h * dh4;
        var acc = 0.0;
        for (var c = 0u; c < dh4; c++) {
            acc += dot(s[q + c] * scale, s[k + c]);
        }
        let p = scores + idx;
        s[p / 4u][p % 4u] = acc;
    }
    storageBarrier();
    for (var idx = lid; idx < H * T * dh4; idx += WG) {
        let c = idx % dh4;
        let i = (idx / dh4) % T;
        let h = idx / (dh4 * T);
        let row = scores + (h * T + i) * T;
        var m = s[row / 4u][row % 4u];
        for (var j = 1u; j < T; j++) {
            let p = row + j;
            m = max(m, s[p / 4u][p % 4u]);
        }
        var l = 0.0;
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < T; j++) {
            let p = row + j;
            let e = exp(s[p / 4u][p % 4u] - m);
            l += e;
            acc = fma(vec4<f32>(e), s[qkv + j * row4 + 2u * d4() + h * dh4 + c], acc);
        }
        s[dst + i * d4() + h * dh4 + c] = acc / l;
    }
    storageBarrier();
}

// Layer l on the sample's activations in `a` (in place), FiLM last.
fn layer(l: u32, a: u32, qkv: u32, n: u32, m: u32, hid: u32, scores: u32, sample: u32, lid: u32) {
    let w = l * plan.layers.y;
    let p = l * plan.layers.z;
    if (NORM_FIRST) {
        // x1 = x + out(attention(in(LN1(x)))); x ← FiLM(x1 + l2(act(l1(LN2(x1))))).
        norm(a, NONE, n, p + P_N1G, p + P_N1B, NONE, sample, lid);
        dense(w + W_QKV, p + P_QKV, d4(), 3u * d4(), n, qkv, NONE, false, NONE, sample, lid);
        attention(qkv, scores, n, lid);
        dense(w + W_OUT, p + P_OUT, d4(), d4(), n, a, a, false, NONE, sample, lid);
        norm(a, NONE, n, p + P_N2G, p + P_N2B, NONE, sample, lid);
        dense(w + W_L1, p + P_L1, d4(), FF / 4u, n, hid, NONE, true, NONE, sample, lid);
        dense(w + W_L2, p + P_L2, FF / 4u, d4(), hid, a, a, false, l, sample, lid);
    } else {
        // x1 = LN1(x + out(attention(in(x)))); x ← FiLM(LN2(x1 + l2(act(l1(x1))))).
        dense(w + W_QKV, p + P_QKV, d4(), 3u * d4(), a, qkv, NONE, false, NONE, sample, lid);
        attention(qkv, scores, n, lid);
        dense(w + W_OUT, p + P_OUT, d4(), d4(), n, m, NONE, false, NONE, sample, lid);
        norm(m, a, a, p + P_N1G, p + P_N1B, NONE, sample, lid);
        dense(w + W_L1, p + P_L1, d4(), FF / 4u, a, hid, NONE, true, NONE, sample, lid);
        dense(w + W_L2, p + P_L2, FF / 4u, d4(), hid, m, NONE, false, NONE, sample, lid);
        norm(m, a, a, p + P_N2G, p + P_N2B, l, sample, lid);
    }
}

fn load_plan() {
    T = plan.dims.x;
    D = plan.dims.y;
    H = plan.dims.z;
    FF = plan.dims.w;
    LATENT = plan.misc.x;
    W_QKV = plan.w.x;
    W_OUT = plan.w.y;
    W_L1 = plan.w.z;
    W_L2 = plan.w.w;
    P_QKV = plan.p0.x;
    P_OUT = plan.p0.y;
    P_L1 = plan.p0.z;
    P_L2 = plan.p0.w;
    P_N1G = plan.p1.x;
    P_N1B = plan.p1.y;
    P_N2G = plan.p1.z;
    P_N2B = plan.p1.w;
}

// One layer, without head or tail (the encoders' and decoder's layers): a smaller kernel than
// `step`, which lavapipe compiles in a fraction of the time.
@compute @workgroup_size(256)
fn layer_main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    load_plan();
    let sample = wid.x;
    let base = sample * per_sample();
    let a = base + off_a();
    for (var i = lid; i < T * d4(); i += WG) {
        s[a + i] = x[sample * T * d4() + i];
    }
    storageBarrier();
    layer(0u, a, base + off_qkv(), base + off_n(), base + off_m(), base + off_hid(), 4u * (base + off_p()), sample, lid);
    for (var i = lid; i < T * d4(); i += WG) {
        y[sample * T * d4() + i] = s[a + i];
    }
}

// `plan.layers.x` layers, with the head and the tail where the plan says so (a whole
// denoising step).
@compute @workgroup_size(256)
fn step(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    load_plan();
    let sample = wid.x;
    let base = sample * per_sample();
    let a = base + off_a();
    let qkv = base + off_qkv();
    let n = base + off_n();
    let m = base + off_m();
    let hid = base + off_hid();
    let scores = 4u * (base + off_p());
    let l4 = LATENT / 4u;
    if (plan.head.x == 1u) {
        // x_t into hid, the addends into a, then a ← x_t · W + a.
        for (var i = lid; i < T * l4; i += WG) {
            s[hid + i] = x[sample * T * l4 + i];
        }
        for (var i = lid; i < T * d4(); i += WG) {
            s[a + i] = head_add[sample * T * d4() + i] + row_add[i];
        }
        storageBarrier();
        dense(plan.head.y, plan.head.z, l4, d4(), hid, a, a, false, NONE, sample, lid);
    } else {
        for (var i = lid; i < T * d4(); i += WG) {
            s[a + i] = x[sample * T * d4() + i];
        }
        storageBarrier();
    }
    for (var l = 0u; l < plan.layers.x; l++) {
        layer(l, a, qkv, n, m, hid, scores, sample, lid);
    }
    if (plan.tail.x == 1u) {
        // x̂0 into n, then the posterior from it and x_t.
        dense(plan.tail.y, plan.tail.z, d4(), l4, a, n, NONE, false, NONE, sample, lid);
        let c = plan.coef;
        for (var i = lid; i < T * l4; i += WG) {
            let g = sample * T * l4 + i;
            let x0 = s[n + i];
            x0_out[g] = x0;
            var next = c.x * x0 + c.y * x[g];
            if (plan.tail.w == 1u) {
                next += c.z * noise[g];
            }
            y[g] = next;
        }
    } else {
        for (var i = lid; i < T * d4(); i += WG) {
            y[sample * T * d4() + i] = s[a + i];
        }
    }
}
