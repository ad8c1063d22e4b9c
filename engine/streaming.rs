//! A streaming tracker for robots: one observed frame (joints and their visibility) in, the
//! current estimate and the forecast out, every frame, from one planned call.
//!
//! The window the model sees ends at the newest frame: the last `history` frames are observed
//! (fewer while the stream starts), the remaining `48 − history` frames of the window are the
//! forecast. Each push builds the window's observation exactly as offline tracking does
//! (canonical frame, mean-pose fill, zero-order hold, mask; SPEC §1), casts the scene (if any)
//! into the window's grid, and runs the [`TrackForecastPlan`] planned at construction: no
//! allocation of GPU memory and no new pipeline after the first frame.

use std::collections::VecDeque;

use crate::gpu::Gpu;
use crate::models::motion::MotionModel;
use crate::motion::follow::Follow;
use crate::motion::skeleton::J;
use crate::motion::window::{build_observation, Frame, WINDOW};
use crate::sampling::ddpm::TrackForecastPlan;
use crate::scene::occupancy::human_centric_grid;
use crate::tracking::{mean_and_spread, SceneScan};
use crate::{Error, Result};

/// How a [`Tracker`] runs.
#[derive(Debug, Clone, Copy)]
pub struct TrackerSettings {
    /// Observed frames in the window, ending at the newest (1..=47); the window's other
    /// `48 − history` frames are the forecast.
    pub history: usize,
    /// Samples per frame.
    pub samples: usize,
    /// Seed of frame 0's sampler (frame k uses seed + k).
    pub seed: u64,
    /// How the output follows the joints it sees ([`Follow`]; None: the weights file's own,
    /// [`crate::weights::config::MotionConfig::follow_default`]).
    pub follow: Option<Follow>,
}

impl Default for TrackerSettings {
    /// 24 frames observed (2.4 s at 10 fps), 24 forecast, 10 samples.
    fn default() -> Self {
        TrackerSettings {
            history: 24,
            samples: 10,
            seed: 0,
            follow: None,
        }
    }
}

/// What one push returns, in the world frame.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// Index of the pushed frame in the stream (0 for the first).
    pub frame: u64,
    /// The mean of the samples at the pushed frame: the tracked pose, every joint (also the
    /// ones not seen in it).
    pub current: Frame,
    /// Per-joint spread of the samples at the pushed frame (RMS distance from the mean), metres.
    pub current_spread: [f64; J],
    /// The mean of the samples for each frame after the pushed one (`48 − observed frames`).
    pub forecast: Vec<Frame>,
    /// Per-joint spread of each forecast frame, metres.
    pub forecast_spread: Vec<[f64; J]>,
    /// Every sample over the whole window, `[S][48]`; frame `observed − 1` is the pushed one.
    pub samples: Vec<Vec<Frame>>,
    /// Frames of the window that were observed (history, or fewer at the stream's start).
    pub observed: usize,
}

/// Streaming tracking + forecasting with one planned call (see the module docs).
pub struct Tracker<'g> {
    gpu: GpuRef<'g>,
    plan: TrackForecastPlan,
    settings: TrackerSettings,
    follow: Follow,
    mean_pose: Frame,
    scene_cfg: crate::weights::config::SceneConfig,
    unknown: Vec<f32>,
    scene: Option<SceneScan>,
    history: VecDeque<(Frame, [bool; J])>,
    pushed: u64,
}

/// The tracker's adapter: borrowed ([`Tracker::new`]) or shared ([`Tracker::shared`]).
enum GpuRef<'g> {
    Borrowed(&'g Gpu),
    Shared(std::sync::Arc<Gpu>),
}

impl GpuRef<'_> {
    fn get(&self) -> &Gpu {
        match self {
            GpuRef::Borrowed(g) => g,
            GpuRef::Shared(g) => g,
        }
    }
}

impl Tracker<'static> {
    /// As [`Tracker::new`] on a shared adapter, so that the tracker borrows nothing and can be
    /// kept in a struct or handed to a thread (`Tracker<'static>` is `Send`).
    pub fn shared(
        gpu: std::sync::Arc<Gpu>,
        model: &MotionModel,
        settings: TrackerSettings,
    ) -> Result<Self> {
        Self::with_gpu(GpuRef::Shared(gpu), model, settings)
    }
}

impl<'g> Tracker<'g> {
    /// Plan for `model` on `gpu` (the device the model was loaded on), and warm the plan up
    /// ([`TrackForecastPlan::warm_up`]) so the first frame is as fast as the rest.
    pub fn new(gpu: &'g Gpu, model: &MotionModel, settings: TrackerSettings) -> Result<Self> {
        Self::with_gpu(GpuRef::Borrowed(gpu), model, settings)
    }

