//! Tracking and forecasting whole clips: a person's joints of any length (world frame, with a
//! visibility mask) go through HumanFlow in overlapping 48-frame windows, each with its own
//! canonical frame and scene grid, and come back blended into one track in the world frame —
//! every sample, their mean and the per-joint spread.
//!
//! Windows start every `stride` frames and the last one ends at the last frame, so every frame
//! is covered; where windows overlap, each frame is a weighted mean of them with a tent weight
//! (highest mid-window, lowest at its edges). Sample s of a window is blended with sample s of
//! its neighbours.

use crate::gpu::Gpu;
use crate::models::motion::MotionModel;
use crate::motion::follow::Follow;
use crate::motion::skeleton::J;
use crate::motion::window::{build_observation, Frame, WINDOW};
use crate::sampling::ddpm::TrackForecastPlan;
use crate::scene::occupancy::human_centric_grid;
use crate::{Error, Result};

/// A scan of the scene in the motion's world frame: the sensor and the points it saw.
#[derive(Debug, Clone)]
pub struct SceneScan {
    /// Sensor position.
    pub sensor: [f64; 3],
    /// Points, metres.
    pub points: Vec<[f64; 3]>,
}

/// How a clip is tracked.
#[derive(Debug, Clone, Copy)]
pub struct TrackSettings {
    /// Frames between window starts (1 ..= 48).
    pub stride: usize,
    /// Frames after the input to forecast (0 ..= 40).
    pub forecast: usize,
    /// Only the first `observed` input frames are seen (None: all); the rest is forecast.
    pub observed: Option<usize>,
    /// Seed of the sampler (window k uses seed + k).
    pub seed: u64,
    /// How the output follows the joints it sees ([`Follow`]; None: the weights file's own,
    /// [`crate::weights::config::MotionConfig::follow_default`]).
    pub follow: Option<Follow>,
}

impl Default for TrackSettings {
    fn default() -> Self {
        TrackSettings {
            stride: 24,
            forecast: 0,
            observed: None,
            seed: 0,
            follow: None,
        }
    }
}

/// A tracked clip in the world frame.
#[derive(Debug, Clone)]
pub struct Track {
    /// Every sample, `[S][T]`.
    pub samples: Vec<Vec<Frame>>,
    /// The mean of the samples, `[T]`.
    pub mean: Vec<Frame>,
    /// Per-joint spread: the RMS distance of the samples from their mean, metres, `[T][J]`.
    pub spread: Vec<[f64; J]>,
    /// What was observed, `[T][J]` (false for every forecast frame).
    pub observed: Vec<[bool; J]>,
    /// Window starts used.
    pub windows: Vec<usize>,
}

