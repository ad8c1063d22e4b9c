//! The planners of the closed loop ([`super::sim::Planner`]): the distance-constraint baselines
//! of the paper's Table III (static, constant-velocity and reachable-set humans), the
//! distance-constraint / scenario MPC on HumanFlow forecasts, and the learned flow-matching
//! policy. The model-based ones plan their GPU work once when made and replay it at every
//! 0.1 s step.

use std::time::Instant;

use super::mav::MavModel;
use super::mpc::{
    body_distance, closest_on_segment, dist, solve, Joints, MpcSettings, ScenarioProblem,
};
use super::policy_frame::{PolicyEncoders, PolicyFrame};
use super::sim::{no_human, Plan, PlanInput, Planner, SimSettings};
use crate::Result;
use humanflow::gpu::Gpu;
use humanflow::model::HumanFlow;
use humanflow::motion::skeleton::{J, SMPL_PARENTS};
use humanflow::motion::skeleton::{LEFT_HIP, LEFT_SHOULDER, PELVIS, RIGHT_HIP, RIGHT_SHOULDER};
use humanflow::motion::window::{build_observation, Frame, Observation, WindowError, WINDOW};
use humanflow::sampling::flow::ActPlan;
use humanflow::tracking::TrackingMethod;
use humanflow::weights::config::PolicyConditioning;

/// The joints that define the canonical frame (SPEC §1).
const TORSO: [usize; 5] = [PELVIS, LEFT_HIP, RIGHT_HIP, LEFT_SHOULDER, RIGHT_SHOULDER];

/// The observation of the last `t_obs` observed frames as a window (the first frame repeated
/// before the clip's start; visibility as observed), the rest to be forecast: what the
/// forecasting planners and the policy build at every step.
///
/// Where the MAV's view hides the torso in every observed frame (no canonical frame, SPEC §1),
/// the pelvis, hips and shoulders count as observed at the positions they were last seen at
/// (what the distance-constraint baselines plan against), so that the planner still plans.
pub fn observation_window(
    observed: &[Joints],
    visible: &[[bool; J]],
    t_obs: usize,
    mean: &Frame,
) -> Result<Observation> {
    let n = observed.len();
    if n == 0 || visible.len() != n {
        return Err(no_human());
    }
    let pick = |k: usize| (n as isize - t_obs as isize + k as isize).max(0) as usize;
    let frames: Vec<Frame> = (0..WINDOW)
        .map(|k| observed[pick(k.min(t_obs.saturating_sub(1)))])
        .collect();
    let mut vis: Vec<[bool; J]> = (0..WINDOW)
        .map(|k| {
            if k < t_obs {
                visible[pick(k)]
            } else {
                [false; J]
            }
        })
        .collect();
    match build_observation(&frames, &vis, t_obs, mean) {
        Err(WindowError::NoReferenceFrame) => {
            for v in vis.iter_mut().take(t_obs) {
                for j in TORSO {
                    v[j] = true;
                }
            }
            Ok(build_observation(&frames, &vis, t_obs, mean)?)
        }
        other => Ok(other?),
    }
}

/// Distance-constraint MPC against the model's forecasts: one sample (`dc-forecast`) or S
/// samples as the scenarios of the scenario MPC (`scenario`). The forecasts see the episode's
/// scene through its human-centric grid; the MPC keeps the scene margin.
pub struct ForecastPlanner {
    method: TrackingMethod,
    mean: Frame,
    warm: Vec<f64>,
}

impl ForecastPlanner {
    /// From a tracking method (planned for 1 or S samples) and the mean pose of the weights.
    pub fn new(method: TrackingMethod, mean: Frame) -> Self {
        ForecastPlanner {
            method,
            mean,
            warm: Vec::new(),
        }
    }
}

impl Planner for ForecastPlanner {
    fn reset(&mut self) {
        self.warm.clear();
    }

    fn name(&self) -> String {
        if self.method.samples() == 1 {
            "DC MPC, HumanFlow forecast".into()
        } else {
            format!("scenario MPC, {} HumanFlow futures", self.method.samples())
        }
    }

