//! Tracking and forecasting a person from the user's own motion files, optionally in a scanned
//! scene: [`TrackJob::run`], behind `humanflow track`. Each file gives the samples, their mean
//! and spread (`.npz`), what produced them (`.json`) and pictures (PNG strip and GIF).

use std::path::{Path, PathBuf};

use humanflow::motion::input::load_motion;
use humanflow::motion::joints_file::write_npz;
use humanflow::motion::skeleton::{JointMap, J};
use humanflow::motion::window::Frame;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::tracking::{track, SceneScan, TrackSettings};
use humanflow::{Gpu, HumanFlow};

use crate::inputs::{self, bad, load_weights};
use crate::provenance::{self, FOLLOW_OF_FLAGS};
use crate::render::{panel, strip, write_gif, Scene};
use crate::report::Report;
use crate::synth::{RoomScan, ScanPlacement, SceneSettings};
use crate::Result;

/// What to track and how; the fields are `track`'s flags.
#[derive(Debug, Clone)]
pub struct TrackJob {
    /// A motion file, or a folder of them (each tracked in turn).
    pub input: PathBuf,
    /// Scene scan or mesh in the motion's world frame.
    pub scene: Option<PathBuf>,
    /// Sensor position in the scan file's frame.
    pub sensor: [f64; 3],
    /// Rotation of the scan about z (degrees), before `scene_offset`.
    pub scene_yaw: f64,
    /// Translation of the scan into the world frame (m).
    pub scene_offset: [f64; 3],
    /// Place the scan around the motion instead, from this seed.
    pub place_scene: Option<u64>,
    /// Only the first N frames (10 fps) observed.
    pub observed: Option<usize>,
    /// Frames to forecast past the end.
    pub forecast: usize,
    /// Samples per window.
    pub samples: usize,
    /// Engine weights.
    pub weights: PathBuf,
    /// Joint map file of BVH input (else the Bandai Namco map).
    pub map: Option<PathBuf>,
    /// Frame rate of joint arrays that store none.
    pub fps: f64,
    /// Frames between window starts.
    pub stride: usize,
    /// Seed of the sampler.
    pub seed: u64,
    /// The model's prior error on a visible joint (m); else the file's own.
    pub follow_prior: Option<f64>,
    /// Width of the following's smoothing; else the file's own.
    pub follow_sigma: Option<f64>,
    /// Output folder.
    pub output: PathBuf,
}

/// One file tracked.
#[derive(Debug, Clone)]
pub struct Tracked {
    /// The input file.
    pub file: String,
    /// Frames in and out (10 fps).
    pub frames: (usize, usize),
    /// Windows run.
    pub windows: usize,
    /// Seconds the model took.
    pub seconds: f64,
    /// Mean spread of the samples (m).
    pub mean_spread: f64,
    /// Where `place_scene` put the scan.
    pub placed: Option<ScanPlacement>,
    /// The `.npz`, `.json`, `.png` and `.gif` written.
    pub outputs: [PathBuf; 4],
}

impl Tracked {
    /// Its lines for the user: the placement found, the numbers, the files written.
    pub fn lines(&self, samples: usize) -> String {
        let mut out = String::new();
        if let Some(p) = &self.placed {
            out += &format!(
                "scene placed: --scene-yaw {:.3} --scene-offset {:.3},{:.3},{:.3}\n",
                p.yaw.to_degrees(),
                p.offset[0],
                p.offset[1],
                p.offset[2]
            );
        }
        let [npz, json, png, gif] = &self.outputs;
        out += &format!(
            "{}: {} frames in, {} out ({} windows, {samples} samples, {:.1} s); mean spread {:.0} mm\nwrote {}, {}, {} and {}",
            self.file,
            self.frames.0,
            self.frames.1,
            self.windows,
            self.seconds,
            1e3 * self.mean_spread,
            npz.display(),
            json.display(),
            png.display(),
            gif.display()
        );
        out
    }
}

/// What every file of a run shares.
struct Shared<'a> {
    weights_tag: String,
    map: JointMap,
    raw_scene: Option<Vec<[f32; 3]>>,
    gpu: &'a Gpu,
    m: &'a humanflow::models::motion::MotionModel,
    plan: TrackForecastPlan,
}

