// Roofline probes for the benchmarks: what the adapter can do at best.
//   fma_probe: ITER rounds of CHAINS independent vec4 FMA chains per invocation, no memory
//              traffic but one store (so nothing is optimised away): 8·CHAINS·ITER flops per
//              invocation.
//   copy:      y = x as vec4, 32 bytes moved per element.

override ITER: u32 = 1024u;
override N4: u32 = 1u;
// Independent vec4 FMA chains per invocation, 1..=8 (enough to hide FMA latency, few enough
// to stay in registers).
override CHAINS: u32 = 4u;

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;

@compute @workgroup_size(64)
fn fma_probe(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    let s = f32(i) * 1e-9;
    var a: array<vec4<f32>, 8>;
    for (var c = 0u; c < CHAINS; c++) {
        a[c] = vec4<f32>(s, s + 0.1, s + 0.2, s + 0.3) + f32(c);
    }
    let m = vec4<f32>(0.999999);
    let k = vec4<f32>(1e-7);
    for (var it = 0u; it < ITER; it++) {
        for (var c = 0u; c < CHAINS; c++) {
            a[c] = fma(a[c], m, k);
        }
    }
    var sum = vec4<f32>(0.0);
    for (var c = 0u; c < CHAINS; c++) {
        sum += a[c];
    }
    y[i % N4] = sum;
}

@compute @workgroup_size(64)
fn copy(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i < N4) {
        y[i] = x[i];
    }
}
