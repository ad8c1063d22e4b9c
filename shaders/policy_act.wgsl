// The policy's whole act() in one dispatch (SPEC §4): one workgroup per batch row runs the token
// MLPs on z_noisy and z_S, the condition part of the velocity MLP's first layer, the 10 Euler
// steps y ← y + dt·v(y, t_k) and the de-normalisation, with every activation in workgroup memory
// and the weights streamed from one storage buffer. The unfused path (engine/models/policy.rs,
// one dispatch per layer) is its tested reference.
//
// Weights (`params`) are stored transposed as vec4 column groups, [in][ceil(out/4)] per layer
// (zero past out), so that a lane computes four outputs from one vec4 load per input and
// neighbouring lanes read neighbouring weights; every offset is in vec4 units. The layout of `params` and of the
// workgroup scratch `s` is computed on the host (engine/models/policy.rs, `FusedPolicy`) and
// passed in `plan`; every loop bound comes from `plan`, a uniform, so the barriers stay in
// uniform control flow.

// Workgroup scratch in floats: 16 KiB, the WebGPU default limit.
const SCRATCH: u32 = 4096u;
const WG: u32 = 256u;
// activate_code(): shaders/prelude/activations.wgsl (this module applies per-layer codes).
override ACT: u32 = 0u;

struct Plan {
    // tokens T', latent width d, token-MLP layers, velocity-MLP layers after the first
    dims: vec4<u32>,
    // y length, first hidden width h₀, condition columns (T'·tok + tok + state width), Euler steps
    dims2: vec4<u32>,
    // params offsets: first layer's condition part [cond][h₀], its bias, its y part [y][h₀], its t column
    first: vec4<u32>,
    // params offset of y_std then y_mean; token-MLP output width; widest token layer; widest hidden layer
    misc: vec4<u32>,
    // scratch: condition vector, first-layer condition output, y, start of the phase union
    keep: vec4<u32>,
    // scratch (token phase): z_noisy, z_S, ping, pong
    tok: vec4<u32>,
    // scratch (Euler phase): ping, pong, velocity; then the state width (8, or 11 with the
    // vector to the human)
    euler: vec4<u32>,
    // (weight offset, bias offset, in, out) of the cm layers, then cs, then the velocity MLP's rest
    layers: array<vec4<u32>, 24>,
    // activation code of each of those layers, four per entry
    acts: array<vec4<u32>, 6>,
}

@group(0) @binding(0) var<uniform> plan: Plan;
@group(0) @binding(1) var<storage, read> params: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> z_noisy: array<f32>;
@group(0) @binding(3) var<storage, read> z_scene: array<f32>;
@group(0) @binding(4) var<storage, read> state: array<f32>;
@group(0) @binding(5) var<storage, read> y0: array<f32>;
@group(0) @binding(6) var<storage, read_write> controls: array<f32>;

var<workgroup> s: array<f32, SCRATCH>;

fn act_of(l: u32) -> u32 {
    return plan.acts[l / 4u][l % 4u];
}

fn activate4(v: vec4<f32>, code: u32) -> vec4<f32> {
    return vec4<f32>(activate_code(v.x, code), activate_code(v.y, code), activate_code(v.z, code), activate_code(v.w, code));
}

// rows × out outputs of layer l: s[dst + r·dst_stride + j] = act(b_j + Σ_i W[i][j]·s[src + r·src_stride + i]).
fn dense(l: u32, rows: u32, src: u32, src_stride: u32, dst: u32, dst_stride: u32, lid: u32) {
    let ly = plan.layers[l];
    let code = act_of(l);
    let n_in = ly.z;
    let n_out = ly.w;
    let n4 = (n_out + 3u) / 4u;
    for (var idx = lid; idx < rows * n4; idx += WG) {
        let r = idx / n4;
        let j4 = idx % n4;
        var acc = params[ly.y + j4];
        let xs = src + r * src_stride;
        for (var i = 0u; i < n_in; i++) {
            acc += params[ly.x + i * n4 + j4] * s[xs + i];
        }
        let v = activate4(acc, code);
        let o = dst + r * dst_stride + 4u * j4;
        for (var e = 0u; e < min(4u, n_out - 4u * j4); e++) {
            s[o + e] = v[e];
        }
    }
    workgroupBarrier();
}

