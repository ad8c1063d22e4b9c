//! The short way in: open a motion model once, then track clips with a builder.
//!
//! ```no_run
//! # fn main() -> humanflow::Result<()> {
//! let hf = humanflow::Model::open_default()?;
//! let clip = humanflow::motion::input::load_joints("walk.npz", 30.0)?;
//! let out = hf.track(&clip.frames).visible(&clip.visible).samples(10).forecast(12).run()?;
//! println!("{} frames, pelvis spread {:.3} m", out.mean.len(), out.spread[0][0]);
//! # Ok(())
//! # }
//! ```
//!
//! [`Model`] owns its adapter ([`Gpu`]), its weights and its plans: a plan
//! ([`TrackForecastPlan`]) is made the first time a sample count is asked for and kept, so a
//! second call of that count costs no planning. `Model` is `Send` and `Sync`: threads share one
//! model (an `Arc<Model>` or a scoped borrow). Each thread that runs at the same time as another
//! takes a plan of its own from the model's pool (made once, then kept), so concurrent calls do
//! not share GPU buffers, and each call's result depends only on its input and seed.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::motion::follow::Follow;
use crate::motion::skeleton::J;
use crate::motion::window::Frame;
use crate::sampling::ddpm::TrackForecastPlan;
use crate::streaming::{Tracker, TrackerSettings};
use crate::tracking::{track, SceneScan, Track, TrackSettings};
use crate::weights::Weights;
use crate::{Error, Gpu, HumanFlow, Result};

/// The default motion model's file, relative to the repository root.
pub const DEFAULT_WEIGHTS_FILE: &str = "weights/humanflow-default.safetensors.gz";

/// The repository this crate was built from (the workspace root above `engine/`), where the
/// shipped weights, splits and examples are.
pub fn source_tree() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Where [`Model::open_default`] looks, in order: `$HUMANFLOW_WEIGHTS`; the default file under
/// the working directory; the default file in the source tree this crate was built from.
pub fn default_weights_candidates() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("HUMANFLOW_WEIGHTS") {
        out.push(PathBuf::from(p));
    }
    out.push(PathBuf::from(DEFAULT_WEIGHTS_FILE));
    out.push(source_tree().join(DEFAULT_WEIGHTS_FILE));
    out
}

/// A shipped file (a path relative to the repository root, such as [`DEFAULT_WEIGHTS_FILE`]):
/// under the working directory where it is there, else in the source tree this crate was built
/// from ([`source_tree`]).
pub fn shipped_file(relative: &str) -> PathBuf {
    if Path::new(relative).is_file() {
        PathBuf::from(relative)
    } else {
        source_tree().join(relative)
    }
}

/// A motion model ready to track: its adapter, its weights and the plans made so far.
pub struct Model {
    gpu: Arc<Gpu>,
    model: HumanFlow,
    path: PathBuf,
    /// Plans not in use, by sample count.
    plans: Mutex<Vec<(usize, TrackForecastPlan)>>,
}

