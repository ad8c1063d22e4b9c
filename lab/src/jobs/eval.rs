//! The tracking evaluation (the paper's Table I) of the baselines and the model on a folder
//! of motion files or a split's validation clips: [`EvalJob::run`], behind `humanflow eval`.

use std::path::{Path, PathBuf};

use humanflow::motion::follow::Follow;
use humanflow::motion::window::Frame;

use crate::baselines::Smoothed;
use crate::eval::{
    baseline_methods, choose_smoothing, evaluate_in_scenes, markdown, EvalClip, EvalSettings,
    LeftOut, Method, SmoothedMethod, WindowScene,
};
use crate::inputs::{self, bad, load_eval_clips, load_weights, weights_mean_pose};
use crate::protocol::Protocol;
use crate::provenance;
use crate::report::Report;
use crate::split::Split;
use crate::Result;

/// What to evaluate and how; the fields are `eval`'s flags.
#[derive(Debug, Clone)]
pub struct EvalJob {
    /// A motion file or a folder of them, or the folder a split's names are relative to.
    pub data: PathBuf,
    /// `occ-l`, `occ-10` or `forecast`.
    pub protocol: String,
    /// Noise level k (k° on rotations, k cm on the root).
    pub noise: f64,
    /// Observed frames of the forecast protocol.
    pub observed: usize,
    /// A split file: its validation clips, not everything under `data`.
    pub split: Option<PathBuf>,
    /// Frame rate of joint arrays that store none.
    pub fps: f64,
    /// Engine weights: the model's rows.
    pub weights: Option<PathBuf>,
    /// Samples per window for the model.
    pub samples: usize,
    /// Seed of masks and noise.
    pub seed: u64,
    /// Frames between window starts.
    pub stride: usize,
    /// Scenes built around the motion (else every grid unknown).
    pub scenes: bool,
    /// Room scans to place around the motion.
    pub rooms: Vec<PathBuf>,
    /// Only windows whose scene comes this close (m) to the motion.
    pub near_obstacles: Option<f64>,
    /// Also the model without the scene.
    pub scene_ablation: bool,
    /// The smoothed baseline's width in frames (else chosen on the split's training clips).
    pub smooth_sigma: Option<f64>,
    /// Every clip on a random body of other proportions, from this seed.
    pub bodies: Option<u64>,
    /// Followings of the model's rows (one row each; empty: the weights file's own).
    pub follow_prior: Vec<f64>,
    /// Width of the following's smoothing (else the file's own).
    pub follow_sigma: Option<f64>,
    /// Also the model without following.
    pub follow_ablation: bool,
}

/// An evaluation's tables and record.
#[derive(Debug, Clone)]
pub struct EvalRun {
    /// The table, Markdown.
    pub markdown: String,
    /// How many clips were found and loaded, and every clip or window left out with why.
    pub summary: String,
    /// What produced it and every row (the JSON written).
    pub json: serde_json::Value,
    /// The file stem: every parameter that tells runs apart.
    pub stem: String,
}

