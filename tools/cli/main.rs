//! `humanflow`: the command line around the engine.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod convert;
mod progress;
mod provenance;
mod track;
mod train_data;

/// The shipped default weights.
pub const DEFAULT_WEIGHTS: &str = "weights/humanflow-default.safetensors.gz";

/// Load a weights file; say on stderr when it carries no training record (test fixtures with
/// random weights), so that nobody reads its numbers as a model's.
pub fn load_weights(path: &std::path::Path) -> Result<humanflow::weights::Weights, String> {
    // The default path is relative to the repository; from elsewhere, look beside the crate.
    let fallback = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let path =
        if !path.exists() && path == std::path::Path::new(DEFAULT_WEIGHTS) && fallback.exists() {
            fallback.as_path()
        } else {
            path
        };
    let w = humanflow::weights::Weights::load(path).map_err(|e| e.to_string())?;
    if w.training().is_none() {
        eprintln!(
            "warning: {} has no training record: these are untrained weights (e.g. a test fixture with random weights), and what the model outputs means nothing",
            path.display()
        );
    }
    Ok(w)
}
use humanflow::{selfcheck, Gpu};

#[derive(Parser)]
#[command(name = "humanflow", version, about = "HumanFlow GPU inference engine")]
struct Cli {
    /// Largest input file, after decompression, in MiB (weights, clips, arrays, scans): a
    /// larger file, or a gzip/zip member inflating past it, is refused.
    #[arg(long, global = true, default_value_t = 1024)]
    max_input_mb: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the adapter, backend, driver and the limits that matter.
    ///
    /// The adapter is chosen by WGPU_BACKEND, WGPU_ADAPTER_NAME and WGPU_POWER_PREF; without a
    /// hardware GPU the software adapter (e.g. lavapipe) is used.
    Info {
        /// Also run the kernel self-check against the f64 references.
        #[arg(long)]
        self_check: bool,
        /// Seed of the self-check's random data.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Check the engine against a golden file written by `tools/export.py --golden` (or by your
    /// own reference): runs every group the file holds and prints the max abs and relative
    /// error of each output; exits non-zero above the tolerance.
    Verify {
        /// Engine weights file (.safetensors from tools/export.py).
        weights: std::path::PathBuf,
        /// Golden file (.safetensors).
        golden: std::path::PathBuf,
        /// Largest relative error allowed: max |engine − reference| / max |reference|.
        #[arg(long, default_value_t = 1e-4)]
        tolerance: f64,
    },
    /// Split a mocap folder into training and validation by clip and compute the training
    /// clips' mean configuration; writes the split as JSON.
    Split {
        /// Folder of motion files (.bvh, .bvh.gz, .npy, .npz; searched recursively).
        #[arg(long)]
        data: std::path::PathBuf,
        /// Output file.
        #[arg(short, long, default_value = "weights/splits/bandai.json")]
        output: std::path::PathBuf,
        /// Percent of the clips for validation (1–99).
        #[arg(long, default_value_t = 10)]
        val_percent: u64,
        /// Replace OUTPUT when it holds a different split.
        #[arg(long)]
        force: bool,
        /// Frame rate of .npy files (and .npz files without an fps entry).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
    },
    /// Tracking evaluation like the paper's Table I: baselines, and the model when --weights
    /// is given, on every motion file under --data, or on a split's validation clips with
    /// --split. Writes JSON and Markdown.
    Eval {
        /// A motion file or a folder of them (searched recursively): .bvh, .bvh.gz, .npy and
        /// .npz in any mix (joint arrays at --noise 0 only: pose noise needs rotations).
        #[arg(long)]
        data: std::path::PathBuf,
        /// occ-l, occ-10 or forecast.
        #[arg(long, default_value = "occ-l")]
        protocol: String,
        /// Noise level k: k° on rotations, k cm on the root (0 for none).
        #[arg(long, default_value_t = 3.0)]
        noise: f64,
        /// Observed frames for the forecast protocol.
        #[arg(long, default_value_t = 24)]
        observed: usize,
        /// Split file (from `humanflow split`): evaluate its validation clips (found under
        /// --data) instead of everything under --data.
        #[arg(long)]
        split: Option<std::path::PathBuf>,
        /// Frame rate of .npy files (and .npz files without an fps entry).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Engine weights: adds the model to the table.
        #[arg(long)]
        weights: Option<std::path::PathBuf>,
        /// Samples per window for the model.
        #[arg(long, default_value_t = 10)]
        samples: usize,
        /// Seed of masks and noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Frames between window starts.
        #[arg(long, default_value_t = 48)]
        stride: usize,
        /// Folder for the JSON and Markdown tables.
        #[arg(long, default_value = "out")]
        out: std::path::PathBuf,
        /// Scenes around the validation motion for the model: `synthetic` (walls, boxes and
        /// the --room scans placed outside the motion, seen from a sensor near the human, as in
        /// training) or `none` (every grid unknown).
        #[arg(long, default_value = "none")]
        scenes: String,
        /// Room scans to place around the motion with --scenes synthetic (repeatable).
        #[arg(long)]
        room: Vec<std::path::PathBuf>,
        /// Evaluate only windows whose scene comes within this many metres of the motion.
        #[arg(long)]
        near_obstacles: Option<f64>,
        /// Also run the model with the scene withheld (grid unknown): the scene ablation.
        #[arg(long)]
        scene_ablation: bool,
        /// Smoothing width of the smoothed baseline in frames; chosen on the split's training
        /// clips when not given (without --split and without it, the smoothed baseline is
        /// left out, and said so).
        #[arg(long)]
        smooth_sigma: Option<f64>,
    },
    /// Closed-loop MAV navigation among replayed human motion; prints a table like the paper's
    /// Table III and draws top-down and side views of the first episode.
    Fly {
        /// dc-static, dc-cv, reachable, dc-forecast or scenario (the last two with --weights).
        #[arg(long, default_value = "dc-static")]
        planner: String,
        /// Episodes.
        #[arg(long, default_value_t = 50)]
        episodes: usize,
        /// Seed of clips, start frames, starts and goals.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Folder of clips.
        #[arg(long, default_value = "../shared/data")]
        data: std::path::PathBuf,
        /// Split file: its validation clips are replayed.
        #[arg(long, default_value = "weights/splits/bandai.json")]
        split: std::path::PathBuf,
        /// Steps (0.1 s) before an episode times out.
        #[arg(long, default_value_t = 150)]
        max_steps: usize,
        /// Observation noise level of the human as the planner sees it (e.g. 5), 0 for none.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        /// The human's body hides joints from the MAV (hidden joints keep their last seen place).
        #[arg(long)]
        occlusion: bool,
        /// Motion-model weights, for dc-forecast (one sample) and scenario (--samples samples).
        #[arg(long)]
        weights: Option<std::path::PathBuf>,
        /// Human futures of the scenario planner.
        #[arg(long, default_value_t = 10)]
        samples: usize,
        /// Output folder.
        #[arg(short, long, default_value = "out")]
        output: std::path::PathBuf,
    },
    /// Offline training data for the policy: for training windows, HumanFlow's S futures, a
    /// sampled MAV start and goal near the human, and the scenario-MPC controls; written in
    /// safetensors chunks, resumable, spread over machines with --shard i/n.
    MakePolicyData {
        /// Folder of clips.
        #[arg(long, default_value = "../shared/data")]
        data: std::path::PathBuf,
        /// Split file: its training clips are used.
        #[arg(long, default_value = "weights/splits/bandai.json")]
        split: std::path::PathBuf,
        /// Engine weights of the motion model.
        #[arg(long)]
        weights: std::path::PathBuf,
        /// Items in all shards together.
        #[arg(long, default_value_t = 1000)]
        items: usize,
        /// This machine's shard, `i/n`: items with index ≡ i (mod n).
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// Human futures per item (scenarios).
        #[arg(long, default_value_t = 10)]
        samples: usize,
        /// Items per output file.
        #[arg(long, default_value_t = 64)]
        chunk: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(short, long, default_value = "out/policy-data")]
        output: std::path::PathBuf,
    },
    /// Training material for the motion model: every window of the split's clips with corrupted
    /// copies (pose noise, frame and body-part dropout, forecast masking) and scenes built
    /// around the motion, as safetensors shards; resumable (finished shards are skipped).
    MakeTrainData(train_data::Args),
    /// Convert a motion file (BVH, or joint arrays at any rate) to SMPL-22 joints at 10 fps as
    /// a .npz (`joints`, `mask`, `fps`).
    Convert(convert::Args),
    /// Track and forecast a person from a motion file (BVH or joint arrays, any length) in an
    /// optional scene scan, on the shipped default weights: writes the samples, their mean and
    /// spread (.npz), what produced them (.json), and a picture (PNG strip and GIF).
    Track(track::Args),
    /// Draw a window's ground truth (grey), observation (blue) and prediction (red) as a PNG
    /// strip of key frames and an animated GIF.
    Render {
        /// Folder of clips.
        #[arg(long)]
        data: std::path::PathBuf,
        /// The clip, relative to --data; without it, --data is a motion file or a folder of
        /// them (any mix of .bvh, .bvh.gz, .npy, .npz), each drawn in turn.
        #[arg(long)]
        clip: Option<String>,
        /// First frame (10 fps) of the 48-frame window.
        #[arg(long, default_value_t = 0)]
        start: usize,
        /// occ-l, occ-10 or forecast.
        #[arg(long, default_value = "occ-10")]
        protocol: String,
        /// Observed frames for forecast.
        #[arg(long, default_value_t = 24)]
        observed: usize,
        /// Noise level.
        #[arg(long, default_value_t = 3.0)]
        noise: f64,
        /// Seed of mask and noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Engine weights; without them a baseline is drawn (linear for tracking, constant
        /// velocity for forecasting).
        #[arg(long)]
        weights: Option<std::path::PathBuf>,
        /// Samples drawn from the model.
        #[arg(long, default_value_t = 3)]
        samples: usize,
        /// Split file: the mean pose when no --weights are given (with weights, theirs).
        #[arg(long, default_value = "weights/splits/bandai.json")]
        split: std::path::PathBuf,
        /// Frame rate of .npy files (and .npz files without an fps entry).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Output folder.
        #[arg(short, long, default_value = "out/render")]
        output: std::path::PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.max_input_mb == 0 {
        eprintln!("error: --max-input-mb must be ≥ 1");
        return ExitCode::FAILURE;
    }
    humanflow::io::set_max_input_bytes(cli.max_input_mb.saturating_mul(1 << 20));
    match cli.command {
        Command::Info { self_check, seed } => info(self_check, seed),
        Command::MakeTrainData(a) => report(train_data::run(a)),
        Command::Convert(a) => report(convert::run(a)),
        Command::Track(a) => report(track::run(a)),
        Command::Verify {
            weights,
            golden,
            tolerance,
        } => verify(&weights, &golden, tolerance),
        Command::Split {
            data,
            output,
            val_percent,
            force,
            fps,
        } => report(split(&data, &output, val_percent, force, fps)),
        Command::Render {
            data,
            clip,
            start,
            protocol,
            observed,
            noise,
            seed,
            weights,
            samples,
            split,
            fps,
            output,
        } => report(render(
            &data,
            clip.as_deref(),
            start,
            &protocol,
            observed,
            noise,
            seed,
            weights.as_deref(),
            samples,
            &split,
            fps,
            &output,
        )),
        Command::Fly {
            planner,
            episodes,
            seed,
            data,
            split,
            max_steps,
            noise,
            occlusion,
            weights,
            samples,
            output,
        } => report(fly(
            &planner,
            episodes,
            seed,
            &data,
            &split,
            max_steps,
            noise,
            occlusion,
            weights.as_deref(),
            samples,
            &output,
        )),
        Command::MakePolicyData {
            data,
            split,
            weights,
            items,
            shard,
            samples,
            chunk,
            seed,
            output,
        } => report(make_policy_data(
            &data, &split, &weights, items, &shard, samples, chunk, seed, &output,
        )),
        Command::Eval {
            data,
            protocol,
            noise,
            observed,
            split,
            fps,
            weights,
            samples,
            seed,
            stride,
            out,
            scenes,
            room,
            near_obstacles,
            scene_ablation,
            smooth_sigma,
        } => report(eval(EvalArgs {
            data: &data,
            protocol: &protocol,
            noise,
            observed,
            split_file: split.as_deref(),
            fps,
            weights: weights.as_deref(),
            samples,
            seed,
            stride,
            out: &out,
            scenes: &scenes,
            rooms: &room,
            near_obstacles,
            scene_ablation,
            smooth_sigma,
        })),
    }
}

fn verify(weights: &std::path::Path, golden: &std::path::Path, tolerance: f64) -> ExitCode {
    let run = || -> humanflow::Result<bool> {
        let gpu = Gpu::new()?;
        let w = humanflow::weights::Weights::load(weights)?;
        let g = humanflow::verify::Golden::load(golden)?;
        println!(
            "adapter {}; weights {} ({} tensors); golden groups: {}",
            gpu.adapter_name(),
            weights.display(),
            w.len(),
            g.groups().join(", ")
        );
        let t0 = std::time::Instant::now();
        let model = humanflow::HumanFlow::load(&gpu, &w)?;
        let results = humanflow::verify::verify(&gpu, &model, &g)?;
        println!(
            "{:<24} {:>10} {:>12} {:>12}  ",
            "output", "values", "max abs", "relative"
        );
        let mut ok = true;
        for r in &results {
            let pass = r.relative <= tolerance;
            ok &= pass;
            println!(
                "{:<24} {:>10} {:>12.3e} {:>12.3e}  {}",
                r.output,
                r.values,
                r.max_abs,
                r.relative,
                if pass { "ok" } else { "FAIL" }
            );
        }
        println!("relative = max |engine − reference| / max |reference|; tolerance {tolerance:.0e}; {:.1} s", t0.elapsed().as_secs_f64());
        Ok(ok)
    };
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            println!("verify FAILED");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn info(self_check: bool, seed: u64) -> ExitCode {
    let gpu = match Gpu::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("{}", gpu.report());
    if !self_check {
        return ExitCode::SUCCESS;
    }
    println!();
    println!("kernel self-check (seed {seed}), error = max |got − ref| / (|ref| + rms(ref)):");
    match selfcheck::run(&gpu, seed) {
        Ok(results) => {
            let mut ok = true;
            for r in &results {
                println!(
                    "  {:<6} {:<34} error {:.2e}  (tolerance {:.0e})",
                    if r.passed() { "ok" } else { "FAIL" },
                    r.name,
                    r.error,
                    r.tolerance
                );
                ok &= r.passed();
            }
            if ok {
                println!("all {} checks passed", results.len());
                ExitCode::SUCCESS
            } else {
                println!("self-check FAILED");
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn report(r: Result<(), String>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A scan's points; points with a non-finite coordinate are left out, and said so on stderr.
fn load_scan_points(path: &std::path::Path) -> Result<Vec<[f32; 3]>, String> {
    let cloud = humanflow::scene::load_points(path)?;
    if cloud.non_finite > 0 {
        eprintln!(
            "note: {}: {} point(s) with a NaN or infinite coordinate (no return) left out; {} used",
            path.display(),
            cloud.non_finite,
            cloud.points.len()
        );
    }
    if cloud.points.is_empty() {
        return Err(format!("{}: the scan has no finite point", path.display()));
    }
    Ok(cloud.points)
}

/// Every motion file under `data` (a file or a folder, recursively) as evaluation clips; the
/// ones that do not load are listed with why. Returns (clips, left out, files found).
fn load_motion_clips(
    data: &std::path::Path,
    fps: f64,
) -> Result<
    (
        Vec<humanflow::motion::eval::EvalClip>,
        Vec<humanflow::motion::eval::LeftOut>,
        usize,
    ),
    String,
> {
    use humanflow::motion::eval::{EvalClip, LeftOut};
    let files = humanflow::motion::input::find_motion_files(data).map_err(|e| e.to_string())?;
    if files.is_empty() {
        return Err(format!(
            "{}: no motion file (.bvh, .bvh.gz, .npy, .npz) found",
            data.display()
        ));
    }
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let bar = progress::Progress::new(files.len() as u64, "loading clips");
    let (mut clips, mut left) = (Vec::new(), Vec::new());
    for (i, f) in files.iter().enumerate() {
        match humanflow::motion::input::load_motion(f, &map, fps) {
            Ok(m) => clips.push(EvalClip::from_input(m)),
            Err(e) => left.push(LeftOut {
                clip: f.display().to_string(),
                reason: e.to_string(),
            }),
        }
        bar.set(i as u64 + 1);
    }
    bar.finish();
    Ok((clips, left, files.len()))
}

fn load_clips(
    data: &std::path::Path,
    names: &[String],
) -> (
    Vec<humanflow::motion::clip::SkeletalClip>,
    Vec<humanflow::motion::eval::LeftOut>,
) {
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let bar = progress::Progress::new(names.len() as u64, "loading clips");
    let mut clips = Vec::new();
    let mut left = Vec::new();
    for n in names {
        match humanflow::motion::clip::SkeletalClip::load(data.join(n), &map) {
            Ok(c) => clips.push(c),
            Err(e) => left.push(humanflow::motion::eval::LeftOut {
                clip: n.clone(),
                reason: e.to_string(),
            }),
        }
        bar.inc(1);
    }
    bar.finish();
    (clips, left)
}

/// `names` (relative to `data`) as evaluation clips through the motion loader (BVH or joint
/// arrays, `.npy` at `fps`); the ones that do not load are listed with why.
fn load_eval_clips(
    data: &std::path::Path,
    names: &[String],
    fps: f64,
) -> (
    Vec<humanflow::motion::eval::EvalClip>,
    Vec<humanflow::motion::eval::LeftOut>,
) {
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let bar = progress::Progress::new(names.len() as u64, "loading clips");
    let (mut clips, mut left) = (Vec::new(), Vec::new());
    for (i, n) in names.iter().enumerate() {
        match humanflow::motion::input::load_motion(&data.join(n), &map, fps) {
            Ok(m) => clips.push(humanflow::motion::eval::EvalClip::from_input(m)),
            Err(e) => left.push(humanflow::motion::eval::LeftOut {
                clip: n.clone(),
                reason: e.to_string(),
            }),
        }
        bar.set(i as u64 + 1);
    }
    bar.finish();
    (clips, left)
}

fn split(
    data: &std::path::Path,
    output: &std::path::Path,
    val_percent: u64,
    force: bool,
    fps: f64,
) -> Result<(), String> {
    use humanflow::motion::eval::{find_clips, is_validation, mean_configuration, Split};
    if !(1..=99).contains(&val_percent) {
        return Err(format!(
            "--val-percent {val_percent}: must be in 1..=99 (a split needs training clips for the mean pose, and validation clips)"
        ));
    }
    let all = find_clips(data).map_err(|e| format!("{}: {e}", data.display()))?;
    if all.is_empty() {
        return Err(format!(
            "{}: no motion files (.bvh, .bvh.gz, .npy, .npz)",
            data.display()
        ));
    }
    let (val, train): (Vec<String>, Vec<String>) =
        all.into_iter().partition(|c| is_validation(c, val_percent));
    if train.is_empty() || val.is_empty() {
        return Err(format!(
            "{}: {} training and {} validation clips at --val-percent {val_percent}; both must be ≥ 1",
            data.display(),
            train.len(),
            val.len()
        ));
    }
    let (clips, left) = load_eval_clips(data, &train, fps);
    for l in &left {
        eprintln!("left out of the mean pose: {}: {}", l.clip, l.reason);
    }
    if clips.is_empty() {
        return Err(format!(
            "{}: none of the {} training clips loaded, so there is no mean pose",
            data.display(),
            train.len()
        ));
    }
    let mean = mean_configuration(&clips).map_err(|e| e.to_string())?;
    let s = Split {
        rule: format!("validation when a hash of the file name falls in the lowest {val_percent} % (humanflow split)"),
        train,
        val,
        mean_pose: mean.to_vec(),
    };
    let text = serde_json::to_string_pretty(&s).map_err(|e| e.to_string())?;
    if let Ok(old) = std::fs::read_to_string(output) {
        if old != text && !force {
            return Err(format!(
                "{} exists and holds a different split; write elsewhere with -o, or pass --force to replace it",
                output.display()
            ));
        }
    }
    if let Some(dir) = output.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(output, text).map_err(|e| format!("{}: {e}", output.display()))?;
    println!(
        "{}: {} training clips, {} validation clips",
        output.display(),
        s.train.len(),
        s.val.len()
    );
    Ok(())
}

/// The model as an evaluation method, from a weights file (see `humanflow::tracking::TrackingMethod`).
fn model_method(
    weights: &std::path::Path,
    samples: usize,
    first_seed: u64,
) -> Result<humanflow::tracking::TrackingMethod, String> {
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let wf = load_weights(weights)?;
    let model = humanflow::HumanFlow::load(&gpu, &wf).map_err(|e| e.to_string())?;
    let m = model.motion().map_err(|e| e.to_string())?;
    humanflow::tracking::TrackingMethod::new(gpu, m, samples, first_seed).map_err(|e| e.to_string())
}

struct EvalArgs<'a> {
    data: &'a std::path::Path,
    protocol: &'a str,
    noise: f64,
    observed: usize,
    split_file: Option<&'a std::path::Path>,
    fps: f64,
    weights: Option<&'a std::path::Path>,
    samples: usize,
    seed: u64,
    stride: usize,
    out: &'a std::path::Path,
    scenes: &'a str,
    rooms: &'a [std::path::PathBuf],
    near_obstacles: Option<f64>,
    scene_ablation: bool,
    smooth_sigma: Option<f64>,
}

fn eval(a: EvalArgs) -> Result<(), String> {
    use humanflow::motion::baselines::{Baseline, Smoothed};
    use humanflow::motion::eval::{
        choose_smoothing, evaluate_in_scenes, markdown, BaselineMethod, EvalClip, EvalSettings,
        LeftOut, Method, SmoothedMethod, Split, WindowScene,
    };
    use humanflow::motion::protocol::Protocol;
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
    let protocol = checked_protocol(protocol, observed, noise, samples)?;
    if stride == 0 {
        return Err("--stride must be ≥ 1".into());
    }
    let use_scenes = match a.scenes {
        "synthetic" => true,
        "none" => false,
        s => return Err(format!("--scenes {s:?}: expected synthetic or none")),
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
                let n = split.val.len();
                (clips, left, Some((split, mean)), n)
            }
            None => {
                let (clips, left, n) = load_motion_clips(data, a.fps)?;
                (clips, left, None, n)
            }
        };
    // The mean pose of the observations: the weights' (SPEC §1), else the split's.
    let mean: humanflow::motion::window::Frame = match (weights, &split) {
        (Some(w), _) => weights_mean_pose(w)?,
        (None, Some((_, mean))) => *mean,
        (None, None) => return Err(
            "the observations need a mean pose (SPEC §1): give --weights (it holds one) or --split"
                .into(),
        ),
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
        (Some(s), _) => return Err(format!("--smooth-sigma {s} must be ≥ 0")),
        (None, None) => {
            eprintln!("note: the smoothed baseline is left out: its width is chosen on a split's training clips (give --split, or --smooth-sigma)");
            None
        }
        (None, Some((split, _))) => {
            let names: Vec<String> = split.train.iter().step_by(5).cloned().collect();
            let (train, _) = load_eval_clips(data, &names, a.fps);
            if train.is_empty() {
                return Err(format!(
                    "{}: none of the split's training clips loads from {}, so the smoothing width cannot be chosen on them; give --smooth-sigma",
                    split_file.map_or(String::new(), |f| f.display().to_string()),
                    data.display()
                ));
            }
            let tune = EvalSettings {
                near_obstacles: None,
                seed: seed ^ 0x7471_6e65,
                ..settings
            };
            let (best, scored) =
                choose_smoothing(&train, &tune, &mean, &[0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0])
                    .map_err(|e| e.to_string())?;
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
    let mut methods: Vec<Box<dyn Method>> = Baseline::ALL
        .iter()
        .map(|&b| {
            Box::new(BaselineMethod {
                baseline: b,
                mean_pose: mean,
            }) as Box<dyn Method>
        })
        .collect();
    if let Some(sigma) = sigma {
        methods.push(Box::new(SmoothedMethod {
            baseline: Smoothed { sigma },
            mean_pose: mean,
        }));
    }
    let mut adapter = None;
    if let Some(w) = weights {
        let mm = model_method(w, samples, 0)?;
        adapter = Some(mm.gpu().adapter_name().to_string());
        methods.push(Box::new(mm));
        if a.scene_ablation {
            methods.push(Box::new(model_method(w, samples, 0)?.without_scene()));
        }
    }
    let mut rooms = Vec::new();
    for r in a.rooms {
        let pts = load_scan_points(r)?;
        let name = r
            .file_stem()
            .map_or("room".into(), |s| s.to_string_lossy().into_owned());
        rooms.push(
            humanflow::scene::synth::RoomScan::new(&name, &pts)
                .ok_or_else(|| format!("{}: fewer than 100 finite points", r.display()))?,
        );
    }
    let scene_settings = humanflow::scene::synth::SceneSettings::default();
    let scene_source = |ci: usize, start: usize, gt: &[humanflow::motion::window::Frame]| {
        use_scenes.then(|| {
            let scene = humanflow::scene::synth::scene_around(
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
    )
    .map_err(|e| e.to_string())?;
    bar.finish();
    let unloadable = left.len();
    left.extend(skipped);
    let windows = results.first().map_or(0, |r| r.windows);
    let what = if split.is_some() {
        "validation clips"
    } else {
        "clips"
    };
    let title = format!(
        "{} · noise {noise} · {} {what}, {windows} windows · seed {seed}",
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
        ));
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
    let stem = format!(
        "eval-{tag}-noise{noise}-seed{seed}-stride{stride}-s{samples}{scene_tag}-{weights_tag}-d{data_tag}"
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
        "mean_pose_from": if weights.is_some() { "weights" } else { "split" },
        "scenes": a.scenes,
        "rooms": a.rooms.iter().map(|r| r.display().to_string()).collect::<Vec<_>>(),
        "near_obstacles": a.near_obstacles,
        "smoothing_sigma_frames": sigma,
        "weights": weights.map(provenance::weights),
        "engine": {"version": env!("CARGO_PKG_VERSION"), "adapter": adapter},
        "results": results,
        "left_out": left,
    });
    std::fs::write(
        out.join(format!("{stem}.json")),
        serde_json::to_string_pretty(&json).unwrap(),
    )
    .map_err(|e| e.to_string())?;
    std::fs::write(out.join(format!("{stem}.md")), md).map_err(|e| e.to_string())?;
    println!("wrote {}/{stem}.json and {stem}.md", out.display());
    Ok(())
}

/// The mean pose a weights file holds (SPEC §1), as a frame.
fn weights_mean_pose(w: &std::path::Path) -> Result<humanflow::motion::window::Frame, String> {
    let m = load_weights(w)?
        .get("mean_pose")
        .map_err(|e| e.to_string())?
        .to_vec();
    if m.len() != 3 * humanflow::motion::skeleton::J {
        return Err(format!(
            "{}: mean_pose holds {} values, not 66",
            w.display(),
            m.len()
        ));
    }
    Ok(std::array::from_fn(|j| {
        [m[3 * j] as f64, m[3 * j + 1] as f64, m[3 * j + 2] as f64]
    }))
}

/// The protocol, noise level and sample count of `eval` and `render`, checked: each bad value
/// is an error naming its flag and range.
fn checked_protocol(
    protocol: &str,
    observed: usize,
    noise: f64,
    samples: usize,
) -> Result<humanflow::motion::protocol::Protocol, String> {
    use humanflow::motion::window::WINDOW;
    let p = humanflow::motion::protocol::Protocol::parse(protocol, observed)
        .ok_or_else(|| format!("unknown protocol {protocol:?} (occ-l, occ-10, forecast)"))?;
    if protocol == "forecast" && !(1..WINDOW).contains(&observed) {
        return Err(format!(
            "--observed {observed}: the forecast protocol observes 1..={} of the {WINDOW} frames of a window",
            WINDOW - 1
        ));
    }
    if !(0.0..=10.0).contains(&noise) {
        return Err(format!(
            "--noise {noise}: the noise level must be in 0..=10"
        ));
    }
    if samples == 0 {
        return Err("--samples must be ≥ 1".into());
    }
    Ok(p)
}

#[allow(clippy::too_many_arguments)]
fn render(
    data: &std::path::Path,
    clip: Option<&str>,
    start: usize,
    protocol: &str,
    observed: usize,
    noise: f64,
    seed: u64,
    weights: Option<&std::path::Path>,
    samples: usize,
    split_file: &std::path::Path,
    fps: f64,
    output: &std::path::Path,
) -> Result<(), String> {
    use humanflow::motion::eval::EvalClip;
    let protocol_p = checked_protocol(protocol, observed, noise, samples)?;
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let files = match clip {
        Some(c) => vec![data.join(c)],
        None => humanflow::motion::input::find_motion_files(data).map_err(|e| e.to_string())?,
    };
    if files.is_empty() {
        return Err(format!("{}: no motion file found", data.display()));
    }
    // The mean pose of the observation: the weights' (SPEC §1), else the split's.
    let mut model = match weights {
        Some(w) => Some(model_method(w, samples, seed)?),
        None => None,
    };
    let mean: humanflow::motion::window::Frame = match weights {
        Some(w) => weights_mean_pose(w)?,
        None => humanflow::motion::eval::Split::load(split_file)?.1,
    };
    let weights_tag = weights
        .and_then(provenance::sha256_file)
        .map_or("baseline".to_string(), |h| format!("w{}", &h[..8]));
    let mut failed = Vec::new();
    for f in &files {
        let label = match clip {
            Some(c) => c.to_string(),
            None if data.is_dir() => f
                .strip_prefix(data)
                .unwrap_or(f)
                .to_string_lossy()
                .into_owned(),
            None => f
                .file_name()
                .map_or("clip".into(), |n| n.to_string_lossy().into_owned()),
        };
        let r = humanflow::motion::input::load_motion(f, &map, fps)
            .map_err(|e| e.to_string())
            .and_then(|m| {
                render_one(
                    &EvalClip::from_input(m),
                    &label,
                    RenderWindow {
                        start,
                        protocol: protocol_p,
                        noise,
                        seed,
                        mean: &mean,
                    },
                    model.as_mut(),
                    &weights_tag,
                    output,
                )
            });
        if let Err(e) = r {
            if files.len() == 1 {
                return Err(e);
            }
            eprintln!("error: {e}");
            failed.push(f.display().to_string());
        }
    }
    if !failed.is_empty() {
        return Err(format!(
            "{} of {} files could not be drawn: {}",
            failed.len(),
            files.len(),
            failed.join(", ")
        ));
    }
    Ok(())
}

/// The window to draw and how it is corrupted.
struct RenderWindow<'a> {
    start: usize,
    protocol: humanflow::motion::protocol::Protocol,
    noise: f64,
    seed: u64,
    mean: &'a humanflow::motion::window::Frame,
}

fn render_one(
    c: &humanflow::motion::eval::EvalClip,
    label: &str,
    w: RenderWindow,
    model: Option<&mut humanflow::tracking::TrackingMethod>,
    weights_tag: &str,
    output: &std::path::Path,
) -> Result<(), String> {
    use humanflow::motion::baselines::Baseline;
    use humanflow::motion::eval::Method;
    use humanflow::motion::render::{panel, strip, write_gif, Scene};
    use humanflow::motion::window::{build_observation, Frame, WINDOW};
    let RenderWindow {
        start,
        protocol,
        noise,
        seed,
        mean,
    } = w;
    if start + WINDOW > c.frames() {
        return Err(format!(
            "{}: {} frames at 10 fps, no 48-frame window starts at {start}",
            c.file(),
            c.frames()
        ));
    }
    if !c.complete(start..start + WINDOW) {
        return Err(format!(
            "{}: the file leaves joints unobserved in frames {start}..{}, so there is no ground truth to draw the protocol against",
            c.file(),
            start + WINDOW
        ));
    }
    let (clean, noisy) = c.clean_and_noisy(noise, seed).map_err(|e| e.to_string())?;
    let (gt, obs) = (&clean[start..start + WINDOW], &noisy[start..start + WINDOW]);
    let (visible, t_obs) = protocol.visibility(WINDOW, seed);
    let observation = build_observation(obs, &visible, t_obs, mean).map_err(|e| e.to_string())?;
    let with_model = model.is_some();
    let predicted: Vec<Vec<Frame>> = if let Some(m) = model {
        m.predict(&humanflow::motion::eval::WindowInput {
            observed: obs,
            visible: &visible,
            t_obs,
            observation: &observation,
            scene: None,
        })?
    } else {
        // Tracking: linear interpolation; forecasting: constant velocity (per-joint linear
        // extrapolation over 24 frames flies apart).
        let b = if t_obs < WINDOW {
            Baseline::ConstantVelocity
        } else {
            Baseline::Linear
        };
        vec![b.predict(obs, &visible, t_obs, &observation.transform, mean)]
    };
    let tr = &observation.transform;
    let canon = |f: &Frame| tr.frame_to_canonical(f);
    let frame_panel = |k: usize| {
        let truth = canon(&gt[k]);
        let o = canon(&obs[k]);
        let vis = observation.visible[k];
        let preds: Vec<Frame> = predicted.iter().map(|p| canon(&p[k])).collect();
        let scene = Scene {
            truth: Some(&truth),
            observed: Some((&o, &vis)),
            predicted: &preds,
        };
        let label = format!("t={}{}", k, if k >= t_obs { "*" } else { "" });
        panel(&scene, [truth[0][0], truth[0][1]], &label)
    };
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let base = [".bvh.gz", ".bvh", ".npz", ".npy"]
        .iter()
        .find_map(|e| label.strip_suffix(e))
        .unwrap_or(label)
        .replace(['/', '\\'], "_");
    let tag = match protocol {
        humanflow::motion::protocol::Protocol::OccL => "occ-l".to_string(),
        humanflow::motion::protocol::Protocol::Occ10 => "occ-10".to_string(),
        humanflow::motion::protocol::Protocol::Forecast { observed } => {
            format!("forecast{observed}")
        }
    };
    let stem = format!("{base}_{start}_{tag}_noise{noise}_seed{seed}_{weights_tag}");
    let keys: Vec<usize> = (0..WINDOW)
        .step_by(8)
        .chain(std::iter::once(WINDOW - 1))
        .collect();
    let png = output.join(format!("{stem}.png"));
    strip(&keys.iter().map(|&k| frame_panel(k)).collect::<Vec<_>>())
        .save(&png)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    let gif = output.join(format!("{stem}.gif"));
    write_gif(&gif, (0..WINDOW).map(frame_panel).collect(), 10)
        .map_err(|e| format!("{}: {e}", gif.display()))?;
    println!(
        "wrote {} and {} ({}; grey truth, blue observed, red {})",
        png.display(),
        gif.display(),
        protocol.name(),
        if with_model {
            "model samples"
        } else if t_obs < WINDOW {
            "constant-velocity baseline"
        } else {
            "linear baseline"
        }
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn fly(
    planner: &str,
    episodes: usize,
    seed: u64,
    data: &std::path::Path,
    split_file: &std::path::Path,
    max_steps: usize,
    noise: f64,
    occlusion: bool,
    weights: Option<&std::path::Path>,
    samples: usize,
    output: &std::path::Path,
) -> Result<(), String> {
    use humanflow::control::mav::{MavModel, MavParams};
    use humanflow::control::planners::{ForecastPlanner, PolicyPlanner};
    use humanflow::control::sim::{
        percentile, run_episode, sample_start_goal, DcBaseline, DcPlanner, Planner, SimSettings,
    };
    use humanflow::motion::protocol::uniform;
    if episodes == 0 {
        return Err("--episodes 0: a run of no episode measures nothing (≥ 1)".into());
    }
    if max_steps == 0 {
        return Err("--max-steps 0: an episode needs ≥ 1 step".into());
    }
    if !(0.0..=10.0).contains(&noise) {
        return Err(format!(
            "--noise {noise}: the noise level must be in 0..=10"
        ));
    }
    if samples == 0 {
        return Err("--samples must be ≥ 1".into());
    }
    let (split, mean) = humanflow::motion::eval::Split::load(split_file)?;
    let needs =
        || weights.ok_or_else(|| format!("planner {planner} needs --weights (a motion model)"));
    let mut p: Box<dyn Planner> = match planner {
        "dc-static" => Box::new(DcPlanner { kind: DcBaseline::Static, esdf: None }),
        "dc-cv" => Box::new(DcPlanner { kind: DcBaseline::ConstantVelocity, esdf: None }),
        "reachable" => Box::new(DcPlanner { kind: DcBaseline::Reachable, esdf: None }),
        "dc-forecast" => Box::new(ForecastPlanner::new(model_method(needs()?, 1, 0)?, mean)),
        "scenario" => Box::new(ForecastPlanner::new(model_method(needs()?, samples, 0)?, mean)),
        "policy" => {
            let gpu = Gpu::new().map_err(|e| e.to_string())?;
            let model = humanflow::HumanFlow::load(&gpu, &load_weights(needs()?)?)
                .map_err(|e| e.to_string())?;
            Box::new(PolicyPlanner::new(gpu, &model, mean).map_err(|e| e.to_string())?)
        }
        other => return Err(format!("unknown planner {other:?} (dc-static, dc-cv, reachable, dc-forecast, scenario, policy)")),
    };
    let settings = SimSettings {
        max_steps,
        occlusion,
        ..SimSettings::default()
    };
    let (clips, left) = load_clips(data, &split.val);
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    let long: Vec<_> = clips.iter().filter(|c| c.frames() > 40).collect();
    if long.is_empty() {
        return Err("no clip of more than 4 s to replay".into());
    }
    let model = MavModel::new(MavParams::default());
    let bar = progress::Progress::new(episodes as u64, &format!("{planner}: episodes"));
    let mut results = Vec::new();
    let mut first: Option<(
        humanflow::control::sim::Episode,
        Vec<humanflow::control::mpc::Joints>,
    )> = None;
    for e in 0..episodes {
        let clip = long[(uniform(seed, e as u64, 1, 0) * long.len() as f64) as usize];
        let joints = clip.joints(None).map_err(|e| e.to_string())?;
        let room = joints.len().saturating_sub(max_steps + 1);
        let start_frame = (uniform(seed, e as u64, 2, 0) * (room + 1) as f64) as usize;
        let human: Vec<_> = joints[start_frame..].to_vec();
        // Observation noise of level k through forward kinematics, as in the tracking protocols.
        let noisy = if noise > 0.0 {
            let mut n = humanflow::motion::protocol::GaussianPoseNoise {
                level: noise,
                seed: seed ^ e as u64,
                units_per_metre: 1.0 / clip.map().units,
            };
            Some(clip.joints(Some(&mut n)).map_err(|e| e.to_string())?[start_frame..].to_vec())
        } else {
            None
        };
        let (start, goal) = sample_start_goal(&human[0], seed ^ (e as u64) << 20, settings.margin);
        let mut ep = run_episode(
            p.as_mut(),
            &model,
            &human,
            noisy.as_deref(),
            start,
            goal,
            &settings,
        );
        ep.human_start = start_frame;
        if let Some(f) = &ep.failure {
            bar.suspend(|| eprintln!("episode {e} ({}): {f}", clip.file));
        }
        if first.is_none() {
            first = Some((ep.clone(), human.clone()));
        }
        results.push(ep);
        bar.inc(1);
    }
    bar.finish();
    let safe = results.iter().filter(|r| r.safe).count();
    let mut ttg: Vec<f64> = results.iter().filter_map(|r| r.time_to_goal).collect();
    ttg.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let solver_ms =
        1e3 * results.iter().map(|r| r.solver_time).sum::<f64>() / results.len().max(1) as f64;
    let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.1}"));
    let md = format!(
        "| Planner | episodes | collision-free | reached goal | time-to-goal p25 / p50 / p75 (s) | planning ms/step |\n|---|---|---|---|---|---|\n| {} | {} | {:.0} % | {} | {} / {} / {} | {:.1} |\n",
        p.name(),
        results.len(),
        100.0 * safe as f64 / results.len().max(1) as f64,
        ttg.len(),
        f(percentile(&ttg, 25.0)),
        f(percentile(&ttg, 50.0)),
        f(percentile(&ttg, 75.0)),
        solver_ms
    );
    println!("{md}");
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let json = serde_json::json!({"planner": p.name(), "seed": seed, "episodes": results});
    std::fs::write(
        output.join(format!("fly-{planner}.json")),
        serde_json::to_string_pretty(&json).unwrap(),
    )
    .map_err(|e| e.to_string())?;
    std::fs::write(output.join(format!("fly-{planner}.md")), &md).map_err(|e| e.to_string())?;
    if let Some((ep, human)) = first {
        let img = humanflow::control::picture::episode_views(&ep, &human);
        let png = output.join(format!("fly-{planner}-episode0.png"));
        img.save(&png)
            .map_err(|e| format!("{}: {e}", png.display()))?;
        println!(
            "wrote {} (top-down and side view of episode 0)",
            png.display()
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn make_policy_data(
    data: &std::path::Path,
    split_file: &std::path::Path,
    weights: &std::path::Path,
    items: usize,
    shard: &str,
    samples: usize,
    chunk: usize,
    seed: u64,
    output: &std::path::Path,
) -> Result<(), String> {
    use humanflow::control::mav::{MavModel, MavParams, NX};
    use humanflow::control::mpc::{solve, MpcSettings, ScenarioProblem};
    use humanflow::control::sim::sample_start_goal;
    use humanflow::motion::protocol::uniform;
    use humanflow::motion::window::{build_observation, WINDOW};
    let (si, sn) = shard
        .split_once('/')
        .and_then(|(a, b)| Some((a.parse::<usize>().ok()?, b.parse::<usize>().ok()?)))
        .filter(|(a, b)| *b > 0 && a < b)
        .ok_or_else(|| format!("--shard {shard:?} must be i/n with 0 ≤ i < n"))?;
    if chunk == 0 || samples == 0 {
        return Err("--chunk and --samples must be ≥ 1".into());
    }
    if items == 0 {
        return Err("--items 0: a run that writes no item is an error (≥ 1)".into());
    }
    let (split, mean) = humanflow::motion::eval::Split::load(split_file)?;
    let (clips, left) = load_clips(data, &split.train);
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    let clips: Vec<_> = clips.into_iter().filter(|c| c.frames() >= WINDOW).collect();
    if clips.is_empty() {
        return Err("no training clip of 48 frames or more".into());
    }
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let wf = load_weights(weights)?;
    let model = humanflow::HumanFlow::load(&gpu, &wf).map_err(|e| e.to_string())?;
    let m = model.motion().map_err(|e| e.to_string())?;
    let c = m.config().clone();
    let horizon = 20usize.min(WINDOW - 1);
    let t_obs = WINDOW - horizon;
    let grid = vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()];
    let z_scene = model.encode_scene(&gpu, &grid).map_err(|e| e.to_string())?;
    let mav = MavModel::new(MavParams::default());
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let mine: Vec<usize> = (0..items).filter(|k| k % sn == si).collect();
    let bar = progress::Progress::new(mine.len() as u64, &format!("shard {si}/{sn}: items"));
    let (mut written, mut resumed, mut failed) = (0usize, 0usize, 0usize);
    for (ci, group) in mine.chunks(chunk).enumerate() {
        let stem = output.join(format!("policy-data-{si}of{sn}-{ci:05}"));
        let file = stem.with_extension("safetensors");
        if file.exists() {
            resumed += group.len();
            bar.inc(group.len() as u64);
            continue;
        }
        let (mut zn, mut zs, mut st, mut ctrl, mut ids) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut failures = Vec::new();
        for &item in group {
            let u = |k: u64| uniform(seed, item as u64, k, 3);
            let clip = &clips[(u(0) * clips.len() as f64) as usize];
            let joints = clip.joints(None).map_err(|e| e.to_string())?;
            let start = (u(1) * (joints.len() - WINDOW + 1) as f64) as usize;
            let window = &joints[start..start + WINDOW];
            let visible = vec![[true; 22]; WINDOW];
            let obs = build_observation(window, &visible, t_obs, &mean)
                .map_err(|e| format!("{}: {e}", clip.file))?;
            let z = model
                .encode_noisy(&gpu, &obs.encoder_input())
                .map_err(|e| e.to_string())?;
            let zrep: Vec<f32> = z.iter().copied().cycle().take(samples * z.len()).collect();
            let (_, motion) = model
                .sample(
                    &gpu,
                    &zrep,
                    &z_scene,
                    None,
                    seed ^ (item as u64).wrapping_mul(0x9E37_79B9),
                )
                .map_err(|e| e.to_string())?;
            let futures: Vec<Vec<[[f64; 3]; 22]>> = (0..samples)
                .map(|s| {
                    (t_obs..WINDOW)
                        .map(|k| {
                            let mut f = [[0.0; 3]; 22];
                            for (j, p) in f.iter_mut().enumerate() {
                                let o = ((s * WINDOW + k) * 22 + j) * 3;
                                *p = obs.transform.to_world([
                                    motion[o] as f64,
                                    motion[o + 1] as f64,
                                    motion[o + 2] as f64,
                                ]);
                            }
                            f
                        })
                        .collect()
                })
                .collect();
            let (p0, goal) = sample_start_goal(&window[t_obs - 1], seed ^ item as u64, 0.5);
            let mut x0 = [0.0; NX];
            x0[..3].copy_from_slice(&p0);
            // A small initial horizontal velocity.
            x0[3] = 0.5 * (u(3) - 0.5);
            x0[4] = 0.5 * (u(4) - 0.5);
            let problem = ScenarioProblem {
                model: &mav,
                x0,
                goal,
                horizon,
                humans: &futures,
                esdf: None,
                margin: 0.5,
                growth: &[],
            };
            match solve(&problem, &MpcSettings::default()) {
                Ok(sol) if sol.certified => {
                    zn.extend_from_slice(&z);
                    zs.extend_from_slice(&z_scene);
                    st.extend([goal[0] - p0[0], goal[1] - p0[1], goal[2] - p0[2], x0[3], x0[4], x0[5], x0[6], x0[7]].map(|v| v as f32));
                    ctrl.extend(sol.controls.iter().flatten().map(|&v| v as f32));
                    ids.push(item as i64);
                }
                Ok(sol) => failures.push(serde_json::json!({"item": item, "reason": format!("not certified: min joint distance {:.3} m", sol.min_joint_distance)})),
                Err(e) => failures.push(serde_json::json!({"item": item, "reason": e.to_string()})),
            }
            bar.inc(1);
        }
        let n = ids.len();
        failed += failures.len();
        written += n;
        let (tok, d) = (c.latent_tokens, c.latent_dim);
        let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let (b_zn, b_zs, b_st, b_ct) = (bytes(&zn), bytes(&zs), bytes(&st), bytes(&ctrl));
        let b_id: Vec<u8> = ids.iter().flat_map(|x| x.to_le_bytes()).collect();
        let views = vec![
            (
                "z_noisy",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![n, tok, d],
                    &b_zn,
                )
                .map_err(|e| e.to_string())?,
            ),
            (
                "z_scene",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![n, z_scene.len()],
                    &b_zs,
                )
                .map_err(|e| e.to_string())?,
            ),
            (
                "state",
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![n, 8], &b_st)
                    .map_err(|e| e.to_string())?,
            ),
            (
                "controls",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![n, samples, horizon, 3],
                    &b_ct,
                )
                .map_err(|e| e.to_string())?,
            ),
            (
                "item",
                safetensors::tensor::TensorView::new(safetensors::Dtype::I64, vec![n], &b_id)
                    .map_err(|e| e.to_string())?,
            ),
        ];
        let meta = std::collections::HashMap::from([
            ("format".to_string(), "humanflow-policy-data".to_string()),
            (
                "state".to_string(),
                "goal − position (3, body frame, yaw 0), velocity (3), pitch, roll".to_string(),
            ),
            (
                "failures".to_string(),
                serde_json::to_string(&failures).unwrap(),
            ),
        ]);
        let tmp = stem.with_extension("partial");
        safetensors::serialize_to_file(views, Some(meta), &tmp).map_err(|e| e.to_string())?;
        std::fs::rename(&tmp, &file).map_err(|e| e.to_string())?;
        for f in &failures {
            bar.suspend(|| eprintln!("item {}: {}", f["item"], f["reason"].as_str().unwrap_or("")));
        }
    }
    bar.finish();
    println!("shard {si}/{sn}: {written} items written, {failed} failed (listed in each file's metadata), {resumed} already done");
    Ok(())
}
