//! The model-based planners of the closed loop ([`super::sim::Planner`]): the distance-
//! constraint / scenario MPC on HumanFlow forecasts, and the learned flow-matching policy.
//! Each plans its GPU work once when made and replays it at every 0.1 s step.

use std::time::Instant;

use super::mav::MavModel;
use super::mpc::{solve, Joints, MpcSettings, ScenarioProblem};
use super::sim::{PlanInput, Planner, SimSettings};
use crate::gpu::{Gpu, Program, Tensor};
use crate::model::HumanFlow;
use crate::motion::eval::{Method, WindowInput};
use crate::motion::skeleton::J;
use crate::motion::window::{build_observation, Frame, WINDOW};
use crate::sampling::flow::ActPlan;
use crate::tracking::TrackingMethod;
use crate::Result;

/// The last `t_obs` observed frames as a window (the first frame repeated before the clip's
/// start), the rest the last frame (to be forecast).
fn window_of(observed: &[Joints], t_obs: usize) -> Result<Vec<Frame>> {
    let n = observed.len();
    let last = *observed.last().ok_or_else(super::sim::no_human)?;
    Ok((0..WINDOW)
        .map(|k| {
            if k < t_obs {
                observed[(n as isize - t_obs as isize + k as isize).max(0) as usize]
            } else {
                last
            }
        })
        .collect())
}

/// Distance-constraint MPC against the model's forecasts: one sample (`dc-forecast`) or S
/// samples as the scenarios of the scenario MPC (`scenario`).
pub struct ForecastPlanner {
    method: TrackingMethod,
    mean: Frame,
}

impl ForecastPlanner {
    /// From a tracking method (planned for 1 or S samples) and the mean pose of the weights.
    pub fn new(method: TrackingMethod, mean: Frame) -> Self {
        ForecastPlanner { method, mean }
    }
}

impl Planner for ForecastPlanner {
    fn name(&self) -> String {
        if self.method.samples() == 1 {
            "DC MPC, HumanFlow forecast".into()
        } else {
            format!("scenario MPC, {} HumanFlow futures", self.method.samples())
        }
    }

    fn plan(
        &mut self,
        input: &PlanInput,
        model: &MavModel,
        s: &SimSettings,
    ) -> Result<([f64; 3], f64)> {
        let t0 = Instant::now();
        let t_obs = WINDOW - s.horizon;
        let frames = window_of(input.observed, t_obs)?;
        let visible = vec![[true; J]; WINDOW];
        let obs = build_observation(&frames, &visible, t_obs, &self.mean)?;
        let samples = self
            .method
            .predict(&WindowInput {
                observed: &frames,
                visible: &visible,
                t_obs,
                observation: &obs,
                scene: None,
            })
            .map_err(|message| crate::motion::clip::MotionError::Method {
                method: self.method.name(),
                message,
            })?;
        let futures: Vec<Vec<Joints>> = samples.iter().map(|f| f[t_obs..].to_vec()).collect();
        let problem = ScenarioProblem {
            model,
            x0: input.x,
            goal: input.goal,
            horizon: s.horizon,
            humans: &futures,
            esdf: None,
            margin: s.margin,
            growth: &[],
        };
        let sol = solve(&problem, &MpcSettings::default())?;
        Ok((sol.u0, t0.elapsed().as_secs_f64()))
    }
}

/// The learned flow-matching policy (SPEC §4) as a planner: E_B of the last observed frames,
/// E_S of the (unknown) scene once, then act() on the GPU; the first control is applied. E_B and
/// act() are planned once and replayed at every step.
pub struct PolicyPlanner {
    gpu: Gpu,
    encode: Program,
    observation: Tensor,
    z_noisy: Tensor,
    act: ActPlan,
    z_scene: Vec<f32>,
    mean: Frame,
    calls: u64,
}

impl PolicyPlanner {
    /// Plan for `model` (motion model and policy) on `gpu`; `mean` is the weights' mean pose.
    pub fn new(gpu: Gpu, model: &HumanFlow, mean: Frame) -> Result<Self> {
        let m = model.motion()?;
        let p = model.policy()?;
        let c = m.config();
        let grid = vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()];
        let z_scene = model.encode_scene(&gpu, &grid)?;
        let mut encode = Program::new();
        let observation = Tensor::zeros(
            &gpu,
            "policy_planner.observation",
            &[1, c.window, c.noisy_encoder.in_features],
        );
        let z_noisy = m
            .noisy_encoder()
            .record(&gpu, &mut encode, &observation, 1, c.window)?;
        encode.keep(&z_noisy);
        encode.finish(&gpu)?;
        let act = ActPlan::new(&gpu, p, 1, true)?;
        gpu.check_errors("planning the policy planner")?;
        Ok(PolicyPlanner {
            gpu,
            encode,
            observation,
            z_noisy,
            act,
            z_scene,
            mean,
            calls: 0,
        })
    }
}

impl Planner for PolicyPlanner {
    fn name(&self) -> String {
        "HumanFlow policy (flow matching)".into()
    }

    fn plan(
        &mut self,
        input: &PlanInput,
        _model: &MavModel,
        _s: &SimSettings,
    ) -> Result<([f64; 3], f64)> {
        let t0 = Instant::now();
        self.calls += 1;
        let frames = window_of(input.observed, WINDOW)?;
        let visible = vec![[true; J]; WINDOW];
        let obs = build_observation(&frames, &visible, WINDOW, &self.mean)?;
        self.observation
            .write_f32(&self.gpu, &obs.encoder_input())?;
        self.encode.run(&self.gpu)?;
        let z = self.z_noisy.read_f32(&self.gpu)?;
        let x = input.x;
        let state = [
            input.goal[0] - x[0],
            input.goal[1] - x[1],
            input.goal[2] - x[2],
            x[3],
            x[4],
            x[5],
            x[6],
            x[7],
        ]
        .map(|v| v as f32);
        self.act
            .write_inputs(&self.gpu, &z, &self.z_scene, &state, None, self.calls)?;
        let controls = self.act.run(&self.gpu)?;
        Ok((
            [controls[0] as f64, controls[1] as f64, controls[2] as f64],
            t0.elapsed().as_secs_f64(),
        ))
    }
}
