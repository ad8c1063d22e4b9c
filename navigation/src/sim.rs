//! Closed-loop simulation among real human motion (SPEC §5–§6): the human replays a mocap clip
//! (10 fps, world frame) and, once the clip ends, stands at its last frame; the MAV re-plans
//! every 0.1 s with horizon 20 and applies the first control of the plan.
//!
//! Outcomes are kept apart ([`Outcome`]): a collision is the MAV within the safety distance of
//! any body point (the joints and the bones between them) or within the scene margin of the
//! scene; the goal reached; a time-out. A planner failure (an infeasible or failed solve, a
//! non-finite control, an engine error) does what a MAV stack does: the previous plan's next
//! control, or, with none left, a brake towards hover. It is counted, and the episode goes on;
//! it is a collision only if a collision follows.
//!
//! Planners plug in through [`Planner`]; those of the paper's Table III are in
//! [`super::planners`]:
//! - `dc-static`: distance-constraint MPC against the last observed pose held still;
//! - `dc-cv`: against the last pose moving with the pelvis's recent velocity;
//! - `reachable`: against the last pose with a margin growing by the human's top speed
//!   (a forward-reachable set);
//! - the forecast-based planners (`dc-forecast`, the scenario MPC, the learned policy) on
//!   model samples.

use super::mav::{MavModel, NX};
pub use super::mpc::body_distance;
use super::mpc::{closest_on_segment, dist, Joints};
use crate::esdf::Esdf;

/// How far a command may leave the vehicle's limits before the step counts as saturated (the
/// QP solver's tolerance on the MPCs' bounds).
pub const SATURATION_TOLERANCE: f64 = 1e-6;

/// Simulation settings.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct SimSettings {
    /// Planning horizon (steps of 0.1 s).
    pub horizon: usize,
    /// Safety distance d to the human's body (joints and bones), metres.
    pub margin: f64,
    /// Safety distance to the scene, metres (closer is a collision).
    pub scene_margin: f64,
    /// What planners keep beyond `scene_margin` (the ESDF constraint is linearised and the
    /// field interpolated, so a plan at exactly the margin can end a millimetre inside it).
    pub scene_buffer: f64,
    /// What planners keep beyond `margin` from the human's body: 0.2 m by default, the
    /// setting the cards report (0: plan to exactly the collision distance d, as SPEC §5; the
    /// human moves between steps, and a plan at d grazes a moving hand).
    pub body_buffer: f64,
    /// Steps before an episode times out.
    pub max_steps: usize,
    /// Distance to the goal that counts as reached.
    pub goal_radius: f64,
    /// Human speed bound for the reachable set, m/s.
    pub human_speed: f64,
    /// Steps over which the sound safety layer verifies a plan against the reachable set (at
    /// most `horizon`; the default is the whole horizon). Where nothing new verifies, it flies
    /// on the verified part of its last plan, so this is also how long that can last.
    pub verify_horizon: usize,
    /// Whether the sound safety layer's reachable set also bounds a joint through its bones
    /// ([`crate::planners::ReachableHuman::through_bones`]: within the lengths of the bones
    /// between it and a joint seen more recently, of that joint's reach), which tightens it
    /// around joints the body hides (on by default). It adds an assumption to the promise:
    /// rigid bones, no longer than the longest seen.
    pub reach_through_bones: bool,
    /// Where above 0, the reachable set's speed bound is at least this many times the fastest
    /// a joint was seen to move over the last 0.5 s
    /// ([`crate::planners::ReachableHuman::at_least_observed_speed`]), so a person running
    /// faster than `human_speed` is bounded at their own pace (0, the default: the fixed bound
    /// alone). Measured on the card's episodes at 1.2 it does worse: near a runner the wider set
    /// verifies nothing, the layer runs out of verified plan, and it collides more, not less.
    pub observed_speed_margin: f64,
    /// Whether the human's own body hides joints from the MAV (a hidden joint keeps its last
    /// seen position in what the planner observes).
    pub occlusion: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            horizon: 20,
            margin: 0.5,
            scene_margin: 0.3,
            scene_buffer: 0.1,
            body_buffer: 0.2,
            max_steps: 150,
            goal_radius: 0.3,
            human_speed: 1.5,
            verify_horizon: 20,
            reach_through_bones: true,
            observed_speed_margin: 0.0,
            occlusion: false,
        }
    }
}