impl TrackJob {
    /// Track every file, handing each result to `done` as it is written; in a folder a file
    /// that fails is said and the others go on (see [`inputs::for_each_file`]).
    pub fn run(&self, report: &dyn Report, done: &mut dyn FnMut(&Tracked)) -> Result<()> {
        if self.samples == 0 {
            return Err(bad("--samples must be ≥ 1"));
        }
        {
            use humanflow::motion::joints_file::{MAX_FPS, MIN_FPS};
            if !(MIN_FPS..=MAX_FPS).contains(&self.fps) {
                return Err(bad(format!(
                    "--fps {} must be in [{MIN_FPS}, {MAX_FPS}]",
                    self.fps
                )));
            }
        }
        let map = match &self.map {
            Some(p) => {
                let text =
                    std::fs::read_to_string(p).map_err(|e| bad(format!("{}: {e}", p.display())))?;
                JointMap::parse(&p.display().to_string(), &text).map_err(|e| bad(e.to_string()))?
            }
            None => JointMap::bandai(),
        };
        let files = if self.input.is_dir() {
            inputs::motion_files(&self.input)?
        } else {
            vec![self.input.clone()]
        };
        if !self.scene_yaw.is_finite() {
            return Err(bad(format!(
                "--scene-yaw {} must be finite",
                self.scene_yaw
            )));
        }
        let raw_scene = match &self.scene {
            Some(p) => Some(inputs::load_scan_points(p, report)?),
            None => None,
        };
        let gpu = Gpu::new()?;
        let wf = load_weights(&self.weights, report)?;
        let model = HumanFlow::load(&gpu, &wf)?;
        let m = model.motion()?;
        let shared = Shared {
            weights_tag: provenance::sha256_file(&self.weights)
                .map_or("w".to_string(), |h| format!("w{}", &h[..8])),
            map,
            raw_scene,
            gpu: &gpu,
            m,
            plan: TrackForecastPlan::new(&gpu, m, self.samples)?,
        };
        inputs::for_each_file(&files, "tracked", report, |f| {
            let label = inputs::output_label(&self.input, f);
            let t = self.track_file(f, &label, &shared, report)?;
            done(&t);
            Ok(())
        })
    }

    /// Where --scene-yaw and --scene-offset put the scan.
    fn given_placement(&self) -> ScanPlacement {
        ScanPlacement {
            yaw: self.scene_yaw.to_radians(),
            offset: self.scene_offset,
        }
    }

    /// The scan in the motion's world frame, placed as the flags say (or found around the
    /// motion); the placement found, if searched.
    fn place(
        &self,
        input: &Path,
        motion: &humanflow::motion::input::MotionInput,
        raw: &[[f32; 3]],
    ) -> Result<(ScanPlacement, bool)> {
        let given = self.given_placement();
        let (Some(seed), Some(p)) = (self.place_scene, &self.scene) else {
            return Ok((given, false));
        };
        let room = RoomScan::new("scan", raw)
            .ok_or_else(|| bad(format!("{}: fewer than 100 finite points", p.display())))?;
        let finite: Vec<Frame> = motion
            .frames
            .iter()
            .zip(&motion.visible)
            .filter(|(_, v)| v.iter().all(|&b| b))
            .map(|(f, _)| *f)
            .collect();
        if finite.is_empty() {
            return Err(bad(format!(
                "--place-scene: {} has no frame with every joint observed to place the scene around",
                input.display()
            )));
        }
        let found = room
            .place_around(&finite, &SceneSettings::default(), seed)
            .ok_or_else(|| bad(format!("{}: found no placement that keeps the motion in free space (try another --place-scene seed)", p.display())))?;
        Ok((found, true))
    }