    fn plan(&mut self, input: &PlanInput, model: &MavModel, s: &SimSettings) -> Result<Plan> {
        let t0 = Instant::now();
        let t_obs = WINDOW - s.horizon;
        let obs = observation_window(input.observed, input.visible, t_obs, &self.mean)?;
        let scan = input.scene.map(|sc| (sc.sensor, sc.points.as_slice()));
        let samples = self.method.forecast(&obs, scan)?;
        let futures: Vec<Vec<Joints>> = samples.iter().map(|f| f[t_obs..].to_vec()).collect();
        let problem = ScenarioProblem {
            model,
            x0: input.x,
            goal: input.goal,
            horizon: s.horizon,
            humans: &futures,
            esdf: input.scene.map(|sc| &sc.esdf),
            margin: s.margin + s.body_buffer,
            scene_margin: s.scene_margin + s.scene_buffer,
            growth: &[],
            warm_start: &self.warm,
        };
        let sol = solve(&problem, &MpcSettings::default());
        if sol.is_err() {
            self.warm.clear();
        }
        let sol = sol?;
        // The plan flown on a failure: the mean of the scenarios' sequences (u₀ is shared).
        let mut mean = vec![0.0; sol.controls[0].len()];
        for c in &sol.controls {
            for (m, v) in mean.iter_mut().zip(c) {
                *m += v / sol.controls.len() as f64;
            }
        }
        self.warm = shifted(&mean);
        Ok(Plan::from_flat(&mean, t0.elapsed().as_secs_f64()))
    }
}

/// The learned flow-matching policy (SPEC §4) as a planner: at every step E_B of the window in
/// the [`PolicyFrame`], E_S of the window's grid of the scene, then act() on the GPU; its whole
/// control sequence is the plan. E_B, E_S and act() are planned once and replayed.
///
/// With [`PolicyPlanner::best_of`] K > 1 (an extension, not SPEC §4), act() draws K control
/// sequences in one batch and [`select_sample`] keeps the one whose rollout stays clear of
/// the human and of the scene, nearest the goal. Where no draw is clear, it flies a fallback:
/// a brake to hover ([`brake_sequence`]) or an escape manoeuvre ([`escape_velocities`]), the
/// clear one nearest the goal. The fallbacks are built and checked only on the steps where no
/// draw is clear; [`PolicyPlanner::with_mpc_fallback`] adds the DC MPC's plan before them.
///
/// What "clear" means is the [`HumanCheck`] ([`PolicyPlanner::with_check`]):
/// - [`HumanCheck::Reachable`], the default, checks every candidate against the human's
///   forward-reachable set over the whole horizon ([`check_sample_reachable`]) and keeps the
///   plan it flies (the gatekeeper pattern): where no candidate is verified, it flies on the
///   last verified plan, whose steps were checked against every motion within the bound when
///   it was chosen. Only when that plan is used up too does it fly the candidate that falls
///   least short ([`Plan::unverified`]). The promise: while every body point moves at most
///   [`SimSettings::human_speed`] and the observation is exact, no flown step comes closer to
///   the body than the safety distance plus the body buffer, unless the step is counted as
///   unverified.
/// - [`HumanCheck::ConstantVelocity`] checks against the last observed pose moving on at
///   constant velocity, re-decided from scratch at every step; where nothing is clear, it
///   flies the candidate that falls least short.
pub struct PolicyPlanner {
    gpu: Gpu,
    encoders: PolicyEncoders,
    act: ActPlan,
    mean: Frame,
    calls: u64,
    seed: u64,
    human_position: bool,
    /// With [`PolicyConditioning::PastJoints`], the z tokens' count and width.
    past_joints: Option<(usize, usize)>,
    samples: usize,
    /// With [`PolicyPlanner::with_mpc_fallback`], the DC MPC (on the human the check uses)
    /// tried first where no draw is clear (its warm start is kept only from one such step to
    /// the next).
    mpc: Option<DcPlanner>,
    /// What candidates are checked against.
    check: HumanCheck,
    /// With [`HumanCheck::Reachable`], the verified controls of the last verified plan not yet
    /// flown.
    committed: Vec<[f64; 3]>,
    /// With [`PolicyPlanner::with_competing_mpc`], the MPC plans at every step and its plan
    /// competes with the draws on cost.
    mpc_competes: bool,
}

/// The clearances a safety layer keeps: from the human's body and from the scene, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearances {
    /// Least distance to the body (joints and bones).
    pub body: f64,
    /// Least distance to the scene.
    pub scene: f64,
}

