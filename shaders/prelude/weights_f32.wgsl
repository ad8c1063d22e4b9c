// Weights of the linear kernels stored as f32 (engine/ops/linear.rs: the default).
@group(0) @binding(1) var<storage, read> w4: array<vec4<f32>>;

fn load_w(i: u32) -> vec4<f32> {
    return w4[i];
}
