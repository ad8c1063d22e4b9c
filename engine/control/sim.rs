//! Closed-loop simulation among real human motion (SPEC §5–§6): the human replays a mocap clip
//! (10 fps, world frame), the MAV re-plans every 0.1 s with horizon 20 and applies the first
//! control; an episode is collision-free if the MAV never comes within 0.5 m of any joint.
//! A planner failure ends the episode and counts against the collision figure.
//!
//! Planners (the paper's Table III baselines):
//! - `dc-static`: distance-constraint MPC against the last observed pose held still;
//! - `dc-cv`: against the last pose moving with the pelvis's recent velocity;
//! - `reachable`: against the last pose with a margin growing by the human's top speed
//!   (a forward-reachable set);
//! - forecast-based planners (`dc-forecast`, the scenario MPC, the learned policy) plug in
//!   through [`Planner`] with model samples.

use super::mav::{MavModel, NX};
use super::mpc::{solve, Joints, MpcSettings, ScenarioProblem};
use crate::motion::protocol::uniform;
use crate::scene::esdf::Esdf;

/// Simulation settings.
#[derive(Debug, Clone, Copy)]
pub struct SimSettings {
    /// Planning horizon (steps of 0.1 s).
    pub horizon: usize,
    /// Safety margin d.
    pub margin: f64,
    /// Steps before an episode times out.
    pub max_steps: usize,
    /// Distance to the goal that counts as reached.
    pub goal_radius: f64,
    /// Human speed bound for the reachable set, m/s.
    pub human_speed: f64,
    /// Whether the human's own body hides joints from the MAV (a hidden joint keeps its last
    /// seen position in what the planner observes).
    pub occlusion: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            horizon: 20,
            margin: 0.5,
            max_steps: 150,
            goal_radius: 0.3,
            human_speed: 1.5,
            occlusion: false,
        }
    }
}

/// What a planner sees at one step.
pub struct PlanInput<'a> {
    /// MAV state.
    pub x: [f64; NX],
    /// Goal.
    pub goal: [f64; 3],
    /// Human frames observed so far (the last one is now).
    pub observed: &'a [Joints],
}

/// A planner: the first control to apply, or why it could not plan.
pub trait Planner {
    /// Name as in the table.
    fn name(&self) -> String;
    /// Plan from the current situation: the first control and the seconds planning took
    /// (forecasting included, for planners that forecast). An error (an infeasible or failed
    /// solve, an engine error) is a planner failure of that step.
    fn plan(
        &mut self,
        input: &PlanInput,
        model: &MavModel,
        settings: &SimSettings,
    ) -> crate::Result<([f64; 3], f64)>;
}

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

/// A [`DcBaseline`] planner, optionally with a scene.
pub struct DcPlanner<'a> {
    /// Which baseline.
    pub kind: DcBaseline,
    /// Scene distance field.
    pub esdf: Option<&'a Esdf>,
}

impl Planner for DcPlanner<'_> {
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
    ) -> crate::Result<([f64; 3], f64)> {
        let last = *input.observed.last().ok_or_else(no_human)?;
        let t = s.horizon;
        let future: Vec<Joints> = match self.kind {
            DcBaseline::Static | DcBaseline::Reachable => vec![last; t],
            DcBaseline::ConstantVelocity => {
                let n = input.observed.len();
                let back = n.saturating_sub(6);
                let dt = (n - 1 - back).max(1) as f64;
                let v: Vec<f64> = (0..3)
                    .map(|c| {
                        if n > 1 {
                            (last[0][c] - input.observed[back][0][c]) / dt
                        } else {
                            0.0
                        }
                    })
                    .collect();
                (1..=t)
                    .map(|k| last.map(|p| [p[0] + v[0] * k as f64, p[1] + v[1] * k as f64, p[2]]))
                    .collect()
            }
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
            esdf: self.esdf,
            margin: s.margin,
            growth: &growth,
        };
        let sol = solve(&problem, &MpcSettings::default())?;
        Ok((sol.u0, sol.solve_time))
    }
}

