// Global average pooling over the voxels (or positions) of each sample, channels last:
//   y[b, c] = (1/V) Σ_v x[b, v, c]
// In two barrier-free stages: `partial_sums` adds CHUNK consecutive voxels per invocation into
// part[b, chunk, c]; `finish` adds the chunks and divides by V.

override B: u32;
override V: u32;
override C: u32;
override CHUNK: u32 = 256u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> part: array<f32>;
@group(0) @binding(2) var<storage, read> part_in: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

fn chunks() -> u32 {
    return (V + CHUNK - 1u) / CHUNK;
}

@compute @workgroup_size(64)
fn partial_sums(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    let nc = chunks();
    if (i >= B * nc * C) {
        return;
    }
    let c = i % C;
    let chunk = (i / C) % nc;
    let b = i / (C * nc);
    let v0 = chunk * CHUNK;
    let v1 = min(v0 + CHUNK, V);
    var s = 0.0;
    for (var v = v0; v < v1; v++) {
        s += x[(b * V + v) * C + c];
    }
    part[i] = s;
}

@compute @workgroup_size(64)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= B * C) {
        return;
    }
    let c = i % C;
    let b = i / C;
    let nc = chunks();
    var s = 0.0;
    for (var k = 0u; k < nc; k++) {
        s += part_in[(b * nc + k) * C + c];
    }
    y[i] = s / f32(V);
}
