//! `humanflow eval`: the tracking evaluation (Table I) of the baselines and the model on the user's files or a split.

use super::*;

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// A motion file or a folder of them (searched recursively): .bvh, .bvh.gz, .npy and
    /// .npz in any mix (joint arrays at --noise 0 only: pose noise needs rotations).
    #[arg(long)]
    pub(crate) data: std::path::PathBuf,
    /// occ-l, occ-10 or forecast.
    #[arg(long, default_value = "occ-l")]
    pub(crate) protocol: String,
    /// Noise level k: k° on rotations, k cm on the root (0 for none).
    #[arg(long, default_value_t = 3.0)]
    pub(crate) noise: f64,
    /// Observed frames for the forecast protocol.
    #[arg(long, default_value_t = 24)]
    pub(crate) observed: usize,
    /// Split file (from `humanflow split`): evaluate its validation clips (found under
    /// --data) instead of everything under --data.
    #[arg(long)]
    pub(crate) split: Option<std::path::PathBuf>,
    /// Frame rate of .npy files (and .npz files without an fps entry).
    #[arg(long, default_value_t = 30.0)]
    pub(crate) fps: f64,
    /// Engine weights: adds the model to the table.
    #[arg(long)]
    pub(crate) weights: Option<std::path::PathBuf>,
    /// Samples per window for the model.
    #[arg(long, default_value_t = 10)]
    pub(crate) samples: usize,
    /// Seed of masks and noise.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Frames between window starts.
    #[arg(long, default_value_t = 48)]
    pub(crate) stride: usize,
    /// Folder for the JSON and Markdown tables.
    #[arg(long, default_value = "out")]
    pub(crate) out: std::path::PathBuf,
    /// Scenes around the validation motion for the model: `synthetic` (walls, boxes and
    /// the --room scans placed outside the motion, seen from a sensor near the human, as in
    /// training) or `none` (every grid unknown).
    #[arg(long, default_value = "none")]
    pub(crate) scenes: String,
    /// Room scans to place around the motion with --scenes synthetic (repeatable).
    #[arg(long)]
    pub(crate) room: Vec<std::path::PathBuf>,
    /// Evaluate only windows whose scene comes within this many metres of the motion.
    #[arg(long)]
    pub(crate) near_obstacles: Option<f64>,
    /// Also run the model with the scene withheld (grid unknown): the scene ablation.
    #[arg(long)]
    pub(crate) scene_ablation: bool,
    /// Smoothing width of the smoothed baseline in frames; chosen on the split's training
    /// clips when not given (without --split and without it, the smoothed baseline is
    /// left out, and said so).
    #[arg(long)]
    pub(crate) smooth_sigma: Option<f64>,
    /// Evaluate every clip on a random body of other proportions, drawn per clip from this
    /// seed: hips 10–16 cm from the pelvis, each bone group ×0.8–1.25, statures 1.5–1.95 m,
    /// through forward kinematics (the other-proportions set; BVH clips only).
    #[arg(long)]
    pub(crate) bodies: Option<u64>,
    /// How closely the model's output follows the joints it sees: its prior error on a visible
    /// joint in metres (0: the model's output as it is; see `track --follow-prior`). Default:
    /// the weights file's own (`motion.follow`), else 0.02. A list (`0.02,0.03,0.04`) gives a
    /// row per value from one run of the model per window: the sweep that chooses a file's
    /// `motion.follow` on validation (`tools/export.py --follow-prior`).
    #[arg(long, value_delimiter = ',')]
    pub(crate) follow_prior: Vec<f64>,
    /// Width (frames) of the smoothing of the residual to the observation when following it.
    /// Default: the weights file's own, else 1.5.
    #[arg(long)]
    pub(crate) follow_sigma: Option<f64>,
    /// Also run the model without following the observation (its output as it is): the
    /// follow ablation.
    #[arg(long)]
    pub(crate) follow_ablation: bool,
}

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    eval(EvalArgs {
        data: &a.data,
        protocol: &a.protocol,
        noise: a.noise,
        observed: a.observed,
        split_file: a.split.as_deref(),
        fps: a.fps,
        weights: a.weights.as_deref(),
        samples: a.samples,
        seed: a.seed,
        stride: a.stride,
        out: &a.out,
        scenes: &a.scenes,
        rooms: &a.room,
        near_obstacles: a.near_obstacles,
        scene_ablation: a.scene_ablation,
        smooth_sigma: a.smooth_sigma,
        bodies: a.bodies,
        follow_prior: &a.follow_prior,
        follow_sigma: a.follow_sigma,
        follow_ablation: a.follow_ablation,
    })
}

