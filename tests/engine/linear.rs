//! The linear kernel (tiled, subgroup and fused-epilogue variants, every activation) against
//! its f64 reference at the models' shapes and at awkward ones, one pipeline for every shape,
//! and its refusal of wrong shapes; tolerance and error measure as in `kernels`.

use crate::common;

use super::kernels::TOL;
use common::{check, gpu, output, rng, upload};
use humanflow::ops::{
    attention,
    linear::{Linear, Tiling},
    Activation,
};
use humanflow::reference;
use humanflow::{Error, Program};
fn linear_case(m: usize, k: usize, n: usize, act: Activation, tile: u32, bias: bool) {
    linear_tiled(
        m,
        k,
        n,
        act,
        Tiling {
            rows: tile,
            cols4: 1,
        },
        bias,
    );
    linear_tiled(
        m,
        k,
        n,
        act,
        Tiling {
            rows: 9 - tile,
            cols4: 2,
        },
        bias,
    );
}

fn linear_tiled(m: usize, k: usize, n: usize, act: Activation, tiling: Tiling, bias: bool) {
    linear_variant(m, k, n, act, tiling, bias, false);
    if gpu().report().subgroups && tiling.cols4 == 1 {
        linear_variant(m, k, n, act, tiling, bias, true);
    }
}

fn linear_variant(
    m: usize,
    k: usize,
    n: usize,
    act: Activation,
    tiling: Tiling,
    bias: bool,
    subgroups: bool,
) {
    let mut r = rng(&format!("linear {m}x{k}x{n}"));
    let s = 1.0 / (k as f32).sqrt();
    let x = r.vec(m * k, -1.0, 1.0);
    let w = r.vec(n * k, -s, s);
    let b = r.vec(n, -0.5, 0.5);
    let b = bias.then_some(b.as_slice());
    let lin = Linear::new(gpu(), "lin", &w, b, k, n, act)
        .unwrap()
        .with_tiling(tiling)
        .unwrap()
        .with_subgroups(gpu(), subgroups)
        .unwrap();
    let xt = upload("x", &[m, k], &x);
    let yt = output("y", &[m, n]);
    let mut p = Program::new();
    lin.record(gpu(), &mut p, &xt, &yt, m).unwrap();
    let want = reference::linear(&x, &w, b, m, k, n, act);
    check(
        &format!("linear {m}×{k}→{n} {act:?} {tiling:?} subgroups {subgroups}"),
        &p,
        &yt,
        &want,
        TOL,
    );
}

#[test]
fn linear_at_model_shapes() {
    // Each case runs the scalar-k and vec4-k kernels (K % 4) with tiles r×1 and (9−r)×2.
    // Denoiser: 10 samples × 12 tokens; in-proj, feed-forward up and down, output head.
    linear_case(120, 256, 768, Activation::None, 4, true);
    linear_case(120, 256, 1024, Activation::Gelu, 4, true);
    linear_case(120, 1024, 256, Activation::None, 4, true);
    linear_case(12, 256, 128, Activation::None, 4, true);
    // Motion encoder feed-forward, FiLM projection, timestep MLP.
    linear_case(12, 128, 512, Activation::Relu, 4, true);
    linear_case(10, 128, 512, Activation::None, 4, true);
    linear_case(1, 256, 256, Activation::Silu, 4, true);
}

#[test]
fn linear_at_awkward_shapes() {
    linear_case(1, 66, 130, Activation::Relu, 4, true);
    linear_case(13, 257, 5, Activation::Gelu, 4, true);
    linear_case(13, 3, 1, Activation::GeluTanh, 4, false);
    linear_case(7, 61, 67, Activation::Silu, 3, true);
    linear_case(10, 104, 7, Activation::None, 8, true);
    linear_case(130, 9, 66, Activation::Relu, 1, false);
    linear_case(9, 300, 260, Activation::None, 5, true); // K % 4 == 0, N4 not a multiple of 64
}

