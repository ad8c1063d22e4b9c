//! The distance-constraint baselines of the paper's Table III: the DC MPC against the last
//! observed pose held still, moving on at constant velocity, or with a margin growing at the
//! human's top speed.

use super::mav::MavModel;
use super::mpc::{solve, Joints, MpcSettings, ScenarioProblem};
use super::sim::{no_human, Plan, PlanInput, Planner, SimSettings};

/// The distance-constraint baselines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DcBaseline {
    /// The last pose held still.
    Static,
    /// The last pose moving with the pelvis velocity.
    ConstantVelocity,
    /// The last pose with a margin growing at the human's top speed.
    Reachable,
}

/// The last observed pose moving on with the pelvis's horizontal velocity over the last
/// (up to) 5 steps, at steps 1..=`t` ahead: the human of the constant-velocity baseline. Empty
/// where nothing was observed.
pub fn constant_velocity_future(observed: &[Joints], t: usize) -> Vec<Joints> {
    let Some(last) = observed.last() else {
        return Vec::new();
    };
    let n = observed.len();
    let back = n.saturating_sub(6);
    let dt = (n - 1 - back).max(1) as f64;
    let v: Vec<f64> = (0..3)
        .map(|c| {
            if n > 1 {
                (last[0][c] - observed[back][0][c]) / dt
            } else {
                0.0
            }
        })
        .collect();
    (1..=t)
        .map(|k| last.map(|p| [p[0] + v[0] * k as f64, p[1] + v[1] * k as f64, p[2]]))
        .collect()
}

/// A [`DcBaseline`] planner; it keeps the scene margin of the episode's scene, if any, and
/// linearises each step's MPC around its previous plan shifted by one step.
pub struct DcPlanner {
    kind: DcBaseline,
    warm: Vec<f64>,
}

impl DcPlanner {
    /// A planner of `kind`.
    pub fn new(kind: DcBaseline) -> Self {
        DcPlanner {
            kind,
            warm: Vec::new(),
        }
    }
}

/// A plan `[T·3]` shifted by one step (the last control repeated): where the next step's MPC
/// starts its linearisation.
pub fn shifted(plan: &[f64]) -> Vec<f64> {
    let mut w = plan.get(3..).unwrap_or(&[]).to_vec();
    if let Some(last) = plan.rchunks_exact(3).next() {
        w.extend_from_slice(last);
    }
    w
}

impl Planner for DcPlanner {
    fn reset(&mut self) {
        self.warm.clear();
    }

    fn name(&self) -> String {
        match self.kind {
            DcBaseline::Static => "DC MPC, static human".into(),
            DcBaseline::ConstantVelocity => "DC MPC, constant-velocity human".into(),
            DcBaseline::Reachable => "forward reachable set".into(),
        }
    }

    fn plan(
        &mut self,
        input: &PlanInput,
        model: &MavModel,
        s: &SimSettings,
    ) -> crate::Result<Plan> {
        let last = *input.observed.last().ok_or_else(no_human)?;
        let t = s.horizon;
        let future: Vec<Joints> = match self.kind {
            DcBaseline::Static | DcBaseline::Reachable => vec![last; t],
            DcBaseline::ConstantVelocity => constant_velocity_future(input.observed, t),
        };
        let growth: Vec<f64> = if self.kind == DcBaseline::Reachable {
            (1..=t)
                .map(|k| s.human_speed * model.params.dt * k as f64)
                .collect()
        } else {
            Vec::new()
        };
        let humans = [future];
        let problem = ScenarioProblem {
            model,
            x0: input.x,
            goal: input.goal,
            horizon: t,
            humans: &humans,
            esdf: input.scene.map(|s| &s.esdf),
            margin: s.margin + s.body_buffer,
            scene_margin: s.scene_margin + s.scene_buffer,
            growth: &growth,
            warm_start: &self.warm,
        };
        let sol = solve(&problem, &MpcSettings::default());
        self.warm = match &sol {
            Ok(sol) => shifted(&sol.controls[0]),
            Err(_) => Vec::new(),
        };
        let sol = sol?;
        Ok(Plan::from_flat(&sol.controls[0], sol.solve_time))
    }
}
