//! `humanflow track`: track and forecast a person from the user's own motion file, optionally
//! in a scanned scene, on the shipped default weights unless told otherwise.

use crate::CliResult;

use std::path::PathBuf;

use humanflow::motion::input::load_motion;
use humanflow::motion::joints_file::write_npz;
use humanflow::motion::skeleton::{JointMap, J};
use humanflow::motion::window::Frame;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::tracking::{track, SceneScan, TrackSettings};
use humanflow::Gpu;
use humanflow::HumanFlow;
use humanflow_lab::render::{panel, strip, write_gif, Scene};
use humanflow_lab::synth::{RoomScan, ScanPlacement, SceneSettings};

/// Arguments of `track`.
#[derive(clap::Args)]
pub struct Args {
    /// Motion: .bvh / .bvh.gz (through --map), or .npy / .npz joints [T, 22, 3] in metres,
    /// z up (NaN = unobserved, or a `mask` [T, 22] array in the .npz); or a folder of them
    /// (searched recursively), each tracked in turn.
    input: PathBuf,
    /// Scene scan or mesh (.pcd, .ply, .obj) in the motion's world frame.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Sensor position, `x,y,z` in the scan file's frame (rays are cast from it).
    #[arg(long, default_value = "0,0,0", value_parser = parse_point)]
    sensor: [f64; 3],
    /// Where the scan sits in the motion's world frame: rotation about z (degrees), applied
    /// before --scene-offset.
    #[arg(long, default_value_t = 0.0)]
    scene_yaw: f64,
    /// Translation of the scan into the world frame, `x,y,z` metres.
    #[arg(long, default_value = "0,0,0", value_parser = parse_point)]
    scene_offset: [f64; 3],
    /// Instead of --scene-yaw/--scene-offset, place the scan around the motion so that the
    /// motion stays in free space (for demos with a scan from elsewhere; its floor is found and
    /// moved to z = 0); the value seeds the search, and the placement found is printed.
    #[arg(long)]
    place_scene: Option<u64>,
    /// Only the first N frames (10 fps) are observed; the rest is forecast (and compared with
    /// the input in the picture).
    #[arg(long)]
    observed: Option<usize>,
    /// Frames (10 fps) to forecast past the end of the input (0–40).
    #[arg(long, default_value_t = 0)]
    forecast: usize,
    /// Samples per window.
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Engine weights.
    #[arg(long, default_value = crate::DEFAULT_WEIGHTS)]
    weights: PathBuf,
    /// Joint map of BVH input (default: the Bandai Namco map).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Frame rate of .npy input (and of .npz input that does not store one).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Frames between window starts (1–48).
    #[arg(long, default_value_t = 24)]
    stride: usize,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// How closely the output follows the joints it sees: the model's prior error on a visible
    /// joint in metres, weighed against each joint's observation noise measured in the window
    /// (0: the model's output as it is; `humanflow::motion::follow`). Default: the weights
    /// file's own (`motion.follow` of its config), else 0.02.
    #[arg(long)]
    follow_prior: Option<f64>,
    /// Width (frames) of the smoothing of the residual to the observation when following it.
    /// Default: the weights file's own, else 1.5.
    #[arg(long)]
    follow_sigma: Option<f64>,
    /// Output folder.
    #[arg(short, long, default_value = "out/track")]
    output: PathBuf,
}

fn parse_point(s: &str) -> CliResult<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| format!("{x:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("{s:?}: expected three finite numbers x,y,z").into()),
    }
}

