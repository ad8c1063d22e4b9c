//! `humanflow`: the command line around the engine.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod convert;
mod eval;
mod fly;
mod policy_data;
mod progress;
mod provenance;
mod render;
mod split;
mod track;
mod train_data;

/// What a subcommand fails with: any typed error of the library, or a message of the CLI's own
/// (a bad flag), printed as `error: …` with the exit status 1.
pub type CliError = Box<dyn std::error::Error + Send + Sync>;
/// A subcommand's result.
pub type CliResult<T = ()> = Result<T, CliError>;

/// The shipped default weights.
pub const DEFAULT_WEIGHTS: &str = "weights/humanflow-default.safetensors.gz";
/// The shipped policy weights (the flow-matching MAV policy).
pub const DEFAULT_POLICY: &str = "weights/humanflow-policy.safetensors.gz";
/// The motion model whose latents the shipped policy was trained on (`fly`'s default motion
/// weights): the policy reads its E_B and E_S. Since 2026-12-22 the default itself.
pub const DEFAULT_POLICY_MOTION: &str = DEFAULT_WEIGHTS;

/// Load a weights file; say on stderr when it carries no training record (test fixtures with
/// random weights), so that nobody reads its numbers as a model's.
pub fn load_weights(path: &std::path::Path) -> CliResult<humanflow::weights::Weights> {
    // The default path is relative to the repository; from elsewhere, look beside the crate.
    let fallback = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let path = if !path.exists()
        && [DEFAULT_WEIGHTS, DEFAULT_POLICY]
            .iter()
            .any(|d| path == std::path::Path::new(d))
        && fallback.exists()
    {
        fallback.as_path()
    } else {
        path
    };
    let w = humanflow::weights::Weights::load(path)?;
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
    Split(split::Args),
    /// Tracking evaluation like the paper's Table I: baselines, and the model when --weights
    /// is given, on every motion file under --data, or on a split's validation clips with
    /// --split. Writes JSON and Markdown.
    Eval(eval::Args),
    /// Closed-loop MAV navigation among replayed human motion; prints a table like the paper's
    /// Table III and draws top-down and side views of the first episode.
    Fly(fly::Args),
    /// Offline training data for the policy: for training windows, HumanFlow's S futures, a
    /// sampled MAV start and goal near the human, and the scenario-MPC controls; written in
    /// safetensors chunks, resumable, spread over machines with --shard i/n.
    MakePolicyData(policy_data::Args),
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
    Render(render::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The docs' test (tests/cli/readme.rs) checks every documented command's arguments this way,
    // without running it.
    if std::env::var_os("HUMANFLOW_CHECK_ARGS").is_some() {
        println!("arguments parse");
        return ExitCode::SUCCESS;
    }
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
        Command::Split(a) => report(split::run(a)),
        Command::Render(a) => report(render::run(a)),
        Command::Fly(a) => report(fly::run(a)),
        Command::MakePolicyData(a) => report(policy_data::run(a)),
        Command::Eval(a) => report(eval::run(a)),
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

/// Run `one` on every file; a single file's error is the command's, and in a folder every
/// failure is said on stderr, the others go on, and the command fails at the end naming them.
fn for_each_file(
    files: &[std::path::PathBuf],
    done: &str,
    mut one: impl FnMut(&std::path::Path) -> CliResult,
) -> CliResult {
    let mut failed = Vec::new();
    for f in files {
        if let Err(e) = one(f) {
            if files.len() == 1 {
                return Err(e);
            }
            eprintln!("error: {e}");
            failed.push(f.display().to_string());
        }
    }
    if !failed.is_empty() {
        return Err(format!(
            "{} of {} files could not be {done}: {}",
            failed.len(),
            files.len(),
            failed.join(", ")
        )
        .into());
    }
    Ok(())
}

/// What names a file's outputs: its path below `root` when `root` is a folder (so that equal
/// names in different subfolders never collide), else its file name; without the motion
/// extension, `/` as `_`.
fn output_label(root: &std::path::Path, f: &std::path::Path) -> String {
    let name = if root.is_dir() {
        f.strip_prefix(root)
            .unwrap_or(f)
            .to_string_lossy()
            .into_owned()
    } else {
        f.file_name()
            .map_or("input".into(), |n| n.to_string_lossy().into_owned())
    };
    [".bvh.gz", ".bvh", ".npz", ".npy"]
        .iter()
        .find_map(|e| name.strip_suffix(e))
        .unwrap_or(&name)
        .replace(['/', '\\'], "_")
}

fn report(r: CliResult) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A scan's points; points with a non-finite coordinate are left out, and said so on stderr.
/// Room scans to place around motion (`--room` of eval, make-train-data, fly,
/// make-policy-data), each named by its file stem.
/// The scene points within `reach` metres (in x and y) of any of `path`'s points, at most
/// `most` of them, evenly taken: what the pictures and recordings draw of a scene.
fn points_near(points: &[[f64; 3]], path: &[[f64; 2]], reach: f64, most: usize) -> Vec<[f64; 3]> {
    let close: Vec<[f64; 3]> = points
        .iter()
        .filter(|q| {
            path.iter()
                .any(|p| (q[0] - p[0]).abs() <= reach && (q[1] - p[1]).abs() <= reach)
        })
        .copied()
        .collect();
    let every = close.len().div_ceil(most).max(1);
    close.into_iter().step_by(every).collect()
}

fn load_rooms(paths: &[std::path::PathBuf]) -> CliResult<Vec<humanflow_lab::synth::RoomScan>> {
    paths
        .iter()
        .map(|r| {
            let pts = load_scan_points(r)?;
            let name = r
                .file_stem()
                .map_or("room".into(), |s| s.to_string_lossy().into_owned());
            humanflow_lab::synth::RoomScan::new(&name, &pts)
                .ok_or_else(|| format!("{}: fewer than 100 finite points", r.display()).into())
        })
        .collect()
}

fn load_scan_points(path: &std::path::Path) -> CliResult<Vec<[f32; 3]>> {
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
        return Err(format!("{}: the scan has no finite point", path.display()).into());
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
        Vec<humanflow_lab::eval::EvalClip>,
        Vec<humanflow_lab::eval::LeftOut>,
        usize,
    ),
    CliError,
> {
    let files = humanflow::motion::input::find_motion_files(data)?;
    if files.is_empty() {
        return Err(format!(
            "{}: no motion file (.bvh, .bvh.gz, .npy, .npz) found",
            data.display()
        )
        .into());
    }
    let named: Vec<_> = files
        .iter()
        .map(|f| (f.clone(), f.display().to_string()))
        .collect();
    let (clips, left) = load_eval_files(&named, fps);
    Ok((clips, left, files.len()))
}

fn load_clips(
    data: &std::path::Path,
    names: &[String],
) -> (
    Vec<humanflow::motion::clip::SkeletalClip>,
    Vec<humanflow_lab::eval::LeftOut>,
) {
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let bar = progress::Progress::new(names.len() as u64, "loading clips");
    let mut clips = Vec::new();
    let mut left = Vec::new();
    for n in names {
        match humanflow::motion::clip::SkeletalClip::load(data.join(n), &map) {
            Ok(c) => clips.push(c),
            Err(e) => left.push(humanflow_lab::eval::LeftOut {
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
    Vec<humanflow_lab::eval::EvalClip>,
    Vec<humanflow_lab::eval::LeftOut>,
) {
    let files: Vec<_> = names.iter().map(|n| (data.join(n), n.clone())).collect();
    load_eval_files(&files, fps)
}

/// Files (path, name to report) as evaluation clips; the ones that do not load are listed with
/// why.
fn load_eval_files(
    files: &[(std::path::PathBuf, String)],
    fps: f64,
) -> (
    Vec<humanflow_lab::eval::EvalClip>,
    Vec<humanflow_lab::eval::LeftOut>,
) {
    let map = humanflow::motion::skeleton::JointMap::bandai();
    let bar = progress::Progress::new(files.len() as u64, "loading clips");
    let (mut clips, mut left, mut assumed) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (path, name)) in files.iter().enumerate() {
        match humanflow::motion::input::load_motion(path, &map, fps) {
            Ok(m) => {
                if m.fps_assumed.is_some() {
                    assumed.push(name.clone());
                }
                clips.push(humanflow_lab::eval::EvalClip::from_input(m))
            }
            Err(e) => left.push(humanflow_lab::eval::LeftOut {
                clip: name.clone(),
                reason: e.to_string(),
            }),
        }
        bar.set(i as u64 + 1);
    }
    bar.finish();
    if !assumed.is_empty() {
        let shown: Vec<&str> = assumed.iter().take(3).map(String::as_str).collect();
        eprintln!(
            "note: {} of the joint arrays store no frame rate and were read at {fps} fps (--fps): {}{}",
            assumed.len(),
            shown.join(", "),
            if assumed.len() > 3 { ", …" } else { "" }
        );
    }
    (clips, left)
}

/// The model as an evaluation method, from a weights file read once (see
/// `humanflow::tracking::TrackingMethod`).
fn model_method(
    wf: &humanflow::weights::Weights,
    samples: usize,
    first_seed: u64,
) -> CliResult<humanflow::tracking::TrackingMethod> {
    let gpu = Gpu::new()?;
    let model = humanflow::HumanFlow::load(&gpu, wf)?;
    let m = model.motion()?;
    Ok(humanflow::tracking::TrackingMethod::new(
        gpu, m, samples, first_seed,
    )?)
}

/// The mean pose a weights file holds (SPEC §1), as a frame; `path` names the file in errors.
pub(crate) fn weights_mean_pose(
    wf: &humanflow::weights::Weights,
    path: &std::path::Path,
) -> CliResult<humanflow::motion::window::Frame> {
    let m = wf.get("mean_pose")?.to_vec();
    if m.len() != 3 * humanflow::motion::skeleton::J {
        return Err(format!(
            "{}: mean_pose holds {} values, not 66",
            path.display(),
            m.len()
        )
        .into());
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
) -> CliResult<humanflow_lab::protocol::Protocol> {
    use humanflow::motion::window::WINDOW;
    let p = humanflow_lab::protocol::Protocol::parse(protocol, observed)
        .ok_or_else(|| format!("unknown protocol {protocol:?} (occ-l, occ-10, forecast)"))?;
    if protocol == "forecast" && !(1..WINDOW).contains(&observed) {
        return Err(format!(
            "--observed {observed}: the forecast protocol observes 1..={} of the {WINDOW} frames of a window",
            WINDOW - 1
        ).into());
    }
    if !(0.0..=10.0).contains(&noise) {
        return Err(format!("--noise {noise}: the noise level must be in 0..=10").into());
    }
    if samples == 0 {
        return Err("--samples must be ≥ 1".into());
    }
    Ok(p)
}