impl EvalRun {
    /// Write `STEM.json` and `STEM.md` under `out`; returns their paths.
    pub fn write(&self, out: &Path) -> Result<[PathBuf; 2]> {
        std::fs::create_dir_all(out).map_err(|e| bad(format!("{}: {e}", out.display())))?;
        let json = out.join(format!("{}.json", self.stem));
        let md = out.join(format!("{}.md", self.stem));
        let text = serde_json::to_string_pretty(&self.json).map_err(|e| bad(e.to_string()))?;
        for (path, text) in [(&json, &text), (&md, &self.markdown)] {
            std::fs::write(path, text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        }
        Ok([json, md])
    }
}

/// Every clip on a random body of other proportions: clip `i` draws from `seed` and its
/// index, so a clip keeps its body whatever else is evaluated.
fn other_bodies(clips: Vec<EvalClip>, seed: Option<u64>) -> Result<Vec<EvalClip>> {
    use crate::body::{Body, BodyRanges};
    let Some(seed) = seed else {
        return Ok(clips);
    };
    clips
        .into_iter()
        .enumerate()
        .map(|(i, c)| match c {
            EvalClip::Skeletal(clip) => {
                let mut rng = humanflow::rng::Rng::salted(
                    seed ^ (i as u64 + 1).wrapping_mul(0xB0D1_E5B0_D1E5),
                    crate::synth::SALT,
                );
                let body = Body::draw(&BodyRanges::OTHER_PROPORTIONS, &mut rng);
                Ok(EvalClip::Skeletal(body.apply(&clip)?))
            }
            other => Err(bad(format!(
                "--bodies: {} is a joint array; other bodies are made through forward kinematics, so they need BVH clips",
                other.file()
            ))),
        })
        .collect()
}

/// The smoothed baseline's width (frames) that `eval` chose on the shipped split's training
/// clips (`weights/splits/bandai.json`, every fifth, with its synthetic scenes and seed 0), by
/// protocol and noise level, for folders that come without training clips. Measured on
/// 2026-12-22 with `tools/train/eval_generalization.sh` (its `smoothing_sigma_frames`).
const SHIPPED_SMOOTHING: &[(&str, f64, f64)] = &[
    ("occ-10", 0.0, 0.0),
    ("occ-l", 0.0, 0.0),
    ("occ-10", 3.0, 1.0),
    ("occ-l", 3.0, 1.5),
    ("forecast", 3.0, 2.0),
];

/// [`SHIPPED_SMOOTHING`]'s width for `protocol` at the measured noise level nearest `noise`,
/// and that level.
fn shipped_smoothing(protocol: &str, noise: f64) -> (f64, f64) {
    SHIPPED_SMOOTHING
        .iter()
        .filter(|(p, _, _)| *p == protocol)
        .min_by(|a, b| (a.1 - noise).abs().total_cmp(&(b.1 - noise).abs()))
        .map(|&(_, at, sigma)| (sigma, at))
        .unwrap_or((1.5, 3.0))
}

/// The clips, those left out, the split with its mean pose, and the number of files found.
type Clips = (Vec<EvalClip>, Vec<LeftOut>, Option<(Split, Frame)>, usize);

/// The model's rows: one per following asked for (and without following for the ablation),
/// with what the followings were and where they came from.
struct ModelRows {
    methods: Vec<Box<dyn Method>>,
    follows: Vec<Follow>,
    from: &'static str,
    adapter: String,
}

impl EvalJob {
    /// The clips, and those left out, with the split and the number of files found.
    fn clips(&self, report: &dyn Report) -> Result<Clips> {
        match &self.split {
            Some(f) => {
                let (split, mean) = Split::load(f)?;
                let (clips, left) = load_eval_clips(&self.data, &split.val, self.fps, report);
                let n = split.val.len();
                Ok((
                    other_bodies(clips, self.bodies)?,
                    left,
                    Some((split, mean)),
                    n,
                ))
            }
            None => {
                let (clips, left, n) = inputs::load_motion_clips(&self.data, self.fps, report)?;
                Ok((other_bodies(clips, self.bodies)?, left, None, n))
            }
        }
    }

