//! The frame the learned policy sees everything in (a decision, SPEC §4 leaves it open).
//!
//! SPEC §4 gives the policy z_noisy, z_S, the goal and the MAV's velocity, pitch and roll, but
//! no slot for where the MAV is relative to the human; in the window's canonical frame
//! (SPEC §1) that relation would be lost. So the policy's frame is the window's canonical
//! rotation (the human faces +x at the reference frame) with its origin at the MAV's horizontal
//! position, z unchanged:
//! - E_B reads the window's observation (built exactly as SPEC §1) moved into this frame: the
//!   human sits where it is relative to the MAV, so z_noisy carries the relative position (the
//!   motion model's latents already encode trajectories metres from the origin);
//! - z_S is the scene's human-centric grid of the window, as the motion model reads it;
//! - goal − position, velocity, and the tilt (pitch, roll, and the commanded references) are
//!   rotated into it. The MAV model is the same along x and y, so a rotated control sequence
//!   flies the rotated trajectory (the per-axis tilt bounds become a rotated box).
//!
//! `make-policy-data`, the training code and the policy planner all go through this module.

use super::mav::NX;
use crate::Result;
use humanflow::gpu::{Gpu, Program, Tensor};
use humanflow::models::motion::MotionModel;
use humanflow::motion::skeleton::J;
use humanflow::motion::window::{CanonicalTransform, Observation};
use humanflow::scene::occupancy::human_centric_grid;
use humanflow::weights::config::{SceneConfig, PAST_JOINT_FEATURES};

/// The policy's frame for one window and one MAV position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyFrame {
    /// The window's canonical transform with the origin moved to the MAV.
    pub transform: CanonicalTransform,
    /// The window's canonical origin (reference pelvis, world x, y).
    pub human_origin: [f64; 2],
}

impl PolicyFrame {
    /// The frame of `obs`'s window for a MAV at `mav` (world).
    pub fn new(obs: &Observation, mav: [f64; 3]) -> Self {
        PolicyFrame {
            transform: CanonicalTransform {
                origin: [mav[0], mav[1]],
                ..obs.transform
            },
            human_origin: obs.transform.origin,
        }
    }

    /// The frame's yaw in the world as (cos ψ, sin ψ): where the vehicle's per-axis limits
    /// (world axes) lie in this frame, which a policy does not otherwise see.
    pub fn world_yaw(&self) -> [f32; 2] {
        let (s, c) = self.transform.yaw.sin_cos();
        [c as f32, s as f32]
    }

