// 1-D convolution over time, channels last, with fused bias and activation:
//   y[b, l, co] = act(bias[co] + Σ_k Σ_ci x[b, l·S − P + k, ci] · W[co, ci, k])
// x is [B, L_IN, C_IN]; y is [B, L_OUT, C_OUT] with L_OUT = (L_IN + 2P − KS)/S + 1.
// W arrives as PyTorch [C_OUT, C_IN, KS]; the host repacks it to w4[(k·C_IN + ci)·CO4 + j]
// holding W[4j..4j+4, ci, k]. Each invocation computes 4 output channels of one position;
// the x loads are uniform across the workgroup's lanes.

override B: u32;
override L_IN: u32;
override L_OUT: u32;
override C_IN: u32;
override C_OUT: u32;
override KS: u32;
override S: u32 = 1u;
override P: u32 = 0u;
// 0 none, 1 ReLU.
override ACT: u32 = 0u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let co4 = (C_OUT + 3u) / 4u;
    let j = gid.x;
    // Uniform across the workgroup (from workgroup_id), so the x loads are broadcasts.
    let row = wid.y;
    if (j >= co4 || row >= B * L_OUT) {
        return;
    }
    let b = row / L_OUT;
    let l = row % L_OUT;
    var acc = bias4[j];
    for (var k = 0u; k < KS; k++) {
        let pos = i32(l * S + k) - i32(P);
        if (pos >= 0 && pos < i32(L_IN)) {
            let xo = (b * L_IN + u32(pos)) * C_IN;
            let wo = k * C_IN * co4 + j;
            for (var ci = 0u; ci < C_IN; ci++) {
                acc = fma(vec4<f32>(x[xo + ci]), w4[wo + ci * co4], acc);
            }
        }
    }
    if (ACT == 1u) {
        acc = max(acc, vec4<f32>(0.0));
    }
    for (var c = 0u; c < 4u; c++) {
        let n = j * 4u + c;
        if (n < C_OUT) {
            y[row * C_OUT + n] = acc[c];
        }
    }
}
