// Sampler updates, one dispatch per step; the per-step coefficients are a small uniform block
// prepared once when the loop is planned.
//   ddpm_posterior: x_s = c_x0 · x̂0 + c_xt · x_t + σ · ε      (DDPM posterior mean + noise)
//   ddpm_start:     x_T = c_x0 · z + σ · ε                       (√ᾱ_T·z_noisy + √(1−ᾱ_T)·ε)
//   euler_step:     y ← y + dt · v                               (flow-matching Euler step)

struct Coefficients {
    c_x0: f32,
    c_xt: f32,
    sigma: f32,
    n: u32,
}

@group(0) @binding(0) var<uniform> k: Coefficients;
@group(0) @binding(1) var<storage, read> x0: array<f32>;
@group(0) @binding(2) var<storage, read> xt: array<f32>;
@group(0) @binding(3) var<storage, read> eps: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

fn flat(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

@compute @workgroup_size(64)
fn ddpm_posterior(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat(gid, nwg);
    if (i < k.n) {
        out[i] = k.c_x0 * x0[i] + k.c_xt * xt[i] + k.sigma * eps[i];
    }
}

@compute @workgroup_size(64)
fn ddpm_start(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat(gid, nwg);
    if (i < k.n) {
        out[i] = k.c_x0 * x0[i] + k.sigma * eps[i];
    }
}

// For euler_step: x0 is the velocity v, xt the state y, c_x0 = dt.
@compute @workgroup_size(64)
fn euler_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat(gid, nwg);
    if (i < k.n) {
        out[i] = xt[i] + k.c_x0 * x0[i];
    }
}