// A token MLP (layers first..first+count) on `rows` rows from src; its last layer writes rows of
// width tok at dst.
fn token_mlp(first: u32, count: u32, rows: u32, src: u32, src_stride: u32, dst: u32, lid: u32) {
    var cur = src;
    var stride = src_stride;
    for (var l = 0u; l < count; l++) {
        let last = l + 1u == count;
        let ping = select(plan.tok.z, plan.tok.w, l % 2u == 1u);
        let nxt = select(ping, dst, last);
        let to_stride = select(plan.misc.z, plan.misc.y, last);
        dense(first + l, rows, cur, stride, nxt, to_stride, lid);
        cur = nxt;
        stride = to_stride;
    }
}

@compute @workgroup_size(256)
fn act(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.x;
    let tokens = plan.dims.x;
    let d = plan.dims.y;
    let n_tok = plan.dims.z;
    let n_rest = plan.dims.w;
    let ylen = plan.dims2.x;
    let h0 = plan.dims2.y;
    let n_cond = plan.dims2.z;
    let steps = plan.dims2.w;
    let tok = plan.misc.y;
    let cat = plan.keep.x;
    let cond = plan.keep.y;
    let y = plan.keep.z;

    for (var i = lid; i < tokens * d; i += WG) {
        s[plan.tok.x + i] = z_noisy[b * tokens * d + i];
    }
    for (var i = lid; i < d; i += WG) {
        s[plan.tok.y + i] = z_scene[b * d + i];
    }
    let sw = plan.euler.w;
    for (var i = lid; i < sw; i += WG) {
        s[cat + tokens * tok + tok + i] = state[b * sw + i];
    }
    for (var i = lid; i < ylen; i += WG) {
        s[y + i] = y0[b * ylen + i];
    }
    workgroupBarrier();

    // cm on every token (flattened [T', tok] into the condition vector), then cs on z_S.
    token_mlp(0u, n_tok, tokens, plan.tok.x, d, cat, lid);
    token_mlp(n_tok, n_tok, 1u, plan.tok.y, d, cat + tokens * tok, lid);

    // The first layer's condition part, once: b + W_c·[cm ‖ cs ‖ goal ‖ velocity ‖ pitch ‖ roll].
    let h4 = (h0 + 3u) / 4u;
    for (var j4 = lid; j4 < h4; j4 += WG) {
        var acc = params[plan.first.y + j4];
        for (var i = 0u; i < n_cond; i++) {
            acc += params[plan.first.x + i * h4 + j4] * s[cat + i];
        }
        for (var e = 0u; e < min(4u, h0 - 4u * j4); e++) {
            s[cond + 4u * j4 + e] = acc[e];
        }
    }
    workgroupBarrier();

    let dt = 1.0 / f32(steps);
    for (var k = 0u; k < steps; k++) {
        let t = f32(k) / f32(steps);
        // h₁ = ReLU(W_y·y + condition + t·w_t)
        for (var j4 = lid; j4 < h4; j4 += WG) {
            var acc = vec4<f32>(0.0);
            for (var i = 0u; i < ylen; i++) {
                acc += params[plan.first.z + i * h4 + j4] * s[y + i];
            }
            let w_t = params[plan.first.w + j4];
            for (var e = 0u; e < min(4u, h0 - 4u * j4); e++) {
                let j = 4u * j4 + e;
                s[plan.euler.x + j] = max(acc[e] + (s[cond + j] + w_t[e] * t), 0.0);
            }
        }
        workgroupBarrier();
        var cur = plan.euler.x;
        for (var l = 0u; l < n_rest; l++) {
            let last = l + 1u == n_rest;
            let ping = select(plan.euler.y, plan.euler.x, l % 2u == 1u);
            let nxt = select(ping, plan.euler.z, last);
            dense(2u * n_tok + l, 1u, cur, 0u, nxt, 0u, lid);
            cur = nxt;
        }
        for (var i = lid; i < ylen; i += WG) {
            s[y + i] = s[y + i] + dt * s[plan.euler.z + i];
        }
        workgroupBarrier();
    }

    for (var i = lid; i < ylen; i += WG) {
        let y4 = (ylen + 3u) / 4u;
        let sd = params[plan.misc.x + i / 4u][i % 4u];
        let mean = params[plan.misc.x + y4 + i / 4u][i % 4u];
        controls[b * ylen + i] = s[y + i] * sd + mean;
    }
}
