// Nearest-neighbour upsampling over time by an integer FACTOR, channels last:
//   y[b, l, c] = x[b, l / FACTOR, c],  x [B, L, C] → y [B, L·FACTOR, C].

override B: u32;
override L: u32;
override C: u32;
override FACTOR: u32 = 2u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    let lo = L * FACTOR;
    if (i >= B * lo * C) {
        return;
    }
    let c = i % C;
    let l = (i / C) % lo;
    let b = i / (C * lo);
    y[i] = x[(b * L + l / FACTOR) * C + c];
}
