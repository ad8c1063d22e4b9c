// FiLM: y[b,t,c] = h[b,t,c] · (1 + γ[b,c]) + β[b,c], with γβ[b] = [γ (D) | β (D)], the output of
// one Linear(z_S) per layer, broadcast over the T tokens of sample b.

override B: u32;
override T: u32;
override D: u32;
// Rows of gamma_beta: B (one per sample) or 1 (one conditioning shared by all samples).
override GB_ROWS: u32;

@group(0) @binding(0) var<storage, read> h: array<f32>;
@group(0) @binding(1) var<storage, read> gamma_beta: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i >= B * T * D) {
        return;
    }
    let c = i % D;
    let b = select(i / (T * D), 0u, GB_ROWS == 1u);
    let g = gamma_beta[b * 2u * D + c];
    let be = gamma_beta[b * 2u * D + D + c];
    y[i] = fma(h[i], 1.0 + g, be);
}
