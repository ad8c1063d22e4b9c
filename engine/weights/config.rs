//! The model configuration stored in every weights file (`config` metadata, JSON), mirroring
//! `tools/humanflow_ref/config.py`. Unknown keys are refused, so a file written by a newer
//! training side with a changed decision fails loudly instead of running with the old one.

use serde::{Deserialize, Deserializer};

use crate::motion::follow::Follow;
use crate::ops::Activation;

/// A value the config names by a string, with its typed meaning: the one table of names per
/// kind ([`Named::NAMES`]) is what parses it.
pub trait Named: Sized + Copy + PartialEq + std::fmt::Debug + 'static {
    /// Every name this engine knows, with its value.
    const NAMES: &'static [(&'static str, Self)];

    /// The value of `name`, if known.
    fn from_name(name: &str) -> Option<Self> {
        Self::NAMES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }

    /// The known names, comma-separated (for messages).
    fn expected() -> String {
        Self::NAMES
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A named config value: the name as written and its typed value when the engine knows it.
/// Reading never fails on an unknown name, so [`Config::problems`] reports it with its key
/// beside every other problem; a validated config holds only known names.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice<T> {
    name: String,
    value: Option<T>,
}

impl<T: Named> Choice<T> {
    /// A known value.
    pub fn new(value: T) -> Self {
        let name = T::NAMES
            .iter()
            .find(|(_, v)| *v == value)
            .map_or("", |(n, _)| *n);
        Choice {
            name: name.into(),
            value: Some(value),
        }
    }

    /// The typed value (`None` for a name the engine does not know).
    pub fn get(&self) -> Option<T> {
        self.value
    }

    /// The name as written.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl<'de, T: Named> Deserialize<'de> for Choice<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        let value = T::from_name(&name);
        Ok(Choice { name, value })
    }
}

impl Named for Activation {
    const NAMES: &'static [(&'static str, Self)] = &[
        ("relu", Activation::Relu),
        ("gelu", Activation::Gelu),
        ("gelu_tanh", Activation::GeluTanh),
    ];
}

/// How the sampler starts (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartRule {
    /// x_start = √ᾱ_t0·z_noisy + √(1−ᾱ_t0)·ε.
    NoisyLatent,
    /// x_start = ε.
    PureNoise,
}

impl Named for StartRule {
    const NAMES: &'static [(&'static str, Self)] = &[
        ("noisy_latent", StartRule::NoisyLatent),
        ("pure_noise", StartRule::PureNoise),
    ];
}

/// What the denoiser predicts (the engine runs x0-prediction).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prediction {
    /// x̂0.
    X0,
}

impl Named for Prediction {
    const NAMES: &'static [(&'static str, Self)] = &[("x0", Prediction::X0)];
}

/// The β schedule (the engine computes the linear one).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BetaSchedule {
    /// β linear from beta_start to beta_end over the training steps.
    Linear,
}

impl Named for BetaSchedule {
    const NAMES: &'static [(&'static str, Self)] = &[("linear", BetaSchedule::Linear)];
}

/// The version of the file layout this engine reads.
pub const FORMAT_VERSION: u32 = 1;

/// The whole configuration: the motion model, the policy, or both.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Must be [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Names of the joints, in order (SPEC §1).
    pub joint_order: Vec<String>,
    /// E, E_B, D, E_S, the denoiser and the sampler.
    pub motion: Option<MotionConfig>,
    /// The MAV policy.
    pub policy: Option<PolicyConfig>,
}

/// One transformer stack (`nn.TransformerEncoder` of identical layers).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TransformerConfig {
    /// Width.
    pub d_model: usize,
    /// Number of layers.
    pub layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// `relu`, `gelu` (exact, erf) or `gelu_tanh`.
    pub activation: Choice<Activation>,
    /// Pre-norm (`true`) or post-norm.
    pub norm_first: bool,
    /// Layer-norm epsilon.
    pub layer_norm_eps: f64,
    /// Training-time dropout (unused at inference).
    pub dropout: f64,
}

/// E or E_B.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Input features per frame (66 for E, 88 for E_B).
    pub in_features: usize,
    /// Stride-2 conv blocks (each halves the time axis).
    pub down_blocks: usize,
    /// The transformer.
    pub transformer: TransformerConfig,
}