/// The scene of an episode, world frame: its surface points as a sensor would scan them from
/// `sensor` (for planners that read occupancy), and its distance field (for the constraints and
/// the collision check).
#[derive(Debug, Clone)]
pub struct EpisodeScene {
    /// What the scene is ("boxes", "room:NAME", "floor").
    pub kind: String,
    /// The surface points a sensor at `sensor` sees, metres, world frame (what the models'
    /// occupancy grids are cast from).
    pub points: Vec<[f64; 3]>,
    /// Where the scan was taken from.
    pub sensor: [f64; 3],
    /// The signed distance field of the scene.
    pub esdf: Esdf,
}

/// What a planner sees at one step.
pub struct PlanInput<'a> {
    /// MAV state.
    pub x: [f64; NX],
    /// Goal.
    pub goal: [f64; 3],
    /// Human frames observed so far (the last one is now); with occlusion, a hidden joint
    /// holds its last seen position.
    pub observed: &'a [Joints],
    /// Which joints of each observed frame were seen (all, without occlusion).
    pub visible: &'a [[bool; 22]],
    /// The scene, when the episode has one.
    pub scene: Option<&'a EpisodeScene>,
}

/// A planner's answer: the control sequence from now on (the first is applied; the rest is
/// what a failure at the next steps falls back on) and the seconds planning took.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Controls [τ, θʳ, φʳ] for steps 0, 1, … (at least one).
    pub controls: Vec<[f64; 3]>,
    /// Wall-clock seconds of planning (forecasting included, for planners that forecast).
    pub seconds: f64,
    /// Whether these controls are a safety layer's fallback rather than the planner's own
    /// (e.g. the brake or an escape where none of a policy's draws was clear).
    pub fallback: bool,
    /// Whether a safety layer flies these controls without having verified them: none of its
    /// candidates passed its check and no earlier verified plan was left to fly on, so the
    /// controls are the candidate that fell least short. False for planners without a layer.
    pub unverified: bool,
}

impl Plan {
    /// A plan from a flat `[T·3]` control sequence.
    pub fn from_flat(flat: &[f64], seconds: f64) -> Self {
        Plan {
            controls: flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            seconds,
            fallback: false,
            unverified: false,
        }
    }
}

/// A planner: the control sequence to follow, or why it could not plan.
pub trait Planner {
    /// Name as in the table.
    fn name(&self) -> String;
    /// Forget what the last episode left (a warm start, a seed counter); called as an
    /// episode starts.
    fn reset(&mut self) {}
    /// Plan from the current situation. An error (an infeasible or failed solve, an engine
    /// error) is a planner failure of that step.
    fn plan(
        &mut self,
        input: &PlanInput,
        model: &MavModel,
        settings: &SimSettings,
    ) -> crate::Result<Plan>;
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
        best = best.min(dist(p, closest_on_segment(p, q0, q1)));
    }
    best
}

/// Which joints the MAV at `eye` sees: a joint is hidden when the line of sight to it passes
/// within [`LIMB_RADIUS`] of a bone not attached to it.
pub fn visible_joints(eye: [f64; 3], human: &Joints) -> [bool; 22] {
    let parents = humanflow::motion::skeleton::SMPL_PARENTS;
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

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Within the goal radius before the time-out, without a collision.
    GoalReached,
    /// Within the safety distance of the human's body.
    HumanCollision,
    /// Within the scene margin of the scene.
    SceneCollision,
    /// Neither goal nor collision within the step budget.
    TimedOut,
}

impl Outcome {
    /// Whether this is a collision (with the human or the scene).
    pub fn is_collision(self) -> bool {
        matches!(self, Outcome::HumanCollision | Outcome::SceneCollision)
    }
}

/// A step at which the planner failed, and what the MAV did instead.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlannerFailure {
    /// The step (0.1 s each from the start).
    pub step: usize,
    /// Why the planner failed.
    pub reason: String,
    /// `true`: the previous plan's next control was applied; `false`: a brake towards hover.
    pub previous_plan: bool,
}

/// One simulated episode.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Episode {
    /// How it ended.
    pub outcome: Outcome,
    /// Seconds to the goal, if reached.
    pub time_to_goal: Option<f64>,
    /// What the collision was, if any (step, distance).
    pub collision: Option<String>,
    /// Smallest MAV–body distance (joints and bones), metres.
    pub min_distance: f64,
    /// Step of the smallest MAV–body distance (the MAV at `path[step + 1]`).
    pub min_distance_step: usize,
    /// Smallest MAV–scene distance, metres (∞ without a scene).
    pub min_scene_distance: f64,
    /// Planning time of every step, seconds (failed steps included).
    pub planning_seconds: Vec<f64>,
    /// Every step at which the planner failed.
    pub planner_failures: Vec<PlannerFailure>,
    /// Steps whose command left the vehicle's limits and was saturated
    /// ([`MavModel::saturate`]).
    pub saturated_steps: usize,
    /// Every step's command as the planner gave it `[τ, θʳ, φʳ]` in the world, before the
    /// vehicle's limits saturated it.
    pub commands: Vec<[f64; 3]>,
    /// Steps that flew a safety layer's fallback ([`Plan::fallback`]).
    pub fallback_steps: usize,
    /// Steps that flew a safety layer's unverified controls ([`Plan::unverified`]).
    pub unverified_steps: usize,
    /// MAV positions: the start, then one per step.
    pub path: Vec<[f64; 3]>,
    /// Index of the human's first frame in the clip.
    pub human_start: usize,
    /// Steps from which on the human stood at the clip's last frame (`None`: the clip lasted).
    pub human_held_from: Option<usize>,
    /// Start.
    pub start: [f64; 3],
    /// Goal.
    pub goal: [f64; 3],
}

