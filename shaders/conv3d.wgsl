// 3-D convolution, kernel 3, padding 1, stride 1, channels last, fused bias and activation:
//   y[b, x, y, z, co] = act(bias[co] + Σ_{taps} Σ_ci in[b, x+dx−1, y+dy−1, z+dz−1, ci] · W[co, ci, dx, dy, dz])
// in [B, X, Y, Z, C_IN] → out [B, X, Y, Z, C_OUT]; zero padding outside the grid.
// W arrives as PyTorch [C_OUT, C_IN, 3, 3, 3]; the host repacks it to
// w4[(tap·C_IN + ci)·CO4 + j] holding W[4j..4j+4, ci, tap], tap = (dx·3 + dy)·3 + dz.
//
// Lanes run over voxel columns: one invocation computes ZT = 8 consecutive z voxels × 4 output
// channels (vec4 j = workgroup_id.y). For each (dx, dy, ci) it loads the 10 inputs of its column
// once and the three dz weights once, and does 24 vec4 FMAs with them, so a loaded value feeds
// several FMAs (on lavapipe every load in a loop costs a per-lane gather).

override B: u32;
override X: u32;
override Y: u32;
override Z: u32;
override C_IN: u32;
override C_OUT: u32;
// 0 none, 1 ReLU.
override ACT: u32 = 1u;

const ZT: u32 = 8u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let zblocks = (Z + ZT - 1u) / ZT;
    let columns = B * X * Y * zblocks;
    let col = gid.x + gid.z * nwg.x * 64u;
    if (col >= columns) {
        return;
    }
    let co4 = (C_OUT + 3u) / 4u;
    // Uniform across the workgroup (from workgroup_id), so the weight loads are broadcasts.
    let j = wid.y;
    let zb = col % zblocks;
    let vy = (col / zblocks) % Y;
    let vx = (col / (zblocks * Y)) % X;
    let b = col / (zblocks * Y * X);
    let z0 = zb * ZT;
    var acc: array<vec4<f32>, 8>;
    let bj = bias4[j];
    for (var t = 0u; t < ZT; t++) {
        acc[t] = bj;
    }
    for (var dx = 0u; dx < 3u; dx++) {
        let ix = i32(vx + dx) - 1;
        if (ix < 0 || ix >= i32(X)) {
            continue;
        }
        for (var dy = 0u; dy < 3u; dy++) {
            let iy = i32(vy + dy) - 1;
            if (iy < 0 || iy >= i32(Y)) {
                continue;
            }
            let row = ((b * X + u32(ix)) * Y + u32(iy)) * Z;
            for (var ci = 0u; ci < C_IN; ci++) {
                // The column's inputs z0 − 1 … z0 + ZT, zero outside the grid.
                var xs: array<f32, 10>;
                for (var k = 0u; k < ZT + 2u; k++) {
                    let iz = i32(z0 + k) - 1;
                    let inside = iz >= 0 && iz < i32(Z);
                    let idx = (row + u32(clamp(iz, 0, i32(Z) - 1))) * C_IN + ci;
                    xs[k] = select(0.0, x[idx], inside);
                }
                let wo = ((dx * 3u + dy) * 3u * C_IN + ci) * co4 + j;
                let w0 = w4[wo];
                let w1 = w4[wo + C_IN * co4];
                let w2 = w4[wo + 2u * C_IN * co4];
                for (var t = 0u; t < ZT; t++) {
                    acc[t] = fma(vec4<f32>(xs[t]), w0, acc[t]);
                    acc[t] = fma(vec4<f32>(xs[t + 1u]), w1, acc[t]);
                    acc[t] = fma(vec4<f32>(xs[t + 2u]), w2, acc[t]);
                }
            }
        }
    }
    for (var t = 0u; t < ZT; t++) {
        let vz = z0 + t;
        if (vz >= Z) {
            break;
        }
        var a = acc[t];
        if (ACT == 1u) {
            a = max(a, vec4<f32>(0.0));
        }
        let o = (((b * X + vx) * Y + vy) * Z + vz) * C_OUT;
        for (var c = 0u; c < 4u; c++) {
            let n = j * 4u + c;
            if (n < C_OUT) {
                y[o + n] = a[c];
            }
        }
    }
}