/// D.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DecoderConfig {
    /// Output features per frame (66).
    pub out_features: usize,
    /// Upsampling blocks (each doubles the time axis).
    pub up_blocks: usize,
    /// The transformer.
    pub transformer: TransformerConfig,
}

/// The trajectory path (this project's decision; absent: SPEC §2's single path). The latent's
/// last `latent_dim` features come from `path_encoder` (`noisy_path_encoder` for E_B): E's
/// (E_B's) convolution blocks at this width on the same input, + positional encoding, no
/// transformer; D's output gains `path_decoder`'s of them: + positional encoding, D's up blocks
/// at this width and its k1 projection, no transformer. E, E_B and D keep the first
/// `motion.latent_dim − latent_dim` features.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PathConfig {
    /// The path's latent features per token.
    pub latent_dim: usize,
}

/// Values of the three occupancy states in the scene grid.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OccupancyValues {
    /// Occupied voxels.
    pub occupied: f32,
    /// Unknown voxels.
    pub unknown: f32,
    /// Free voxels.
    pub free: f32,
}

/// E_S and its grid.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Voxels along x, y, z.
    pub grid: [usize; 3],
    /// Edge of a voxel in metres.
    pub voxel_size: f64,
    /// Canonical-frame position of the grid's lower corner.
    pub origin: [f64; 3],
    /// Output channels of the three Conv3d layers.
    pub channels: Vec<usize>,
    /// Width of z_S.
    pub out_features: usize,
    /// Encoding of the occupancy states.
    pub values: OccupancyValues,
}

impl SceneConfig {
    /// SPEC §2's default grid: 32 × 32 × 16 voxels of 0.125 m over x, y ∈ [−2, 2] m and
    /// z ∈ [0, 2] m of the canonical frame; channels 8, 16, 32; z_S of 128; occupied +1,
    /// unknown 0, free −1.
    pub fn spec_default() -> Self {
        SceneConfig {
            grid: [32, 32, 16],
            voxel_size: 0.125,
            origin: [-2.0, -2.0, 0.0],
            channels: vec![8, 16, 32],
            out_features: 128,
            values: OccupancyValues {
                occupied: 1.0,
                unknown: 0.0,
                free: -1.0,
            },
        }
    }
}

/// The denoiser.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DenoiserConfig {
    /// Width of the learned timestep embedding.
    pub t_embed_dim: usize,
    /// The transformer.
    pub transformer: TransformerConfig,
    /// FiLM from z_S after each layer.
    pub film: bool,
}

/// The diffusion schedule and sampler.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DiffusionConfig {
    /// Training steps (rows of the timestep embedding and of ᾱ).
    pub train_steps: usize,
    /// `linear`.
    pub beta_schedule: Choice<BetaSchedule>,
    /// First β.
    pub beta_start: f64,
    /// Last β.
    pub beta_end: f64,
    /// `x0`.
    pub prediction: Choice<Prediction>,
    /// Whether x̂0 is clipped (the engine supports `false`).
    pub clip_x0: bool,
    /// Inference timesteps, decreasing (e.g. 90, 80, …, 0).
    pub inference_timesteps: Vec<usize>,
    /// `noisy_latent` (√ᾱ·z_noisy + √(1−ᾱ)·ε) or `pure_noise` (ε).
    pub start: Choice<StartRule>,
}

/// The motion model.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// Joints J.
    pub joints: usize,
    /// Frames per window T.
    pub window: usize,
    /// Latent width d (with a [`PathConfig`], the pose's features and the path's).
    pub latent_dim: usize,
    /// Latent tokens T'.
    pub latent_tokens: usize,
    /// The trajectory path (absent: none).
    #[serde(default)]
    pub path: Option<PathConfig>,
    /// How the output follows the joints it sees, as measured for this model on validation
    /// (this project's decision; absent: [`Follow::default`], the setting chosen for the first
    /// default weights). Commands and the API use it unless told otherwise.
    #[serde(default)]
    pub follow: Option<Follow>,
    /// E.
    pub encoder: EncoderConfig,
    /// E_B.
    pub noisy_encoder: EncoderConfig,
    /// D.
    pub decoder: DecoderConfig,
    /// E_S.
    pub scene_encoder: SceneConfig,
    /// The denoiser.
    pub denoiser: DenoiserConfig,
    /// Schedule and sampler.
    pub diffusion: DiffusionConfig,
}

impl MotionConfig {
    /// The model's own following ([`Self::follow`], else [`Follow::default`]).
    pub fn follow_default(&self) -> Follow {
        self.follow.unwrap_or_default()
    }