    /// The smoothed baseline's width: the flag's, else chosen on the split's training clips,
    /// else the shipped split's.
    fn smoothing(
        &self,
        split: Option<&Split>,
        settings: &EvalSettings,
        mean: &Frame,
        report: &dyn Report,
    ) -> Result<Option<f64>> {
        match (self.smooth_sigma, split) {
            (Some(s), _) if s >= 0.0 && s.is_finite() => Ok(Some(s)),
            (Some(s), _) => Err(bad(format!("--smooth-sigma {s} must be ≥ 0"))),
            (None, None) => {
                let (sigma, at) = shipped_smoothing(&self.protocol, self.noise);
                report.say(&format!(
                    "note: no --split to choose the smoothing width on: σ = {sigma} frames, the width chosen on the shipped split's training clips ({}, noise {at}; give --smooth-sigma for another)",
                    self.protocol
                ));
                Ok(Some(sigma))
            }
            (None, Some(split)) => {
                let names: Vec<String> = split.train.iter().step_by(5).cloned().collect();
                let (train, _) = load_eval_clips(&self.data, &names, self.fps, report);
                let train = other_bodies(train, self.bodies.map(|b| b ^ 0x0074_7261_696e))?;
                if train.is_empty() {
                    return Err(bad(format!(
                        "{}: none of the split's training clips loads from {}, so the smoothing width cannot be chosen on them; give --smooth-sigma",
                        self.split.as_ref().map_or(String::new(), |f| f.display().to_string()),
                        self.data.display()
                    )));
                }
                let tune = EvalSettings {
                    near_obstacles: None,
                    seed: self.seed ^ 0x7471_6e65,
                    ..*settings
                };
                let (best, scored) =
                    choose_smoothing(&train, &tune, mean, &[0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0])?
                        .ok_or_else(|| bad(format!(
                            "no window of the {} training clips of {} that load (every fifth) to choose the smoothing width on: each is shorter than a 48-frame window; give --smooth-sigma",
                            train.len(),
                            self.split.as_ref().map_or(String::new(), |f| f.display().to_string())
                        )))?;
                report.say(&format!(
                    "smoothing width chosen on {} training clips: σ = {best} frames (GMPJPE-all {})",
                    train.len(),
                    scored
                        .iter()
                        .map(|(s, e)| format!("{s}: {e:.1} mm"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
                Ok(Some(best))
            }
        }
    }

    /// The model's rows from the weights file read once.
    fn model_rows(&self, wf: &humanflow::weights::Weights) -> Result<ModelRows> {
        let mm = inputs::model_method(wf, self.samples, 0)?;
        let own = mm.follow();
        let follows: Vec<Follow> = if self.follow_prior.is_empty() {
            vec![own.with_given(None, self.follow_sigma)]
        } else {
            self.follow_prior
                .iter()
                .map(|&prior| own.with_given(Some(prior), self.follow_sigma))
                .collect()
        };
        for f in &follows {
            f.check()
                .map_err(|e| bad(format!("--follow-prior / --follow-sigma: {e}")))?;
        }
        let cfg = wf
            .config()
            .motion
            .as_ref()
            .ok_or_else(|| bad("--weights: the file has no motion model"))?;
        let from = provenance::follow_source(
            !self.follow_prior.is_empty() || self.follow_sigma.is_some(),
            cfg,
        );
        let adapter = mm.gpu().adapter_name().to_string();
        let mut rows = follows.clone();
        if self.follow_ablation && !rows.iter().any(|f| f.is_off()) {
            rows.push(Follow::OFF);
        }
        let mut methods: Vec<Box<dyn Method>> = Vec::new();
        if rows.len() == 1 {
            methods.push(Box::new(mm.with_follow(rows[0])?));
        } else {
            for row in crate::follow_sweep::follow_rows(mm, &rows) {
                methods.push(Box::new(row));
            }
        }
        if self.scene_ablation {
            methods.push(Box::new(
                inputs::model_method(wf, self.samples, 0)?
                    .with_follow(follows[0])?
                    .without_scene(),
            ));
        }
        Ok(ModelRows {
            methods,
            follows,
            from,
            adapter,
        })
    }

    /// Evaluate: the table, its summary and its record.
    pub fn run(&self, report: &dyn Report) -> Result<EvalRun> {
        let protocol = Protocol::checked(&self.protocol, self.observed, self.noise, self.samples)?;
        let (noise, seed, stride, samples) = (self.noise, self.seed, self.stride, self.samples);
        if stride == 0 {
            return Err(bad("--stride must be ≥ 1"));
        }
        if self.near_obstacles.is_some() && !self.scenes {
            return Err(bad("--near-obstacles needs --scenes synthetic"));
        }
        let (clips, mut left, split, found) = self.clips(report)?;
        // The weights file, read once for the mean pose and every model row.
        let wf = self
            .weights
            .as_deref()
            .map(|w| load_weights(w, report))
            .transpose()?;
        // The mean pose of the observations: the weights' (SPEC §1), else the split's, else
        // the default weights' (as `track` uses).
        let mean: Frame = match (self.weights.as_deref().zip(wf.as_ref()), &split) {
            (Some((w, wf)), _) => weights_mean_pose(wf, w)?,
            (None, Some((_, mean))) => *mean,
            (None, None) => {
                let default = Path::new(humanflow::api::DEFAULT_WEIGHTS_FILE);
                if !default.is_file() {
                    return Err(bad(format!(
                        "the observations need a mean pose (SPEC §1): give --weights (it holds one) or --split ({} is not here to take it from)",
                        default.display()
                    )));
                }
                report.say(&format!(
                    "note: neither --weights nor --split: the observations are filled with the mean pose of {} (SPEC §1)",
                    default.display()
                ));
                weights_mean_pose(&load_weights(default, report)?, default)?
            }
        };
        let settings = EvalSettings {
            protocol,
            noise,
            seed,
            stride,
            near_obstacles: self.near_obstacles,
        };
        let sigma = self.smoothing(split.as_ref().map(|s| &s.0), &settings, &mean, report)?;
        let mut methods = baseline_methods(mean);
        if let Some(sigma) = sigma {
            methods.push(Box::new(SmoothedMethod {
                baseline: Smoothed { sigma },
                mean_pose: mean,
            }));
        }
        let model = wf.as_ref().map(|wf| self.model_rows(wf)).transpose()?;
        let (follows, follow_from, adapter) = match model {
            Some(m) => {
                methods.extend(m.methods);
                (m.follows, Some(m.from), Some(m.adapter))
            }
            None => (Vec::new(), None, None),
        };
        let rooms = inputs::load_rooms(&self.rooms, report)?;
        let scene_settings = crate::synth::SceneSettings::default();
        let scene_source = |ci: usize, start: usize, gt: &[Frame]| {
            self.scenes.then(|| {
                let scene = crate::synth::scene_around(
                    gt,
                    &rooms,
                    &scene_settings,
                    seed ^ (ci as u64) << 32 ^ (start as u64) << 8 ^ 0xE7A1,
                );
                let points = if scene.kind.starts_with("room") {
                    scene.points.clone()
                } else {
                    scene.visible_points(1.0)
                };
                WindowScene {
                    sensor: scene.sensor,
                    clearance: scene.clearance(gt),
                    points,
                }
            })
        };
        let stage = report.stage("evaluating clips", clips.len() as u64);
        let (results, skipped) = evaluate_in_scenes(
            &clips,
            &settings,
            &mean,
            &mut methods,
            &scene_source,
            |_| stage.inc(1),
        )?;
        drop(stage);
        let unloadable = left.len();
        left.extend(skipped);
        let windows = results.first().map_or(0, |r| r.windows);
        let what = if split.is_some() {
            "validation clips"
        } else {
            "clips"
        };
        let bodies_note = self
            .bodies
            .map_or(String::new(), |b| format!(" · other bodies (seed {b})"));
        let title = format!(
            "{} · noise {noise} · {} {what}{bodies_note}, {windows} windows · seed {seed}",
            protocol.name(),
            clips.len()
        );
        if windows == 0 {
            for l in &left {
                report.say(&format!("  left out: {}: {}", l.clip, l.reason));
            }
            return Err(bad(format!(
                "no window was evaluated ({} clips loaded, {} left out; see above)",
                clips.len(),
                left.len()
            )));
        }
        let md = markdown(&title, &results);
        let mut summary = format!(
            "{found} {what} {}: {} loaded, {unloadable} could not be loaded; {} clips or windows left out:",
            if split.is_some() { "in the split" } else { "found" },
            clips.len(),
            left.len() - unloadable
        );
        for l in &left {
            summary += &format!("\n  {}: {}", l.clip, l.reason);
        }
        let weights_tag = self
            .weights
            .as_deref()
            .and_then(provenance::sha256_file)
            .map_or("baselines".to_string(), |h| format!("w{}", &h[..8]));
        let scene_tag = match (self.scenes, self.near_obstacles) {
            (false, _) => String::new(),
            (true, None) => "-scenes".into(),
            (true, Some(d)) => format!("-near{d}"),
        };
        // The data (path and split) in the name too, so that runs on other data never
        // overwrite.
        let data_tag = provenance::sha256_bytes(
            format!(
                "{}|{}",
                self.data.display(),
                self.split
                    .as_ref()
                    .map_or(String::new(), |f| f.display().to_string())
            )
            .as_bytes(),
        )[..8]
            .to_string();
        let mut bodies_tag = self.bodies.map_or(String::new(), |b| format!("-bodies{b}"));
        if follow_from == Some(provenance::FOLLOW_OF_FLAGS) {
            let priors: Vec<String> = follows.iter().map(|f| f.prior.to_string()).collect();
            bodies_tag += &format!("-follow{}x{}", priors.join("+"), follows[0].sigma);
        }
        if self.follow_ablation {
            bodies_tag += "-followablation";
        }
        let stem = format!(
            "eval-{}-noise{noise}-seed{seed}-stride{stride}-s{samples}{scene_tag}{bodies_tag}-{weights_tag}-d{data_tag}",
            protocol.tag()
        );
        let split_file = self.split.as_deref();
        let json = serde_json::json!({
            "title": title,
            "command": provenance::command(),
            "protocol": protocol.name(),
            "noise": noise,
            "seed": seed,
            "stride": stride,
            "samples": samples,
            "data": self.data.display().to_string(),
            "split": split_file.map(|f| serde_json::json!({"path": f.display().to_string(), "sha256": provenance::sha256_file(f)})),
            "scenes": if self.scenes { "synthetic" } else { "none" },
            "rooms": self.rooms.iter().map(|r| r.display().to_string()).collect::<Vec<_>>(),
            "near_obstacles": self.near_obstacles,
            "smoothing_sigma_frames": sigma,
            "smoothing_sigma_from": match (self.smooth_sigma, split_file) {
                (Some(_), _) => "--smooth-sigma",
                (None, Some(_)) => "chosen on the split's training clips",
                (None, None) => "the width chosen on the shipped split (no --split)",
            },
            "fps_of_joint_arrays_without_a_rate": self.fps,
            "follow": follows,
            "follow_from": follow_from,
            "follow_ablation": self.follow_ablation,
            "bodies": self.bodies.map(|seed| serde_json::json!({
                "seed": seed,
                "ranges": crate::body::BodyRanges::OTHER_PROPORTIONS,
            })),
            "weights": self.weights.as_deref().map(provenance::weights),
            "mean_pose_from": match (&self.weights, split_file) {
                (Some(w), _) => w.display().to_string(),
                (None, Some(f)) => f.display().to_string(),
                (None, None) => humanflow::api::DEFAULT_WEIGHTS_FILE.to_string(),
            },
            "engine": {"version": env!("CARGO_PKG_VERSION"), "adapter": adapter},
            "results": results,
            "left_out": left,
        });
        Ok(EvalRun {
            markdown: md,
            summary,
            json,
            stem,
        })
    }
}