/// Run it.
pub fn run(a: Args) -> CliResult {
    if a.samples == 0 {
        return Err("--samples must be ≥ 1".into());
    }
    {
        use humanflow::motion::joints_file::{MAX_FPS, MIN_FPS};
        if !(MIN_FPS..=MAX_FPS).contains(&a.fps) {
            return Err(format!("--fps {} must be in [{MIN_FPS}, {MAX_FPS}]", a.fps).into());
        }
    }
    let map = match &a.map {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
            JointMap::parse(&p.display().to_string(), &text)?
        }
        None => JointMap::bandai(),
    };
    let files = if a.input.is_dir() {
        humanflow::motion::input::find_motion_files(&a.input)?
    } else {
        vec![a.input.clone()]
    };
    if files.is_empty() {
        return Err(format!(
            "{}: no motion file (.bvh, .bvh.gz, .npy, .npz) in the folder",
            a.input.display()
        )
        .into());
    }
    if !a.scene_yaw.is_finite() {
        return Err(format!("--scene-yaw {} must be finite", a.scene_yaw).into());
    }
    let raw_scene = match &a.scene {
        Some(p) => Some(crate::load_scan_points(p)?),
        None => None,
    };
    let gpu = Gpu::new()?;
    let wf = crate::load_weights(&a.weights)?;
    let model = HumanFlow::load(&gpu, &wf)?;
    let m = model.motion()?;
    let plan = TrackForecastPlan::new(&gpu, m, a.samples)?;
    let weights_tag = crate::provenance::sha256_file(&a.weights)
        .map_or("w".to_string(), |h| format!("w{}", &h[..8]));
    crate::for_each_file(&files, "tracked", |f| {
        let label = crate::output_label(&a.input, f);
        track_file(
            &a,
            Job {
                input: f,
                label: &label,
                weights_tag: &weights_tag,
                map: &map,
                raw_scene: raw_scene.as_deref(),
                gpu: &gpu,
                m,
                plan: &plan,
            },
        )
    })
}

/// One file's tracking, with what every file of a run shares.
struct Job<'a> {
    input: &'a std::path::Path,
    label: &'a str,
    weights_tag: &'a str,
    map: &'a JointMap,
    raw_scene: Option<&'a [[f32; 3]]>,
    gpu: &'a Gpu,
    m: &'a humanflow::models::humanflow::MotionModel,
    plan: &'a TrackForecastPlan,
}