/// The shape of a linear layer and of an attention core travels in a uniform per dispatch, so
/// one pipeline serves every shape: layers of different shapes recorded into one program (one
/// submission) each get their own result, also where the second is larger than the first.
#[test]
fn one_pipeline_serves_every_shape_in_one_program() {
    let mut p = Program::new();
    let mut checks = Vec::new();
    for (i, (m, k, n)) in [(7, 61, 67), (120, 256, 768), (1, 3, 1), (13, 257, 5)]
        .into_iter()
        .enumerate()
    {
        let mut r = rng(&format!("shared pipeline {i}"));
        let s = 1.0 / (k as f32).sqrt();
        let (x, w, b) = (
            r.vec(m * k, -1.0, 1.0),
            r.vec(n * k, -s, s),
            r.vec(n, -0.5, 0.5),
        );
        let lin = Linear::new(gpu(), "lin", &w, Some(&b), k, n, Activation::Gelu).unwrap();
        let (xt, yt) = (upload("x", &[m, k], &x), output("y", &[m, n]));
        lin.record(gpu(), &mut p, &xt, &yt, m).unwrap();
        let want = reference::linear(&x, &w, Some(&b), m, k, n, Activation::Gelu);
        checks.push((format!("linear {m}×{k}→{n} in a shared program"), yt, want));
    }
    for (batch, t, h, dh) in [(3, 13, 8, 5), (10, 12, 8, 32), (1, 1, 8, 128)] {
        let mut r = rng(&format!("shared attention {batch} {t} {dh}"));
        let qkv = r.vec(batch * t * 3 * h * dh, -1.5, 1.5);
        let qt = upload("qkv", &[batch * t, 3 * h * dh], &qkv);
        let ot = output("o", &[batch * t, h * dh]);
        attention::record(gpu(), &mut p, "attn", &qt, &ot, batch, t, h, dh).unwrap();
        let want = reference::attention(&qkv, batch, t, h, dh);
        checks.push((
            format!("attention {batch}×{h}×{t}×{dh} in a shared program"),
            ot,
            want,
        ));
    }
    p.run(gpu()).unwrap();
    for (what, out, want) in checks {
        common::check_values(&what, &out.read_f32(gpu()).unwrap(), &want, TOL);
    }
}

#[test]
fn linear_activations_match_pytorch_definitions() {
    // Inputs spread over [−6, 6] exercise the tails of erf, tanh and the sigmoid.
    for act in [
        Activation::Gelu,
        Activation::GeluTanh,
        Activation::Silu,
        Activation::Relu,
    ] {
        let n = 1001;
        let mut r = rng("activations");
        let x = r.vec(n, -6.0, 6.0);
        let w = [1.0f32];
        let lin = Linear::new(gpu(), "act", &w, None, 1, 1, act).unwrap();
        let xt = upload("x", &[n, 1], &x);
        let yt = output("y", &[n, 1]);
        let mut p = Program::new();
        lin.record(gpu(), &mut p, &xt, &yt, n).unwrap();
        let want = reference::linear(&x, &w, None, n, 1, 1, act);
        check(&format!("activation {act:?}"), &p, &yt, &want, TOL);
    }
}

#[test]
fn linear_rejects_wrong_shapes() {
    let w = vec![0.0; 6];
    let e = Linear::new(gpu(), "enc.fc", &w, None, 4, 2, Activation::None)
        .err()
        .unwrap();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    assert!(
        e.to_string().contains("enc.fc") && e.to_string().contains("[2, 4]"),
        "{e}"
    );
    let lin = Linear::new(gpu(), "enc.fc", &[0.0; 8], None, 4, 2, Activation::None).unwrap();
    let x = upload("x", &[3, 5], &[0.0; 15]);
    let y = output("y", &[3, 2]);
    let e = lin
        .record(gpu(), &mut Program::new(), &x, &y, 3)
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("input (x) must hold 12 values"),
        "{e}"
    );
    let square = Linear::new(gpu(), "enc.sq", &[0.0; 16], None, 4, 4, Activation::None).unwrap();
    let x = upload("x", &[2, 4], &[0.0; 8]);
    let e = square
        .record(gpu(), &mut Program::new(), &x, &x, 2)
        .err()
        .unwrap();
    assert!(e.to_string().contains("shares its buffer"), "{e}");
}
