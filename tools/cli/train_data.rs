//! `humanflow make-train-data`: the motion model's training material, written by the engine's
//! own observation code (see `humanflow_lab::training`).

use crate::CliResult;

use std::path::PathBuf;

use humanflow::weights::config::SceneConfig;
use humanflow_lab::split::Split;
use humanflow_lab::training::{write_dataset, TrainDataSettings};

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

/// The augmentation the flags ask for; errors name the flag.
fn augment(a: &Args) -> Result<humanflow_lab::body::Augment, String> {
    use humanflow_lab::body::Augment;
    let base = if a.augment {
        Augment::TRAINING
    } else {
        Augment::NONE
    };
    let range = a
        .speed_range
        .split_once(':')
        .and_then(|(l, h)| Some([l.trim().parse::<f64>().ok()?, h.trim().parse::<f64>().ok()?]))
        .ok_or_else(|| {
            format!(
                "--speed-range {:?}: expected LOW:HIGH, e.g. 0.7:1.4",
                a.speed_range
            )
        })?;
    let out = Augment {
        p_body: a.p_body.unwrap_or(base.p_body),
        p_mirror: a.p_mirror.unwrap_or(base.p_mirror),
        p_speed: a.p_speed.unwrap_or(base.p_speed),
        speed: range,
        ..base
    };
    for (flag, p) in [
        ("--p-body", a.p_body),
        ("--p-mirror", a.p_mirror),
        ("--p-speed", a.p_speed),
    ] {
        if let Some(p) = p {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{flag} {p}: must be within 0–1"));
            }
        }
    }
    out.check()
        .map_err(|e| format!("--speed-range {:?}: {e}", a.speed_range))?;
    Ok(out)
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
    let augment = augment(&a)?;
    let (split, mean) = Split::load(&a.split)?;
    let mean = match &a.weights {
        Some(w) => {
            let wf = crate::load_weights(w)?;
            crate::weights_mean_pose(&wf, w)?
        }
        None => mean,
    };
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
        augment,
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
