//! The one declaration of every tensor an engine file holds (SPEC §8): its name and its shape,
//! for a given [`Config`].
//!
//! Everything else follows from it: the file's validation ([`Config::expected_tensors`]), the
//! model loaders (which read each layer by the [`Affine`] or [`TensorSpec`] given here and
//! never spell a name), the lab's latent-input digest, and the exporter on the Python side,
//! which reads [`Manifest::to_json`] through the `humanflow` package. This is the only Rust
//! file where a tensor name is written (`tests/engine/manifest.rs` checks it).

use serde::Serialize;

use super::config::{Config, DecoderConfig, EncoderConfig, MotionConfig, PolicyConfig};
use super::TransformerConfig;

mod walk;
use walk::Tensors;

/// The first part of every tensor name an engine file may hold: a checkpoint's own prefix
/// (`model.` of a Lightning module) is what comes before one of these.
pub const ROOTS: [&str; 12] = [
    "encoder",
    "noisy_encoder",
    "decoder",
    "path_encoder",
    "noisy_path_encoder",
    "path_decoder",
    "scene_encoder",
    "denoiser",
    "schedule",
    "mean_pose",
    "policy",
    "policy_norm",
];

/// One tensor: its name in the file, its shape, and whether it stays f32 in a file whose
/// other tensors are stored as f16 (the sampler's ᾱ table, the mean pose and the policy's
/// normalisation: small and precision-critical).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TensorSpec {
    /// The name, dotted as in the PyTorch state dict.
    pub name: String,
    /// The shape, PyTorch's.
    pub shape: Vec<usize>,
    /// Kept in f32 whatever the storage of the rest.
    pub keep_f32: bool,
}

impl TensorSpec {
    fn new(name: String, shape: Vec<usize>) -> Self {
        TensorSpec {
            name,
            shape,
            keep_f32: false,
        }
    }

    fn f32(name: String, shape: Vec<usize>) -> Self {
        TensorSpec {
            name,
            shape,
            keep_f32: true,
        }
    }

    /// The number of values.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

/// A layer's weight and bias: a linear layer (`[out, in]`), a convolution (`[out, in, k…]`)
/// or a layer norm (`[d]`), each with its bias `[out]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Affine {
    /// The layer's name (the tensors' common prefix), also the label of its GPU buffers.
    pub name: String,
    /// The weight.
    pub weight: TensorSpec,
    /// The bias.
    pub bias: TensorSpec,
}

impl Affine {
    /// `name.weight` of `shape` and `name.bias` `[shape[0]]`.
    fn new(name: String, shape: Vec<usize>) -> Self {
        Affine {
            weight: TensorSpec::new(format!("{name}.weight"), shape.clone()),
            bias: TensorSpec::new(format!("{name}.bias"), vec![shape[0]]),
            name,
        }
    }

    fn linear(name: String, inputs: usize, outputs: usize) -> Self {
        Self::new(name, vec![outputs, inputs])
    }

    /// Output features (channels).
    pub fn outputs(&self) -> usize {
        self.weight.shape[0]
    }

    /// Input features (channels); a layer norm's width.
    pub fn inputs(&self) -> usize {
        *self.weight.shape.get(1).unwrap_or(&self.weight.shape[0])
    }

    /// A 1-D convolution's kernel size (1 for a linear layer).
    pub fn kernel(&self) -> usize {
        *self.weight.shape.get(2).unwrap_or(&1)
    }
}

/// One `nn.TransformerEncoderLayer`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LayerSpec {
    /// The layer's name.
    pub name: String,
    /// `self_attn.in_proj_weight` `[3d, d]` and `in_proj_bias`.
    pub in_proj: Affine,
    /// `self_attn.out_proj` `[d, d]`.
    pub out_proj: Affine,
    /// `linear1` `[ff, d]`.
    pub linear1: Affine,
    /// `linear2` `[d, ff]`.
    pub linear2: Affine,
    /// `norm1` `[d]`.
    pub norm1: Affine,
    /// `norm2` `[d]`.
    pub norm2: Affine,
}