    /// The path's latent features per token (0 without a path).
    pub fn path_dim(&self) -> usize {
        self.path.as_ref().map_or(0, |p| p.latent_dim)
    }

    /// The width of E's, E_B's and D's transformers: the latent less the path's features.
    pub fn pose_dim(&self) -> usize {
        self.latent_dim.saturating_sub(self.path_dim())
    }

    /// What [`Self::pose_dim`] is called in messages.
    fn pose_width_name(&self) -> String {
        match &self.path {
            None => format!("latent_dim {}", self.latent_dim),
            Some(p) => format!(
                "latent_dim {} less path.latent_dim {}, {}",
                self.latent_dim,
                p.latent_dim,
                self.pose_dim()
            ),
        }
    }
}

/// The policy.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Width of the latent tokens it reads.
    pub latent_dim: usize,
    /// Number of z_noisy tokens.
    pub latent_tokens: usize,
    /// Control horizon T.
    pub horizon: usize,
    /// Controls per step (3: thrust, pitch and roll references).
    pub controls: usize,
    /// Widths of the shared token MLP.
    pub token_mlp: Vec<usize>,
    /// Whether the token MLP's last layer has a ReLU.
    pub token_mlp_final_relu: bool,
    /// Hidden widths of the velocity MLP.
    pub hidden: Vec<usize>,
    /// Euler steps from t = 0 to 1.
    pub euler_steps: usize,
    /// An extension of SPEC §4 (absent or false: the SPEC's policy). When true, the state gains
    /// the vector from the MAV to the human (`humanflow_navigation::policy_frame`'s `to_human`,
    /// 3 values after pitch and roll) and z_noisy is E_B of the window in its own canonical
    /// frame: the motion model's latents do not carry a human moved metres from the origin
    /// faithfully, so the policy is told where the human is instead.
    #[serde(default)]
    pub human_position: bool,
    /// What the policy's z tokens hold (absent: SPEC §4's latents).
    #[serde(default)]
    pub conditioning: PolicyConditioning,
}

/// Values per past-joints token before its zero padding: the 22 joints' coordinates and their
/// mask ([`PolicyConditioning::PastJoints`]).
pub const PAST_JOINT_FEATURES: usize = 4 * crate::motion::skeleton::J;

/// What the policy reads as its `latent_tokens` z tokens, beside z_S.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PolicyConditioning {
    /// z_noisy, E_B's latent tokens of the window (SPEC §4).
    #[default]
    Latent,
    /// The paper's "past joints" ablation: the observed joints themselves, in the policy
    /// frame, instead of the pretrained encoder's latents
    /// (`humanflow_navigation::policy_frame::PolicyFrame::past_joint_tokens`): `latent_tokens`
    /// observed frames at a stride of 2 ending at the last one, each the 22 joints'
    /// coordinates then their mask (88 values), zero-padded to `latent_dim`.
    PastJoints,
}

impl PolicyConfig {
    /// Width of the state after the latents: goal 3, velocity 3, pitch, roll, and with
    /// [`PolicyConfig::human_position`] the vector to the human (3).
    pub fn state_features(&self) -> usize {
        if self.human_position {
            11
        } else {
            8
        }
    }

    /// Length of the flow state y (controls × horizon).
    pub fn y_len(&self) -> usize {
        self.controls * self.horizon
    }

    /// Width of the token MLP's output.
    pub fn token_out(&self) -> usize {
        *self.token_mlp.last().unwrap_or(&0)
    }

    /// Width of the velocity MLP's input: [cm(z_noisy) flat, cs(z_S), goal 3, velocity 3,
    /// pitch, roll, (to the human 3), y, t] (SPEC §8).
    pub fn input_features(&self) -> usize {
        self.latent_tokens * self.token_out()
            + self.token_out()
            + self.state_features()
            + self.y_len()
            + 1
    }

