//! `humanflow render`: pictures of truth, observation and prediction for windows of the
//! user's files.

use std::path::PathBuf;

use humanflow_lab::jobs::RenderJob;
use humanflow_lab::report::Report;

use super::ProtocolArg;
use crate::CliResult;

/// Arguments of `render`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of clips.
    #[arg(long)]
    data: PathBuf,
    /// The clip, relative to --data; without it, --data is a motion file or a folder of
    /// them (any mix of .bvh, .bvh.gz, .npy, .npz), each drawn in turn.
    #[arg(long)]
    clip: Option<String>,
    /// First frame (10 fps) of the 48-frame window.
    #[arg(long, default_value_t = 0)]
    start: usize,
    /// The protocol: which joints are hidden.
    #[arg(long, value_enum, default_value = "occ-10")]
    protocol: ProtocolArg,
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
    weights: Option<PathBuf>,
    /// Samples drawn from the model.
    #[arg(long, default_value_t = 3)]
    samples: usize,
    /// Split file: the mean pose when no --weights are given (with weights, theirs).
    #[arg(long, default_value = "weights/splits/bandai.json")]
    split: PathBuf,
    /// Frame rate of .npy files (and .npz files without an fps entry).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Output folder.
    #[arg(short, long, default_value = "out/render")]
    output: PathBuf,
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    let job = RenderJob {
        data: a.data,
        clip: a.clip,
        start: a.start,
        protocol: a.protocol.name(),
        observed: a.observed,
        noise: a.noise,
        seed: a.seed,
        weights: a.weights,
        samples: a.samples,
        split: a.split,
        fps: a.fps,
        output: a.output,
    };
    job.run(report, &mut |line| println!("{line}"))?;
    Ok(())
}
