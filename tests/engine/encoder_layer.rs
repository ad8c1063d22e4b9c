//! A whole transformer encoder layer built from the kernels equals the CPU reference
//! composition (`reference::encoder_layer`, PyTorch `nn.TransformerEncoderLayer` semantics), for
//! post-norm and pre-norm, ReLU and GELU, at the motion encoder's and the denoiser's sizes.
//!
//! Both paths: the fused one-dispatch kernel (`shaders/encoder_layer.wgsl`) and the seven-kernel
//! path, each against the reference and against each other, outputs poisoned first.
//!
//! Tolerance 2e-5: the reference rounds to f32 between sub-layers as the engine does, so what
//! remains is accumulation order across seven chained kernels (1e-5 between the two paths).

use crate::common;

use common::{check, check_values, gpu, output, rng, upload};
use humanflow::models::transformer::{EncoderLayer, EncoderLayerConfig};
use humanflow::models::transformer_fused::FusedEncoderLayer;
use humanflow::ops::Activation;
use humanflow::reference::{self, EncoderLayerWeights};
use humanflow::Program;

fn case(
    batch: usize,
    seq: usize,
    d: usize,
    heads: usize,
    ff: usize,
    norm_first: bool,
    act: Activation,
) {
    let mut r = rng("encoder layer");
    let w = EncoderLayerWeights::random(&mut r, d, ff);
    let x = r.vec(batch * seq * d, -1.0, 1.0);
    let cfg = EncoderLayerConfig {
        d_model: d,
        heads,
        ff,
        norm_first,
        activation: act,
        eps: 1e-5,
    };
    let fused = EncoderLayer::fused(gpu(), "layers.0", cfg, &w).unwrap();
    assert_eq!(
        fused.is_fused(),
        FusedEncoderLayer::supports(&cfg),
        "d{d} h{heads} ff{ff}: the fused kernel where it covers the shapes"
    );
    let unfused = EncoderLayer::unfused(gpu(), "layers.0", cfg, &w).unwrap();
    let xt = upload("x", &[batch * seq, d], &x);
    let want = reference::encoder_layer(&x, &w, batch, seq, d, heads, ff, norm_first, act, 1e-5);
    let what = format!("b{batch} t{seq} d{d} h{heads} ff{ff} norm_first {norm_first} {act:?}");
    let mut outs = Vec::new();
    for (path, layer, dispatches) in [("fused", &fused, 1), ("unfused", &unfused, 7)] {
        if path == "fused" && !fused.is_fused() {
            continue;
        }
        let out = output("out", &[batch * seq, d]);
        let mut p = Program::new();
        layer.record(gpu(), &mut p, &xt, &out, batch, seq).unwrap();
        assert_eq!(p.len(), dispatches, "{what}: {path} dispatches");
        check(
            &format!("encoder layer ({path}) {what}"),
            &p,
            &out,
            &want,
            2e-5,
        );
        outs.push(out.read_f32(gpu()).unwrap());
    }
    if let [a, b] = &outs[..] {
        let b: Vec<f64> = b.iter().map(|&v| v as f64).collect();
        check_values(&format!("fused vs unfused {what}"), a, &b, 1e-5);
    }
}

#[test]
fn post_norm_relu_motion_encoder_size() {
    case(1, 12, 128, 8, 512, false, Activation::Relu);
}

#[test]
fn pre_norm_relu_motion_encoder_size() {
    case(2, 13, 128, 8, 512, true, Activation::Relu);
}

#[test]
fn post_norm_gelu_denoiser_size_ten_samples() {
    case(10, 12, 256, 8, 1024, false, Activation::Gelu);
}

#[test]
fn pre_norm_gelu_denoiser_size() {
    case(1, 13, 256, 8, 1024, true, Activation::Gelu);
}

#[test]
fn awkward_sizes() {
    // Off the fused kernel's vec4 widths: the unfused path alone.
    case(3, 5, 36, 3, 70, false, Activation::Gelu);
    case(1, 1, 20, 4, 9, true, Activation::Relu);
    // Fused: sequences off every register tile (13 and 7 are prime, 1 is one row), heads of
    // 4 and 12, feed-forwards off 64-lane multiples.
    case(3, 13, 20, 5, 36, false, Activation::Gelu);
    case(2, 7, 24, 2, 44, true, Activation::Gelu);
    case(4, 1, 8, 2, 12, false, Activation::Relu);
    // (The small fixture's post-norm shape runs in the parity tests, on its own weights, and
    // pre-norm ReLU in pre_norm_relu_motion_encoder_size: each case here is one more fused
    // shader to compile, a minute's part of a cold run.)
}

#[test]
fn bad_head_count_is_a_typed_error() {
    let mut r = rng("encoder layer heads");
    let w = EncoderLayerWeights::random(&mut r, 30, 16);
    let cfg = EncoderLayerConfig {
        d_model: 30,
        heads: 8,
        ff: 16,
        norm_first: false,
        activation: Activation::Relu,
        eps: 1e-5,
    };
    let e = EncoderLayer::new(gpu(), "tf.layers.3", cfg, &w)
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("tf.layers.3") && e.to_string().contains("8 heads"),
        "{e}"
    );
}