    /// Why this policy cannot read the latents of motion model `m`, one sentence a problem
    /// (empty: it can): z_noisy's tokens and width against E_B's output (not with the
    /// past-joints ablation, whose tokens are the joints themselves), and z_S's width against
    /// E_S's output. The one check for a policy and a motion model, in one file
    /// ([`Config::problems`]) or two (`humanflow_navigation::planners::check_policy_motion`);
    /// `tools/humanflow_ref/validate.py` words it the same.
    pub fn motion_problems(&self, m: &MotionConfig) -> Vec<String> {
        let mut p = Vec::new();
        if self.conditioning == PolicyConditioning::Latent
            && (self.latent_tokens, self.latent_dim) != (m.latent_tokens, m.latent_dim)
        {
            p.push(format!(
                "the policy reads z_noisy of {} tokens × {} and the motion model's E_B writes {} × {}",
                self.latent_tokens, self.latent_dim, m.latent_tokens, m.latent_dim
            ));
        }
        if self.latent_dim != m.scene_encoder.out_features {
            p.push(format!(
                "the policy reads z_S of {} features and the motion model's E_S writes {}",
                self.latent_dim, m.scene_encoder.out_features
            ));
        }
        p
    }
}

fn check_transformer(problems: &mut Vec<String>, at: &str, t: &TransformerConfig) {
    if t.heads == 0 || !t.d_model.is_multiple_of(t.heads) {
        problems.push(format!(
            "{at}: d_model {} does not divide into {} heads",
            t.d_model, t.heads
        ));
    } else if t.d_model / t.heads > limits().head_dim {
        problems.push(format!(
            "{at}: head dimension {} exceeds the engine's {}",
            t.d_model / t.heads,
            limits().head_dim
        ));
    }
    if t.activation.get().is_none() {
        problems.push(format!(
            "{at}: unknown activation {:?} ({})",
            t.activation.name(),
            Activation::expected()
        ));
    }
    if t.layers == 0 || t.ff == 0 {
        problems.push(format!("{at}: layers and ff must be ≥ 1"));
    }
}

/// The largest value of each size the engine plans (bounds that keep every derived size, buffer
/// and loop finite before anything is allocated), from `engine/weights/limits.json` — the file
/// the exporter (`tools/humanflow_ref/validate.py`) reads too.
#[derive(Debug, Clone, Deserialize)]
pub struct Limits {
    /// Transformer layers per stack.
    pub layers: usize,
    /// Model width (d_model, latent_dim, t_embed_dim, out_features, MLP widths, channels).
    pub width: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// Attention heads.
    pub heads: usize,
    /// Head dimension (d_model / heads) the attention kernel handles.
    pub head_dim: usize,
    /// Down or up blocks (each halves or doubles the frames).
    pub blocks: usize,
    /// Frames of a window (and latent tokens).
    pub window: usize,
    /// Joints.
    pub joints: usize,
    /// Voxels of the scene grid along one axis.
    pub grid_axis: usize,
    /// Voxels of the scene grid in all.
    pub grid_voxels: usize,
    /// Conv3d layers of the scene encoder.
    pub conv_layers: usize,
    /// Diffusion training steps.
    pub train_steps: usize,
    /// Policy MLP layers (token MLP or hidden).
    pub mlp_layers: usize,
    /// Euler steps of the policy.
    pub euler_steps: usize,
    /// Policy horizon and controls (each).
    pub horizon: usize,
}

/// The limits of `engine/weights/limits.json` (compiled in).
pub fn limits() -> &'static Limits {
    static L: std::sync::OnceLock<Limits> = std::sync::OnceLock::new();
    L.get_or_init(|| {
        #[derive(Deserialize)]
        struct File {
            #[serde(rename = "_comment")]
            _comment: String,
            #[serde(flatten)]
            limits: Limits,
        }
        let f: File = serde_json::from_str(include_str!("limits.json"))
            .expect("engine/weights/limits.json is part of the crate and parses");
        assert_eq!(
            f.limits.head_dim,
            crate::ops::attention::MAX_HEAD_DIM,
            "limits.json head_dim must equal the attention kernel's MAX_HEAD_DIM"
        );
        f.limits
    })
}

fn bound(p: &mut Vec<String>, key: &str, v: usize, lo: usize, hi: usize) {
    if v < lo || v > hi {
        p.push(format!("{key} = {v} is outside {lo}..={hi}"));
    }
}