/// How one candidate control sequence fares when rolled out from the MAV's state with the MAV
/// model (commands saturated as the simulator does) against a predicted human (one pose per
/// step) and the scene's distance field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleCheck {
    /// Smallest distance to the human's body (joints and bones) over the horizon, metres.
    pub body: f64,
    /// Smallest distance to the scene over the horizon (∞ without a scene), metres.
    pub scene: f64,
    /// The MPC objective of the rollout: Σ_k ‖p_k − goal‖², m².
    pub cost: f64,
    /// How far the rollout falls short of the [`Clearances`], summed over its steps:
    /// Σ_k max(0, body clearance − body distance_k) + max(0, scene clearance − scene
    /// distance_k), metre-steps. 0 is clear.
    pub shortfall: f64,
}

impl SampleCheck {
    /// Whether the rollout keeps its clearances at every step.
    pub fn is_clear(&self) -> bool {
        self.shortfall == 0.0
    }
}

/// Roll `controls` out from `x` and measure it (see [`SampleCheck`]) against `future`, the
/// human at steps 1, 2, … (its last pose held beyond its end), and `clear`.
pub fn check_sample(
    model: &MavModel,
    x: &[f64],
    controls: &[[f64; 3]],
    future: &[Joints],
    goal: [f64; 3],
    scene: Option<&crate::esdf::Esdf>,
    clear: Clearances,
) -> SampleCheck {
    rollout_check(model, x, controls, goal, scene, clear, |i, p| {
        future.get(i).or(future.last()).map(|h| body_distance(p, h))
    })
}

/// Roll `controls` out from `x` and measure it (see [`SampleCheck`]) against every place the
/// human's body can reach ([`ReachableHuman::distance`] at the end of each step within the
/// set's [`ReachableHuman::horizon`]; the scene at every step), and `clear`. A clear result is
/// a verified plan: for every motion of the human in which no body point moves faster than the
/// set's speed bound, the rollout keeps the clearances at each of those steps.
pub fn check_sample_reachable(
    model: &MavModel,
    x: &[f64],
    controls: &[[f64; 3]],
    human: &ReachableHuman,
    goal: [f64; 3],
    scene: Option<&crate::esdf::Esdf>,
    clear: Clearances,
) -> SampleCheck {
    let dt = model.params.dt;
    rollout_check(model, x, controls, goal, scene, clear, |i, p| {
        let t = (i + 1) as f64 * dt;
        (t <= human.horizon + 1e-9).then(|| human.distance(p, t))
    })
}

/// The rollout both checks share; `body(i, p)` is the distance that counts at step i + 1 from
/// position p (None: no human).
fn rollout_check(
    model: &MavModel,
    x: &[f64],
    controls: &[[f64; 3]],
    goal: [f64; 3],
    scene: Option<&crate::esdf::Esdf>,
    clear: Clearances,
    body: impl Fn(usize, [f64; 3]) -> Option<f64>,
) -> SampleCheck {
    let mut state = x.to_vec();
    let mut c = SampleCheck {
        body: f64::INFINITY,
        scene: f64::INFINITY,
        cost: 0.0,
        shortfall: 0.0,
    };
    for (i, u) in controls.iter().enumerate() {
        state = model.step(&state, &model.saturate(u));
        let p = [state[0], state[1], state[2]];
        if let Some(d) = body(i, p) {
            c.body = c.body.min(d);
            c.shortfall += (clear.body - d).max(0.0);
        }
        if let Some(e) = scene {
            let d = e.distance_at(p);
            c.scene = c.scene.min(d);
            c.shortfall += (clear.scene - d).max(0.0);
        }
        c.cost += (0..3).map(|i| (p[i] - goal[i]).powi(2)).sum::<f64>();
    }
    c
}

/// The person as one step's check mode sees them (one a step, on the stack, so the variants'
/// sizes do not matter).
#[allow(clippy::large_enum_variant)]
enum CheckedHuman {
    /// [`HumanCheck::Reachable`]: the forward-reachable set.
    Reachable(ReachableHuman),
    /// [`HumanCheck::ConstantVelocity`]: the last pose moving on, one pose per step.
    ConstantVelocity(Vec<Joints>),
}