impl Model {
    /// The default motion model (see [`default_weights_candidates`]) on the default adapter
    /// ([`Gpu::new`]: `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`, `WGPU_POWER_PREF`).
    pub fn open_default() -> Result<Self> {
        let tried = default_weights_candidates();
        // $HUMANFLOW_WEIGHTS, when set, is the only choice: a wrong path is an error.
        if std::env::var_os("HUMANFLOW_WEIGHTS").is_some() {
            return Self::open(&tried[0]);
        }
        match tried.iter().find(|p| p.is_file()) {
            Some(p) => Self::open(p),
            None => Err(Error::Input {
                call: "Model::open_default".into(),
                problem: format!(
                    "no default weights file: tried {} (set HUMANFLOW_WEIGHTS or use Model::open)",
                    tried
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
        }
    }

    /// The motion model in the engine file `path` (`.safetensors` or `.safetensors.gz`) on the
    /// default adapter.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        // The file first: a missing or malformed file is refused before an adapter is made.
        let weights = Weights::load(path.as_ref())?;
        Self::with_weights(Arc::new(Gpu::new()?), path.as_ref(), &weights)
    }

    /// The motion model in `path` on `gpu`: a [`Gpu`] of its own, or an `Arc<Gpu>` that other
    /// models and the rest of the program share (one adapter, one set of compiled pipelines).
    pub fn open_on(gpu: impl Into<Arc<Gpu>>, path: impl AsRef<Path>) -> Result<Self> {
        let weights = Weights::load(path.as_ref())?;
        Self::with_weights(gpu.into(), path.as_ref(), &weights)
    }

    fn with_weights(gpu: Arc<Gpu>, path: &Path, weights: &Weights) -> Result<Self> {
        let model = HumanFlow::load(&gpu, weights)?;
        model.motion()?; // a policy-only file is refused here, not at the first call
        Ok(Model {
            gpu,
            model,
            path: path.to_path_buf(),
            plans: Mutex::new(Vec::new()),
        })
    }

    /// How its output follows the joints it sees unless a call says otherwise: the weights
    /// file's own (`motion.follow`), else [`Follow::default`]. Errors on a policy-only file.
    pub fn follow(&self) -> Result<Follow> {
        Ok(self.model.motion()?.config().follow_default())
    }

    /// The weights file it was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The adapter it runs on.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// The adapter as the `Arc` it is kept in, to share with other models or a
    /// [`Tracker::shared`].
    pub fn shared_gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The loaded model, for the per-stage calls ([`HumanFlow::encode`] and the rest).
    pub fn model(&self) -> &HumanFlow {
        &self.model
    }

    /// Track `joints` `[T][22]` (world frame, metres, z up; NaN coordinates are unobserved
    /// joints unless [`TrackCall::visible`] says otherwise). Nothing runs until
    /// [`TrackCall::run`].
    pub fn track<'a>(&'a self, joints: &'a [Frame]) -> TrackCall<'a> {
        TrackCall {
            model: self,
            joints,
            visible: None,
            scene: None,
            samples: 10,
            settings: TrackSettings::default(),
        }
    }

    /// A streaming tracker on this model ([`Tracker`]: one observed frame in, the current
    /// estimate and forecast out); it plans its own call once.
    pub fn tracker(&self, settings: TrackerSettings) -> Result<Tracker<'_>> {
        Tracker::new(&self.gpu, self.model.motion()?, settings)
    }

    /// A plan for `samples` from the pool, or a new one.
    fn take_plan(&self, samples: usize) -> Result<TrackForecastPlan> {
        let mut pool = self.plans.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = pool.iter().position(|(s, _)| *s == samples) {
            return Ok(pool.swap_remove(i).1);
        }
        drop(pool);
        TrackForecastPlan::new(&self.gpu, self.model.motion()?, samples)
    }

    fn give_back(&self, samples: usize, plan: TrackForecastPlan) {
        let mut pool = self.plans.lock().unwrap_or_else(|e| e.into_inner());
        pool.push((samples, plan));
    }
}

/// One tracking call, built by [`Model::track`]; [`TrackCall::run`] runs it.
#[must_use = "a TrackCall does nothing until .run()"]
pub struct TrackCall<'a> {
    model: &'a Model,
    joints: &'a [Frame],
    visible: Option<&'a [[bool; J]]>,
    scene: Option<&'a SceneScan>,
    samples: usize,
    settings: TrackSettings,
}

impl<'a> TrackCall<'a> {
    /// Which joints are observed, `[T][22]` (default: every joint whose coordinates are all
    /// finite).
    pub fn visible(mut self, visible: &'a [[bool; J]]) -> Self {
        self.visible = Some(visible);
        self
    }

    /// Samples per window (default 10). Each count gets its own plan, made once.
    pub fn samples(mut self, samples: usize) -> Self {
        self.samples = samples;
        self
    }

    /// Frames (10 fps) to forecast past the end of the input (0–40, default 0).
    pub fn forecast(mut self, frames: usize) -> Self {
        self.settings.forecast = frames;
        self
    }

    /// Only the first `frames` input frames are seen; the rest is forecast.
    pub fn observed(mut self, frames: usize) -> Self {
        self.settings.observed = Some(frames);
        self
    }

    /// A scan of the scene in the motion's world frame, with its sensor position.
    pub fn scene(mut self, scene: &'a SceneScan) -> Self {
        self.scene = Some(scene);
        self
    }

    /// Seed of the sampler (default 0; window k uses seed + k).
    pub fn seed(mut self, seed: u64) -> Self {
        self.settings.seed = seed;
        self
    }

    /// Frames between window starts (1–48, default 24).
    pub fn stride(mut self, stride: usize) -> Self {
        self.settings.stride = stride;
        self
    }

    /// How the output follows the joints it sees ([`Follow`]; [`Follow::OFF`] for the model's
    /// output as it is; by default the weights file's own).
    pub fn follow(mut self, follow: Follow) -> Self {
        self.settings.follow = Some(follow);
        self
    }

    /// Run it: the samples, their mean and spread in the world frame, at 10 fps.
    pub fn run(self) -> Result<Track> {
        let input = |problem: String| Error::Input {
            call: "Model::track".into(),
            problem,
        };
        if self.samples == 0 {
            return Err(input("samples: 0; draw at least 1".into()));
        }
        if self.joints.is_empty() {
            return Err(input("joints: 0 frames".into()));
        }
        let found: Vec<[bool; J]>;
        let visible = match self.visible {
            Some(v) => v,
            None => {
                found = self
                    .joints
                    .iter()
                    .map(|f| std::array::from_fn(|j| f[j].iter().all(|c| c.is_finite())))
                    .collect();
                &found
            }
        };
        let motion = self.model.model.motion()?;
        let plan = self.model.take_plan(self.samples)?;
        let out = track(
            &self.model.gpu,
            motion,
            &plan,
            self.joints,
            visible,
            self.scene,
            &self.settings,
        );
        self.model.give_back(self.samples, plan);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<Model>();
        check::<Gpu>();
        fn send<T: Send>() {}
        send::<Tracker<'static>>();
    }
}

/// The README's Rust block, run as a doctest so that it stays true.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeExample;