/// The error of a planner called before any human frame was observed.
pub(crate) fn no_human() -> crate::Error {
    crate::Error::Input {
        call: "planner".into(),
        problem: "no human observed".into(),
    }
}

/// Radius of the body's limbs for self-occlusion, metres.
pub const LIMB_RADIUS: f64 = 0.08;

fn segment_distance(p0: [f64; 3], p1: [f64; 3], q0: [f64; 3], q1: [f64; 3]) -> f64 {
    // Closest points of two segments, by sampling one and projecting on the other (enough here).
    let mut best = f64::INFINITY;
    for i in 0..=16 {
        let t = i as f64 / 16.0;
        let p = [0, 1, 2].map(|a| p0[a] + (p1[a] - p0[a]) * t);
        let d = [q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]];
        let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let u = if l2 > 0.0 {
            (((p[0] - q0[0]) * d[0] + (p[1] - q0[1]) * d[1] + (p[2] - q0[2]) * d[2]) / l2)
                .clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = [0, 1, 2].map(|a| q0[a] + d[a] * u);
        best = best.min(dist(p, c));
    }
    best
}

/// Which joints the MAV at `eye` sees: a joint is hidden when the line of sight to it passes
/// within [`LIMB_RADIUS`] of a bone not attached to it.
pub fn visible_joints(eye: [f64; 3], human: &Joints) -> [bool; 22] {
    let parents = crate::motion::skeleton::SMPL_PARENTS;
    let mut vis = [true; 22];
    for (j, v) in vis.iter_mut().enumerate() {
        let target = human[j];
        // Stop the ray short of the joint so the joint's own limbs do not hide it.
        let len = dist(eye, target);
        if len < 1e-9 {
            continue;
        }
        let end = [0, 1, 2].map(|a| target[a] + (eye[a] - target[a]) * (2.0 * LIMB_RADIUS / len));
        for (b, &p) in parents.iter().enumerate().skip(1) {
            let p = p as usize;
            if b == j || p == j {
                continue;
            }
            if segment_distance(eye, end, human[b], human[p]) < LIMB_RADIUS {
                *v = false;
                break;
            }
        }
    }
    vis
}

/// One simulated episode.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Episode {
    /// Collision-free (and the planner never failed).
    pub safe: bool,
    /// Seconds to the goal, if reached safely.
    pub time_to_goal: Option<f64>,
    /// Smallest MAV–joint distance.
    pub min_distance: f64,
    /// Mean planning time per step (solver, and forecasting where the planner forecasts), seconds.
    pub solver_time: f64,
    /// Why it ended early, if it did.
    pub failure: Option<String>,
    /// MAV positions, one per step.
    pub path: Vec<[f64; 3]>,
    /// Index of the human's first frame in the clip.
    pub human_start: usize,
    /// Goal.
    pub goal: [f64; 3],
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A start and goal on opposite sides of the human at `frame`, 2–3 m from the pelvis, 1–1.8 m
/// high, both at least d + 0.3 from every joint.
pub fn sample_start_goal(human: &Joints, seed: u64, margin: f64) -> ([f64; 3], [f64; 3]) {
    let pelvis = human[0];
    for attempt in 0..100u64 {
        let u = |c: u64| uniform(seed, attempt, c, 7);
        let a = std::f64::consts::TAU * u(0);
        let (r0, r1) = (2.0 + u(1), 2.0 + u(2));
        let b = a + std::f64::consts::PI + (u(3) - 0.5);
        let start = [
            pelvis[0] + r0 * a.cos(),
            pelvis[1] + r0 * a.sin(),
            1.0 + 0.8 * u(4),
        ];
        let goal = [
            pelvis[0] + r1 * b.cos(),
            pelvis[1] + r1 * b.sin(),
            1.0 + 0.8 * u(5),
        ];
        let clear = |p: [f64; 3]| human.iter().all(|j| dist(p, *j) > margin + 0.3);
        if clear(start) && clear(goal) {
            return (start, goal);
        }
    }
    let p = [pelvis[0] + 3.0, pelvis[1], 1.4];
    (p, [pelvis[0] - 3.0, pelvis[1], 1.4])
}

