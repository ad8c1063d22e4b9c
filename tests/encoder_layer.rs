//! A whole transformer encoder layer built from the kernels equals the CPU reference
//! composition (`reference::encoder_layer`, PyTorch `nn.TransformerEncoderLayer` semantics), for
//! post-norm and pre-norm, ReLU and GELU, at the motion encoder's and the denoiser's sizes.
//!
//! Tolerance 2e-5: the reference rounds to f32 between sub-layers as the engine does, so what
//! remains is accumulation order across seven chained kernels.

mod common;

use common::{check, gpu, output, rng, upload};
use humanflow::models::transformer::{EncoderLayer, EncoderLayerConfig};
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
    let layer = EncoderLayer::new(gpu(), "layers.0", cfg, &w).unwrap();
    let xt = upload("x", &[batch * seq, d], &x);
    let out = output("out", &[batch * seq, d]);
    let mut p = Program::new();
    layer.record(gpu(), &mut p, &xt, &out, batch, seq).unwrap();
    let want = reference::encoder_layer(&x, &w, batch, seq, d, heads, ff, norm_first, act, 1e-5);
    check(
        &format!(
            "encoder layer b{batch} t{seq} d{d} h{heads} ff{ff} norm_first {norm_first} {act:?}"
        ),
        &p,
        &out,
        &want,
        2e-5,
    );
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
    case(3, 5, 36, 3, 70, false, Activation::Gelu);
    case(1, 1, 20, 4, 9, true, Activation::Relu);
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
