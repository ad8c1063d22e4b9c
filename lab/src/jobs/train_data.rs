//! The motion model's training material from a split's clips: [`TrainDataJob::run`], behind
//! `humanflow make-train-data` (see [`crate::training`]).

use std::path::PathBuf;

use humanflow::weights::config::SceneConfig;

use crate::body::Augment;
use crate::inputs::{self, bad, load_weights, weights_mean_pose};
use crate::report::Report;
use crate::split::Split;
use crate::training::{write_dataset, TrainDataSettings};
use crate::Result;

/// What to write; the fields are `make-train-data`'s flags.
#[derive(Debug, Clone)]
pub struct TrainDataJob {
    /// Folder the split's names are relative to.
    pub data: PathBuf,
    /// Split file.
    pub split: PathBuf,
    /// Its validation clips instead of its training clips.
    pub validation: bool,
    /// Output folder of the shards.
    pub output: PathBuf,
    /// Frames between window starts.
    pub stride: usize,
    /// Corrupted copies per window.
    pub variants: usize,
    /// Pose-noise level at full augmentation strength.
    pub max_noise: f64,
    /// Scenes built around the motion (else every grid unknown).
    pub scenes: bool,
    /// Room scans to place around the motion.
    pub rooms: Vec<PathBuf>,
    /// Clips per shard file.
    pub clips_per_shard: usize,
    /// Worker threads.
    pub threads: usize,
    /// Seed.
    pub seed: u64,
    /// Start from the default recipe's augmentation (else from none).
    pub augment: bool,
    /// Share of copies on a random body, over the recipe's.
    pub p_body: Option<f64>,
    /// Share of mirrored copies, over the recipe's.
    pub p_mirror: Option<f64>,
    /// Share of copies at another speed, over the recipe's.
    pub p_speed: Option<f64>,
    /// Speed range `LOW:HIGH` of those copies.
    pub speed_range: String,
    /// The observations' mean pose from this engine file instead of from the split.
    pub weights: Option<PathBuf>,
}

impl TrainDataJob {
    /// The augmentation asked for; errors name the flag.
    fn augmentation(&self) -> Result<Augment> {
        let base = if self.augment {
            Augment::TRAINING
        } else {
            Augment::NONE
        };
        let range = self
            .speed_range
            .split_once(':')
            .and_then(|(l, h)| Some([l.trim().parse::<f64>().ok()?, h.trim().parse::<f64>().ok()?]))
            .ok_or_else(|| {
                bad(format!(
                    "--speed-range {:?}: expected LOW:HIGH, e.g. 0.7:1.4",
                    self.speed_range
                ))
            })?;
        let out = Augment {
            p_body: self.p_body.unwrap_or(base.p_body),
            p_mirror: self.p_mirror.unwrap_or(base.p_mirror),
            p_speed: self.p_speed.unwrap_or(base.p_speed),
            speed: range,
            ..base
        };
        for (flag, p) in [
            ("--p-body", self.p_body),
            ("--p-mirror", self.p_mirror),
            ("--p-speed", self.p_speed),
        ] {
            if let Some(p) = p.filter(|p| !(0.0..=1.0).contains(p)) {
                return Err(bad(format!("{flag} {p}: must be within 0–1")));
            }
        }
        out.check()
            .map_err(|e| bad(format!("--speed-range {:?}: {e}", self.speed_range)))?;
        Ok(out)
    }

    /// Write the shards (finished ones are kept: a rerun resumes); returns the line for the
    /// user.
    pub fn run(&self, report: &dyn Report) -> Result<String> {
        if self.stride == 0 {
            return Err(bad("--stride must be ≥ 1"));
        }
        if self.variants == 0 {
            return Err(bad("--variants must be ≥ 1"));
        }
        if !(self.max_noise >= 0.0 && self.max_noise.is_finite()) {
            return Err(bad(format!(
                "--max-noise {} must be a finite level ≥ 0",
                self.max_noise
            )));
        }
        if self.clips_per_shard == 0 || self.threads == 0 {
            return Err(bad("--clips-per-shard and --threads must be ≥ 1"));
        }
        let augment = self.augmentation()?;
        let (split, mean) = Split::load(&self.split)?;
        let mean = match &self.weights {
            Some(w) => weights_mean_pose(&load_weights(w, report)?, w)?,
            None => mean,
        };
        if split.train.is_empty() {
            return Err(bad(format!(
                "{}: the split has no training clips, so no mean pose",
                self.split.display()
            )));
        }
        let (part, names) = if self.validation {
            ("val", &split.val)
        } else {
            ("train", &split.train)
        };
        let (clips, left) = inputs::load_clips(&self.data, names, report);
        for l in &left {
            report.say(&format!("left out: {}: {}", l.clip, l.reason));
        }
        if clips.is_empty() {
            return Err(bad(format!(
                "no clip of the split's {part} part loads from {}",
                self.data.display()
            )));
        }
        let rooms = inputs::load_rooms(&self.rooms, report)?;
        let settings = TrainDataSettings {
            stride: self.stride,
            variants: self.variants,
            max_noise: self.max_noise,
            scenes: self.scenes,
            seed: self.seed,
            augment,
            ..TrainDataSettings::default()
        };
        let stage = report.stage("clips", clips.len() as u64);
        let summary = write_dataset(
            &clips,
            &settings,
            &mean,
            &SceneConfig::spec_default(),
            &rooms,
            &self.output,
            self.clips_per_shard,
            self.threads,
            &|d| stage.set(d as u64),
        )?;
        drop(stage);
        for s in &summary.short {
            report.say(&format!("left out: {s}: shorter than a 48-frame window"));
        }
        if summary.written + summary.resumed == 0 {
            return Err(bad("no shard written: no clip has a 48-frame window"));
        }
        Ok(format!(
            "{}: {} shards written ({} samples), {} already there",
            self.output.display(),
            summary.written,
            summary.samples,
            summary.resumed
        ))
    }
}