impl LayerSpec {
    fn new(name: String, t: &TransformerConfig) -> Self {
        let (d, ff) = (t.d_model, t.ff);
        let attn = format!("{name}.self_attn");
        LayerSpec {
            in_proj: Affine {
                name: format!("{attn}.in_proj"),
                weight: TensorSpec::new(format!("{attn}.in_proj_weight"), vec![3 * d, d]),
                bias: TensorSpec::new(format!("{attn}.in_proj_bias"), vec![3 * d]),
            },
            out_proj: Affine::linear(format!("{attn}.out_proj"), d, d),
            linear1: Affine::linear(format!("{name}.linear1"), d, ff),
            linear2: Affine::linear(format!("{name}.linear2"), ff, d),
            norm1: Affine::new(format!("{name}.norm1"), vec![d]),
            norm2: Affine::new(format!("{name}.norm2"), vec![d]),
            name,
        }
    }

    fn stack(name: &str, t: &TransformerConfig) -> Vec<Self> {
        (0..t.layers)
            .map(|l| Self::new(format!("{name}.{l}"), t))
            .collect()
    }
}

/// A convolution block of the autoencoder: `c1` (kernel 3) then `c2` (kernel 1).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BlockSpec {
    /// The kernel-3 convolution.
    pub c1: Affine,
    /// The kernel-1 convolution.
    pub c2: Affine,
}

/// E, E_B or a path encoder: its down blocks and its transformer (none in a path module).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncoderSpec {
    /// The module's name.
    pub name: String,
    /// The stride-2 blocks.
    pub down: Vec<BlockSpec>,
    /// The transformer layers.
    pub layers: Vec<LayerSpec>,
}

impl EncoderSpec {
    fn new(name: &str, e: &EncoderConfig, width: usize, transformer: bool) -> Self {
        let mut i = e.in_features;
        let down = (0..e.down_blocks)
            .map(|b| {
                let blk = format!("{name}.down.{b}");
                let c1 = Affine::new(format!("{blk}.c1"), vec![width, i, 3]);
                i = width;
                BlockSpec {
                    c1,
                    c2: Affine::new(format!("{blk}.c2"), vec![width, width, 1]),
                }
            })
            .collect();
        EncoderSpec {
            name: name.into(),
            down,
            layers: if transformer {
                LayerSpec::stack(&format!("{name}.tf.layers"), &e.transformer)
            } else {
                Vec::new()
            },
        }
    }
}

/// D or the path decoder: its transformer (none in a path module), up blocks and projection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecoderSpec {
    /// The module's name.
    pub name: String,
    /// The transformer layers.
    pub layers: Vec<LayerSpec>,
    /// The upsampling blocks.
    pub up: Vec<BlockSpec>,
    /// The kernel-1 projection to the output features.
    pub proj: Affine,
}

impl DecoderSpec {
    fn new(name: &str, d: &DecoderConfig, width: usize, transformer: bool) -> Self {
        let up = (0..d.up_blocks)
            .map(|b| {
                let blk = format!("{name}.up.{b}");
                BlockSpec {
                    c1: Affine::new(format!("{blk}.c1"), vec![width, width, 3]),
                    c2: Affine::new(format!("{blk}.c2"), vec![width, width, 1]),
                }
            })
            .collect();
        DecoderSpec {
            name: name.into(),
            layers: if transformer {
                LayerSpec::stack(&format!("{name}.tf.layers"), &d.transformer)
            } else {
                Vec::new()
            },
            up,
            proj: Affine::new(format!("{name}.proj"), vec![d.out_features, width, 1]),
        }
    }
}

/// The trajectory path's three modules.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PathSpec {
    /// Beside E.
    pub encoder: EncoderSpec,
    /// Beside E_B.
    pub noisy_encoder: EncoderSpec,
    /// Beside D.
    pub decoder: DecoderSpec,
}

/// E_S: its Conv3d layers (`[c, c_in, 3, 3, 3]`) and the projection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneSpec {
    /// The convolutions, in order.
    pub convs: Vec<Affine>,
    /// The linear projection to z_S.
    pub fc: Affine,
}