/// Track (and forecast) `joints` `[T][J]` (world frame; entries with `visible` false are
/// ignored, and may be NaN) with a plan made for `model`; `scene` is ray cast into each
/// window's grid (else every grid is unknown).
pub fn track(
    gpu: &Gpu,
    model: &MotionModel,
    plan: &TrackForecastPlan,
    joints: &[Frame],
    visible: &[[bool; J]],
    scene: Option<&SceneScan>,
    settings: &TrackSettings,
) -> Result<Track> {
    let input = |problem: String| Error::Input {
        call: "track".into(),
        problem,
    };
    if joints.len() != visible.len() {
        return Err(input(format!(
            "{} frames of joints but {} of visibility",
            joints.len(),
            visible.len()
        )));
    }
    if joints.is_empty() {
        return Err(input("no frames".into()));
    }
    let follow = settings
        .follow
        .unwrap_or_else(|| model.config().follow_default());
    follow.check().map_err(&input)?;
    if settings.stride == 0 || settings.stride > WINDOW {
        return Err(input(format!(
            "stride {} must be in 1..={WINDOW}",
            settings.stride
        )));
    }
    if settings.forecast > 40 {
        return Err(input(format!(
            "forecast of {} frames: at most 40 beyond the last observed frame",
            settings.forecast
        )));
    }
    let observed_len = settings.observed.unwrap_or(joints.len());
    if observed_len == 0 || observed_len > joints.len() {
        return Err(input(format!(
            "observed {observed_len} frames of a {}-frame input: must be 1..={}",
            joints.len(),
            joints.len()
        )));
    }
    if joints.len() - observed_len + settings.forecast > 40 {
        return Err(input(format!(
            "{} frames to forecast after the last observed one: at most 40",
            joints.len() - observed_len + settings.forecast
        )));
    }
    for (t, (f, v)) in joints.iter().zip(visible).enumerate() {
        for j in 0..J {
            if v[j] && f[j].iter().any(|c| !c.is_finite()) {
                return Err(input(format!(
                    "frame {t}, joint {j}: marked visible but not finite"
                )));
            }
        }
    }
    let total = joints.len() + settings.forecast;
    let padded = total.max(WINDOW);
    // The timeline: input frames, then forecast frames (unobserved placeholders).
    let mut frames: Vec<Frame> = joints.to_vec();
    frames.resize(padded, [[0.0; 3]; J]);
    let vis: Vec<[bool; J]> = (0..padded)
        .map(|t| {
            if t < observed_len {
                visible[t]
            } else {
                [false; J]
            }
        })
        .collect();
    let mut starts: Vec<usize> = (0..=padded - WINDOW).step_by(settings.stride).collect();
    if *starts.last().unwrap() != padded - WINDOW {
        starts.push(padded - WINDOW);
    }
    let c = model.config();
    let mean_pose: Frame = model.mean_frame();
    let unknown = vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()];
    let s_count = plan.samples();
    let mut sum = vec![vec![[[0.0f64; 3]; J]; padded]; s_count];
    let mut weight = vec![0.0f64; padded];
    let mut used = Vec::new();
    let mut failures = Vec::new();
    for (wi, &start) in starts.iter().enumerate() {
        let w_frames = &frames[start..start + WINDOW];
        let w_vis = &vis[start..start + WINDOW];
        let t_obs = observed_len.saturating_sub(start).min(WINDOW);
        let obs = match build_observation(w_frames, w_vis, t_obs, &mean_pose) {
            Ok(o) => o,
            Err(e) => {
                failures.push(format!("window at frame {start}: {e}"));
                continue;
            }
        };
        let grid = match scene {
            Some(s) => human_centric_grid(
                &c.scene_encoder,
                &obs.transform,
                &[(s.sensor, s.points.as_slice())],
            )
            .encode(&c.scene_encoder.values),
            None => unknown.clone(),
        };
        let mut out = plan.run(
            gpu,
            &obs.encoder_input(),
            &grid,
            settings.seed.wrapping_add(wi as u64),
        )?;
        follow.apply(&mut out, s_count, &obs)?;
        used.push(start);
        for k in 0..WINDOW {
            let w = (k.min(WINDOW - 1 - k) + 1) as f64;
            weight[start + k] += w;
            for (s, acc) in sum.iter_mut().enumerate() {
                for (j, p) in acc[start + k].iter_mut().enumerate() {
                    let o = ((s * WINDOW + k) * J + j) * 3;
                    let q = obs.transform.to_world([
                        out[o] as f64,
                        out[o + 1] as f64,
                        out[o + 2] as f64,
                    ]);
                    for a in 0..3 {
                        p[a] += w * q[a];
                    }
                }
            }
        }
    }
    let uncovered: Vec<usize> = (0..total).filter(|&t| weight[t] == 0.0).collect();
    if !uncovered.is_empty() {
        return Err(input(format!(
            "frames {}..={} are covered by no window that could be built ({})",
            uncovered[0],
            uncovered[uncovered.len() - 1],
            failures.join("; ")
        )));
    }
    let samples: Vec<Vec<Frame>> = sum
        .into_iter()
        .map(|s| {
            s.into_iter()
                .take(total)
                .enumerate()
                .map(|(t, f)| f.map(|p| p.map(|v| v / weight[t])))
                .collect()
        })
        .collect();
    let (mean, spread) = (0..total).map(|t| mean_and_spread(&samples, t)).unzip();
    Ok(Track {
        samples,
        mean,
        spread,
        observed: vis.into_iter().take(total).collect(),
        windows: used,
    })
}