    fn track_file(
        &self,
        input: &Path,
        label: &str,
        sh: &Shared,
        report: &dyn Report,
    ) -> Result<Tracked> {
        let motion = load_motion(input, &sh.map, self.fps)?;
        if let Some(rate) = motion.fps_assumed {
            report.say(&format!(
                "note: {} stores no frame rate; read at {rate} fps (give --fps if it is another)",
                input.display()
            ));
        }
        let frames = motion.frames.len();
        if let Some(n) = self.observed {
            if n == 0 || n > frames {
                return Err(bad(format!(
                    "--observed {n}: {} has {frames} frames at 10 fps, so 1–{frames}",
                    input.display()
                )));
            }
        }
        let (placement, searched) = match &sh.raw_scene {
            Some(raw) => self.place(input, &motion, raw)?,
            None => (self.given_placement(), false),
        };
        // load_scan_points has left out (and said) the non-finite points.
        let scene = sh.raw_scene.as_ref().map(|raw| SceneScan {
            sensor: placement.apply(self.sensor),
            points: raw
                .iter()
                .map(|q| placement.apply(q.map(|c| c as f64)))
                .collect(),
        });
        let (follow, follow_from) =
            provenance::follow_setting(self.follow_prior, self.follow_sigma, sh.m.config());
        let settings = TrackSettings {
            stride: self.stride,
            forecast: self.forecast,
            observed: self.observed,
            seed: self.seed,
            follow: Some(follow),
        };
        let t0 = std::time::Instant::now();
        let tr = track(
            sh.gpu,
            sh.m,
            &sh.plan,
            &motion.frames,
            &motion.visible,
            scene.as_ref(),
            &settings,
        )?;
        let seconds = t0.elapsed().as_secs_f64();
        let total = tr.mean.len();
        let out = &self.output;
        std::fs::create_dir_all(out).map_err(|e| bad(format!("{}: {e}", out.display())))?;
        let stem = format!(
            "{label}_obs{}_fc{}_s{}_seed{}{}{}{}_{}",
            self.observed.unwrap_or(frames),
            self.forecast,
            self.samples,
            self.seed,
            if self.stride == TrackSettings::default().stride {
                String::new()
            } else {
                format!("_stride{}", self.stride)
            },
            if follow_from == FOLLOW_OF_FLAGS {
                format!("_follow{}x{}", follow.prior, follow.sigma)
            } else {
                String::new()
            },
            if scene.is_some() { "_scene" } else { "" },
            sh.weights_tag
        );
        // The scene's points near the person's path (at most 20,000, evenly taken): drawn in
        // the picture and kept in the npz (for a recording, `python -m humanflow.recording`).
        let pelvis: Vec<[f64; 2]> = tr
            .mean
            .iter()
            .step_by(5)
            .map(|f| [f[0][0], f[0][1]])
            .collect();
        let near = scene.as_ref().map_or_else(Vec::new, |sc| {
            inputs::points_near(&sc.points, &pelvis, 1.0, 20_000)
        });
        let npz = out.join(format!("{stem}.npz"));
        write_arrays(&npz, &tr, &motion.frames, &near, self.samples)?;
        let record = serde_json::json!({
            "command": provenance::command(),
            "input": motion.file,
            "frames_in": frames,
            "fps_in": motion.fps_assumed.map_or_else(
                || serde_json::json!("stored in the file"),
                |r| serde_json::json!({"assumed": r}),
            ),
            "frames_out": total,
            "observed": self.observed.unwrap_or(frames),
            "forecast": self.forecast,
            "scene": self.scene.as_ref().map(|p| p.display().to_string()),
            "sensor_in_scan": self.sensor,
            "scene_placement": {"yaw_degrees": placement.yaw.to_degrees(), "offset": placement.offset},
            "weights": provenance::weights(&self.weights),
            "samples": self.samples,
            "stride": self.stride,
            "seed": self.seed,
            "follow": follow,
            "follow_from": follow_from,
            "windows": tr.windows,
            "seconds": seconds,
            "engine": provenance::engine(sh.gpu),
            "arrays": {"samples": "[S, T, 22, 3] m, world frame", "mean": "[T, 22, 3]", "spread": "[T, 22] RMS distance of the samples from their mean, m", "mask": "[T, 22] 1 = observed", "observed": "[T, 22, 3] the observation read, NaN where not observed", "scene_points": "[N, 3] the scene's points within 1 m (x, y) of the person's path, at most 20,000", "fps": "10"},
        });
        let json = out.join(format!("{stem}.json"));
        std::fs::write(
            &json,
            serde_json::to_string_pretty(&record).map_err(|e| bad(e.to_string()))?,
        )
        .map_err(|e| bad(format!("{}: {e}", json.display())))?;
        let [png, gif] = self.draw(&motion, &tr, &near, &out.join(&stem))?;
        Ok(Tracked {
            file: motion.file.clone(),
            frames: (frames, total),
            windows: tr.windows.len(),
            seconds,
            mean_spread: tr.spread.iter().flatten().sum::<f64>() / (total * J) as f64,
            placed: searched.then_some(placement),
            outputs: [npz, json, png, gif],
        })
    }

