//! The planners of the closed loop ([`super::sim::Planner`]): the distance-constraint baselines
//! of the paper's Table III (static, constant-velocity and reachable-set humans), the
//! distance-constraint / scenario MPC on HumanFlow forecasts, and the learned flow-matching
//! policy. The model-based ones plan their GPU work once when made and replay it at every
//! 0.1 s step.

use std::time::Instant;

use super::mav::MavModel;
use super::mpc::{solve, Joints, MpcSettings, ScenarioProblem};
use super::policy_frame::{PolicyEncoders, PolicyFrame};
use super::sim::{no_human, Plan, PlanInput, Planner, SimSettings};
pub use crate::dc::{constant_velocity_future, shifted, DcBaseline, DcPlanner};
pub use crate::safety::{
    brake_sequence, check_sample, check_sample_reachable, escape_velocities, select_sample,
    steer_sequence, Clearances, HumanCheck, ReachableHuman, SampleCheck,
};
use crate::Result;
use humanflow::gpu::Gpu;
use humanflow::model::HumanFlow;
use humanflow::motion::skeleton::J;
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
    /// How the policy alone replans ([`PolicyPlanner::alone`]).
    replan: Replan,
    /// The last plan's controls in the world, for [`Replan::Commit`] and
    /// [`Replan::WarmStart`]; its first is flown, and it is shifted by one at every step
    /// flown without planning.
    last: Vec<[f64; 3]>,
    /// Steps flown from `last` since it was planned.
    flown: usize,
    /// y's normalisation (mean, std), for [`Replan::WarmStart`].
    y_norm: (Vec<f32>, Vec<f32>),
}

/// How the policy alone (one draw a step, no safety layer) replans: SPEC §4's policy plans
/// afresh at every step from fresh noise ([`Replan::Every`]). A generative policy may then switch
/// between going left and going right from one step to the next and fly between them; the two
/// others commit (issue 36, part A, rung 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Replan {
    /// Plan at every step from fresh noise (SPEC §4).
    Every,
    /// Fly the first k controls of each plan before planning again (Diffusion Policy's
    /// receding horizon); `Commit(1)` is [`Replan::Every`].
    Commit(usize),
    /// Plan at every step, from y(0) = the previous plan shifted by one step (its last control
    /// repeated) in this step's policy frame, normalised as y is; the first step from noise.
    WarmStart,
}

impl Replan {
    /// The name in tables and flags: `every`, `commit{k}`, `warm`.
    pub fn name(&self) -> String {
        match self {
            Replan::Every => "every".into(),
            Replan::Commit(k) => format!("commit{k}"),
            Replan::WarmStart => "warm".into(),
        }
    }

    /// From [`Replan::name`]'s text; an error naming the text otherwise (k in 1..=20, the
    /// plan's horizon).
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || crate::Error::Input {
            call: "Replan::parse".into(),
            problem: format!(
                "{text:?}: `every`, `commit<k>` (k = 1..=20 controls of each plan flown) or `warm`"
            ),
        };
        match text {
            "every" => Ok(Replan::Every),
            "warm" => Ok(Replan::WarmStart),
            t => {
                let k: usize = t
                    .strip_prefix("commit")
                    .and_then(|k| k.parse().ok())
                    .ok_or_else(bad)?;
                if (1..=crate::policy_data::HORIZON).contains(&k) {
                    Ok(if k == 1 {
                        Replan::Every
                    } else {
                        Replan::Commit(k)
                    })
                } else {
                    Err(bad())
                }
            }
        }
    }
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
        Self::build(gpu, motion, policy, mean, seed, samples, Replan::Every)
    }

    /// The policy alone, one draw a step, replanning as `replan` says ([`Replan::Every`] is
    /// [`PolicyPlanner::new`]).
    pub fn alone(
        gpu: Gpu,
        motion: &HumanFlow,
        policy: &HumanFlow,
        mean: Frame,
        seed: u64,
        replan: Replan,
    ) -> Result<Self> {
        Self::build(gpu, motion, policy, mean, seed, 1, replan)
    }

    fn build(
        gpu: Gpu,
        motion: &HumanFlow,
        policy: &HumanFlow,
        mean: Frame,
        seed: u64,
        samples: usize,
        replan: Replan,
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
        let act = ActPlan::new(&gpu, p, samples, replan != Replan::WarmStart)?;
        gpu.check_errors("planning the policy planner")?;
        let (ym, ys) = p.y_norm();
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
            replan,
            last: Vec::new(),
            flown: 0,
            y_norm: (ym.to_vec(), ys.to_vec()),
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
        self.last.clear();
        self.flown = 0;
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
            match self.replan {
                Replan::Every => base.into(),
                Replan::Commit(k) => format!("{base}, {k} controls of each plan flown"),
                Replan::WarmStart => format!("{base}, warm-started from its last plan"),
            }
        }
    }

    fn plan(&mut self, input: &PlanInput, model: &MavModel, s: &SimSettings) -> Result<Plan> {
        let t0 = Instant::now();
        if let Replan::Commit(k) = self.replan {
            if self.flown > 0 && self.flown < k && self.last.len() > 1 {
                // Fly on the plan: its next control.
                self.last.remove(0);
                self.flown += 1;
                return Ok(Plan {
                    controls: self.last.clone(),
                    seconds: t0.elapsed().as_secs_f64(),
                    fallback: false,
                    unverified: false,
                });
            }
        }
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
        let y0 = (self.replan == Replan::WarmStart).then(|| self.warm_y0(&frame));
        self.act.write_inputs(
            &self.gpu,
            &z.repeat(k),
            &z_scene.repeat(k),
            &state.repeat(k),
            y0.as_deref(),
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
                let r = if s.observed_speed_margin > 0.0 {
                    r.at_least_observed_speed(
                        input.observed,
                        input.visible,
                        model.params.dt,
                        s.observed_speed_margin,
                    )
                } else {
                    r
                };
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
        if self.replan != Replan::Every {
            self.last = plan.controls.clone();
            self.flown = 1;
        }
        Ok(Plan {
            seconds: t0.elapsed().as_secs_f64(),
            ..plan
        })
    }
}

impl PolicyPlanner {
    /// [`Replan::WarmStart`]'s y(0): the last plan shifted by one step (its last control
    /// repeated), in `frame`, normalised; standard normal draws (seeded by the call) where there
    /// is none yet.
    fn warm_y0(&self, frame: &PolicyFrame) -> Vec<f32> {
        let (mean, std) = (&self.y_norm.0, &self.y_norm.1);
        let n = mean.len();
        if self.last.is_empty() {
            return (0..n)
                .map(|i| humanflow::rng::hashed_normal(self.seed, self.calls, i as u64, 0) as f32)
                .collect();
        }
        // Step k of y(0) is the last plan's step k + 1 (its last one repeated), in this frame.
        (0..n / 3)
            .flat_map(|k| frame.control(self.last[(k + 1).min(self.last.len() - 1)]))
            .zip(mean.iter().zip(std))
            .map(|(u, (m, s))| ((u as f32) - m) / s.max(1e-6))
            .collect()
    }
}