fn bound_transformer(p: &mut Vec<String>, at: &str, t: &TransformerConfig) {
    let l = limits();
    bound(p, &format!("{at}.d_model"), t.d_model, 1, l.width);
    bound(p, &format!("{at}.layers"), t.layers, 1, l.layers);
    bound(p, &format!("{at}.heads"), t.heads, 1, l.heads);
    bound(p, &format!("{at}.ff"), t.ff, 1, l.ff);
    if !(t.layer_norm_eps.is_finite() && t.layer_norm_eps > 0.0 && t.layer_norm_eps < 1.0) {
        p.push(format!(
            "{at}.layer_norm_eps = {} must be in (0, 1)",
            t.layer_norm_eps
        ));
    }
    if !(t.dropout >= 0.0 && t.dropout < 1.0) {
        p.push(format!("{at}.dropout = {} must be in [0, 1)", t.dropout));
    }
}

impl Config {
    /// Sizes and values out of the ranges the engine can plan ([`limits()`]); these are checked
    /// first, since the other checks compute with them.
    fn out_of_bounds(&self) -> Vec<String> {
        let l = limits();
        let (joints, window, width, blocks) = (l.joints, l.window, l.width, l.blocks);
        let (grid_axis, grid_voxels, conv_layers) = (l.grid_axis, l.grid_voxels, l.conv_layers);
        let (train_steps, horizon, euler_steps, mlp_layers) =
            (l.train_steps, l.horizon, l.euler_steps, l.mlp_layers);
        let mut p = Vec::new();
        if let Some(m) = &self.motion {
            bound(&mut p, "motion.joints", m.joints, 1, joints);
            bound(&mut p, "motion.window", m.window, 1, window);
            bound(&mut p, "motion.latent_dim", m.latent_dim, 1, width);
            bound(&mut p, "motion.latent_tokens", m.latent_tokens, 1, window);
            if let Some(path) = &m.path {
                bound(&mut p, "motion.path.latent_dim", path.latent_dim, 1, width);
            }
            if let Some(f) = &m.follow {
                for (key, v, hi) in [
                    ("motion.follow.prior", f.prior, 1.0),
                    ("motion.follow.sigma", f.sigma, m.window as f64),
                ] {
                    if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                        p.push(format!("{key} = {v} is outside 0..={hi}"));
                    }
                }
            }
            for (name, e) in [
                ("motion.encoder", &m.encoder),
                ("motion.noisy_encoder", &m.noisy_encoder),
            ] {
                bound(
                    &mut p,
                    &format!("{name}.in_features"),
                    e.in_features,
                    1,
                    width,
                );
                bound(
                    &mut p,
                    &format!("{name}.down_blocks"),
                    e.down_blocks,
                    0,
                    blocks,
                );
                bound_transformer(&mut p, &format!("{name}.transformer"), &e.transformer);
            }
            let d = &m.decoder;
            bound(
                &mut p,
                "motion.decoder.out_features",
                d.out_features,
                1,
                width,
            );
            bound(&mut p, "motion.decoder.up_blocks", d.up_blocks, 0, blocks);
            bound_transformer(&mut p, "motion.decoder.transformer", &d.transformer);
            let s = &m.scene_encoder;
            for (a, &n) in ["x", "y", "z"].iter().zip(&s.grid) {
                bound(
                    &mut p,
                    &format!("motion.scene_encoder.grid.{a}"),
                    n,
                    1,
                    grid_axis,
                );
            }
            if s.grid.iter().all(|&n| (1..=grid_axis).contains(&n)) {
                bound(
                    &mut p,
                    "motion.scene_encoder.grid voxels",
                    s.grid.iter().product(),
                    1,
                    grid_voxels,
                );
            }
            if !(s.voxel_size.is_finite() && s.voxel_size > 0.0) {
                p.push(format!(
                    "motion.scene_encoder.voxel_size = {} must be a positive number of metres",
                    s.voxel_size
                ));
            }
            if s.origin.iter().any(|c| !c.is_finite()) {
                p.push("motion.scene_encoder.origin is not finite".into());
            }
            let v = &s.values;
            if ![v.occupied, v.unknown, v.free]
                .iter()
                .all(|x| x.is_finite())
            {
                p.push("motion.scene_encoder.values are not finite".into());
            }
            bound(
                &mut p,
                "motion.scene_encoder.channels (layers)",
                s.channels.len(),
                1,
                conv_layers,
            );
            for (i, &c) in s.channels.iter().enumerate() {
                bound(
                    &mut p,
                    &format!("motion.scene_encoder.channels[{i}]"),
                    c,
                    1,
                    width,
                );
            }
            bound(
                &mut p,
                "motion.scene_encoder.out_features",
                s.out_features,
                1,
                width,
            );
            bound(
                &mut p,
                "motion.denoiser.t_embed_dim",
                m.denoiser.t_embed_dim,
                1,
                width,
            );
            bound_transformer(
                &mut p,
                "motion.denoiser.transformer",
                &m.denoiser.transformer,
            );
            let d = &m.diffusion;
            bound(
                &mut p,
                "motion.diffusion.train_steps",
                d.train_steps,
                1,
                train_steps,
            );
            bound(
                &mut p,
                "motion.diffusion.inference_timesteps (count)",
                d.inference_timesteps.len(),
                1,
                d.train_steps.clamp(1, train_steps),
            );
            if !(d.beta_start.is_finite()
                && d.beta_end.is_finite()
                && d.beta_start > 0.0
                && d.beta_end < 1.0
                && d.beta_start <= d.beta_end)
            {
                p.push(format!(
                    "motion.diffusion: beta_start {} and beta_end {} must satisfy 0 < beta_start ≤ beta_end < 1",
                    d.beta_start, d.beta_end
                ));
            }
        }
        if let Some(pc) = &self.policy {
            bound(&mut p, "policy.latent_dim", pc.latent_dim, 1, width);
            bound(&mut p, "policy.latent_tokens", pc.latent_tokens, 1, window);
            bound(&mut p, "policy.horizon", pc.horizon, 1, horizon);
            bound(&mut p, "policy.controls", pc.controls, 1, horizon);
            bound(&mut p, "policy.euler_steps", pc.euler_steps, 1, euler_steps);
            if pc.conditioning == PolicyConditioning::PastJoints {
                if pc.latent_dim < PAST_JOINT_FEATURES {
                    p.push(format!(
                        "policy.latent_dim {}: past_joints tokens hold 88 values (22 joints × 3 and their mask)",
                        pc.latent_dim
                    ));
                }
                if pc.human_position {
                    p.push(
                        "policy: human_position and conditioning past_joints exclude each other (past joints already say where the human is)"
                            .into(),
                    );
                }
            }
            for (key, list) in [
                ("policy.token_mlp", &pc.token_mlp),
                ("policy.hidden", &pc.hidden),
            ] {
                bound(
                    &mut p,
                    &format!("{key} (layers)"),
                    list.len(),
                    1,
                    mlp_layers,
                );
                for (i, &w) in list.iter().enumerate() {
                    bound(&mut p, &format!("{key}[{i}]"), w, 1, width);
                }
            }
        }
        p
    }

    /// Whether every size is within [`limits()`] (so that the tensor list and every plan are
    /// bounded).
    pub fn within_limits(&self) -> bool {
        self.out_of_bounds().is_empty()
    }

    /// Every inconsistency of the configuration, or none. Sizes out of [`limits()`] are
    /// reported alone (the other checks would compute with them).
    pub fn problems(&self) -> Vec<String> {
        let bounds = self.out_of_bounds();
        if !bounds.is_empty() {
            return bounds;
        }
        let mut p = Vec::new();
        if self.format_version != FORMAT_VERSION {
            p.push(format!(
                "config format_version {} is not the {FORMAT_VERSION} this engine reads",
                self.format_version
            ));
        }
        if self.motion.is_none() && self.policy.is_none() {
            p.push("config has neither `motion` nor `policy`".into());
        }
        if let Some(m) = &self.motion {
            if self.joint_order.len() != m.joints {
                p.push(format!(
                    "joint_order names {} joints, motion.joints is {}",
                    self.joint_order.len(),
                    m.joints
                ));
            }
            if let Some(path) = &m.path {
                if path.latent_dim >= m.latent_dim {
                    p.push(format!(
                        "motion.path.latent_dim {} leaves no pose features of latent_dim {}",
                        path.latent_dim, m.latent_dim
                    ));
                }
            }
            let (width, pose) = (m.pose_width_name(), m.pose_dim());
            for (name, e) in [
                ("motion.encoder", &m.encoder),
                ("motion.noisy_encoder", &m.noisy_encoder),
            ] {
                check_transformer(&mut p, &format!("{name}.transformer"), &e.transformer);
                if e.transformer.d_model != pose {
                    p.push(format!(
                        "{name}: d_model {} differs from {width}",
                        e.transformer.d_model
                    ));
                }
                if m.window >> e.down_blocks != m.latent_tokens
                    || m.window % (1 << e.down_blocks) != 0
                {
                    p.push(format!(
                        "{name}: {} down blocks take {} frames to {}, not latent_tokens {}",
                        e.down_blocks,
                        m.window,
                        m.window as f64 / (1u64 << e.down_blocks) as f64,
                        m.latent_tokens
                    ));
                }
            }
            check_transformer(&mut p, "motion.decoder.transformer", &m.decoder.transformer);
            if m.decoder.transformer.d_model != pose {
                p.push(format!(
                    "motion.decoder: d_model {} differs from {width}",
                    m.decoder.transformer.d_model
                ));
            }
            if m.latent_tokens << m.decoder.up_blocks != m.window {
                p.push(format!(
                    "motion.decoder: {} up blocks take {} tokens to {} frames, not window {}",
                    m.decoder.up_blocks,
                    m.latent_tokens,
                    m.latent_tokens << m.decoder.up_blocks,
                    m.window
                ));
            }
            let s = &m.scene_encoder;
            if s.channels.is_empty() || s.grid.contains(&0) {
                p.push("motion.scene_encoder: needs ≥ 1 conv layer and a non-empty grid".into());
            }
            check_transformer(
                &mut p,
                "motion.denoiser.transformer",
                &m.denoiser.transformer,
            );
            let d = &m.diffusion;
            if d.beta_schedule.get().is_none() {
                p.push(format!(
                    "motion.diffusion.beta_schedule {:?}: the engine computes {}",
                    d.beta_schedule.name(),
                    BetaSchedule::expected()
                ));
            }
            if d.prediction.get().is_none() {
                p.push(format!(
                    "motion.diffusion.prediction {:?}: the engine runs x0-prediction",
                    d.prediction.name()
                ));
            }
            if d.clip_x0 {
                p.push("motion.diffusion.clip_x0 is true: the engine does not clip".into());
            }
            if d.start.get().is_none() {
                p.push(format!(
                    "motion.diffusion.start {:?}: noisy_latent or pure_noise",
                    d.start.name()
                ));
            }
            if d.inference_timesteps.is_empty() {
                p.push("motion.diffusion.inference_timesteps is empty".into());
            }
            if d.inference_timesteps.windows(2).any(|w| w[1] >= w[0]) {
                p.push(format!(
                    "motion.diffusion.inference_timesteps {:?} are not decreasing",
                    d.inference_timesteps
                ));
            }
            if let Some(t) = d.inference_timesteps.iter().find(|&&t| t >= d.train_steps) {
                p.push(format!(
                    "motion.diffusion.inference_timesteps holds {t} ≥ train_steps {}",
                    d.train_steps
                ));
            }
        }
        if let Some(pc) = &self.policy {
            if pc.token_mlp.is_empty()
                || pc.hidden.is_empty()
                || pc.euler_steps == 0
                || pc.y_len() == 0
            {
                p.push("policy: token_mlp, hidden, euler_steps and horizon × controls must be non-empty".into());
            }
            if let Some(m) = &self.motion {
                p.extend(pc.motion_problems(m));
            }
        }
        p
    }

    /// name → shape of every tensor the file must hold (SPEC §8), in a stable order.
    pub fn expected_tensors(&self) -> Vec<(String, Vec<usize>)> {
        let mut out: Vec<(String, Vec<usize>)> = Vec::new();
        let mut put = |n: String, s: Vec<usize>| out.push((n, s));
        fn layer(put: &mut dyn FnMut(String, Vec<usize>), prefix: &str, t: &TransformerConfig) {
            let (d, ff) = (t.d_model, t.ff);
            for (n, s) in [
                ("self_attn.in_proj_weight", vec![3 * d, d]),
                ("self_attn.in_proj_bias", vec![3 * d]),
                ("self_attn.out_proj.weight", vec![d, d]),
                ("self_attn.out_proj.bias", vec![d]),
                ("linear1.weight", vec![ff, d]),
                ("linear1.bias", vec![ff]),
                ("linear2.weight", vec![d, ff]),
                ("linear2.bias", vec![d]),
                ("norm1.weight", vec![d]),
                ("norm1.bias", vec![d]),
                ("norm2.weight", vec![d]),
                ("norm2.bias", vec![d]),
            ] {
                put(format!("{prefix}{n}"), s);
            }
        }
        fn linear(put: &mut dyn FnMut(String, Vec<usize>), name: &str, i: usize, o: usize) {
            put(format!("{name}.weight"), vec![o, i]);
            put(format!("{name}.bias"), vec![o]);
        }
        fn conv1d(
            put: &mut dyn FnMut(String, Vec<usize>),
            name: &str,
            i: usize,
            o: usize,
            k: usize,
        ) {
            put(format!("{name}.weight"), vec![o, i, k]);
            put(format!("{name}.bias"), vec![o]);
        }
        // An encoder's down blocks, or a decoder's up blocks and projection, at width `w`.
        fn down(put: &mut dyn FnMut(String, Vec<usize>), part: &str, e: &EncoderConfig, w: usize) {
            let mut i = e.in_features;
            for b in 0..e.down_blocks {
                conv1d(put, &format!("{part}.down.{b}.c1"), i, w, 3);
                conv1d(put, &format!("{part}.down.{b}.c2"), w, w, 1);
                i = w;
            }
        }
        fn up(put: &mut dyn FnMut(String, Vec<usize>), part: &str, d: &DecoderConfig, w: usize) {
            for b in 0..d.up_blocks {
                conv1d(put, &format!("{part}.up.{b}.c1"), w, w, 3);
                conv1d(put, &format!("{part}.up.{b}.c2"), w, w, 1);
            }
            conv1d(put, &format!("{part}.proj"), w, d.out_features, 1);
        }
        if let Some(m) = &self.motion {
            let d = m.pose_dim();
            for (part, e) in [("encoder", &m.encoder), ("noisy_encoder", &m.noisy_encoder)] {
                down(&mut put, part, e, d);
                for l in 0..e.transformer.layers {
                    layer(&mut put, &format!("{part}.tf.layers.{l}."), &e.transformer);
                }
            }
            for l in 0..m.decoder.transformer.layers {
                layer(
                    &mut put,
                    &format!("decoder.tf.layers.{l}."),
                    &m.decoder.transformer,
                );
            }
            up(&mut put, "decoder", &m.decoder, d);
            if let Some(path) = &m.path {
                let w = path.latent_dim;
                down(&mut put, "path_encoder", &m.encoder, w);
                down(&mut put, "noisy_path_encoder", &m.noisy_encoder, w);
                up(&mut put, "path_decoder", &m.decoder, w);
            }
            let d = m.latent_dim;
            let s = &m.scene_encoder;
            let mut i = 1;
            for (n, &c) in s.channels.iter().enumerate() {
                put(
                    format!("scene_encoder.net.{}.weight", 2 * n),
                    vec![c, i, 3, 3, 3],
                );
                put(format!("scene_encoder.net.{}.bias", 2 * n), vec![c]);
                i = c;
            }
            linear(&mut put, "scene_encoder.fc", i, s.out_features);
            let den = &m.denoiser;
            let dm = den.transformer.d_model;
            let steps = m.diffusion.train_steps;
            linear(&mut put, "denoiser.inp", 2 * d, dm);
            put("denoiser.t_emb.weight".into(), vec![steps, den.t_embed_dim]);
            linear(&mut put, "denoiser.t_mlp.0", den.t_embed_dim, dm);
            linear(&mut put, "denoiser.t_mlp.2", dm, dm);
            for l in 0..den.transformer.layers {
                layer(&mut put, &format!("denoiser.layers.{l}."), &den.transformer);
            }
            if den.film {
                for l in 0..den.transformer.layers {
                    linear(
                        &mut put,
                        &format!("denoiser.film.{l}"),
                        s.out_features,
                        2 * dm,
                    );
                }
            }
            linear(&mut put, "denoiser.out", dm, d);
            put("schedule.alphas_cumprod".into(), vec![steps]);
            put("mean_pose".into(), vec![m.joints, 3]);
        }
        if let Some(p) = &self.policy {
            for mlp in ["policy.cm", "policy.cs"] {
                let mut i = p.latent_dim;
                for (n, &o) in p.token_mlp.iter().enumerate() {
                    linear(&mut put, &format!("{mlp}.{}", 2 * n), i, o);
                    i = o;
                }
            }
            let mut i = p.input_features();
            for (n, &o) in p
                .hidden
                .iter()
                .chain(std::iter::once(&p.y_len()))
                .enumerate()
            {
                linear(&mut put, &format!("policy.net.{}", 2 * n), i, o);
                i = o;
            }
            put("policy_norm.y_mean".into(), vec![p.y_len()]);
            put("policy_norm.y_std".into(), vec![p.y_len()]);
        }
        out
    }
}
