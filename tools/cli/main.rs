//! `humanflow`: the command line around the engine. Each command's file declares its flags,
//! builds the job of a library crate, runs it and prints what it returns.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod commands;
mod progress;

use commands::*;

/// What a subcommand fails with: any typed error of the libraries, printed as `error: …` with
/// the exit status 1.
pub type CliError = Box<dyn std::error::Error + Send + Sync>;
/// A subcommand's result.
pub type CliResult<T = ()> = Result<T, CliError>;

/// The shipped default weights.
pub const DEFAULT_WEIGHTS: &str = humanflow::api::DEFAULT_WEIGHTS_FILE;
/// The shipped policy weights (the flow-matching MAV policy).
pub const DEFAULT_POLICY: &str = humanflow_navigation::DEFAULT_POLICY_FILES.0;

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
    Info(info::Args),
    /// Check the engine against a golden file written by `tools/export.py --golden` (or by your
    /// own reference): runs every group the file holds and prints the max abs and relative
    /// error of each output; exits non-zero above the tolerance.
    Verify(verify::Args),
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
    let report = progress::Bars::new();
    let r = match cli.command {
        Command::Info(a) => info::run(a),
        Command::Verify(a) => return verify::run(a),
        Command::Split(a) => split::run(a, &report),
        Command::Eval(a) => eval::run(a, &report),
        Command::Fly(a) => fly::run(a, &report),
        Command::MakePolicyData(a) => policy_data::run(a, &report),
        Command::MakeTrainData(a) => train_data::run(a, &report),
        Command::Convert(a) => convert::run(a),
        Command::Track(a) => track::run(a, &report),
        Command::Render(a) => render::run(a, &report),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
