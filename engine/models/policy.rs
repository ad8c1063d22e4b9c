//! The flow-matching MAV policy (SPEC §4): token MLPs on z_noisy and z_S, then a velocity MLP
//! on `[cm(z_noisy), cs(z_S), goal, velocity, pitch, roll, y, t]`; the Euler loop that integrates
//! it is in `crate::sampling::flow` (models only record their layers).
//!
//! The first layer of the velocity MLP is split by input columns: the conditioning part
//! (latents and state) is computed once per act(), the t part is a constant row per step
//! (t_k = k/n is known at load), and only the y part runs every step.

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Program, Tensor};
use crate::models::scope::Scope;
use crate::ops::{columns, elementwise, film, linear::Linear, Activation};
use crate::weights::PolicyConfig;

pub use crate::models::policy_fused::{FusedPolicy, FUSED_MAX_LAYERS, FUSED_SCRATCH_FLOATS};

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

/// The policy's weights on the GPU: the per-layer path (one dispatch per layer, the reference)
/// and, where its activations fit one workgroup's memory, the fused path of
/// `shaders/policy_act.wgsl` (one dispatch for the whole act()).
pub struct Policy {
    cfg: PolicyConfig,
    cm: Vec<Linear>,
    cs: Vec<Linear>,
    first_latents: Linear,
    first_scene: Linear,
    first_state: Linear,
    first_y: Linear,
    t_rows: Vec<Tensor>,
    rest: Vec<Linear>,
    denormalise: Tensor,
    fused: Option<FusedPolicy>,
}