/// What a safety layer checks a candidate control sequence against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum HumanCheck {
    /// The sound check (the default): the human's forward-reachable set ([`ReachableHuman`]),
    /// every body point anywhere within [`SimSettings::human_speed`] × t of where it was last
    /// seen. A plan that passes keeps the clearances over the whole horizon for every motion
    /// within that bound, whatever the person does; where no candidate passes, the layer flies
    /// on the last plan that did (verified when it was chosen) while it lasts.
    Reachable,
    /// The last observed pose moving on at constant velocity ([`constant_velocity_future`]):
    /// one guess of the future, not a bound. A person who turns, stops or reaches out is not
    /// covered.
    ConstantVelocity,
}

/// Where the human's body can be t seconds from now, if no point of it moves faster than
/// `speed`: each joint within `speed` × (t + its age) of where it was last seen, and (with
/// [`ReachableHuman::through_bones`]) within the bones' lengths of a joint seen more recently.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachableHuman {
    /// Each joint where it was last seen (world frame, metres).
    pub pose: Joints,
    /// Seconds since each joint was last seen (0 for a joint seen now).
    pub age: [f64; J],
    /// The speed bound, m/s.
    pub speed: f64,
    /// How far ahead the set is checked, seconds ([`ReachableHuman::within`]; unbounded by
    /// default): a rollout step later than this is not held to it.
    pub horizon: f64,
    /// Each bone's length (joint j to its parent; None for the pelvis and for a bone never
    /// seen with both ends in one frame): the longest seen.
    pub bones: [Option<f64>; J],
    /// The joint each joint's reach is measured from (itself, or through the bones a joint
    /// seen more recently) and how far beyond `speed` × t it reaches from there.
    pub anchor: [(usize, f64); J],
}

impl ReachableHuman {
    /// The same set, checked only over the next `seconds` (a plan verified against it is
    /// verified for that long).
    pub fn within(mut self, seconds: f64) -> Self {
        self.horizon = seconds;
        self
    }