    /// The PNG strip of 8 key frames and the GIF: the input (where every joint is known),
    /// the observation, three samples and the scene's points near the person.
    fn draw(
        &self,
        motion: &humanflow::motion::input::MotionInput,
        tr: &humanflow::tracking::Track,
        near: &[[f64; 3]],
        stem: &Path,
    ) -> Result<[PathBuf; 2]> {
        let frames = motion.frames.len();
        let total = tr.mean.len();
        let truth_known = motion.visible.iter().all(|v| v.iter().all(|&b| b));
        let observed_len = self.observed.unwrap_or(frames);
        let frame_panel = |k: usize| {
            let truth = (truth_known && k < frames).then(|| motion.frames[k]);
            let vis = tr.observed[k];
            let o: Frame = if k < frames {
                motion.frames[k]
            } else {
                tr.mean[k]
            };
            let preds: Vec<Frame> = tr.samples.iter().take(3).map(|s| s[k]).collect();
            let scene = Scene {
                truth: truth.as_ref(),
                observed: (k < observed_len).then_some((&o, &vis)),
                predicted: &preds,
                points: near,
            };
            let label = format!(
                "t={:.1}s{}",
                k as f64 / 10.0,
                if k >= observed_len { "*" } else { "" }
            );
            panel(&scene, [tr.mean[k][0][0], tr.mean[k][0][1]], &label)
        };
        let keys: Vec<usize> = (0..8).map(|i| i * (total - 1) / 7).collect();
        let png = PathBuf::from(format!("{}.png", stem.display()));
        strip(&keys.iter().map(|&k| frame_panel(k)).collect::<Vec<_>>())
            .save(&png)
            .map_err(|e| bad(format!("{}: {e}", png.display())))?;
        let gif = PathBuf::from(format!("{}.gif", stem.display()));
        write_gif(&gif, (0..total).map(frame_panel).collect(), 10)
            .map_err(|e| bad(format!("{}: {e}", gif.display())))?;
        Ok([png, gif])
    }
}

/// The `.npz` of a track: samples, mean, spread, mask, the observation as read (NaN where not
/// observed), the scene's points near the path and the rate.
fn write_arrays(
    npz: &Path,
    tr: &humanflow::tracking::Track,
    input: &[Frame],
    near: &[[f64; 3]],
    samples: usize,
) -> Result<()> {
    let total = tr.mean.len();
    let frames = input.len();
    let flat = |f: &[Frame]| -> Vec<f32> {
        f.iter()
            .flat_map(|x| x.iter().flat_map(|p| p.map(|c| c as f32)))
            .collect()
    };
    let all: Vec<f32> = tr.samples.iter().flat_map(|s| flat(s)).collect();
    let spread: Vec<f32> = tr.spread.iter().flat_map(|r| r.map(|v| v as f32)).collect();
    let mask: Vec<f32> = tr
        .observed
        .iter()
        .flat_map(|r| r.map(|v| if v { 1.0 } else { 0.0 }))
        .collect();
    // The observation as the model read it: NaN where a joint was not observed (hidden,
    // beyond --observed, or forecast).
    let mut observed_in: Vec<f32> = Vec::with_capacity(total * J * 3);
    for k in 0..total {
        for (j, p) in input[k.min(frames - 1)].iter().enumerate() {
            let seen = k < frames && tr.observed[k][j];
            observed_in.extend(p.map(|c| if seen { c as f32 } else { f32::NAN }));
        }
    }
    let points: Vec<f32> = near.iter().flat_map(|q| q.map(|c| c as f32)).collect();
    write_npz(
        npz,
        &[
            ("samples", vec![samples, total, J, 3], &all),
            ("mean", vec![total, J, 3], &flat(&tr.mean)),
            ("spread", vec![total, J], &spread),
            ("mask", vec![total, J], &mask),
            ("observed", vec![total, J, 3], &observed_in),
            ("scene_points", vec![near.len(), 3], &points),
            ("fps", vec![1], &[10.0]),
        ],
    )?;
    Ok(())
}