    /// A world vector (no translation) in this frame.
    pub fn vector(&self, v: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.transform.yaw.sin_cos();
        [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
    }

    /// A vector of this frame in the world.
    pub fn vector_to_world(&self, v: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.transform.yaw.sin_cos();
        [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
    }

    /// Tilt (pitch θ, roll φ) in this frame: the horizontal acceleration g·(θ, −φ) rotates.
    pub fn tilt(&self, pitch: f64, roll: f64) -> (f64, f64) {
        let v = self.vector([pitch, -roll, 0.0]);
        (v[0], -v[1])
    }

    /// Tilt of this frame in the world.
    pub fn tilt_to_world(&self, pitch: f64, roll: f64) -> (f64, f64) {
        let v = self.vector_to_world([pitch, -roll, 0.0]);
        (v[0], -v[1])
    }

    /// E_B's input `[T][3J + J]` of `obs` in this frame (the canonical joints moved by the
    /// offset from the MAV to the reference pelvis; the mask as is).
    pub fn encoder_input(&self, obs: &Observation) -> Vec<f32> {
        let o = self.human_origin;
        let m = self.transform.origin;
        let d = self.vector([o[0] - m[0], o[1] - m[1], 0.0]);
        let mut out = obs.encoder_input();
        let row = 4 * J;
        for r in out.chunks_exact_mut(row) {
            for j in 0..J {
                r[3 * j] += d[0] as f32;
                r[3 * j + 1] += d[1] as f32;
            }
        }
        out
    }

    /// The paper's "past joints" conditioning
    /// ([`humanflow::weights::config::PolicyConditioning::PastJoints`]), `[tokens][width]`, oldest
    /// first: `tokens` observed frames of `obs` at a stride of 2, ending at the last observed
    /// frame `t_obs − 1` (the window's first frame repeated before its start), each its row of
    /// [`PolicyFrame::encoder_input`] (the 22 joints' coordinates in this frame, then their
    /// mask), zero-padded to `width`. An error for `width` below those 88 values or `t_obs`
    /// outside the window.
    pub fn past_joint_tokens(
        &self,
        obs: &Observation,
        t_obs: usize,
        tokens: usize,
        width: usize,
    ) -> Result<Vec<f32>> {
        let row = PAST_JOINT_FEATURES;
        let frames = obs.joints.len();
        if width < row || t_obs == 0 || t_obs > frames {
            return Err(crate::Error::Input {
                call: "PolicyFrame::past_joint_tokens".into(),
                problem: format!(
                    "width {width} (≥ {row}) and t_obs {t_obs} (1..={frames}): tokens hold the 22 joints and their mask of observed frames"
                ),
            });
        }
        let input = self.encoder_input(obs);
        let mut out = vec![0.0; tokens * width];
        for (k, token) in out.chunks_exact_mut(width).enumerate() {
            let f = (t_obs - 1).saturating_sub(2 * (tokens - 1 - k));
            token[..row].copy_from_slice(&input[f * row..(f + 1) * row]);
        }
        Ok(out)
    }

    /// The vector from the MAV (at height `mav_z`) to the window's canonical origin on the
    /// floor (the reference pelvis, z = 0), in this frame: where the human is, for a policy that
    /// reads z_noisy in the canonical frame ([`PolicyEncoders::z_canonical`]), where the motion
    /// model represents it best.
    pub fn to_human(&self, mav_z: f64) -> [f32; 3] {
        let o = self.human_origin;
        let m = self.transform.origin;
        self.vector([o[0] - m[0], o[1] - m[1], -mav_z])
            .map(|v| v as f32)
    }

    /// The policy's state `[goal − position (3), velocity (3), pitch, roll]` in this frame.
    pub fn state(&self, x: &[f64; NX], goal: [f64; 3]) -> [f32; 8] {
        let g = self.vector([goal[0] - x[0], goal[1] - x[1], goal[2] - x[2]]);
        let v = self.vector([x[3], x[4], x[5]]);
        let (pitch, roll) = self.tilt(x[6], x[7]);
        [g[0], g[1], g[2], v[0], v[1], v[2], pitch, roll].map(|v| v as f32)
    }

    /// A world control [τ, θʳ, φʳ] in this frame.
    pub fn control(&self, u: [f64; 3]) -> [f64; 3] {
        let (p, r) = self.tilt(u[1], u[2]);
        [u[0], p, r]
    }

    /// A control of this frame in the world.
    pub fn control_to_world(&self, u: [f64; 3]) -> [f64; 3] {
        let (p, r) = self.tilt_to_world(u[1], u[2]);
        [u[0], p, r]
    }
}

/// E_B and E_S of the motion model planned once, for what the policy reads: z_noisy of an
/// observation in a [`PolicyFrame`], and z_S of a window's human-centric grid of a scene.
pub struct PolicyEncoders {
    encode: Program,
    observation: Tensor,
    z_noisy: Tensor,
    scene: Program,
    grid: Tensor,
    z_scene: Tensor,
    scene_cfg: SceneConfig,
    latent_tokens: usize,
}

impl PolicyEncoders {
    /// Plan both encoders of `model` on `gpu`.
    pub fn new(gpu: &Gpu, model: &MotionModel) -> Result<Self> {
        let c = model.config();
        let mut encode = Program::new();
        let observation = Tensor::zeros(
            gpu,
            "policy.observation",
            &[1, c.window, c.noisy_encoder.in_features],
        );
        let z_noisy = model
            .noisy_encoder()
            .record(gpu, &mut encode, &observation, 1, c.window)?;
        encode.keep(&z_noisy);
        encode.finish(gpu)?;
        let g = c.scene_encoder.grid;
        let mut scene = Program::new();
        let grid = Tensor::zeros(gpu, "policy.grid", &[1, g[0], g[1], g[2]]);
        let z_scene = model.scene_encoder().record(gpu, &mut scene, &grid, 1)?;
        scene.keep(&z_scene);
        scene.finish(gpu)?;
        gpu.check_errors("planning the policy's encoders")?;
        Ok(PolicyEncoders {
            encode,
            observation,
            z_noisy,
            scene,
            grid,
            z_scene,
            scene_cfg: c.scene_encoder.clone(),
            latent_tokens: c.latent_tokens,
        })
    }

    /// T', the tokens of z_noisy.
    pub fn latent_tokens(&self) -> usize {
        self.latent_tokens
    }

    /// z_noisy `[T', d]` of `obs` seen from `frame`.
    pub fn z_noisy(&self, gpu: &Gpu, obs: &Observation, frame: &PolicyFrame) -> Result<Vec<f32>> {
        self.encode(gpu, &frame.encoder_input(obs))
    }

    /// z_noisy `[T', d]` of `obs` in its own canonical frame (the human at the origin, as the
    /// motion model reads it).
    pub fn z_canonical(&self, gpu: &Gpu, obs: &Observation) -> Result<Vec<f32>> {
        self.encode(gpu, &obs.encoder_input())
    }

    /// E_B of one encoder input `[T][4J]` through the planned program.
    fn encode(&self, gpu: &Gpu, input: &[f32]) -> Result<Vec<f32>> {
        self.observation.write_f32(gpu, input)?;
        self.encode.run(gpu)?;
        Ok(self.z_noisy.read_f32(gpu)?)
    }

    /// The human-centric grid of `obs`'s window for a scan (`None`: all unknown), encoded as E_S
    /// reads it.
    pub fn grid(&self, obs: &Observation, scan: Option<([f64; 3], &[[f64; 3]])>) -> Vec<f32> {
        match scan {
            Some(s) => human_centric_grid(&self.scene_cfg, &obs.transform, &[s])
                .encode(&self.scene_cfg.values),
            None => vec![self.scene_cfg.values.unknown; self.scene_cfg.grid.iter().product()],
        }
    }

    /// z_S `[d_S]` of an encoded grid.
    pub fn z_scene(&self, gpu: &Gpu, grid: &[f32]) -> Result<Vec<f32>> {
        self.grid.write_f32(gpu, grid)?;
        self.scene.run(gpu)?;
        Ok(self.z_scene.read_f32(gpu)?)
    }
}