/// Run one episode: the human replays `human` from its first frame; the MAV starts at rest.
/// The planner sees `observed` (e.g. `human` with observation noise; `None` for `human`
/// itself); collisions are judged on `human`.
pub fn run_episode(
    planner: &mut dyn Planner,
    model: &MavModel,
    human: &[Joints],
    observed: Option<&[Joints]>,
    start: [f64; 3],
    goal: [f64; 3],
    s: &SimSettings,
) -> Episode {
    let seen = observed.unwrap_or(human);
    // What the planner has seen so far; with occlusion, hidden joints keep their last seen place.
    let mut view: Vec<Joints> = Vec::new();
    let mut x = [0.0; NX];
    x[..3].copy_from_slice(&start);
    let mut path = vec![start];
    let mut min_distance = f64::INFINITY;
    let mut solver = 0.0;
    let mut steps = 0usize;
    let mut failure = None;
    let mut reached = None;
    // Non-finite input is refused (never judged safe): a NaN joint is never "within the margin".
    let finite = |v: &[f64]| v.iter().all(|c| c.is_finite());
    if !finite(&start) || !finite(&goal) {
        failure = Some(format!("start {start:?} or goal {goal:?} is not finite"));
    } else if let Some(k) = human
        .iter()
        .chain(observed.unwrap_or(&[]))
        .position(|f| f.iter().any(|j| !finite(j)))
    {
        failure = Some(format!("human frame {k} holds a non-finite joint"));
    }
    let steps_to_run = if failure.is_some() {
        0
    } else {
        s.max_steps.min(human.len().saturating_sub(1))
    };
    for k in 0..steps_to_run {
        let mut now = seen[k.min(seen.len() - 1)];
        if s.occlusion {
            let vis = visible_joints([x[0], x[1], x[2]], &human[k]);
            if let Some(prev) = view.last() {
                for j in 0..22 {
                    if !vis[j] {
                        now[j] = prev[j];
                    }
                }
            }
        }
        view.push(now);
        let observed = &view[..];
        match planner.plan(&PlanInput { x, goal, observed }, model, s) {
            Ok((u, _)) if u.iter().any(|v| !v.is_finite()) => {
                failure = Some(format!(
                    "step {k}: the planner returned a non-finite control {u:?}"
                ));
                break;
            }
            Ok((u, t)) => {
                solver += t;
                steps += 1;
                let next = model.step(&x, &u);
                x.copy_from_slice(&next);
            }
            Err(e) => {
                failure = Some(format!("step {k}: {e}"));
                break;
            }
        }
        if x.iter().any(|v| !v.is_finite()) {
            failure = Some(format!("step {k}: the MAV state is not finite"));
            break;
        }
        let p = [x[0], x[1], x[2]];
        path.push(p);
        let d = human[k + 1]
            .iter()
            .map(|j| dist(p, *j))
            .fold(f64::INFINITY, f64::min);
        min_distance = min_distance.min(d);
        if d < s.margin {
            failure.get_or_insert(format!("step {k}: within {d:.3} m of a joint"));
            break;
        }
        if dist(p, goal) < s.goal_radius {
            reached = Some((k + 1) as f64 * model.params.dt);
            break;
        }
    }
    let safe = failure.is_none();
    Episode {
        safe,
        time_to_goal: if safe { reached } else { None },
        min_distance,
        solver_time: if steps > 0 {
            solver / steps as f64
        } else {
            0.0
        },
        failure,
        path,
        human_start: 0,
        goal,
    }
}

/// Percentile (0–100) of sorted values, linear between ranks.
pub fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let r = q / 100.0 * (sorted.len() - 1) as f64;
    let (lo, hi) = (r.floor() as usize, r.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (r - lo as f64))
}