    /// The set from the frames observed so far, one every `dt` seconds (the last is now;
    /// a hidden joint holds its last seen place, as [`PlanInput::observed`] does) and which
    /// joints each frame saw. A joint seen in none of them counts as seen at the first frame;
    /// frames past the end of `visible` count as seeing every joint. None without a frame.
    /// Each joint reaches `speed` × (t + age) from where it was last seen; see
    /// [`ReachableHuman::through_bones`] for the tighter set.
    pub fn new(observed: &[Joints], visible: &[[bool; J]], dt: f64, speed: f64) -> Option<Self> {
        let pose = *observed.last()?;
        let now = observed.len() - 1;
        let seen = |k: usize, j: usize| visible.get(k).is_none_or(|v| v[j]);
        let mut age = [0.0; J];
        for (j, a) in age.iter_mut().enumerate() {
            let last_seen = (0..=now).rev().find(|&k| seen(k, j)).unwrap_or(0);
            *a = (now - last_seen) as f64 * dt;
        }
        let mut bones = [None; J];
        for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
            let parent = parent as usize;
            bones[j] = (0..=now)
                .filter(|&k| seen(k, j) && seen(k, parent))
                .map(|k| dist(observed[k][j], observed[k][parent]))
                .max_by(f64::total_cmp);
        }
        Some(ReachableHuman {
            pose,
            age,
            speed,
            horizon: f64::INFINITY,
            bones,
            anchor: std::array::from_fn(|j| (j, speed * age[j])),
        })
    }

    /// The tighter set, still sound if the bones are rigid (a joint centre keeps its distance
    /// to its parent's, as a skeleton's do): a joint lies within the bones' lengths of any
    /// other joint, so a hidden joint can be no farther from where a more recently seen joint
    /// was than that joint's reach plus the bones between them. Each joint takes the anchor
    /// (itself or another joint, through bones of known length) whose reach plus bones is
    /// least. Without it, a joint hidden for a while reaches `speed` × its age however near a
    /// seen neighbour is.
    pub fn through_bones(mut self) -> Self {
        let mut anchor: [(usize, f64); J] = std::array::from_fn(|j| (j, self.speed * self.age[j]));
        // Shortest paths over the skeleton's tree (21 bones): relax every bone both ways
        // until nothing changes (at most J rounds).
        for _ in 0..J {
            let mut changed = false;
            for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
                let Some(len) = self.bones[j] else { continue };
                let p = parent as usize;
                for (a, b) in [(j, p), (p, j)] {
                    if anchor[b].1 + len < anchor[a].1 - 1e-12 {
                        anchor[a] = (anchor[b].0, anchor[b].1 + len);
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        self.anchor = anchor;
        self
    }

    /// A lower bound on the distance from `p` to the body `t` seconds from now, over every
    /// motion within the bound: the distance to each bone (each joint to its parent) between
    /// its ends' anchors, less the farther reach of the two. Every point of a bone lies between
    /// its ends, and with each end within its reach of its anchor, the point is within the
    /// larger reach of the segment between the anchors (a convex combination of the ends).
    pub fn distance(&self, p: [f64; 3], t: f64) -> f64 {
        let centre = |j: usize| self.pose[self.anchor[j].0];
        let reach = |j: usize| self.speed * t + self.anchor[j].1;
        let mut best = dist(p, centre(PELVIS)) - reach(PELVIS);
        for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
            let parent = parent as usize;
            let c = closest_on_segment(p, centre(j), centre(parent));
            best = best.min(dist(p, c) - reach(j).max(reach(parent)));
        }
        best
    }
}

/// Controls that make the MAV from `x` fly at `velocity` (world frame, m/s): each step a
/// proportional law with a 0.5 s time constant plus the drag's feed-forward, on the
/// velocity that the model predicts, tilting for x and y and thrusting for z; saturated.
pub fn steer_sequence(
    model: &MavModel,
    x: &[f64],
    horizon: usize,
    velocity: [f64; 3],
) -> Vec<[f64; 3]> {
    let p = &model.params;
    let mut state = x.to_vec();
    let accel = |axis: usize, state: &[f64]| {
        p.c[axis] * velocity[axis] + 2.0 * (velocity[axis] - state[3 + axis])
    };
    (0..horizon)
        .map(|_| {
            // ẍ = gθ − c_x ẋ, ÿ = −gφ − c_y ẏ, z̈ = τ − c_z ż (SPEC §5).
            let u = model.saturate(&[
                accel(2, &state),
                accel(0, &state) / p.g,
                -accel(1, &state) / p.g,
            ]);
            state = model.step(&state, &u);
            u
        })
        .collect()
}

/// Controls that bring the MAV from `x` to a hover: [`steer_sequence`] to zero velocity.
pub fn brake_sequence(model: &MavModel, x: &[f64], horizon: usize) -> Vec<[f64; 3]> {
    steer_sequence(model, x, horizon, [0.0; 3])
}

/// The velocities of the escape manoeuvres a safety layer tries beside the brake, for a MAV
/// at `position` bound for `goal`: horizontal headings at 0, ±30, ±60 and ±90° from the
/// goal's bearing at 1 and 2.5 m/s, each level, climbing at 1 or 2 m/s, or sinking at 1 m/s;
/// and straight up or down at 1.5 m/s. 58 in all. They let the layer go round or over a
/// person where no drawn sequence is clear, instead of hovering in front of them.
pub fn escape_velocities(position: [f64; 3], goal: [f64; 3]) -> Vec<[f64; 3]> {
    let (dx, dy) = (goal[0] - position[0], goal[1] - position[1]);
    let bearing = if dx.hypot(dy) > 1e-6 {
        dy.atan2(dx)
    } else {
        0.0
    };
    let mut out = Vec::with_capacity(58);
    for deg in [0.0f64, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0] {
        let a = bearing + deg.to_radians();
        for speed in [1.0, 2.5] {
            for climb in [0.0, 1.0, 2.0, -1.0] {
                out.push([speed * a.cos(), speed * a.sin(), climb]);
            }
        }
    }
    out.push([0.0, 0.0, 1.5]);
    out.push([0.0, 0.0, -1.5]);
    out
}

/// Which of several checked candidates to fly, where the first `draws` are the planner's own
/// (the policy's draws) and the rest fallbacks: the clear draw of lowest cost; else the clear
/// fallback of lowest cost; else, where none is clear, the candidate of least shortfall.
/// None for no candidates.
pub fn select_sample(checks: &[SampleCheck], draws: usize) -> Option<usize> {
    let best = |range: std::ops::Range<usize>, key: &dyn Fn(&SampleCheck) -> f64, clear: bool| {
        range
            .filter(|&i| !clear || checks[i].is_clear())
            .min_by(|&a, &b| key(&checks[a]).total_cmp(&key(&checks[b])))
    };
    let draws = draws.min(checks.len());
    best(0..draws, &|c| c.cost, true)
        .or_else(|| best(draws..checks.len(), &|c| c.cost, true))
        .or_else(|| best(0..checks.len(), &|c| c.shortfall, false))
}

impl PolicyPlanner {
    /// Plan for `motion` (E_B, E_S) and `policy` on `gpu`; `mean` is the motion weights' mean
    /// pose; `seed` seeds y(0) (call k uses `seed + k`). SPEC §4's policy: one draw per step.
    pub fn new(
        gpu: Gpu,
        motion: &HumanFlow,
        policy: &HumanFlow,
        mean: Frame,
        seed: u64,
    ) -> Result<Self> {
        Self::best_of(gpu, motion, policy, mean, seed, 1)
    }

    /// As [`PolicyPlanner::new`], drawing `samples` control sequences per step in one act()
    /// batch and flying the one [`select_sample`] keeps among them and the fallbacks
    /// ([`brake_sequence`], [`escape_velocities`] through [`steer_sequence`]): each rolled out
    /// against [`constant_velocity_future`] of the observed human and the scene,
    /// with the clearances the MPC planners keep (the safety distance plus the body buffer; the
    /// scene margin plus its buffer). 1 is SPEC §4's policy.
    pub fn best_of(
        gpu: Gpu,
        motion: &HumanFlow,
        policy: &HumanFlow,
        mean: Frame,
        seed: u64,
        samples: usize,
    ) -> Result<Self> {
        if samples == 0 {
            return Err(crate::Error::Input {
                call: "PolicyPlanner::best_of".into(),
                problem: "0 samples: draw at least 1".into(),
            });
        }
        let m = motion.motion()?;
        let p = policy.policy()?;
        check_policy_motion(p.config(), m.config())?;
        let encoders = PolicyEncoders::new(&gpu, m)?;
        let act = ActPlan::new(&gpu, p, samples, true)?;
        gpu.check_errors("planning the policy planner")?;
        Ok(PolicyPlanner {
            gpu,
            encoders,
            act,
            mean,
            calls: 0,
            seed,
            human_position: p.config().human_position,
            past_joints: (p.config().conditioning == PolicyConditioning::PastJoints)
                .then(|| (p.config().latent_tokens, p.config().latent_dim)),
            samples,
            mpc: None,
            check: HumanCheck::Reachable,
            committed: Vec::new(),
            mpc_competes: false,
        })
    }

    /// The same planner with one more fallback, tried where none of the draws is clear and
    /// listed before the brake and the escapes: the DC MPC on the human the draws are checked
    /// against ([`DcBaseline::Reachable`] with [`HumanCheck::Reachable`],
    /// [`DcBaseline::ConstantVelocity`] with [`HumanCheck::ConstantVelocity`]), with the same
    /// clearances. Its plan is checked like every other candidate; where its solve fails, the
    /// other fallbacks remain. A no-op with one draw (no safety layer).
    pub fn with_mpc_fallback(mut self) -> Self {
        self.mpc = Some(DcPlanner::new(self.mpc_kind()));
        self
    }

    /// The same planner with its MPC (see [`PolicyPlanner::with_mpc_fallback`], which this
    /// implies) planning at every step, its plan a candidate beside the draws: the cheapest
    /// candidate that passes the check is flown, so where the draws that pass lead away from
    /// the goal, the MPC's plan towards it wins. A no-op with one draw.
    pub fn with_competing_mpc(mut self) -> Self {
        if self.mpc.is_none() {
            self = self.with_mpc_fallback();
        }
        self.mpc_competes = true;
        self
    }

    /// The same planner checking candidates against `check` (by default
    /// [`HumanCheck::Reachable`]); the MPC fallback, if any, follows.
    pub fn with_check(mut self, check: HumanCheck) -> Self {
        self.check = check;
        if self.mpc.is_some() {
            self.mpc = Some(DcPlanner::new(self.mpc_kind()));
        }
        self.committed.clear();
        self
    }

    /// What candidates are checked against.
    pub fn check(&self) -> HumanCheck {
        self.check
    }

    fn mpc_kind(&self) -> DcBaseline {
        match self.check {
            HumanCheck::Reachable => DcBaseline::Reachable,
            HumanCheck::ConstantVelocity => DcBaseline::ConstantVelocity,
        }
    }
}

/// Whether a policy can read the latents of a motion model
/// ([`humanflow::weights::config::PolicyConfig::motion_problems`]). A policy is trained on one
/// motion model's latents, so another model's, even of the same shape, is out of its
/// distribution; a shape that differs is refused here, naming both shapes, rather than failing
/// inside act().
pub fn check_policy_motion(
    p: &humanflow::weights::config::PolicyConfig,
    m: &humanflow::weights::config::MotionConfig,
) -> Result<()> {
    let problems = p.motion_problems(m);
    if problems.is_empty() {
        return Ok(());
    }
    Err(crate::Error::Input {
        call: "PolicyPlanner::best_of".into(),
        problem: format!(
            "{}: the policy was trained on another motion model's latents (pass the motion \
             weights it was trained with, or train a policy on these with make-policy-data)",
            problems.join("; ")
        ),
    })
}

impl Planner for PolicyPlanner {
    fn reset(&mut self) {
        // Only the MPC fallback's warm start: the draws' seeds go on counting across
        // episodes, as they always have.
        if let Some(dc) = &mut self.mpc {
            dc.reset();
        }
        self.committed.clear();
    }

    fn name(&self) -> String {
        let base = if self.human_position {
            "HumanFlow policy (flow matching, told where the human is)"
        } else if self.past_joints.is_some() {
            "HumanFlow policy (flow matching) on past joints instead of latents"
        } else {
            "HumanFlow policy (flow matching)"
        };
        if self.samples > 1 {
            let (mpc, check) = match self.check {
                HumanCheck::Reachable => (
                    "DC-reachable MPC, ",
                    "verified on the human's reachable set".to_string(),
                ),
                HumanCheck::ConstantVelocity => (
                    "DC-CV MPC, ",
                    "checked on a constant-velocity human".to_string(),
                ),
            };
            let fallbacks = if self.mpc_competes {
                format!("{mpc}competing at every step, brake or escape")
            } else if self.mpc.is_some() {
                format!("{mpc}brake or escape")
            } else {
                "brake or escape".to_string()
            };
            format!("{base}, best of {} + {fallbacks}, {check}", self.samples)
        } else {
            base.into()
        }
    }

    fn plan(&mut self, input: &PlanInput, model: &MavModel, s: &SimSettings) -> Result<Plan> {
        let t0 = Instant::now();
        self.calls += 1;
        let t_obs = WINDOW - s.horizon;
        let obs = observation_window(input.observed, input.visible, t_obs, &self.mean)?;
        let x = input.x;
        let frame = PolicyFrame::new(&obs, [x[0], x[1], x[2]]);
        // A policy told where the human is reads the canonical window, the past-joints
        // ablation the joints themselves (see PolicyConfig).
        let z = if let Some((tokens, width)) = self.past_joints {
            frame.past_joint_tokens(&obs, t_obs, tokens, width)?
        } else if self.human_position {
            self.encoders.z_canonical(&self.gpu, &obs)?
        } else {
            self.encoders.z_noisy(&self.gpu, &obs, &frame)?
        };
        let grid = self.encoders.grid(
            &obs,
            input.scene.map(|sc| (sc.sensor, sc.points.as_slice())),
        );
        let z_scene = self.encoders.z_scene(&self.gpu, &grid)?;
        let mut state = frame.state(&x, input.goal).to_vec();
        if self.human_position {
            state.extend(frame.to_human(x[2]));
        }
        // Every row of the batch sees the same conditioning and draws its own y(0).
        let k = self.samples;
        self.act.write_inputs(
            &self.gpu,
            &z.repeat(k),
            &z_scene.repeat(k),
            &state.repeat(k),
            None,
            self.seed.wrapping_add(self.calls),
        )?;
        let controls = self.act.run(&self.gpu)?;
        let mut plans: Vec<Vec<[f64; 3]>> = controls
            .chunks_exact(controls.len() / k)
            .map(|row| {
                row.chunks_exact(3)
                    .map(|c| frame.control_to_world([c[0] as f64, c[1] as f64, c[2] as f64]))
                    .collect()
            })
            .collect();
        let verify = s.verify_horizon.min(s.horizon);
        // The person a candidate is checked against, as the check mode needs it (None: no
        // person seen yet).
        let human = match self.check {
            HumanCheck::Reachable => ReachableHuman::new(
                input.observed,
                input.visible,
                model.params.dt,
                s.human_speed,
            )
            .map(|r| {
                if s.reach_through_bones {
                    r.through_bones()
                } else {
                    r
                }
            })
            .map(|r| CheckedHuman::Reachable(r.within(verify as f64 * model.params.dt))),
            HumanCheck::ConstantVelocity => {
                let future = constant_velocity_future(input.observed, s.horizon);
                (!future.is_empty()).then_some(CheckedHuman::ConstantVelocity(future))
            }
        };
        let mut mpc_planned = false;
        let plan = match human {
            Some(human) if k > 1 => {
                let clear = Clearances {
                    body: s.margin + s.body_buffer,
                    scene: s.scene_margin + s.scene_buffer,
                };
                let esdf = input.scene.map(|sc| &sc.esdf);
                let check = |p: &Vec<[f64; 3]>| match &human {
                    CheckedHuman::Reachable(reach) => {
                        check_sample_reachable(model, &x, p, reach, input.goal, esdf, clear)
                    }
                    CheckedHuman::ConstantVelocity(future) => {
                        check_sample(model, &x, p, future, input.goal, esdf, clear)
                    }
                };
                // With a competing MPC, its plan is one more candidate from the start.
                let mut competing = k;
                if self.mpc_competes {
                    if let Some(dc) = &mut self.mpc {
                        mpc_planned = true;
                        if let Ok(plan) = dc.plan(input, model, s) {
                            plans.push(plan.controls);
                            competing += 1;
                        }
                    }
                }
                let mut checks: Vec<SampleCheck> = plans.iter().map(check).collect();
                if !checks.iter().any(SampleCheck::is_clear) {
                    // The fallbacks a safety layer keeps, where no draw is clear: the DC MPC
                    // (with_mpc_fallback, where it has not planned already), a brake to a
                    // hover, or one of the escape manoeuvres round or over the person.
                    if let Some(dc) = &mut self.mpc {
                        if !mpc_planned {
                            mpc_planned = true;
                            if let Ok(plan) = dc.plan(input, model, s) {
                                plans.push(plan.controls);
                            }
                        }
                    }
                    plans.push(brake_sequence(model, &x, s.horizon));
                    for v in escape_velocities([x[0], x[1], x[2]], input.goal) {
                        plans.push(steer_sequence(model, &x, s.horizon, v));
                    }
                    checks.extend(plans[competing..].iter().map(check));
                }
                let verified = checks.iter().any(SampleCheck::is_clear);
                if !verified && self.check == HumanCheck::Reachable && !self.committed.is_empty() {
                    // Nothing new is verified: fly on the last verified plan. Its steps were
                    // checked against every motion within the bound from the pose seen then,
                    // which holds the human's motion since.
                    let controls = self.committed.clone();
                    self.committed.remove(0);
                    Plan {
                        controls,
                        seconds: 0.0,
                        fallback: true,
                        unverified: false,
                    }
                } else {
                    let chosen = select_sample(&checks, competing).unwrap_or(0);
                    self.committed.clear();
                    if verified && self.check == HumanCheck::Reachable {
                        // What is left of it within the verified horizon.
                        let end = verify.min(plans[chosen].len()).max(1);
                        self.committed.extend_from_slice(&plans[chosen][1..end]);
                    }
                    Plan {
                        fallback: chosen >= k,
                        controls: plans.swap_remove(chosen),
                        seconds: 0.0,
                        unverified: !verified,
                    }
                }
            }
            _ => Plan {
                fallback: false,
                controls: plans.swap_remove(0),
                seconds: 0.0,
                unverified: false,
            },
        };
        if !mpc_planned {
            // The MPC's warm start is its previous step's plan, so it lasts only while it plans
            // at every step.
            if let Some(dc) = &mut self.mpc {
                dc.reset();
            }
        }
        Ok(Plan {
            seconds: t0.elapsed().as_secs_f64(),
            ..plan
        })
    }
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
