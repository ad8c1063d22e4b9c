//! `humanflow make-train-data`: the motion model's training material, written by the engine's
//! own observation code (see `humanflow_lab::training`).

use std::path::PathBuf;

use humanflow_lab::jobs::TrainDataJob;
use humanflow_lab::report::Report;

use super::SceneArg;
use crate::CliResult;

/// `train` or `val`: which clips of the split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// Its training clips.
    Train,
    /// Its validation clips.
    Val,
}

/// Arguments of `make-train-data`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of clips the split's names are relative to (for example the Bandai Namco
    /// clips).
    #[arg(long)]
    data: PathBuf,
    /// Split file: its training clips (or, with --part val, its validation clips).
    #[arg(long, default_value = "weights/splits/bandai.json")]
    split: PathBuf,
    /// Which clips of the split.
    #[arg(long, value_enum, default_value = "train")]
    part: Part,
    /// Output folder of the shards.
    #[arg(short, long, default_value = "out/train-data")]
    output: PathBuf,
    /// Frames between window starts (≥ 1).
    #[arg(long, default_value_t = 6)]
    stride: usize,
    /// Corrupted copies per window (≥ 1).
    #[arg(long, default_value_t = 4)]
    variants: usize,
    /// Pose-noise level at full augmentation strength.
    #[arg(long, default_value_t = 5.0)]
    max_noise: f64,
    /// Build scenes around the motion (else every grid is unknown).
    #[arg(long, value_enum, default_value = "synthetic")]
    scenes: SceneArg,
    /// Room scans (PCD, PLY or OBJ, sensor at the origin) to place around the motion, beside
    /// the synthetic boxes; repeat the flag for several.
    #[arg(long)]
    room: Vec<PathBuf>,
    /// Clips per shard file.
    #[arg(long, default_value_t = 32)]
    clips_per_shard: usize,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Augment with the default's recipe: each copy of a clip (variant) on a random body in
    /// 75 % of the copies (bone groups ×0.8–1.25, hips 6–17 cm from the pelvis, statures
    /// 1.45–2.0 m), mirrored in 50 %, at another speed (0.7–1.4×) in 50 %. The three shares
    /// can be set apart with --p-body, --p-mirror and --p-speed (without --augment they start
    /// from 0).
    #[arg(long)]
    augment: bool,
    /// Share of copies on a random body (0–1).
    #[arg(long)]
    p_body: Option<f64>,
    /// Share of mirrored copies (0–1).
    #[arg(long)]
    p_mirror: Option<f64>,
    /// Share of copies at another speed (0–1), log-uniform in --speed-range.
    #[arg(long)]
    p_speed: Option<f64>,
    /// Speed range LOW:HIGH of those copies.
    #[arg(long, default_value = "0.7:1.4")]
    speed_range: String,
    /// Take the observations' mean pose from this engine file (the weights a fine-tune starts
    /// from, SPEC §1) instead of from the split.
    #[arg(long)]
    weights: Option<PathBuf>,
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    let job = TrainDataJob {
        data: a.data,
        split: a.split,
        validation: a.part == Part::Val,
        output: a.output,
        stride: a.stride,
        variants: a.variants,
        max_noise: a.max_noise,
        scenes: a.scenes == SceneArg::Synthetic,
        rooms: a.room,
        clips_per_shard: a.clips_per_shard,
        threads: a.threads,
        seed: a.seed,
        augment: a.augment,
        p_body: a.p_body,
        p_mirror: a.p_mirror,
        p_speed: a.p_speed,
        speed_range: a.speed_range,
        weights: a.weights,
    };
    println!("{}", job.run(report)?);
    Ok(())
}
