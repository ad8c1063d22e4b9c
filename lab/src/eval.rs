//! The tracking evaluation of the paper's Table I: walk clips in windows, corrupt them by a
//! protocol and pose noise, let each method fill the window, and average the metrics.

use std::time::Instant;

use super::baselines::{Baseline, Fill, Smoothed};
use super::metrics;
use super::protocol::{GaussianPoseNoise, Protocol};
use humanflow::motion::clip::{MotionError, SkeletalClip};
use humanflow::motion::skeleton::J;
use humanflow::motion::window::{build_observation, Frame, Observation, WINDOW};

pub use crate::follow_sweep::{follow_rows, FollowRow};

/// A clip to evaluate: a skeletal clip (BVH: pose noise can be applied to its rotations), or
/// joint positions from a `.npy` / `.npz` file (noise level 0 only; windows where the file
/// leaves joints unobserved have no ground truth and are left out, with the reason).
#[derive(Debug, Clone)]
pub enum EvalClip {
    /// A BVH clip bound to SMPL-22.
    Skeletal(SkeletalClip),
    /// Joints at 10 fps, metres, z up, with which of them the file observes.
    Joints {
        /// Where it came from.
        file: String,
        /// `[T][J]` (NaN where unobserved).
        frames: Vec<Frame>,
        /// `[T][J]` observed.
        visible: Vec<[bool; J]>,
    },
}

impl From<SkeletalClip> for EvalClip {
    fn from(c: SkeletalClip) -> Self {
        EvalClip::Skeletal(c)
    }
}

impl EvalClip {
    /// From any motion file read by [`humanflow::motion::input::load_motion`].
    pub fn from_input(m: humanflow::motion::input::MotionInput) -> Self {
        match m.clip {
            Some(c) => EvalClip::Skeletal(c),
            None => EvalClip::Joints {
                file: m.file,
                frames: m.frames,
                visible: m.visible,
            },
        }
    }

    /// The file.
    pub fn file(&self) -> &str {
        match self {
            EvalClip::Skeletal(c) => &c.file,
            EvalClip::Joints { file, .. } => file,
        }
    }

    /// Frames at 10 fps.
    pub fn frames(&self) -> usize {
        match self {
            EvalClip::Skeletal(c) => c.frames(),
            EvalClip::Joints { frames, .. } => frames.len(),
        }
    }

    /// Whether every joint of frames `range` is observed (has ground truth).
    pub fn complete(&self, range: std::ops::Range<usize>) -> bool {
        match self {
            EvalClip::Skeletal(_) => true,
            EvalClip::Joints { visible, .. } => visible[range].iter().all(|v| v.iter().all(|&b| b)),
        }
    }

    /// The clean joints, and the joints with pose noise `level` (seeded) where `level` > 0
    /// (a joints array has no rotations: noise > 0 is an error).
    pub fn clean_and_noisy(
        &self,
        level: f64,
        seed: u64,
    ) -> Result<(Vec<Frame>, Vec<Frame>), MotionError> {
        match self {
            EvalClip::Skeletal(clip) => {
                let clean = clip.joints(None)?;
                let mut noise = GaussianPoseNoise {
                    level,
                    seed,
                    units_per_metre: 1.0 / clip.map().units,
                };
                let noisy = if level > 0.0 {
                    clip.joints(Some(&mut noise))?
                } else {
                    clean.clone()
                };
                Ok((clean, noisy))
            }
            EvalClip::Joints { file, frames, .. } => {
                if level > 0.0 {
                    return Err(MotionError::Method {
                        method: "pose noise".into(),
                        message: format!(
                            "{file}: pose noise is applied to joint rotations before forward kinematics (SPEC §6), and a joints array has none: evaluate it at --noise 0, or give BVH clips"
                        ),
                    });
                }
                Ok((frames.clone(), frames.clone()))
            }
        }
    }
}

/// What to evaluate.
#[derive(Debug, Clone, Copy)]
pub struct EvalSettings {
    /// Visibility protocol.
    pub protocol: Protocol,
    /// Noise level k (degrees and centimetres); 0 for none.
    pub noise: f64,
    /// Seed of the masks and the noise.
    pub seed: u64,
    /// Frames between window starts.
    pub stride: usize,
    /// Evaluate only windows whose scene comes closer than this to the motion (metres);
    /// `None` for every window.
    pub near_obstacles: Option<f64>,
}

/// Scenes for the windows of an evaluation: `(clip index, start frame, clean window)` →
/// the window's scene, or `None` for none.
pub type SceneSource<'a> = &'a (dyn Fn(usize, usize, &[Frame]) -> Option<WindowScene> + Sync);