fn token_mlp(gpu: &Gpu, name: &str, mlp: &[DenseWeights], p: &PolicyConfig) -> Result<Vec<Linear>> {
    let mut i = p.latent_dim;
    let n = p.token_mlp.len();
    p.token_mlp
        .iter()
        .zip(mlp)
        .enumerate()
        .map(|(k, (&o, w))| {
            let l = Linear::new(
                gpu,
                &format!("policy.{name}.{}", 2 * k),
                &w.weight,
                Some(&w.bias),
                i,
                o,
                token_activation(p, k, n),
            );
            i = o;
            l
        })
        .collect()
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

impl Policy {
    /// Load `policy` and `policy_norm`.
    pub fn load(gpu: &Gpu, scope: &Scope, norm: &Scope, p: &PolicyConfig) -> Result<Self> {
        Self::new(gpu, p, &PolicyWeights::read(scope, norm, p)?)
    }

    /// Upload host weights for `p`.
    pub fn new(gpu: &Gpu, p: &PolicyConfig, w: &PolicyWeights) -> Result<Self> {
        w.check(p)?;
        let h = p.hidden[0];
        let cols = p.input_features();
        let (net0, b) = (&w.net[0].weight, &w.net[0].bias);
        let [a0, a1, a2, a3, _] = first_columns(p);
        let first_latents = Linear::new(
            gpu,
            "policy.net.0[cm]",
            &columns(net0, h, cols, 0, a0),
            Some(b),
            a0,
            h,
            Activation::None,
        )?;
        let first_scene = Linear::new(
            gpu,
            "policy.net.0[cs]",
            &columns(net0, h, cols, a0, a1),
            None,
            a1 - a0,
            h,
            Activation::None,
        )?;
        let first_state = Linear::new(
            gpu,
            "policy.net.0[state]",
            &columns(net0, h, cols, a1, a2),
            None,
            p.state_features(),
            h,
            Activation::None,
        )?;
        let first_y = Linear::new(
            gpu,
            "policy.net.0[y]",
            &columns(net0, h, cols, a2, a3),
            None,
            p.y_len(),
            h,
            Activation::Relu,
        )?;
        let w_t = columns(net0, h, cols, a3, cols);
        let n = p.euler_steps;
        let t_rows = (0..n)
            .map(|k| {
                let t = k as f32 / n as f32;
                let row: Vec<f32> = w_t.iter().map(|v| v * t).collect();
                Tensor::from_f32(gpu, "policy.net.0[t]", &[1, h], &row)
            })
            .collect::<Result<_>>()?;
        let dims = rest_dims(p);
        let rest = (1..dims.len())
            .map(|k| {
                Linear::new(
                    gpu,
                    &format!("policy.net.{}", 2 * k),
                    &w.net[k].weight,
                    Some(&w.net[k].bias),
                    dims[k - 1],
                    dims[k],
                    rest_activation(k, dims.len()),
                )
            })
            .collect::<Result<_>>()?;
        // y·std + mean as FiLM with γ = std − 1, β = mean.
        let gb: Vec<f32> = w
            .y_std
            .iter()
            .map(|s| s - 1.0)
            .chain(w.y_mean.iter().copied())
            .collect();
        Ok(Policy {
            cfg: p.clone(),
            cm: token_mlp(gpu, "cm", &w.cm, p)?,
            cs: token_mlp(gpu, "cs", &w.cs, p)?,
            first_latents,
            first_scene,
            first_state,
            first_y,
            t_rows,
            rest,
            denormalise: Tensor::from_f32(gpu, "policy_norm", &[1, 2 * p.y_len()], &gb)?,
            fused: FusedPolicy::new(gpu, p, w)?,
        })
    }

    /// The fused one-dispatch act(), where this policy's activations fit one workgroup's memory.
    pub fn fused(&self) -> Option<&FusedPolicy> {
        self.fused.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &PolicyConfig {
        &self.cfg
    }

    fn record_mlp(
        gpu: &Gpu,
        program: &mut Program,
        layers: &[Linear],
        x: &Tensor,
        rows: usize,
    ) -> Result<Tensor> {
        let mut h = x.clone();
        for l in layers {
            let out = Tensor::scratch(gpu, "policy.mlp", &[rows, l.out_features()]);
            l.record(gpu, program, &h, &out, rows)?;
            h = out;
        }
        Ok(h)
    }

    /// Record the conditioning of act(): z_noisy `[batch, tokens, d]`, z_S `[batch, d]`, state
    /// `[batch, s]` = `[goal (3), velocity (3), pitch, roll]` in the body frame (s = 8; with
    /// [`PolicyConfig::human_position`], then the vector to the human, s = 11), through the
    /// token MLPs and the first layer's condition part; returns `[batch, hidden₀]`, the same for
    /// every Euler step.
    pub fn record_conditioning(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        z_noisy: &Tensor,
        z_scene: &Tensor,
        state: &Tensor,
        batch: usize,
    ) -> Result<Tensor> {
        let p = &self.cfg;
        let h = p.hidden[0];
        let sw = p.state_features();
        if state.numel() != sw * batch {
            return Err(Error::shape(
                "policy",
                format!("state must be [{batch}, {sw}], got {:?}", state.shape()),
            ));
        }
        let cm = Self::record_mlp(gpu, program, &self.cm, z_noisy, batch * p.latent_tokens)?;
        let cs = Self::record_mlp(gpu, program, &self.cs, z_scene, batch)?;
        let c0 = Tensor::scratch(gpu, "policy.cond0", &[batch, h]);
        self.first_latents.record(gpu, program, &cm, &c0, batch)?;
        let c1 = Tensor::scratch(gpu, "policy.cond1", &[batch, h]);
        self.first_scene
            .record_with_addend(gpu, program, &cs, Some(&c0), &c1, batch)?;
        let cond = Tensor::scratch(gpu, "policy.cond", &[batch, h]);
        self.first_state
            .record_with_addend(gpu, program, state, Some(&c1), &cond, batch)?;
        Ok(cond)
    }

    /// Euler steps of the flow (the config's).
    pub fn steps(&self) -> usize {
        self.t_rows.len()
    }

    /// Record the velocity v(y, t_k | condition) of Euler step `k`: y `[batch, horizon·controls]`
    /// (normalised), `cond` from [`Policy::record_conditioning`]; returns v like y.
    pub fn record_velocity(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        cond: &Tensor,
        y: &Tensor,
        k: usize,
        batch: usize,
    ) -> Result<Tensor> {
        let h = self.cfg.hidden[0];
        let t_row = self.t_rows.get(k).ok_or_else(|| {
            Error::shape("policy", format!("Euler step {k} of {}", self.t_rows.len()))
        })?;
        let ck = Tensor::scratch(gpu, "policy.cond_t", &[batch, h]);
        elementwise::record_add_broadcast(
            gpu,
            program,
            &format!("policy.step{k}.t"),
            cond,
            t_row,
            &ck,
            batch,
            h,
            batch,
        )?;
        let h1 = Tensor::scratch(gpu, "policy.h1", &[batch, h]);
        self.first_y
            .record_with_addend(gpu, program, y, Some(&ck), &h1, batch)?;
        Self::record_mlp(gpu, program, &self.rest, &h1, batch)
    }

    /// Record the de-normalisation of the final y `[batch, horizon·controls]` into controls
    /// `[batch, horizon, controls]` (policy_norm).
    pub fn record_denormalise(
        &self,
        gpu: &Gpu,
        program: &mut Program,
        y: &Tensor,
        batch: usize,
    ) -> Result<Tensor> {
        let p = &self.cfg;
        let out = Tensor::scratch(gpu, "policy.controls", &[batch, p.horizon, p.controls]);
        film::record(
            gpu,
            program,
            "policy.denormalise",
            y,
            &self.denormalise,
            &out,
            batch,
            1,
            p.y_len(),
        )?;
        Ok(out)
    }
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