pub(crate) struct EvalArgs<'a> {
    pub(crate) data: &'a std::path::Path,
    pub(crate) protocol: &'a str,
    pub(crate) noise: f64,
    pub(crate) observed: usize,
    pub(crate) split_file: Option<&'a std::path::Path>,
    pub(crate) fps: f64,
    pub(crate) weights: Option<&'a std::path::Path>,
    pub(crate) samples: usize,
    pub(crate) seed: u64,
    pub(crate) stride: usize,
    pub(crate) out: &'a std::path::Path,
    pub(crate) scenes: &'a str,
    pub(crate) rooms: &'a [std::path::PathBuf],
    pub(crate) near_obstacles: Option<f64>,
    pub(crate) scene_ablation: bool,
    pub(crate) smooth_sigma: Option<f64>,
    pub(crate) bodies: Option<u64>,
    pub(crate) follow_prior: &'a [f64],
    pub(crate) follow_sigma: Option<f64>,
    pub(crate) follow_ablation: bool,
}

/// Every clip on a random body of other proportions (`--bodies SEED`): clip `i` draws from
/// `seed` and its index, so a clip keeps its body whatever else is evaluated.
fn other_bodies(
    clips: Vec<humanflow_lab::eval::EvalClip>,
    seed: u64,
) -> CliResult<Vec<humanflow_lab::eval::EvalClip>> {
    use humanflow_lab::body::{Body, BodyRanges};
    use humanflow_lab::eval::EvalClip;
    clips
        .into_iter()
        .enumerate()
        .map(|(i, c)| match c {
            EvalClip::Skeletal(clip) => {
                let mut rng = humanflow::rng::Rng::salted(
                    seed ^ (i as u64 + 1).wrapping_mul(0xB0D1_E5B0_D1E5),
                    humanflow_lab::synth::SALT,
                );
                let body = Body::draw(&BodyRanges::OTHER_PROPORTIONS, &mut rng);
                Ok(EvalClip::Skeletal(body.apply(&clip)?))
            }
            other => Err(format!(
                "--bodies: {} is a joint array; other bodies are made through forward kinematics, so they need BVH clips",
                other.file()
            )
            .into()),
        })
        .collect()
}

