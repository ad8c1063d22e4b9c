// Elementwise arithmetic over N values:
//   add:            y = a + b
//   scale:          y = a · SCALE
//   add_broadcast:  y[r, c] = a[r, c] + b[r / GROUP, c]  (a row vector per group of GROUP rows,
//                   e.g. one timestep embedding per sample added to each of its tokens)
//   repeat:         y[i] = a[i % C] for i < N (one sample's tensor copied to every sample)
//   concat:         y[r, :C] = a[r, :], y[r, C:C+C2] = b[r, :] (two row blocks side by side)
//   slice:          y[r, c] = a[r, OFF + c] for c < C2, a of C columns (a block of columns)

override N: u32;
override SCALE: f32 = 1.0;
override C: u32 = 1u;
override GROUP: u32 = 1u;
override C2: u32 = 1u;
override OFF: u32 = 0u;

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

fn index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

@compute @workgroup_size(64)
fn add(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < N) {
        y[i] = a[i] + b[i];
    }
}

@compute @workgroup_size(64)
fn scale(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < N) {
        y[i] = a[i] * SCALE;
    }
}

@compute @workgroup_size(64)
fn add_broadcast(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < N) {
        let c = i % C;
        let r = i / C;
        y[i] = a[i] + b[(r / GROUP) * C + c];
    }
}

@compute @workgroup_size(64)
fn repeat(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < N) {
        y[i] = a[i % C];
    }
}

@compute @workgroup_size(64)
fn concat(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < N) {
        let w = C + C2;
        let r = i / w;
        let c = i % w;
        if (c < C) {
            y[i] = a[r * C + c];
        } else {
            y[i] = b[r * C2 + (c - C)];
        }
    }
}

@compute @workgroup_size(64)
fn slice(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < N) {
        let r = i / C2;
        let c = i % C2;
        y[i] = a[r * C + OFF + c];
    }
}