/// A scene around one window, as a sensor saw it (world frame): what a method conditioned on
/// scenes turns into its grid.
#[derive(Debug, Clone)]
pub struct WindowScene {
    /// Sensor position.
    pub sensor: [f64; 3],
    /// The points it saw.
    pub points: Vec<[f64; 3]>,
    /// Distance from the window's joints to the nearest obstacle (infinity without one).
    pub clearance: f64,
}

/// What a method sees of one window.
#[derive(Debug, Clone, Copy)]
pub struct WindowInput<'a> {
    /// Observed (noisy) joints, world frame, `[T][J]` (only visible entries of the first
    /// `t_obs` frames may be read).
    pub observed: &'a [Frame],
    /// Visibility.
    pub visible: &'a [[bool; J]],
    /// Observed frames.
    pub t_obs: usize,
    /// The observation E_B reads, with its canonical transform.
    pub observation: &'a Observation,
    /// The scene, when the evaluation has one.
    pub scene: Option<&'a WindowScene>,
}

/// A method that fills a window: one or more samples `[T][J]` in the world frame.
pub trait Method {
    /// Name as in the table.
    fn name(&self) -> String;
    /// Predict the window from what is observed of it.
    fn predict(&mut self, input: &WindowInput) -> crate::Result<Vec<Vec<Frame>>>;
}

/// A non-learned baseline ([`Baseline`] or [`Smoothed`]) as a [`Method`].
pub struct BaselineMethod<B: Fill = Baseline> {
    /// The baseline.
    pub baseline: B,
    /// Mean configuration for never-observed joints.
    pub mean_pose: Frame,
}

/// The smoothed baseline as a [`Method`].
pub type SmoothedMethod = BaselineMethod<Smoothed>;

impl<B: Fill> Method for BaselineMethod<B> {
    fn name(&self) -> String {
        self.baseline.label()
    }
    fn predict(&mut self, w: &WindowInput) -> crate::Result<Vec<Vec<Frame>>> {
        Ok(vec![self.baseline.fill(
            w.observed,
            w.visible,
            w.t_obs,
            &w.observation.transform,
            &self.mean_pose,
        )])
    }
}

/// Every [`Baseline`] as a [`Method`], in table order, filling never-observed joints from
/// `mean_pose`.
pub fn baseline_methods(mean_pose: Frame) -> Vec<Box<dyn Method>> {
    Baseline::ALL
        .iter()
        .map(|&baseline| {
            Box::new(BaselineMethod {
                baseline,
                mean_pose,
            }) as Box<dyn Method>
        })
        .collect()
}

/// A chosen smoothing width (frames) and every candidate's (width, GMPJPE-all in mm).
pub type Chosen = (f64, Vec<(f64, f64)>);

/// The smoothing width (frames) among `candidates` with the lowest GMPJPE-all on `clips` (the
/// training clips) under `settings`; returns it with every candidate's error (mm), or `None`
/// where no window of `clips` was evaluated (nothing to choose on).
pub fn choose_smoothing(
    clips: &[EvalClip],
    settings: &EvalSettings,
    mean_pose: &Frame,
    candidates: &[f64],
) -> Result<Option<Chosen>, MotionError> {
    let mut methods: Vec<Box<dyn Method>> = candidates
        .iter()
        .map(|&sigma| {
            Box::new(SmoothedMethod {
                baseline: Smoothed { sigma },
                mean_pose: *mean_pose,
            }) as Box<dyn Method>
        })
        .collect();
    let (results, _) = evaluate(clips, settings, mean_pose, &mut methods, |_| {})?;
    if results.iter().all(|r| r.gmpjpe_all.is_none()) {
        return Ok(None);
    }
    let scored: Vec<(f64, f64)> = candidates
        .iter()
        .zip(&results)
        .map(|(&s, r)| (s, r.gmpjpe_all.unwrap_or(f64::INFINITY)))
        .collect();
    let best = scored
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0.0, |b| b.0);
    Ok(Some((best, scored)))
}