pub(crate) fn eval(a: EvalArgs) -> CliResult {
    use humanflow_lab::baselines::Smoothed;
    use humanflow_lab::eval::{
        baseline_methods, choose_smoothing, evaluate_in_scenes, markdown, EvalClip, EvalSettings,
        LeftOut, SmoothedMethod, WindowScene,
    };
    use humanflow_lab::protocol::Protocol;
    use humanflow_lab::split::Split;
    let EvalArgs {
        data,
        protocol,
        noise,
        observed,
        split_file,
        weights,
        samples,
        seed,
        stride,
        out,
        ..
    } = a;
    let protocol_flag = protocol.to_string();
    let protocol = checked_protocol(protocol, observed, noise, samples)?;
    if stride == 0 {
        return Err("--stride must be ≥ 1".into());
    }
    let use_scenes = match a.scenes {
        "synthetic" => true,
        "none" => false,
        s => return Err(format!("--scenes {s:?}: expected synthetic or none").into()),
    };
    if a.near_obstacles.is_some() && !use_scenes {
        return Err("--near-obstacles needs --scenes synthetic".into());
    }
    // What to evaluate: a split's validation clips, or every motion file under --data.
    let (clips, mut left, split, found): (Vec<EvalClip>, Vec<LeftOut>, Option<(Split, _)>, usize) =
        match split_file {
            Some(f) => {
                let (split, mean) = Split::load(f)?;
                let (clips, left) = load_eval_clips(data, &split.val, a.fps);
                let clips = match a.bodies {
                    Some(seed) => other_bodies(clips, seed)?,
                    None => clips,
                };
                let n = split.val.len();
                (clips, left, Some((split, mean)), n)
            }
            None => {
                let (clips, left, n) = load_motion_clips(data, a.fps)?;
                let clips = match a.bodies {
                    Some(seed) => other_bodies(clips, seed)?,
                    None => clips,
                };
                (clips, left, None, n)
            }
        };
    // The weights file, read once for the mean pose and every model row.
    let wf = weights.map(load_weights).transpose()?;
    // The mean pose of the observations: the weights' (SPEC §1), else the split's.
    let mean: humanflow::motion::window::Frame = match (weights.zip(wf.as_ref()), &split) {
        (Some((w, wf)), _) => weights_mean_pose(wf, w)?,
        (None, Some((_, mean))) => *mean,
        (None, None) => {
            // The observations' mean pose is the default weights' (SPEC §1), as `track` uses.
            let default = std::path::Path::new(crate::DEFAULT_WEIGHTS);
            if !default.is_file() {
                return Err(format!(
                    "the observations need a mean pose (SPEC §1): give --weights (it holds one) or --split ({} is not here to take it from)",
                    default.display()
                )
                .into());
            }
            eprintln!(
                "note: neither --weights nor --split: the observations are filled with the mean pose of {} (SPEC §1)",
                default.display()
            );
            weights_mean_pose(&load_weights(default)?, default)?
        }
    };
    let settings = EvalSettings {
        protocol,
        noise,
        seed,
        stride,
        near_obstacles: a.near_obstacles,
    };
    let sigma = match (a.smooth_sigma, &split) {
        (Some(s), _) if s >= 0.0 && s.is_finite() => Some(s),
        (Some(s), _) => return Err(format!("--smooth-sigma {s} must be ≥ 0").into()),
        (None, None) => {
            let (sigma, at) = shipped_smoothing(&protocol_flag, noise);
            eprintln!(
                "note: no --split to choose the smoothing width on: σ = {sigma} frames, the width chosen on the shipped split's training clips ({protocol_flag}, noise {at}; give --smooth-sigma for another)"
            );
            Some(sigma)
        }
        (None, Some((split, _))) => {
            let names: Vec<String> = split.train.iter().step_by(5).cloned().collect();
            let (train, _) = load_eval_clips(data, &names, a.fps);
            let train = match a.bodies {
                Some(seed) => other_bodies(train, seed ^ 0x0074_7261_696e)?,
                None => train,
            };
            if train.is_empty() {
                return Err(format!(
                    "{}: none of the split's training clips loads from {}, so the smoothing width cannot be chosen on them; give --smooth-sigma",
                    split_file.map_or(String::new(), |f| f.display().to_string()),
                    data.display()
                ).into());
            }
            let tune = EvalSettings {
                near_obstacles: None,
                seed: seed ^ 0x7471_6e65,
                ..settings
            };
            let (best, scored) =
                choose_smoothing(&train, &tune, &mean, &[0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0])?;
            eprintln!(
                "smoothing width chosen on {} training clips: σ = {best} frames (GMPJPE-all {})",
                train.len(),
                scored
                    .iter()
                    .map(|(s, e)| format!("{s}: {e:.1} mm"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            Some(best)
        }
    };
    let mut methods = baseline_methods(mean);
    if let Some(sigma) = sigma {
        methods.push(Box::new(SmoothedMethod {
            baseline: Smoothed { sigma },
            mean_pose: mean,
        }));
    }
    let mut adapter = None;
    // How the model's rows follow the observation: the file's own unless the flags say.
    let mut follows = Vec::new();
    let mut follow_from = None;
    if let Some(wf) = &wf {
        let mm = model_method(wf, samples, 0)?;
        let own = mm.follow();
        follows = if a.follow_prior.is_empty() {
            vec![own.with_given(None, a.follow_sigma)]
        } else {
            a.follow_prior
                .iter()
                .map(|&prior| own.with_given(Some(prior), a.follow_sigma))
                .collect()
        };
        for f in &follows {
            f.check()
                .map_err(|e| format!("--follow-prior / --follow-sigma: {e}"))?;
        }
        let cfg = wf
            .config()
            .motion
            .as_ref()
            .ok_or("--weights: the file has no motion model")?;
        follow_from = Some(crate::track::follow_source(
            !a.follow_prior.is_empty() || a.follow_sigma.is_some(),
            cfg,
        ));
        adapter = Some(mm.gpu().adapter_name().to_string());
        let mut rows = follows.clone();
        if a.follow_ablation && !rows.iter().any(|f| f.is_off()) {
            rows.push(humanflow::motion::follow::Follow::OFF);
        }
        if rows.len() == 1 {
            methods.push(Box::new(mm.with_follow(rows[0])?));
        } else {
            for row in humanflow_lab::eval::follow_rows(mm, &rows) {
                methods.push(Box::new(row));
            }
        }
        if a.scene_ablation {
            methods.push(Box::new(
                model_method(wf, samples, 0)?
                    .with_follow(follows[0])?
                    .without_scene(),
            ));
        }
    }
    let rooms = load_rooms(a.rooms)?;
    let scene_settings = humanflow_lab::synth::SceneSettings::default();
    let scene_source = |ci: usize, start: usize, gt: &[humanflow::motion::window::Frame]| {
        use_scenes.then(|| {
            let scene = humanflow_lab::synth::scene_around(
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
    let bar = progress::Progress::new(clips.len() as u64, "evaluating clips");
    let mut done = 0u64;
    let (results, skipped) = evaluate_in_scenes(
        &clips,
        &settings,
        &mean,
        &mut methods,
        &scene_source,
        |_| {
            done += 1;
            bar.set(done)
        },
    )?;
    bar.finish();
    let unloadable = left.len();
    left.extend(skipped);
    let windows = results.first().map_or(0, |r| r.windows);
    let what = if split.is_some() {
        "validation clips"
    } else {
        "clips"
    };
    let bodies_note = a
        .bodies
        .map_or(String::new(), |b| format!(" · other bodies (seed {b})"));
    let title = format!(
        "{} · noise {noise} · {} {what}{bodies_note}, {windows} windows · seed {seed}",
        protocol.name(),
        clips.len()
    );
    if windows == 0 {
        for l in &left {
            eprintln!("  left out: {}: {}", l.clip, l.reason);
        }
        return Err(format!(
            "no window was evaluated ({} clips loaded, {} left out; see above)",
            clips.len(),
            left.len()
        )
        .into());
    }
    let md = markdown(&title, &results);
    println!("{md}");
    println!(
        "{found} {what} {}: {} loaded, {unloadable} could not be loaded; {} clips or windows left out:",
        if split.is_some() { "in the split" } else { "found" },
        clips.len(),
        left.len() - unloadable
    );
    for l in &left {
        println!("  {}: {}", l.clip, l.reason);
    }
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let tag = match protocol {
        Protocol::OccL => "occ-l".to_string(),
        Protocol::Occ10 => "occ-10".to_string(),
        Protocol::Forecast { observed } => format!("forecast{observed}"),
    };
    let weights_tag = weights
        .and_then(provenance::sha256_file)
        .map_or("baselines".to_string(), |h| format!("w{}", &h[..8]));
    let scene_tag = match (use_scenes, a.near_obstacles) {
        (false, _) => String::new(),
        (true, None) => "-scenes".into(),
        (true, Some(d)) => format!("-near{d}"),
    };
    // The data (path and split) in the name too, so that runs on other data never overwrite.
    let data_tag = {
        use sha2::Digest;
        let key = format!(
            "{}|{}",
            data.display(),
            split_file.map_or(String::new(), |f| f.display().to_string())
        );
        let h = sha2::Sha256::digest(key.as_bytes());
        format!("{:02x}{:02x}{:02x}{:02x}", h[0], h[1], h[2], h[3])
    };
    let mut bodies_tag = a.bodies.map_or(String::new(), |b| format!("-bodies{b}"));
    if follow_from == Some(crate::track::FOLLOW_OF_FLAGS) {
        let priors: Vec<String> = follows.iter().map(|f| f.prior.to_string()).collect();
        bodies_tag += &format!("-follow{}x{}", priors.join("+"), follows[0].sigma);
    }
    if a.follow_ablation {
        bodies_tag += "-followablation";
    }
    let stem = format!(
        "eval-{tag}-noise{noise}-seed{seed}-stride{stride}-s{samples}{scene_tag}{bodies_tag}-{weights_tag}-d{data_tag}"
    );
    let json = serde_json::json!({
        "title": title,
        "command": provenance::command(),
        "protocol": protocol.name(),
        "noise": noise,
        "seed": seed,
        "stride": stride,
        "samples": samples,
        "data": data.display().to_string(),
        "split": split_file.map(|f| serde_json::json!({"path": f.display().to_string(), "sha256": provenance::sha256_file(f)})),
        "scenes": a.scenes,
        "rooms": a.rooms.iter().map(|r| r.display().to_string()).collect::<Vec<_>>(),
        "near_obstacles": a.near_obstacles,
        "smoothing_sigma_frames": sigma,
        "smoothing_sigma_from": match (a.smooth_sigma, split_file) {
            (Some(_), _) => "--smooth-sigma",
            (None, Some(_)) => "chosen on the split's training clips",
            (None, None) => "the width chosen on the shipped split (no --split)",
        },
        "fps_of_joint_arrays_without_a_rate": a.fps,
        "follow": follows,
        "follow_from": follow_from,
        "follow_ablation": a.follow_ablation,
        "bodies": a.bodies.map(|seed| serde_json::json!({
            "seed": seed,
            "ranges": humanflow_lab::body::BodyRanges::OTHER_PROPORTIONS,
        })),
        "weights": weights.map(provenance::weights),
        "mean_pose_from": match (weights, split_file) {
            (Some(w), _) => w.display().to_string(),
            (None, Some(f)) => f.display().to_string(),
            (None, None) => crate::DEFAULT_WEIGHTS.to_string(),
        },
        "engine": {"version": env!("CARGO_PKG_VERSION"), "adapter": adapter},
        "results": results,
        "left_out": left,
    });
    std::fs::write(
        out.join(format!("{stem}.json")),
        serde_json::to_string_pretty(&json).unwrap(),
    )?;
    std::fs::write(out.join(format!("{stem}.md")), md)?;
    println!("wrote {}/{stem}.json and {stem}.md", out.display());
    Ok(())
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