    fn with_gpu(gpu: GpuRef<'g>, model: &MotionModel, settings: TrackerSettings) -> Result<Self> {
        let follow = settings
            .follow
            .unwrap_or_else(|| model.config().follow_default());
        follow.check().map_err(|problem| Error::Input {
            call: "Tracker::new".into(),
            problem,
        })?;
        if settings.history == 0 || settings.history >= WINDOW {
            return Err(Error::Input {
                call: "Tracker".into(),
                problem: format!(
                    "history of {} frames: must be 1..={} (the window holds {WINDOW}, at least one is forecast)",
                    settings.history,
                    WINDOW - 1
                ),
            });
        }
        let plan = TrackForecastPlan::new(gpu.get(), model, settings.samples)?;
        plan.warm_up(gpu.get())?;
        let c = model.config();
        Ok(Tracker {
            gpu,
            plan,
            settings,
            follow,
            mean_pose: model.mean_frame(),
            unknown: vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()],
            scene_cfg: c.scene_encoder.clone(),
            scene: None,
            history: VecDeque::with_capacity(settings.history),
            pushed: 0,
        })
    }

    /// The scene scan (world frame) that every later window's grid is cast from; `None` leaves
    /// the grid unknown.
    pub fn set_scene(&mut self, scene: Option<SceneScan>) {
        self.scene = scene;
    }

    /// Forget the stream (a new person, or a gap in the data); the plan is kept.
    pub fn reset(&mut self) {
        self.history.clear();
        self.pushed = 0;
    }

    /// The settings.
    pub fn settings(&self) -> &TrackerSettings {
        &self.settings
    }

    /// How it follows the joints it sees: the settings', else the weights file's own.
    pub fn follow(&self) -> Follow {
        self.follow
    }

    /// The planned call (its program, for dispatch counts and timings).
    pub fn plan(&self) -> &TrackForecastPlan {
        &self.plan
    }

    /// Push the next frame: `joints` in the world frame (metres, z up), `visible` per joint
    /// (an invisible joint's value is ignored, and may be NaN). A frame with no joint visible
    /// is held (zero-order hold), once the stream has seen one.
    ///
    /// While no frame of the history sees the pelvis and both hips (or both shoulders) there is
    /// no canonical frame: the push is an [`Error::Input`] naming the frame, and the frame is kept
    /// in the history, so a later push that sees the torso estimates over it too.
    pub fn push(&mut self, joints: &Frame, visible: &[bool; J]) -> Result<Estimate> {
        let frame = self.pushed;
        for j in 0..J {
            if visible[j] && joints[j].iter().any(|c| !c.is_finite()) {
                return Err(Error::Input {
                    call: "Tracker::push".into(),
                    problem: format!("frame {frame}, joint {j}: marked visible but not finite"),
                });
            }
        }
        if self.history.len() == self.settings.history {
            self.history.pop_front();
        }
        self.history.push_back((*joints, *visible));
        self.pushed += 1;
        let observed = self.history.len();
        let mut frames: Vec<Frame> = self.history.iter().map(|(f, _)| *f).collect();
        let mut vis: Vec<[bool; J]> = self.history.iter().map(|(_, v)| *v).collect();
        frames.resize(WINDOW, [[0.0; 3]; J]);
        vis.resize(WINDOW, [false; J]);
        let obs = build_observation(&frames, &vis, observed, &self.mean_pose).map_err(|e| {
            Error::Input {
                call: "Tracker::push".into(),
                problem: format!("frame {frame}: {e}"),
            }
        })?;
        let grid = match &self.scene {
            Some(s) => human_centric_grid(
                &self.scene_cfg,
                &obs.transform,
                &[(s.sensor, s.points.as_slice())],
            )
            .encode(&self.scene_cfg.values),
            None => self.unknown.clone(),
        };
        let mut out = self.plan.run(
            self.gpu.get(),
            &obs.encoder_input(),
            &grid,
            self.settings.seed.wrapping_add(frame),
        )?;
        self.follow.apply(&mut out, self.settings.samples, &obs)?;
        let samples = obs.transform.motions_to_world(&out, self.settings.samples);
        let (current, current_spread) = mean_and_spread(&samples, observed - 1);
        let (forecast, forecast_spread) = (observed..WINDOW)
            .map(|t| mean_and_spread(&samples, t))
            .unzip();
        Ok(Estimate {
            frame,
            current,
            current_spread,
            forecast,
            forecast_spread,
            samples,
            observed,
        })
    }
}