/// Averages of one method over the evaluated windows (None where a metric had no data).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MethodResult {
    /// Method name.
    pub method: String,
    /// Windows evaluated.
    pub windows: usize,
    /// GMPJPE over visible joints (mm).
    pub gmpjpe_visible: Option<f64>,
    /// GMPJPE over occluded joints (mm).
    pub gmpjpe_occluded: Option<f64>,
    /// GMPJPE over all joints (mm).
    pub gmpjpe_all: Option<f64>,
    /// Acceleration error (m/s²).
    pub accel: Option<f64>,
    /// Foot skating fraction.
    pub skating: Option<f64>,
    /// Toe penetration (mm).
    pub dist: Option<f64>,
    /// ADE over the forecast frames of the mean of the samples (mm).
    pub ade: Option<f64>,
    /// FDE of the mean of the samples (mm).
    pub fde: Option<f64>,
    /// ADE over the forecast frames, best of the samples (minADE, mm).
    pub min_ade: Option<f64>,
    /// FDE, best of the samples (minFDE, mm).
    pub min_fde: Option<f64>,
    /// Mean wall-clock per window (ms).
    pub runtime_ms: f64,
}

#[derive(Default)]
struct Acc {
    sums: [f64; 10],
    counts: [usize; 10],
    windows: usize,
    seconds: f64,
}

impl Acc {
    fn add(&mut self, i: usize, v: Option<f64>) {
        if let Some(v) = v {
            self.sums[i] += v;
            self.counts[i] += 1;
        }
    }
    fn mean(&self, i: usize) -> Option<f64> {
        (self.counts[i] > 0).then(|| self.sums[i] / self.counts[i] as f64)
    }
}

/// Why a clip was left out of an evaluation.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LeftOut {
    /// The clip.
    pub clip: String,
    /// Why.
    pub reason: String,
}

/// Evaluate `methods` on every window of `clips`; observations are filled with `mean_pose`;
/// `progress` is called after each clip.
pub fn evaluate(
    clips: &[EvalClip],
    settings: &EvalSettings,
    mean_pose: &Frame,
    methods: &mut [Box<dyn Method>],
    progress: impl FnMut(usize),
) -> Result<(Vec<MethodResult>, Vec<LeftOut>), MotionError> {
    evaluate_in_scenes(
        clips,
        settings,
        mean_pose,
        methods,
        &|_, _, _| None,
        progress,
    )
}

