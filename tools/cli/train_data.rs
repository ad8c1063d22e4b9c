//! `humanflow make-train-data`: the motion model's training material, written by the engine's
//! own observation code (see `humanflow::training`).

use crate::CliResult;

use std::path::PathBuf;

use humanflow::motion::split::Split;
use humanflow::training::{write_dataset, TrainDataSettings};
use humanflow::weights::config::SceneConfig;

/// Arguments of `make-train-data`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of clips the split's names are relative to.
    #[arg(long, default_value = "../shared/data")]
    data: PathBuf,
    /// Split file: its training clips (or, with --part val, its validation clips).
    #[arg(long, default_value = "weights/splits/bandai.json")]
    split: PathBuf,
    /// Which clips of the split: train or val.
    #[arg(long, default_value = "train")]
    part: String,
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
    #[arg(long, default_value = "synthetic")]
    scenes: String,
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
}

/// Run it.
pub fn run(a: Args) -> CliResult {
    if a.stride == 0 {
        return Err("--stride must be ≥ 1".into());
    }
    if a.variants == 0 {
        return Err("--variants must be ≥ 1".into());
    }
    if !(a.max_noise >= 0.0 && a.max_noise.is_finite()) {
        return Err(format!("--max-noise {} must be a finite level ≥ 0", a.max_noise).into());
    }
    if a.clips_per_shard == 0 || a.threads == 0 {
        return Err("--clips-per-shard and --threads must be ≥ 1".into());
    }
    let scenes = match a.scenes.as_str() {
        "synthetic" => true,
        "none" => false,
        s => return Err(format!("--scenes {s:?}: expected synthetic or none").into()),
    };
    let (split, mean) = Split::load(&a.split)?;
    if split.train.is_empty() {
        return Err(format!(
            "{}: the split has no training clips, so no mean pose",
            a.split.display()
        )
        .into());
    }
    let names = match a.part.as_str() {
        "train" => &split.train,
        "val" => &split.val,
        p => return Err(format!("--part {p:?}: expected train or val").into()),
    };
    let (clips, left) = crate::load_clips(&a.data, names);
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    if clips.is_empty() {
        return Err(format!(
            "no clip of the split's {} part loads from {}",
            a.part,
            a.data.display()
        )
        .into());
    }
    let rooms = crate::load_rooms(&a.room)?;
    let settings = TrainDataSettings {
        stride: a.stride,
        variants: a.variants,
        max_noise: a.max_noise,
        scenes,
        seed: a.seed,
        ..TrainDataSettings::default()
    };
    let bar = crate::progress::Progress::new(clips.len() as u64, "clips");
    let summary = write_dataset(
        &clips,
        &settings,
        &mean,
        &SceneConfig::spec_default(),
        &rooms,
        &a.output,
        a.clips_per_shard,
        a.threads,
        &|d| bar.set(d as u64),
    )?;
    bar.finish();
    for s in &summary.short {
        eprintln!("left out: {s}: shorter than a 48-frame window");
    }
    if summary.written + summary.resumed == 0 {
        return Err("no shard written: no clip has a 48-frame window".into());
    }
    println!(
        "{}: {} shards written ({} samples), {} already there",
        a.output.display(),
        summary.written,
        summary.samples,
        summary.resumed
    );
    Ok(())
}
