//! Expert labels on the policy's own flights (DAgger): the policy flies episodes of training
//! motion, and at every `every`-th step the expert (the scenario MPC on HumanFlow's futures)
//! says what it would do from the state the policy reached, seeing what the policy saw: the
//! same observed window (noise and the MAV's view), the same scene grid, the same frame.
//! The flight follows the policy; the items join the generator's in training, so the policy
//! learns the states its own errors lead to, which the generator's random states miss. Where
//! the policy flew faster than the speed bound, the expert plans within the braking envelope
//! ([`super::mpc::braking_envelope`]) instead of giving up.

use super::mav::MavModel;
use super::planners::observation_window;
use super::policy_data::{forecast_window, ExpertContext, PolicyItem, WindowForecast, HORIZON};
use super::policy_frame::PolicyEncoders;
use super::sim::{Plan, PlanInput, Planner, SimSettings};
use crate::Result;
use humanflow::gpu::Gpu;
use humanflow::models::motion::MotionModel;
use humanflow::motion::window::{Frame, WINDOW};
use humanflow::sampling::ddpm::TrackForecastPlan;

/// A planner that flies `policy` and has the expert label the situation at every `every`-th
/// step (keeping its body buffer, or, where no plan keeps it, the bare collision distance). Items are numbered `episode · per_episode + k` (k counts the labels of the episode).
pub struct Dagger<'a> {
    policy: &'a mut dyn Planner,
    gpu: &'a Gpu,
    plan: TrackForecastPlan,
    encoders: PolicyEncoders,
    mean: Frame,
    sim: SimSettings,
    every: usize,
    per_episode: usize,
    seed: u64,
    episode: usize,
    next_episode: usize,
    step: usize,
    labels: usize,
    /// Labelled items so far.
    pub items: Vec<PolicyItem>,
    /// Situations the expert found no certified plan for (item, reason).
    pub failures: Vec<(usize, String)>,
}

impl<'a> Dagger<'a> {
    /// Fly `policy`; label with `samples` HumanFlow futures of `model` (mean pose `mean`) and
    /// the scenario MPC under `sim` (its margins and body buffer); at most `per_episode`
    /// labels per episode.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        policy: &'a mut dyn Planner,
        gpu: &'a Gpu,
        model: &MotionModel,
        mean: Frame,
        samples: usize,
        sim: SimSettings,
        every: usize,
        per_episode: usize,
        seed: u64,
    ) -> Result<Self> {
        if every == 0 || per_episode == 0 {
            return Err(crate::Error::Input {
                call: "Dagger::new".into(),
                problem: format!("every {every} and per_episode {per_episode} must be ≥ 1"),
            });
        }
        Ok(Dagger {
            policy,
            gpu,
            plan: TrackForecastPlan::new(gpu, model, samples)?,
            encoders: PolicyEncoders::new(gpu, model)?,
            mean,
            sim,
            every,
            per_episode,
            seed,
            episode: 0,
            next_episode: 0,
            step: 0,
            labels: 0,
            items: Vec::new(),
            failures: Vec::new(),
        })
    }

    /// Number the items of the next episode flown (each episode starts with the planner's
    /// reset) from `episode · per_episode`, the one after from `(episode + 1) · per_episode`…
    pub fn number_from(&mut self, episode: usize) {
        self.next_episode = episode;
    }

    fn label(&mut self, input: &PlanInput, model: &MavModel) -> Result<()> {
        let item = self.episode * self.per_episode + self.labels;
        self.labels += 1;
        let t_obs = WINDOW - HORIZON;
        let obs = observation_window(input.observed, input.visible, t_obs, &self.mean)?;
        let scan = input.scene.map(|sc| (sc.sensor, sc.points.as_slice()));
        let WindowForecast {
            z_scene,
            z_canonical,
            futures,
        } = forecast_window(
            self.gpu,
            &self.plan,
            &self.encoders,
            &obs,
            scan,
            self.seed ^ (item as u64).wrapping_mul(0x9E37_79B9),
        )?;
        let ctx = ExpertContext {
            gpu: self.gpu,
            encoders: &self.encoders,
            mav: model,
            sim: &self.sim,
            obs: &obs,
            futures: &futures,
            esdf: input.scene.map(|sc| &sc.esdf),
            z_canonical: &z_canonical,
            z_scene: &z_scene,
            recover: true,
            full_avoidance: false,
        };
        // Where the policy's flight left no plan that keeps the buffer, the expert plans to the
        // collision distance itself (what it would do to get out of there).
        let mut answer = ctx.label(item, input.x, input.goal)?;
        if answer.is_err() && self.sim.body_buffer > 0.0 {
            let bare = SimSettings {
                body_buffer: 0.0,
                ..self.sim
            };
            if let Ok(it) =
                (ExpertContext { sim: &bare, ..ctx }).label(item, input.x, input.goal)?
            {
                answer = Ok(it);
            }
        }
        match answer {
            Ok(it) => self.items.push(it),
            Err((item, reason)) => {
                let x = input.x;
                let near = input.observed.last().map_or(f64::NAN, |h| {
                    super::mpc::body_distance([x[0], x[1], x[2]], h)
                });
                self.failures.push((
                    item,
                    format!(
                        "{reason} (step {}: velocity ({:.2}, {:.2}, {:.2}) m/s, pitch {:.2}, roll {:.2} rad, {near:.2} m from the body last seen)",
                        self.step, x[3], x[4], x[5], x[6], x[7]
                    ),
                ))
            }
        }
        Ok(())
    }
}

impl Planner for Dagger<'_> {
    fn reset(&mut self) {
        self.episode = self.next_episode;
        self.next_episode += 1;
        self.step = 0;
        self.labels = 0;
        self.policy.reset();
    }

    fn name(&self) -> String {
        format!("{} (labelled by the scenario MPC)", self.policy.name())
    }

    fn plan(&mut self, input: &PlanInput, model: &MavModel, s: &SimSettings) -> Result<Plan> {
        if self.step.is_multiple_of(self.every) && self.labels < self.per_episode {
            self.label(input, model)?;
        }
        self.step += 1;
        self.policy.plan(input, model, s)
    }
}