/// Frame `t` of `samples` `[S][T]`: their mean, and per joint the RMS distance of the samples
/// from it (metres).
pub fn mean_and_spread(samples: &[Vec<Frame>], t: usize) -> (Frame, [f64; J]) {
    let n = samples.len() as f64;
    let mean: Frame = std::array::from_fn(|j| {
        std::array::from_fn(|a| samples.iter().map(|s| s[t][j][a]).sum::<f64>() / n)
    });
    let spread = std::array::from_fn(|j| {
        let d2: f64 = samples
            .iter()
            .map(|s| {
                (0..3)
                    .map(|a| (s[t][j][a] - mean[j][a]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        (d2 / n).sqrt()
    });
    (mean, spread)
}

/// The model as a tracking-evaluation method (the evaluation crate's `Method`): tracking +
/// forecasting planned once for `samples` samples, each window's scene ray cast into its grid
/// (or the grid unknown), one run per window with the next seed.
pub struct TrackingMethod {
    plan: TrackForecastPlan,
    gpu: Gpu,
    unknown: Vec<f32>,
    scene_cfg: crate::weights::config::SceneConfig,
    use_scene: bool,
    samples: usize,
    seed: u64,
    follow: Follow,
}

impl TrackingMethod {
    /// Plan for `model` on `gpu`; window i runs with seed `first_seed + i + 1`; following the
    /// observation as the weights file says ([`crate::weights::config::MotionConfig::follow_default`]).
    pub fn new(gpu: Gpu, model: &MotionModel, samples: usize, first_seed: u64) -> Result<Self> {
        let c = model.config();
        let plan = TrackForecastPlan::new(&gpu, model, samples)?;
        Ok(TrackingMethod {
            plan,
            unknown: vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()],
            scene_cfg: c.scene_encoder.clone(),
            gpu,
            use_scene: true,
            samples,
            seed: first_seed,
            follow: c.follow_default(),
        })
    }

    /// The same following the observation as `follow` says ([`Follow::OFF`]: the model's
    /// output as it is); errors on a setting out of range.
    pub fn with_follow(mut self, follow: Follow) -> Result<Self> {
        follow.check().map_err(|problem| crate::Error::Input {
            call: "TrackingMethod::with_follow".into(),
            problem,
        })?;
        self.follow = follow;
        Ok(self)
    }

    /// The same with every window's scene withheld (grid unknown): the scene ablation.
    pub fn without_scene(mut self) -> Self {
        self.use_scene = false;
        self
    }

    /// The adapter it runs on.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Samples per window.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Whether each window's scene is used (false after [`TrackingMethod::without_scene`]).
    pub fn uses_scene(&self) -> bool {
        self.use_scene
    }

    /// How the output follows the observation.
    pub fn follow(&self) -> Follow {
        self.follow
    }
}

impl TrackingMethod {
    /// The samples `[S][T][J]` (world frame) of one observation, its grid ray cast from `scan`
    /// (sensor, points; world frame) unless the scene is withheld or absent; the next seed.
    pub fn forecast(
        &mut self,
        obs: &crate::motion::window::Observation,
        scan: Option<([f64; 3], &[[f64; 3]])>,
    ) -> Result<Vec<Vec<Frame>>> {
        let follow = self.follow;
        Ok(self
            .forecast_each(obs, scan, &[follow])?
            .pop()
            .expect("one following, one result"))
    }

    /// As [`Self::forecast`], for each following of `follows` from one run of the model (the
    /// same seed and samples): the follow sweep of `eval --follow-prior A,B,…`.
    pub fn forecast_each(
        &mut self,
        obs: &crate::motion::window::Observation,
        scan: Option<([f64; 3], &[[f64; 3]])>,
        follows: &[Follow],
    ) -> Result<Vec<Vec<Vec<Frame>>>> {
        for f in follows {
            f.check().map_err(|problem| crate::Error::Input {
                call: "TrackingMethod::forecast_each".into(),
                problem,
            })?;
        }
        let grid = match (scan, self.use_scene) {
            (Some(s), true) => human_centric_grid(&self.scene_cfg, &obs.transform, &[s])
                .encode(&self.scene_cfg.values),
            _ => self.unknown.clone(),
        };
        self.seed += 1;
        let raw = self
            .plan
            .run(&self.gpu, &obs.encoder_input(), &grid, self.seed)?;
        follows
            .iter()
            .map(|f| {
                let mut out = raw.clone();
                f.apply(&mut out, self.samples, obs)?;
                Ok(obs.transform.motions_to_world(&out, self.samples))
            })
            .collect()
    }
}