fn track_file(a: &Args, job: Job) -> CliResult {
    let Job {
        input,
        label,
        weights_tag,
        map,
        raw_scene,
        gpu,
        m,
        plan,
    } = job;
    let motion = load_motion(input, map, a.fps)?;
    if let Some(rate) = motion.fps_assumed {
        eprintln!(
            "note: {} stores no frame rate; read at {rate} fps (give --fps if it is another)",
            input.display()
        );
    }
    let frames = motion.frames.len();
    if let Some(n) = a.observed {
        if n == 0 || n > frames {
            return Err(format!(
                "--observed {n}: {} has {frames} frames at 10 fps, so 1–{frames}",
                input.display()
            )
            .into());
        }
    }
    let mut placement = ScanPlacement {
        yaw: a.scene_yaw.to_radians(),
        offset: a.scene_offset,
    };
    let scene = match (&a.scene, raw_scene) {
        (Some(p), Some(raw)) => {
            if let Some(seed) = a.place_scene {
                let room = RoomScan::new("scan", raw)
                    .ok_or_else(|| format!("{}: fewer than 100 finite points", p.display()))?;
                let finite: Vec<Frame> = motion
                    .frames
                    .iter()
                    .zip(&motion.visible)
                    .filter(|(_, v)| v.iter().all(|&b| b))
                    .map(|(f, _)| *f)
                    .collect();
                if finite.is_empty() {
                    return Err(format!(
                        "--place-scene: {} has no frame with every joint observed to place the scene around",
                        input.display()
                    ).into());
                }
                placement = room
                    .place_around(&finite, &SceneSettings::default(), seed)
                    .ok_or_else(|| format!("{}: found no placement that keeps the motion in free space (try another --place-scene seed)", p.display()))?;
                println!(
                    "scene placed: --scene-yaw {:.3} --scene-offset {:.3},{:.3},{:.3}",
                    placement.yaw.to_degrees(),
                    placement.offset[0],
                    placement.offset[1],
                    placement.offset[2]
                );
            }
            Some(SceneScan {
                sensor: placement.apply(a.sensor),
                // load_scan_points has left out (and reported) non-finite points.
                points: raw
                    .iter()
                    .map(|q| placement.apply(q.map(|c| c as f64)))
                    .collect(),
            })
        }
        _ => None,
    };
    let (follow, follow_from) = follow_setting(a.follow_prior, a.follow_sigma, m.config());
    let settings = TrackSettings {
        stride: a.stride,
        forecast: a.forecast,
        observed: a.observed,
        seed: a.seed,
        follow: Some(follow),
    };
    let t0 = std::time::Instant::now();
    let tr = track(
        gpu,
        m,
        plan,
        &motion.frames,
        &motion.visible,
        scene.as_ref(),
        &settings,
    )?;
    let seconds = t0.elapsed().as_secs_f64();
    let total = tr.mean.len();
    std::fs::create_dir_all(&a.output).map_err(|e| format!("{}: {e}", a.output.display()))?;
    let stem = {
        let base = label;
        format!(
            "{base}_obs{}_fc{}_s{}_seed{}{}{}{}_{weights_tag}",
            a.observed.unwrap_or(frames),
            a.forecast,
            a.samples,
            a.seed,
            if a.stride == TrackSettings::default().stride {
                String::new()
            } else {
                format!("_stride{}", a.stride)
            },
            if follow_from == FOLLOW_OF_FLAGS {
                format!("_follow{}x{}", follow.prior, follow.sigma)
            } else {
                String::new()
            },
            if scene.is_some() { "_scene" } else { "" }
        )
    };
    let flat = |f: &[Frame]| -> Vec<f32> {
        f.iter()
            .flat_map(|x| x.iter().flat_map(|p| p.map(|c| c as f32)))
            .collect()
    };
    let samples: Vec<f32> = tr.samples.iter().flat_map(|s| flat(s)).collect();
    let spread: Vec<f32> = tr.spread.iter().flat_map(|r| r.map(|v| v as f32)).collect();
    let mask: Vec<f32> = tr
        .observed
        .iter()
        .flat_map(|r| r.map(|v| if v { 1.0 } else { 0.0 }))
        .collect();
    // The scene's points near the person's path (at most 20,000, evenly taken): drawn in the
    // picture and kept in the npz (for a recording, `python -m humanflow.recording`).
    let pelvis: Vec<[f64; 2]> = tr
        .mean
        .iter()
        .step_by(5)
        .map(|f| [f[0][0], f[0][1]])
        .collect();
    let near = scene.as_ref().map_or_else(Vec::new, |sc| {
        super::points_near(&sc.points, &pelvis, 1.0, 20_000)
    });
    // The observation as the model read it: NaN where a joint was not observed (hidden, beyond
    // --observed, or forecast).
    let mut observed_in: Vec<f32> = Vec::with_capacity(total * J * 3);
    for k in 0..total {
        for j in 0..J {
            let seen = k < frames && tr.observed[k][j];
            let p = motion.frames[k.min(frames - 1)][j];
            observed_in.extend(p.map(|c| if seen { c as f32 } else { f32::NAN }));
        }
    }
    let points: Vec<f32> = near.iter().flat_map(|q| q.map(|c| c as f32)).collect();
    let npz = a.output.join(format!("{stem}.npz"));
    write_npz(
        &npz,
        &[
            ("samples", vec![a.samples, total, J, 3], &samples),
            ("mean", vec![total, J, 3], &flat(&tr.mean)),
            ("spread", vec![total, J], &spread),
            ("mask", vec![total, J], &mask),
            ("observed", vec![total, J, 3], &observed_in),
            ("scene_points", vec![near.len(), 3], &points),
            ("fps", vec![1], &[10.0]),
        ],
    )?;
    let provenance = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>(),
        "input": motion.file,
        "frames_in": frames,
        "fps_in": motion.fps_assumed.map_or_else(
            || serde_json::json!("stored in the file"),
            |r| serde_json::json!({"assumed": r}),
        ),
        "frames_out": total,
        "observed": a.observed.unwrap_or(frames),
        "forecast": a.forecast,
        "scene": a.scene.as_ref().map(|p| p.display().to_string()),
        "sensor_in_scan": a.sensor,
        "scene_placement": {"yaw_degrees": placement.yaw.to_degrees(), "offset": placement.offset},
        "weights": crate::provenance::weights(&a.weights),
        "samples": a.samples,
        "stride": a.stride,
        "seed": a.seed,
        "follow": follow,
        "follow_from": follow_from,
        "windows": tr.windows,
        "seconds": seconds,
        "engine": crate::provenance::engine(gpu),
        "arrays": {"samples": "[S, T, 22, 3] m, world frame", "mean": "[T, 22, 3]", "spread": "[T, 22] RMS distance of the samples from their mean, m", "mask": "[T, 22] 1 = observed", "observed": "[T, 22, 3] the observation read, NaN where not observed", "scene_points": "[N, 3] the scene's points within 1 m (x, y) of the person's path, at most 20,000", "fps": "10"},
    });
    let json = a.output.join(format!("{stem}.json"));
    std::fs::write(&json, serde_json::to_string_pretty(&provenance).unwrap())
        .map_err(|e| format!("{}: {e}", json.display()))?;

    let truth_known = motion.visible.iter().all(|v| v.iter().all(|&b| b));
    let observed_len = a.observed.unwrap_or(frames);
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
            points: &near,
        };
        let label = format!(
            "t={:.1}s{}",
            k as f64 / 10.0,
            if k >= observed_len { "*" } else { "" }
        );
        panel(&scene, [tr.mean[k][0][0], tr.mean[k][0][1]], &label)
    };
    let keys: Vec<usize> = (0..8).map(|i| i * (total - 1) / 7).collect();
    let png = a.output.join(format!("{stem}.png"));
    strip(&keys.iter().map(|&k| frame_panel(k)).collect::<Vec<_>>())
        .save(&png)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    let gif = a.output.join(format!("{stem}.gif"));
    write_gif(&gif, (0..total).map(frame_panel).collect(), 10)
        .map_err(|e| format!("{}: {e}", gif.display()))?;
    let mean_spread = tr.spread.iter().flatten().sum::<f64>() / (total * J) as f64;
    println!(
        "{}: {frames} frames in, {total} out ({} windows, {} samples, {:.1} s); mean spread {:.0} mm",
        motion.file,
        tr.windows.len(),
        a.samples,
        seconds,
        1e3 * mean_spread
    );
    println!(
        "wrote {}, {}, {} and {}",
        npz.display(),
        json.display(),
        png.display(),
        gif.display()
    );
    Ok(())
}

/// Where the following came from when a flag gives it.
pub(crate) const FOLLOW_OF_FLAGS: &str = "--follow-prior / --follow-sigma";

/// The following of `--follow-prior` / `--follow-sigma`, each defaulting to the weights file's
/// own (`motion.follow`, else [`humanflow::motion::follow::Follow::default`]), and where it came
/// from (recorded with the result).
pub(crate) fn follow_setting(
    prior: Option<f64>,
    sigma: Option<f64>,
    cfg: &humanflow::weights::config::MotionConfig,
) -> (humanflow::motion::follow::Follow, &'static str) {
    (
        cfg.follow_default().with_given(prior, sigma),
        follow_source(prior.is_some() || sigma.is_some(), cfg),
    )
}

/// Where a command's following came from, as its result records it: the flags where one was
/// given, else the weights file's `motion.follow`, else the engine's default.
pub(crate) fn follow_source(
    flags_given: bool,
    cfg: &humanflow::weights::config::MotionConfig,
) -> &'static str {
    match (flags_given, cfg.follow.is_some()) {
        (true, _) => FOLLOW_OF_FLAGS,
        (false, true) => "the weights file (motion.follow)",
        (false, false) => "the engine's default (the weights file has no motion.follow)",
    }
}
