//! The safety layer's checks (this project's, beside SPEC §4): a candidate control sequence
//! rolled out with the MAV model and held to clearances from the person (their
//! forward-reachable set, [`ReachableHuman`], or one guess of their future) and from the
//! scene; the fallbacks it can fly instead (a brake to hover, the escape manoeuvres); and
//! which candidate to fly. [`crate::planners::PolicyPlanner`] uses them every step.

use super::mav::MavModel;
use super::mpc::{body_distance, closest_on_segment, dist, Joints};
use humanflow::motion::skeleton::{J, PELVIS, SMPL_PARENTS};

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

/// What a safety layer checks a candidate control sequence against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum HumanCheck {
    /// The sound check (the default): the human's forward-reachable set ([`ReachableHuman`]),
    /// every body point anywhere within [`crate::sim::SimSettings::human_speed`] × t of where it was last
    /// seen. A plan that passes keeps the clearances over the whole horizon for every motion
    /// within that bound, whatever the person does; where no candidate passes, the layer flies
    /// on the last plan that did (verified when it was chosen) while it lasts.
    Reachable,
    /// The last observed pose moving on at constant velocity ([`crate::dc::constant_velocity_future`]):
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
    /// seen more recently) and the length of the bones between them: joint j reaches
    /// `speed` × (t + age of its anchor) + that length from where its anchor was last seen.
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
    /// a hidden joint holds its last seen place, as [`crate::sim::PlanInput::observed`] does) and which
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
            anchor: std::array::from_fn(|j| (j, 0.0)),
        })
    }

    /// The same set with its speed bound raised to `margin` times the fastest a joint was
    /// seen to move over the last (up to) 0.5 s, where that is above the bound: a person
    /// running faster than [`crate::sim::SimSettings::human_speed`] is covered at their own
    /// pace. Each joint's speed is its displacement between the newest frame and the one up to
    /// five frames before in which it was also seen, over that time; a joint seen in only one
    /// of them is left out.
    pub fn at_least_observed_speed(
        mut self,
        observed: &[Joints],
        visible: &[[bool; J]],
        dt: f64,
        margin: f64,
    ) -> Self {
        let seen = |k: usize, j: usize| visible.get(k).is_none_or(|v| v[j]);
        let Some(now) = observed.len().checked_sub(1) else {
            return self;
        };
        let back = now.saturating_sub(5);
        let mut fastest = 0.0f64;
        for (j, &p) in observed[now].iter().enumerate() {
            if now == back || !seen(now, j) {
                continue;
            }
            if let Some(k) = (back..now).find(|&k| seen(k, j)) {
                let v = dist(p, observed[k][j]) / ((now - k) as f64 * dt);
                fastest = fastest.max(v);
            }
        }
        self.speed = self.speed.max(margin * fastest);
        self
    }

    /// The tighter set, still sound if the bones are rigid (a joint centre keeps its distance
    /// to its parent's, as a skeleton's do): a joint lies within the bones' lengths of any
    /// other joint, so a hidden joint can be no farther from where a more recently seen joint
    /// was than that joint's reach plus the bones between them. Each joint takes the anchor
    /// (itself or another joint, through bones of known length) whose reach plus bones is
    /// least. Without it, a joint hidden for a while reaches `speed` × its age however near a
    /// seen neighbour is.
    pub fn through_bones(mut self) -> Self {
        // Each joint's reach beyond `speed` × t through its anchor: the anchor's age at the
        // current speed bound plus the bones between them.
        let slack = |(k, bones): (usize, f64)| self.speed * self.age[k] + bones;
        let mut anchor: [(usize, f64); J] = std::array::from_fn(|j| (j, 0.0));
        // Shortest paths over the skeleton's tree (21 bones): relax every bone both ways
        // until nothing changes (at most J rounds).
        for _ in 0..J {
            let mut changed = false;
            for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
                let Some(len) = self.bones[j] else { continue };
                let p = parent as usize;
                for (a, b) in [(j, p), (p, j)] {
                    let through = (anchor[b].0, anchor[b].1 + len);
                    if slack(through) < slack(anchor[a]) - 1e-12 {
                        anchor[a] = through;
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
        let reach = |j: usize| {
            let (k, bones) = self.anchor[j];
            self.speed * (t + self.age[k]) + bones
        };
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
