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
    /// ([`Config::problems`]) or two (`humanflow_navigation::planners::check_policy_motion`).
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

mod checks;

pub use checks::{limits, Limits};