/// The denoiser.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DenoiserSpec {
    /// The input projection `[d_model, 2·latent]` over `[x_t, z_noisy]`.
    pub inp: Affine,
    /// The timestep embedding table `[train_steps, t_embed_dim]`.
    pub t_emb: TensorSpec,
    /// The timestep MLP's first layer.
    pub t_mlp0: Affine,
    /// The timestep MLP's second layer.
    pub t_mlp2: Affine,
    /// The transformer layers.
    pub layers: Vec<LayerSpec>,
    /// FiLM's projections of z_S, one per layer (none without FiLM).
    pub film: Vec<Affine>,
    /// The output projection.
    pub out: Affine,
}

/// The motion model's tensors.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MotionSpec {
    /// E.
    pub encoder: EncoderSpec,
    /// E_B.
    pub noisy_encoder: EncoderSpec,
    /// D.
    pub decoder: DecoderSpec,
    /// The trajectory path, where the config has one.
    pub path: Option<PathSpec>,
    /// E_S.
    pub scene_encoder: SceneSpec,
    /// The denoiser.
    pub denoiser: DenoiserSpec,
    /// ᾱ_t of every training step.
    pub alphas_cumprod: TensorSpec,
    /// The mean pose `[J, 3]`.
    pub mean_pose: TensorSpec,
}

impl MotionSpec {
    fn new(m: &MotionConfig) -> Self {
        let d = m.pose_dim();
        let s = &m.scene_encoder;
        let mut i = 1;
        let convs = s
            .channels
            .iter()
            .enumerate()
            .map(|(n, &c)| {
                let a = Affine::new(format!("scene_encoder.net.{}", 2 * n), vec![c, i, 3, 3, 3]);
                i = c;
                a
            })
            .collect();
        let scene_encoder = SceneSpec {
            convs,
            fc: Affine::linear("scene_encoder.fc".into(), i, s.out_features),
        };
        let den = &m.denoiser;
        let (dm, latent, steps) = (
            den.transformer.d_model,
            m.latent_dim,
            m.diffusion.train_steps,
        );
        let denoiser = DenoiserSpec {
            inp: Affine::linear("denoiser.inp".into(), 2 * latent, dm),
            t_emb: TensorSpec::new("denoiser.t_emb.weight".into(), vec![steps, den.t_embed_dim]),
            t_mlp0: Affine::linear("denoiser.t_mlp.0".into(), den.t_embed_dim, dm),
            t_mlp2: Affine::linear("denoiser.t_mlp.2".into(), dm, dm),
            layers: LayerSpec::stack("denoiser.layers", &den.transformer),
            film: if den.film {
                (0..den.transformer.layers)
                    .map(|l| Affine::linear(format!("denoiser.film.{l}"), s.out_features, 2 * dm))
                    .collect()
            } else {
                Vec::new()
            },
            out: Affine::linear("denoiser.out".into(), dm, latent),
        };
        MotionSpec {
            encoder: EncoderSpec::new("encoder", &m.encoder, d, true),
            noisy_encoder: EncoderSpec::new("noisy_encoder", &m.noisy_encoder, d, true),
            decoder: DecoderSpec::new("decoder", &m.decoder, d, true),
            path: m.path.as_ref().map(|p| PathSpec {
                encoder: EncoderSpec::new("path_encoder", &m.encoder, p.latent_dim, false),
                noisy_encoder: EncoderSpec::new(
                    "noisy_path_encoder",
                    &m.noisy_encoder,
                    p.latent_dim,
                    false,
                ),
                decoder: DecoderSpec::new("path_decoder", &m.decoder, p.latent_dim, false),
            }),
            scene_encoder,
            denoiser,
            alphas_cumprod: TensorSpec::f32("schedule.alphas_cumprod".into(), vec![steps]),
            mean_pose: TensorSpec::f32("mean_pose".into(), vec![m.joints, 3]),
        }
    }

    /// The tensors that make the latents a policy reads from the observed motion and the scene:
    /// E_B (with its path module), E_S and the mean pose. A policy trained on one file's latents
    /// flies on another's only where these are equal.
    pub fn latent_inputs(&self) -> Vec<&TensorSpec> {
        let mut out: Vec<&TensorSpec> = Vec::new();
        self.noisy_encoder.each(&mut |t| out.push(t));
        if let Some(p) = &self.path {
            p.noisy_encoder.each(&mut |t| out.push(t));
        }
        self.scene_encoder.each(&mut |t| out.push(t));
        out.push(&self.mean_pose);
        out
    }
}