impl Episode {
    /// Mean planning time per step, seconds (0 with no step).
    pub fn mean_planning_seconds(&self) -> f64 {
        let n = self.planning_seconds.len();
        if n == 0 {
            0.0
        } else {
            self.planning_seconds.iter().sum::<f64>() / n as f64
        }
    }
}

/// The control that brakes the MAV towards hover: tilt against the horizontal velocity, thrust
/// against the vertical one, within the model's limits.
pub fn brake_control(model: &MavModel, x: &[f64; NX]) -> [f64; 3] {
    let p = &model.params;
    let gain = 2.0;
    let tilt = |v: f64| v.clamp(-p.max_tilt, p.max_tilt);
    [
        (-gain * x[5]).clamp(p.thrust[0], p.thrust[1]),
        // ẍ = g·θ: θʳ = −k·ẋ / g;  ÿ = −g·φ: φʳ = k·ẏ / g.
        tilt(-gain * x[3] / p.g),
        tilt(gain * x[4] / p.g),
    ]
}

fn input_error(problem: String) -> crate::Error {
    crate::Error::Input {
        call: "run_episode".into(),
        problem,
    }
}

/// Run one episode: the human replays `human` from its first frame and stands at its last one
/// after it; the MAV starts at rest at `start`. The planner sees `observed` (e.g. `human` with
/// observation noise, as long as `human`; `None` for `human` itself), and the scene if any;
/// collisions are judged on `human` and the scene. Non-finite input is an error.
#[allow(clippy::too_many_arguments)]
pub fn run_episode(
    planner: &mut dyn Planner,
    model: &MavModel,
    human: &[Joints],
    observed: Option<&[Joints]>,
    scene: Option<&EpisodeScene>,
    start: [f64; 3],
    goal: [f64; 3],
    s: &SimSettings,
) -> crate::Result<Episode> {
    let finite = |v: &[f64]| v.iter().all(|c| c.is_finite());
    if !finite(&start) || !finite(&goal) {
        return Err(input_error(format!(
            "start {start:?} or goal {goal:?} is not finite"
        )));
    }
    if human.is_empty() {
        return Err(no_human());
    }
    if let Some(o) = observed {
        if o.len() != human.len() {
            return Err(input_error(format!(
                "{} observed frames for {} human frames",
                o.len(),
                human.len()
            )));
        }
    }
    for (what, frames) in [("human", human), ("observed", observed.unwrap_or(&[]))] {
        if let Some(k) = frames.iter().position(|f| f.iter().any(|j| !finite(j))) {
            return Err(input_error(format!(
                "{what} frame {k} holds a non-finite joint"
            )));
        }
    }
    let seen = observed.unwrap_or(human);
    let at = |frames: &[Joints], k: usize| frames[k.min(frames.len() - 1)];
    // What the planner has seen so far; with occlusion, hidden joints keep their last seen place.
    let mut view: Vec<Joints> = Vec::new();
    let mut seen_mask: Vec<[bool; 22]> = Vec::new();
    let mut x = [0.0; NX];
    x[..3].copy_from_slice(&start);
    let mut ep = Episode {
        outcome: Outcome::TimedOut,
        time_to_goal: None,
        collision: None,
        min_distance: f64::INFINITY,
        min_distance_step: 0,
        min_scene_distance: f64::INFINITY,
        planning_seconds: Vec::new(),
        planner_failures: Vec::new(),
        saturated_steps: 0,
        commands: Vec::new(),
        fallback_steps: 0,
        unverified_steps: 0,
        path: vec![start],
        human_start: 0,
        human_held_from: None,
        start,
        goal,
    };
    planner.reset();
    // The last good plan and how many of its controls have been applied.
    let mut last_plan: Option<(Vec<[f64; 3]>, usize)> = None;
    for k in 0..s.max_steps {
        if k + 1 >= human.len() && ep.human_held_from.is_none() {
            ep.human_held_from = Some(k);
        }
        let mut now = at(seen, k);
        let mut vis = [true; 22];
        if s.occlusion {
            vis = visible_joints([x[0], x[1], x[2]], &at(human, k));
            if let Some(prev) = view.last() {
                for j in 0..22 {
                    if !vis[j] {
                        now[j] = prev[j];
                    }
                }
            }
        }
        view.push(now);
        seen_mask.push(vis);
        let input = PlanInput {
            x,
            goal,
            observed: &view,
            visible: &seen_mask,
            scene,
        };
        let t0 = std::time::Instant::now();
        let answer = planner.plan(&input, model, s);
        let failure = match answer {
            Ok(plan) if plan.controls.is_empty() => Err("the planner returned no control".into()),
            Ok(plan) if plan.controls.iter().flatten().any(|v| !v.is_finite()) => Err(format!(
                "the planner returned a non-finite control {:?}",
                plan.controls[0]
            )),
            Ok(plan) => Ok(plan),
            Err(e) => Err(e.to_string()),
        };
        let u = match failure {
            Ok(plan) => {
                ep.planning_seconds.push(plan.seconds);
                ep.fallback_steps += usize::from(plan.fallback);
                ep.unverified_steps += usize::from(plan.unverified);
                let u = plan.controls[0];
                last_plan = Some((plan.controls, 1));
                u
            }
            Err(reason) => {
                ep.planning_seconds.push(t0.elapsed().as_secs_f64());
                let next = last_plan.as_mut().and_then(|(c, used)| {
                    let u = c.get(*used).copied();
                    *used += 1;
                    u
                });
                ep.planner_failures.push(PlannerFailure {
                    step: k,
                    reason,
                    previous_plan: next.is_some(),
                });
                next.unwrap_or_else(|| brake_control(model, &x))
            }
        };
        // The vehicle takes commands within its limits only (the MPCs plan within them; a
        // policy's may leave them): saturated, and counted.
        ep.commands.push(u);
        let applied = model.saturate(&u);
        if applied
            .iter()
            .zip(&u)
            .any(|(a, b)| (a - b).abs() > SATURATION_TOLERANCE)
        {
            ep.saturated_steps += 1;
        }
        let u = applied;
        let next = model.step(&x, &u);
        x.copy_from_slice(&next);
        if !finite(&x) {
            return Err(input_error(format!(
                "step {k}: the MAV state {x:?} is not finite after control {u:?}"
            )));
        }
        let p = [x[0], x[1], x[2]];
        ep.path.push(p);
        let d = body_distance(p, &at(human, k + 1));
        if d < ep.min_distance {
            ep.min_distance = d;
            ep.min_distance_step = k;
        }
        if d < s.margin {
            // What tells collisions apart: the nearest joint (SPEC §5's constraint names joints;
            // the check here holds the bones too) and how fast each was moving.
            let body = at(human, k + 1);
            let joint = body
                .iter()
                .map(|&j| dist(p, j))
                .fold(f64::INFINITY, f64::min);
            let before = at(human, k);
            let human_speed = dist(
                [body[0][0], body[0][1], 0.0],
                [before[0][0], before[0][1], 0.0],
            ) / model.params.dt;
            let mav_speed = (x[3] * x[3] + x[4] * x[4] + x[5] * x[5]).sqrt();
            ep.outcome = Outcome::HumanCollision;
            ep.collision = Some(format!(
                "step {k}: {d:.3} m from the human's body (nearest joint {joint:.3} m; human {human_speed:.2} m/s, MAV {mav_speed:.2} m/s)"
            ));
            break;
        }
        if let Some(sc) = scene {
            let ds = sc.esdf.distance_at(p);
            ep.min_scene_distance = ep.min_scene_distance.min(ds);
            if ds < s.scene_margin {
                ep.outcome = Outcome::SceneCollision;
                ep.collision = Some(format!("step {k}: {ds:.3} m from the scene"));
                break;
            }
        }
        let to_goal = dist(p, goal);
        if to_goal < s.goal_radius {
            ep.outcome = Outcome::GoalReached;
            // When the goal radius was crossed within the step, linear between its ends (the
            // step's own 0.1 s would tie planners that differ by less).
            let before = dist(ep.path[ep.path.len() - 2], goal);
            let within = if before > s.goal_radius {
                (before - s.goal_radius) / (before - to_goal)
            } else {
                0.0
            };
            ep.time_to_goal = Some((k as f64 + within) * model.params.dt);
            break;
        }
    }
    Ok(ep)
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