/// [`evaluate`] with a scene for every window (methods see it in [`WindowInput::scene`]).
/// With `settings.near_obstacles`, windows whose scene stays farther away are left out, and
/// counted in one [`LeftOut`] entry.
pub fn evaluate_in_scenes(
    clips: &[EvalClip],
    settings: &EvalSettings,
    mean_pose: &Frame,
    methods: &mut [Box<dyn Method>],
    scenes: SceneSource,
    mut progress: impl FnMut(usize),
) -> Result<(Vec<MethodResult>, Vec<LeftOut>), MotionError> {
    let mut far = 0usize;
    let mut accs: Vec<Acc> = methods.iter().map(|_| Acc::default()).collect();
    let mut left_out = Vec::new();
    for (ci, clip) in clips.iter().enumerate() {
        let frames = clip.frames();
        if frames < WINDOW {
            left_out.push(LeftOut {
                clip: clip.file().to_string(),
                reason: format!("{frames} frames at 10 fps, shorter than a {WINDOW}-frame window"),
            });
            progress(ci);
            continue;
        }
        let (clean, noisy) = clip.clean_and_noisy(
            settings.noise,
            settings.seed ^ (ci as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        )?;
        let mut start = 0;
        let mut incomplete = 0usize;
        while start + WINDOW <= frames {
            if !clip.complete(start..start + WINDOW) {
                incomplete += 1;
                start += settings.stride;
                continue;
            }
            let gt = &clean[start..start + WINDOW];
            let observed = &noisy[start..start + WINDOW];
            let wseed = settings.seed ^ ((ci as u64) << 32) ^ start as u64;
            let (visible, t_obs) = settings.protocol.visibility(WINDOW, wseed);
            let observation = match build_observation(observed, &visible, t_obs, mean_pose) {
                Ok(o) => o,
                Err(e) => {
                    left_out.push(LeftOut {
                        clip: format!("{} @ frame {start}", clip.file()),
                        reason: e.to_string(),
                    });
                    start += settings.stride;
                    continue;
                }
            };
            let scene = scenes(ci, start, gt);
            if let Some(limit) = settings.near_obstacles {
                if scene.as_ref().is_none_or(|s| s.clearance >= limit) {
                    far += 1;
                    start += settings.stride;
                    continue;
                }
            }
            let input = WindowInput {
                observed,
                visible: &visible,
                t_obs,
                observation: &observation,
                scene: scene.as_ref(),
            };
            let ground = metrics::ground_height(gt);
            for (m, acc) in methods.iter_mut().zip(accs.iter_mut()) {
                let t0 = Instant::now();
                let samples = m.predict(&input).map_err(|e| MotionError::Method {
                    method: m.name(),
                    message: e.to_string(),
                })?;
                acc.seconds += t0.elapsed().as_secs_f64();
                acc.windows += 1;
                let pred = mean_of(&samples);
                let seen = |t: usize, j: usize| t < t_obs && visible[t][j];
                acc.add(0, metrics::gmpjpe(&pred, gt, seen));
                acc.add(1, metrics::gmpjpe(&pred, gt, |t, j| !seen(t, j)));
                acc.add(2, metrics::gmpjpe(&pred, gt, |_, _| true));
                acc.add(3, metrics::accel_error(&pred, gt, 10.0));
                acc.add(4, metrics::foot_skating(&pred, ground, 10.0));
                acc.add(5, metrics::penetration(&pred, ground));
                if t_obs < WINDOW {
                    if let Some((ade, fde)) = metrics::ade_fde(&pred, gt, t_obs) {
                        acc.add(6, Some(ade));
                        acc.add(7, Some(fde));
                    }
                    if let Some((ade, fde)) = metrics::best_of(&samples, gt, t_obs) {
                        acc.add(8, Some(ade));
                        acc.add(9, Some(fde));
                    }
                }
            }
            start += settings.stride;
        }
        if incomplete > 0 {
            left_out.push(LeftOut {
                clip: format!("{} ({incomplete} windows)", clip.file()),
                reason: "the file leaves joints unobserved there, so there is no ground truth"
                    .into(),
            });
        }
        progress(ci);
    }
    if far > 0 {
        left_out.push(LeftOut {
            clip: format!("{far} windows"),
            reason: format!(
                "their scene stays {} m or more from the motion (--near-obstacles)",
                settings.near_obstacles.unwrap_or(0.0)
            ),
        });
    }
    let results = methods
        .iter()
        .zip(&accs)
        .map(|(m, a)| MethodResult {
            method: m.name(),
            windows: a.windows,
            gmpjpe_visible: a.mean(0),
            gmpjpe_occluded: a.mean(1),
            gmpjpe_all: a.mean(2),
            accel: a.mean(3),
            skating: a.mean(4),
            dist: a.mean(5),
            ade: a.mean(6),
            fde: a.mean(7),
            min_ade: a.mean(8),
            min_fde: a.mean(9),
            runtime_ms: if a.windows > 0 {
                1e3 * a.seconds / a.windows as f64
            } else {
                0.0
            },
        })
        .collect();
    Ok((results, left_out))
}

fn mean_of(samples: &[Vec<Frame>]) -> Vec<Frame> {
    let n = samples.len() as f64;
    let mut out = samples[0].clone();
    for (t, f) in out.iter_mut().enumerate() {
        for (j, p) in f.iter_mut().enumerate() {
            for c in 0..3 {
                p[c] = samples.iter().map(|s| s[t][j][c]).sum::<f64>() / n;
            }
        }
    }
    out
}

/// Markdown table shaped like the paper's Table I.
pub fn markdown(title: &str, results: &[MethodResult]) -> String {
    let f = |v: Option<f64>, d: usize| v.map_or("–".to_string(), |x| format!("{x:.d$}"));
    let mut s = format!("### {title}\n\nGMPJPE, ADE and FDE in mm, Accel in m/s², Dist in mm; tracking metrics and ADE/FDE on the mean of the samples, minADE/minFDE best of the samples.\n\n| Method | GMPJPE vis | GMPJPE occ | GMPJPE all | Accel | Skating | Dist | ADE | FDE | minADE | minFDE | ms/window |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in results {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} |\n",
            r.method,
            f(r.gmpjpe_visible, 1),
            f(r.gmpjpe_occluded, 1),
            f(r.gmpjpe_all, 1),
            f(r.accel, 2),
            f(r.skating, 3),
            f(r.dist, 2),
            f(r.ade, 1),
            f(r.fde, 1),
            f(r.min_ade, 1),
            f(r.min_fde, 1),
            r.runtime_ms
        );
    }
    s
}

/// The engine's model, tracking each window ([`humanflow::tracking::TrackingMethod`]).
impl Method for humanflow::tracking::TrackingMethod {
    fn name(&self) -> String {
        format!(
            "HumanFlow (engine, {} samples{}{})",
            self.samples(),
            if self.uses_scene() {
                ""
            } else {
                ", scene unknown"
            },
            if self.follow().is_off() {
                ", not following the observation"
            } else {
                ""
            }
        )
    }

    fn predict(&mut self, w: &WindowInput) -> crate::Result<Vec<Vec<Frame>>> {
        let scan = w.scene.map(|s| (s.sensor, s.points.as_slice()));
        Ok(self.forecast(w.observation, scan)?)
    }
}
