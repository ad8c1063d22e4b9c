// 3-D convolution, kernel 3, padding 1, stride 1, channels last, fused bias and activation:
//   y[b, x, y, z, co] = act(bias[co] + Σ_{taps} Σ_ci in[b, x+dx−1, y+dy−1, z+dz−1, ci] · W[co, ci, dx, dy, dz])
// in [B, X, Y, Z, C_IN] → out [B, X, Y, Z, C_OUT]; zero padding outside the grid.
// W arrives as PyTorch [C_OUT, C_IN, 3, 3, 3]; the host repacks it to
// w4[(tap·C_IN + ci)·CO4 + j] holding W[4j..4j+4, ci, tap], tap = (dx·3 + dy)·3 + dz.
// Lanes run over voxels; each invocation computes up to 32 output channels (8 vec4) of one
// voxel, so one input load feeds 4·CO_TILE FMAs and the weight loads are uniform.
// Larger C_OUT is split over the grid's y dimension.

override B: u32;
override X: u32;
override Y: u32;
override Z: u32;
override C_IN: u32;
override C_OUT: u32;
// 0 none, 1 ReLU.
override ACT: u32 = 1u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let voxels = X * Y * Z;
    let v = gid.x + gid.z * nwg.x * 64u;
    if (v >= B * voxels) {
        return;
    }
    let co4 = (C_OUT + 3u) / 4u;
    // Uniform across the workgroup (from workgroup_id), so the weight loads are broadcasts.
    let j0 = wid.y * 8u;
    let tile = min(8u, co4 - j0);
    let b = v / voxels;
    let r = v % voxels;
    let vz = r % Z;
    let vy = (r / Z) % Y;
    let vx = r / (Y * Z);
    var acc: array<vec4<f32>, 8>;
    for (var t = 0u; t < tile; t++) {
        acc[t] = bias4[j0 + t];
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
            for (var dz = 0u; dz < 3u; dz++) {
                let iz = i32(vz + dz) - 1;
                if (iz < 0 || iz >= i32(Z)) {
                    continue;
                }
                let tap = (dx * 3u + dy) * 3u + dz;
                let xo = (((b * X + u32(ix)) * Y + u32(iy)) * Z + u32(iz)) * C_IN;
                for (var ci = 0u; ci < C_IN; ci++) {
                    let xv = vec4<f32>(x[xo + ci]);
                    let wo = (tap * C_IN + ci) * co4 + j0;
                    for (var t = 0u; t < tile; t++) {
                        acc[t] = fma(xv, w4[wo + t], acc[t]);
                    }
                }
            }
        }
    }
    for (var t = 0u; t < tile; t++) {
        var a = acc[t];
        if (ACT == 1u) {
            a = max(a, vec4<f32>(0.0));
        }
        for (var c = 0u; c < 4u; c++) {
            let n = (j0 + t) * 4u + c;
            if (n < C_OUT) {
                y[v * C_OUT + n] = a[c];
            }
        }
    }
}