/// The policy's tensors.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PolicySpec {
    /// The token MLP over every z_noisy token (`policy.cm.{2k}`).
    pub cm: Vec<Affine>,
    /// The token MLP over z_S (`policy.cs.{2k}`).
    pub cs: Vec<Affine>,
    /// The velocity MLP (`policy.net.{2k}`).
    pub net: Vec<Affine>,
    /// Mean of the normalised flow state.
    pub y_mean: TensorSpec,
    /// Standard deviation of the normalised flow state.
    pub y_std: TensorSpec,
}

impl PolicySpec {
    /// The policy's tensors for `p`.
    pub fn of(p: &PolicyConfig) -> Self {
        let mlp = |name: &str, mut i: usize, widths: &[usize]| -> Vec<Affine> {
            widths
                .iter()
                .enumerate()
                .map(|(n, &o)| {
                    let a = Affine::linear(format!("{name}.{}", 2 * n), i, o);
                    i = o;
                    a
                })
                .collect()
        };
        let net: Vec<usize> = p
            .hidden
            .iter()
            .copied()
            .chain(std::iter::once(p.y_len()))
            .collect();
        PolicySpec {
            cm: mlp("policy.cm", p.latent_dim, &p.token_mlp),
            cs: mlp("policy.cs", p.latent_dim, &p.token_mlp),
            net: mlp("policy.net", p.input_features(), &net),
            y_mean: TensorSpec::f32("policy_norm.y_mean".into(), vec![p.y_len()]),
            y_std: TensorSpec::f32("policy_norm.y_std".into(), vec![p.y_len()]),
        }
    }
}

/// Every tensor of a config's engine file, by part.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Manifest {
    /// The motion model's, where the config has one.
    pub motion: Option<MotionSpec>,
    /// The policy's, where the config has one.
    pub policy: Option<PolicySpec>,
}

impl Manifest {
    /// The manifest of `cfg`. Its sizes must be within the engine's limits
    /// ([`Config::within_limits`]), or the lists may be unbounded.
    pub fn of(cfg: &Config) -> Self {
        Manifest {
            motion: cfg.motion.as_ref().map(MotionSpec::new),
            policy: cfg.policy.as_ref().map(PolicySpec::of),
        }
    }

    /// Every tensor, in a stable order (the motion model's modules, then the policy's).
    pub fn tensors(&self) -> Vec<&TensorSpec> {
        let mut out = Vec::new();
        self.each(&mut |t| out.push(t));
        out
    }

    /// The manifest as JSON, what the exporter reads: `{"roots": [...], "tensors": [{"name",
    /// "shape", "keep_f32", "latent_input"}, ...]}`.
    pub fn to_json(&self) -> serde_json::Value {
        let latent: std::collections::HashSet<&str> = self
            .motion
            .as_ref()
            .map(|m| m.latent_inputs().iter().map(|t| t.name.as_str()).collect())
            .unwrap_or_default();
        let tensors: Vec<serde_json::Value> = self
            .tensors()
            .into_iter()
            .map(|t| {
                serde_json::json!({
                    "name": t.name,
                    "shape": t.shape,
                    "keep_f32": t.keep_f32,
                    "latent_input": latent.contains(t.name.as_str()),
                })
            })
            .collect();
        serde_json::json!({ "roots": ROOTS, "tensors": tensors })
    }
}

impl Config {
    /// The tensors of this config's engine file ([`Manifest::of`]).
    pub fn manifest(&self) -> Manifest {
        Manifest::of(self)
    }

    /// name → shape of every tensor the file must hold (SPEC §8), in the manifest's order.
    pub fn expected_tensors(&self) -> Vec<(String, Vec<usize>)> {
        self.manifest()
            .tensors()
            .into_iter()
            .map(|t| (t.name.clone(), t.shape.clone()))
            .collect()
    }
}
