// Weights of the linear kernels stored as f16 (half the memory and bandwidth), converted to f32
// on load: every product and sum stays f32. Needs `enable f16;` (prelude/enable_f16.wgsl) at the
// top of the module and the adapter's shader-f16 feature.
@group(0) @binding(1) var<storage, read> w4: array<vec4<f16>>;

fn load_w(i: u32) -> vec4<f32> {
    return vec4<f32>(w4[i]);
}
