// Shared prelude: the activations of every kernel that applies one, selected by the module's
// `override ACT: u32` (or per call by code) (0 none, 1 ReLU, 2 GELU (erf), 3 GELU (tanh), 4 SiLU). engine/shaders.rs
// joins this file after each shader that uses it; naga validates the joined module. The
// plain-Rust references are in engine/reference.rs (`activate`), the host enum in engine/ops/mod.rs (`Activation`).

// erf by Abramowitz & Stegun 7.1.26 (absolute error ≤ 1.5e-7).
fn erf_approx(v: f32) -> f32 {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let r = 1.0 - poly * exp(-a * a);
    return select(r, -r, v < 0.0);
}

fn tanh_safe(v: f32) -> f32 {
    let e = exp(-2.0 * abs(v));
    let r = (1.0 - e) / (1.0 + e);
    return select(r, -r, v < 0.0);
}

// The activation of `code` (the host's `Activation::code`): for kernels whose layers differ in
// activation within one dispatch (the fused policy).
fn activate_code(v: f32, code: u32) -> f32 {
    switch code {
        case 1u: { return max(v, 0.0); }
        case 2u: { return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752)); }
        case 3u: { return 0.5 * v * (1.0 + tanh_safe(0.7978845608028654 * (v + 0.044715 * v * v * v))); }
        case 4u: { return v / (1.0 + exp(-v)); }
        default: { return v; }
    }
}

// The activation of the module's `override ACT`.
fn activate(v: f32) -> f32 {
    return activate_code(v, ACT);
}
