//! The policy on the host (SPEC §4): its weights in PyTorch's layouts, and the shape rules
//! that the per-layer path (`policy.rs`) and the fused kernel (`policy_fused.rs`) both follow:
//! the first layer's input columns, the widths after it, and each layer's activation.

use crate::error::{Error, Result};
use crate::models::load;
use crate::ops::Activation;
use crate::weights::manifest::{Affine, PolicySpec};
use crate::weights::{PolicyConfig, Weights};

/// A linear layer's host weights in PyTorch's layout: weight `[out, in]`, bias `[out]`.
#[derive(Debug, Clone)]
pub struct DenseWeights {
    /// `[out, in]`, row-major.
    pub weight: Vec<f32>,
    /// `[out]`.
    pub bias: Vec<f32>,
}

/// The policy's weights on the host, as the checkpoint names them (SPEC §8): `cm.{2k}`,
/// `cs.{2k}` and `net.{2k}` linear layers, and `policy_norm.y_mean`, `y_std`.
#[derive(Debug, Clone)]
pub struct PolicyWeights {
    /// The token MLP applied to every z_noisy token.
    pub cm: Vec<DenseWeights>,
    /// The token MLP applied to z_S.
    pub cs: Vec<DenseWeights>,
    /// The velocity MLP; `net[0]` reads the whole input `[cm flat, cs, state, y, t]`.
    pub net: Vec<DenseWeights>,
    /// Mean of the normalised flow state.
    pub y_mean: Vec<f32>,
    /// Standard deviation of the normalised flow state.
    pub y_std: Vec<f32>,
}

impl PolicyWeights {
    /// Read the policy's tensors (`spec`) from `w`.
    pub fn read(w: &Weights, spec: &PolicySpec) -> Result<Self> {
        let dense = |a: &Affine| -> Result<DenseWeights> {
            let (weight, bias) = load::affine(w, a)?;
            Ok(DenseWeights {
                weight: weight.to_vec(),
                bias: bias.to_vec(),
            })
        };
        let mlp = |layers: &[Affine]| layers.iter().map(dense).collect::<Result<Vec<_>>>();
        Ok(PolicyWeights {
            cm: mlp(&spec.cm)?,
            cs: mlp(&spec.cs)?,
            net: mlp(&spec.net)?,
            y_mean: load::values(w, &spec.y_mean)?.to_vec(),
            y_std: load::values(w, &spec.y_std)?.to_vec(),
        })
    }

    /// Check every shape against `p` (its manifest, [`PolicySpec::of`]), naming the first
    /// tensor that does not fit.
    pub fn check(&self, p: &PolicyConfig) -> Result<()> {
        let spec = PolicySpec::of(p);
        let fit = |a: &Affine, w: &DenseWeights| -> Result<()> {
            if w.weight.len() != a.weight.numel() || w.bias.len() != a.bias.numel() {
                return Err(Error::shape(
                    "policy",
                    format!(
                        "{} must be {:?} with bias {:?}, got {} and {} values",
                        a.name,
                        a.weight.shape,
                        a.bias.shape,
                        w.weight.len(),
                        w.bias.len()
                    ),
                ));
            }
            Ok(())
        };
        for (specs, mlp) in [
            (&spec.cm, &self.cm),
            (&spec.cs, &self.cs),
            (&spec.net, &self.net),
        ] {
            if mlp.len() != specs.len() {
                let name = specs.first().map_or("policy", |a| a.name.as_str());
                return Err(Error::shape(
                    "policy",
                    format!(
                        "{} has {} layers, the config {}",
                        name.trim_end_matches(|c: char| c.is_ascii_digit() || c == '.'),
                        mlp.len(),
                        specs.len()
                    ),
                ));
            }
            for (a, w) in specs.iter().zip(mlp) {
                fit(a, w)?;
            }
        }
        for (t, v) in [(&spec.y_mean, &self.y_mean), (&spec.y_std, &self.y_std)] {
            if v.len() != t.numel() {
                return Err(Error::shape(
                    "policy_norm",
                    format!("{} must hold {} values, got {}", t.name, t.numel(), v.len()),
                ));
            }
        }
        Ok(())
    }
}

pub(crate) fn token_activation(p: &PolicyConfig, k: usize, n: usize) -> Activation {
    if k + 1 < n || p.token_mlp_final_relu {
        Activation::Relu
    } else {
        Activation::None
    }
}

/// The column ranges of the first layer's input: cm flat, cs, state, y, t.
pub(crate) fn first_columns(p: &PolicyConfig) -> [usize; 5] {
    let tok = p.token_out();
    let a0 = p.latent_tokens * tok;
    [
        a0,
        a0 + tok,
        a0 + tok + p.state_features(),
        p.input_features() - 1,
        p.input_features(),
    ]
}

/// Widths of the velocity MLP after its first layer's input: hidden…, y.
pub(crate) fn rest_dims(p: &PolicyConfig) -> Vec<usize> {
    p.hidden
        .iter()
        .copied()
        .chain(std::iter::once(p.y_len()))
        .collect()
}

pub(crate) fn rest_activation(k: usize, n: usize) -> Activation {
    if k + 1 < n {
        Activation::Relu
    } else {
        Activation::None
    }
}
