//! The policy on the host (SPEC §4): its weights in PyTorch's layouts, and the shape rules
//! that the per-layer path (`policy.rs`) and the fused kernel (`policy_fused.rs`) both follow:
//! the first layer's input columns, the widths after it, and each layer's activation.

use crate::error::{Error, Result};
use crate::models::scope::Scope;
use crate::ops::Activation;
use crate::weights::PolicyConfig;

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
    /// Read `policy` (scope) and `policy_norm` (norm) for `p`.
    pub fn read(scope: &Scope, norm: &Scope, p: &PolicyConfig) -> Result<Self> {
        let dense = |name: String| -> Result<DenseWeights> {
            let s = scope.sub(&name);
            Ok(DenseWeights {
                weight: s.get("weight")?.to_vec(),
                bias: s.get("bias")?.to_vec(),
            })
        };
        let tokens = |name: &str| -> Result<Vec<DenseWeights>> {
            (0..p.token_mlp.len())
                .map(|k| dense(format!("{name}.{}", 2 * k)))
                .collect()
        };
        Ok(PolicyWeights {
            cm: tokens("cm")?,
            cs: tokens("cs")?,
            net: (0..=p.hidden.len())
                .map(|k| dense(format!("net.{}", 2 * k)))
                .collect::<Result<_>>()?,
            y_mean: norm.get("y_mean")?.to_vec(),
            y_std: norm.get("y_std")?.to_vec(),
        })
    }

    /// Check every shape against `p`, naming the first layer that does not fit.
    pub fn check(&self, p: &PolicyConfig) -> Result<()> {
        let fit = |name: String, w: &DenseWeights, i: usize, o: usize| -> Result<()> {
            if w.weight.len() != i * o || w.bias.len() != o {
                return Err(Error::shape(
                    "policy",
                    format!(
                        "{name} must be [{o}, {i}] with bias [{o}], got {} and {} values",
                        w.weight.len(),
                        w.bias.len()
                    ),
                ));
            }
            Ok(())
        };
        for (name, mlp) in [("cm", &self.cm), ("cs", &self.cs)] {
            if mlp.len() != p.token_mlp.len() {
                return Err(Error::shape(
                    "policy",
                    format!(
                        "{name} has {} layers, the config {}",
                        mlp.len(),
                        p.token_mlp.len()
                    ),
                ));
            }
            let mut i = p.latent_dim;
            for (k, (w, &o)) in mlp.iter().zip(&p.token_mlp).enumerate() {
                fit(format!("{name}.{}", 2 * k), w, i, o)?;
                i = o;
            }
        }
        let dims: Vec<usize> = std::iter::once(p.input_features())
            .chain(p.hidden.iter().copied())
            .chain(std::iter::once(p.y_len()))
            .collect();
        if self.net.len() + 1 != dims.len() {
            return Err(Error::shape(
                "policy",
                format!(
                    "net has {} layers, the config {}",
                    self.net.len(),
                    dims.len() - 1
                ),
            ));
        }
        for (k, w) in self.net.iter().enumerate() {
            fit(format!("net.{}", 2 * k), w, dims[k], dims[k + 1])?;
        }
        for (name, v) in [("y_mean", &self.y_mean), ("y_std", &self.y_std)] {
            if v.len() != p.y_len() {
                return Err(Error::shape(
                    "policy_norm",
                    format!("{name} must hold {} values, got {}", p.y_len(), v.len()),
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
