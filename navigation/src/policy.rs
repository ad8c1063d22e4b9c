//! The shipped policy with its safety layer, one call per control step: [`Policy`].

use std::path::Path;

use humanflow::motion::skeleton::J;
use humanflow::motion::window::Frame;
use humanflow::weights::Weights;
use humanflow::{shipped_file, Gpu, HumanFlow};

use crate::{Error, Result};

/// The shipped policy file, relative to the repository root, and the motion model whose
/// latents it was trained on.
pub const DEFAULT_POLICY_FILES: (&str, &str) = (
    "weights/humanflow-policy.safetensors.gz",
    "weights/humanflow-default.safetensors.gz",
);

/// What the policy sees at one control step.
#[derive(Debug, Clone, Copy)]
pub struct PolicyInput<'a> {
    /// The MAV's state `[position 3, velocity 3, pitch, roll, their rates]` (SPEC §5), world
    /// frame, SI units.
    pub state: [f64; crate::mav::NX],
    /// Where it flies to, world frame, metres.
    pub goal: [f64; 3],
    /// The person's frames observed so far at 10 fps, the last one now (world frame, metres,
    /// z up); a hidden joint holds its last seen position.
    pub observed: &'a [Frame],
    /// Which joints of each observed frame were seen.
    pub visible: &'a [[bool; J]],
}

impl<'a> PolicyInput<'a> {
    /// The input of one step (see the fields).
    pub fn new(
        state: [f64; crate::mav::NX],
        goal: [f64; 3],
        observed: &'a [Frame],
        visible: &'a [[bool; J]],
    ) -> Self {
        PolicyInput {
            state,
            goal,
            observed,
            visible,
        }
    }
}

/// The MAV's flow-matching policy (SPEC §4) with its safety layer, as `fly` flies it: E_B and
/// E_S of the motion model it was trained on, act() drawing `samples` control sequences, and
/// the draw (or the reachable MPC's plan, competing on cost) whose rollout keeps clear of the
/// person's reachable set kept, else a brake or an escape ([`crate::planners::PolicyPlanner`]). One draw is the paper's policy alone.
///
/// `Policy` is `Send` (a control thread owns it) but not `Sync`: `act` takes `&mut self`, as
/// the draws' seeds and the MPC's warm start move on from one step to the next.
pub struct Policy {
    planner: crate::planners::PolicyPlanner,
    mav: crate::mav::MavModel,
    settings: crate::sim::SimSettings,
}

impl Policy {
    /// The shipped policy ([`DEFAULT_POLICY_FILES`], under the working directory or this
    /// crate's source tree) with 16 draws, checked on the person's reachable set, and the
    /// reachable MPC planning at every step and competing with the draws, on the default
    /// adapter.
    pub fn open_default() -> Result<Self> {
        let (p, m) = DEFAULT_POLICY_FILES;
        Self::open(shipped_file(p), shipped_file(m), 16)
    }

    /// The policy in `policy` on the latents of the motion model in `motion` (the one its
    /// training data came from), drawing `samples` sequences per step (1: no safety layer).
    pub fn open(
        policy: impl AsRef<Path>,
        motion: impl AsRef<Path>,
        samples: usize,
    ) -> Result<Self> {
        use crate::planners::PolicyPlanner;
        let pw = Weights::load(policy.as_ref())?;
        let mw = Weights::load(motion.as_ref())?;
        let gpu = Gpu::new()?;
        let p = HumanFlow::load(&gpu, &pw)?;
        let m = HumanFlow::load(&gpu, &mw)?;
        let mean = m.motion()?.mean_frame();
        let planner = PolicyPlanner::best_of(gpu, &m, &p, mean, 0, samples)?;
        let planner = if samples > 1 {
            planner.with_competing_mpc()
        } else {
            planner
        };
        Ok(Policy {
            planner,
            mav: crate::mav::MavModel::new(crate::mav::MavParams::default()),
            settings: crate::sim::SimSettings::default(),
        })
    }

    /// The clearances and horizon its safety layer keeps (`SimSettings::default()` unless
    /// changed here).
    pub fn settings_mut(&mut self) -> &mut crate::sim::SimSettings {
        &mut self.settings
    }

    /// The controls `[thrust, pitch, roll reference]` from now on; the first is to be applied.
    /// `Plan::fallback` says whether the safety layer replaced the policy's draws,
    /// `Plan::unverified` whether nothing it flies is verified against the person's reachable
    /// set (the promise in docs/navigation.md does not cover that step).
    pub fn act(&mut self, input: &PolicyInput) -> Result<crate::sim::Plan> {
        use crate::sim::{PlanInput, Planner};
        let bad = |problem: String| Error::Input {
            call: "Policy::act".into(),
            problem,
        };
        if input.observed.is_empty() {
            return Err(bad(
                "observed: 0 frames; the policy needs the person's last frame".into(),
            ));
        }
        if input.visible.len() != input.observed.len() {
            return Err(bad(format!(
                "visible has {} frames, observed {}",
                input.visible.len(),
                input.observed.len()
            )));
        }
        if let Some(i) = input.state.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!(
                "state[{i}] = {} is not finite",
                input.state[i]
            )));
        }
        if let Some(i) = input.goal.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("goal[{i}] = {} is not finite", input.goal[i])));
        }
        for (t, f) in input.observed.iter().enumerate() {
            if let Some(j) = (0..J).find(|&j| f[j].iter().any(|c| !c.is_finite())) {
                return Err(bad(format!(
                    "observed frame {t}, joint {j}: not finite (a hidden joint holds its last seen position)"
                )));
            }
        }
        self.planner.plan(
            &PlanInput {
                x: input.state,
                goal: input.goal,
                observed: input.observed,
                visible: input.visible,
                scene: None,
            },
            &self.mav,
            &self.settings,
        )
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn policy_is_send() {
        fn send<T: Send>() {}
        send::<super::Policy>();
    }
}
