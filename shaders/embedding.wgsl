// Embeddings.
//   add_positional: y[b, t, d] = x[b, t, d] + PE(t, d), the sinusoidal encoding
//                   PE(t, 2i) = sin(t / 10000^(2i/D)), PE(t, 2i+1) = cos(t / 10000^(2i/D)).
//   gather_rows:    y[r, :] = table[index[r], :] (the learned timestep embedding lookup);
//                   an index past the table writes NaN, so a bad timestep is loud, not clamped.

override B: u32;
override T: u32 = 1u;
override D: u32;
override TABLE_ROWS: u32 = 1u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<storage, read> table: array<f32>;
@group(0) @binding(3) var<storage, read> index: array<u32>;

fn flat(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

@compute @workgroup_size(64)
fn add_positional(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat(gid, nwg);
    if (i >= B * T * D) {
        return;
    }
    let d = i % D;
    let t = (i / D) % T;
    let pair = f32(d - d % 2u);
    // 10000^(−pair/D) = 2^(−pair/D · log2 10000)
    let freq = exp2(-pair / f32(D) * 13.287712379549449);
    let angle = f32(t) * freq;
    let pe = select(sin(angle), cos(angle), d % 2u == 1u);
    y[i] = x[i] + pe;
}

@compute @workgroup_size(64)
fn gather_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat(gid, nwg);
    if (i >= B * D) {
        return;
    }
    let d = i % D;
    let r = i / D;
    let row = index[r];
    if (row < TABLE_ROWS) {
        y[i] = table[row * D + d];
    } else {
        y[i] = bitcast<f32>(0x7fc00000u);
    }
}
