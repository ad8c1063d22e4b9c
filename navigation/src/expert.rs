//! The expert that labels the policy's training items (SPEC §4): one observed window through
//! the motion model ([`forecast_window`]: E_S, E_B and HumanFlow's futures), and the scenario
//! MPC from a MAV state to its goal against those futures ([`ExpertContext::label`]), the
//! certified controls in the policy's frame. Shared by [`crate::policy_data`] and
//! [`crate::dagger`], so both make items the same way.

use super::mav::{MavModel, NX};
use super::mpc::{solve, Joints, MpcSettings, ScenarioProblem};
use super::policy_data::{PolicyItem, HORIZON};
use super::policy_frame::{PolicyEncoders, PolicyFrame};
use super::sim::SimSettings;
use crate::esdf::Esdf;
use crate::Result;
use humanflow::gpu::Gpu;
use humanflow::motion::window::{Observation, WINDOW};
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::weights::config::PAST_JOINT_FEATURES;

/// One observed window through the motion model, as the expert needs it: E_S of its grid of
/// `scan` (sensor, points), E_B of the window in its canonical frame, and HumanFlow's futures
/// of the horizon's steps in the world frame (`plan` run with `seed`).
pub struct WindowForecast {
    /// E_S of the window's grid.
    pub z_scene: Vec<f32>,
    /// E_B of the window in its canonical frame.
    pub z_canonical: Vec<f32>,
    /// S futures `[horizon]` of joints.
    pub futures: Vec<Vec<Joints>>,
}

/// Make the [`WindowForecast`] of `obs` (see there).
pub fn forecast_window(
    gpu: &Gpu,
    plan: &TrackForecastPlan,
    encoders: &PolicyEncoders,
    obs: &Observation,
    scan: Option<([f64; 3], &[[f64; 3]])>,
    seed: u64,
) -> Result<WindowForecast> {
    let t_obs = WINDOW - HORIZON;
    let grid = encoders.grid(obs, scan);
    let z_scene = encoders.z_scene(gpu, &grid)?;
    let z_canonical = encoders.z_canonical(gpu, obs)?;
    let motion = plan.run(gpu, &obs.encoder_input(), &grid, seed)?;
    let futures = obs
        .transform
        .motions_to_world(&motion, plan.samples())
        .into_iter()
        .map(|f| f[t_obs..].to_vec())
        .collect();
    Ok(WindowForecast {
        z_scene,
        z_canonical,
        futures,
    })
}

/// What the expert labels a MAV state against: one window's observation, HumanFlow's futures
/// of it (world frame, the horizon's steps), the scene's distance field, and the window's
/// latents. Shared by the generator and by the labelling of the policy's own flights
/// ([`super::dagger`]), so both make items the same way.
pub struct ExpertContext<'c> {
    /// The adapter.
    pub gpu: &'c Gpu,
    /// E_B and E_S, planned.
    pub encoders: &'c PolicyEncoders,
    /// The MAV model.
    pub mav: &'c MavModel,
    /// Margins and the body buffer the expert keeps.
    pub sim: &'c SimSettings,
    /// The window as observed.
    pub obs: &'c Observation,
    /// S futures `[horizon]` of joints.
    pub futures: &'c [Vec<Joints>],
    /// The scene's distance field, if any.
    pub esdf: Option<&'c Esdf>,
    /// E_B of the window in its canonical frame.
    pub z_canonical: &'c [f32],
    /// E_S of the window's grid.
    pub z_scene: &'c [f32],
    /// Let the expert come back from outside the speed and tilt bounds
    /// ([`MpcSettings::recover`]): on for the policy's own flights.
    pub recover: bool,
    /// One control sequence that avoids every future ([`MpcSettings::full_avoidance`], the
    /// paper's ablation) instead of one per future with u₀ shared.
    pub full_avoidance: bool,
}

impl ExpertContext<'_> {
    /// The scenario MPC from `x0` to `goal`: `Ok(Ok(item))` with certified controls, `Ok(Err)`
    /// with the reason where it found none; `Err` is an engine failure.
    pub fn label(
        &self,
        item: usize,
        x0: [f64; NX],
        goal: [f64; 3],
    ) -> Result<std::result::Result<PolicyItem, (usize, String)>> {
        let s = self.sim;
        let problem = ScenarioProblem {
            model: self.mav,
            x0,
            goal,
            horizon: HORIZON,
            humans: self.futures,
            esdf: self.esdf,
            margin: s.margin + s.body_buffer,
            scene_margin: s.scene_margin + s.scene_buffer,
            growth: &[],
            warm_start: &[],
        };
        let p = [x0[0], x0[1], x0[2]];
        let settings = MpcSettings {
            recover: self.recover,
            full_avoidance: self.full_avoidance,
            ..MpcSettings::default()
        };
        Ok(match solve(&problem, &settings) {
            Ok(sol) if sol.certified => {
                let frame = PolicyFrame::new(self.obs, p);
                let controls = sol
                    .controls
                    .iter()
                    .flat_map(|c| {
                        c.chunks_exact(3)
                            .flat_map(|u| frame.control([u[0], u[1], u[2]]))
                            .collect::<Vec<_>>()
                    })
                    .map(|v| v as f32)
                    .collect();
                let z_noisy = self.encoders.z_noisy(self.gpu, self.obs, &frame)?;
                Ok(PolicyItem {
                    item,
                    past_joints: frame.past_joint_tokens(
                        self.obs,
                        WINDOW - HORIZON,
                        self.encoders.latent_tokens(),
                        PAST_JOINT_FEATURES,
                    )?,
                    z_noisy,
                    z_canonical: self.z_canonical.to_vec(),
                    to_human: frame.to_human(p[2]),
                    z_scene: self.z_scene.to_vec(),
                    state: frame.state(&x0, goal),
                    controls,
                    frame_yaw: frame.world_yaw(),
                    future: Vec::new(),
                    pelvis: Vec::new(),
                })
            }
            Ok(sol) => Err((
                item,
                format!(
                    "not certified: min body distance {:.3} m, scene {:.3} m",
                    sol.min_body_distance, sol.min_scene_distance
                ),
            )),
            Err(e) => Err((item, e.to_string())),
        })
    }
}
