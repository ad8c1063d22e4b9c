//! `humanflow eval`: the tracking evaluation (Table I) of the baselines and the model on the
//! user's files or a split.

use std::path::PathBuf;

use humanflow_lab::jobs::EvalJob;
use humanflow_lab::report::Report;

use super::{ProtocolArg, SceneArg};
use crate::CliResult;

/// Arguments of `eval`.
#[derive(clap::Args)]
pub struct Args {
    /// A motion file or a folder of them (searched recursively): .bvh, .bvh.gz, .npy and
    /// .npz in any mix (joint arrays at --noise 0 only: pose noise needs rotations).
    #[arg(long)]
    data: PathBuf,
    /// The protocol: which joints are hidden.
    #[arg(long, value_enum, default_value = "occ-l")]
    protocol: ProtocolArg,
    /// Noise level k: k° on rotations, k cm on the root (0 for none).
    #[arg(long, default_value_t = 3.0)]
    noise: f64,
    /// Observed frames for the forecast protocol.
    #[arg(long, default_value_t = 24)]
    observed: usize,
    /// Split file (from `humanflow split`): evaluate its validation clips (found under
    /// --data) instead of everything under --data.
    #[arg(long)]
    split: Option<PathBuf>,
    /// Frame rate of .npy files (and .npz files without an fps entry).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Engine weights: adds the model to the table.
    #[arg(long)]
    weights: Option<PathBuf>,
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
    out: PathBuf,
    /// Scenes around the validation motion for the model: `synthetic` (walls, boxes and
    /// the --room scans placed outside the motion, seen from a sensor near the human, as in
    /// training) or `none` (every grid unknown).
    #[arg(long, value_enum, default_value = "none")]
    scenes: SceneArg,
    /// Room scans to place around the motion with --scenes synthetic (repeatable).
    #[arg(long)]
    room: Vec<PathBuf>,
    /// Evaluate only windows whose scene comes within this many metres of the motion.
    #[arg(long)]
    near_obstacles: Option<f64>,
    /// Also run the model with the scene withheld (grid unknown): the scene ablation.
    #[arg(long)]
    scene_ablation: bool,
    /// Smoothing width of the smoothed baseline in frames; chosen on the split's training
    /// clips when not given (without --split, the width chosen on the shipped split, and said
    /// so).
    #[arg(long)]
    smooth_sigma: Option<f64>,
    /// Evaluate every clip on a random body of other proportions, drawn per clip from this
    /// seed: hips 10–16 cm from the pelvis, each bone group ×0.8–1.25, statures 1.5–1.95 m,
    /// through forward kinematics (the other-proportions set; BVH clips only).
    #[arg(long)]
    bodies: Option<u64>,
    /// How closely the model's output follows the joints it sees: its prior error on a visible
    /// joint in metres (0: the model's output as it is; see `track --follow-prior`). Default:
    /// the weights file's own (`motion.follow`), else 0.02. A list (`0.02,0.03,0.04`) gives a
    /// row per value from one run of the model per window: the sweep that chooses a file's
    /// `motion.follow` on validation (`tools/export.py --follow-prior`).
    #[arg(long, value_delimiter = ',')]
    follow_prior: Vec<f64>,
    /// Width (frames) of the smoothing of the residual to the observation when following it.
    /// Default: the weights file's own, else 1.5.
    #[arg(long)]
    follow_sigma: Option<f64>,
    /// Also run the model without following the observation (its output as it is): the
    /// follow ablation.
    #[arg(long)]
    follow_ablation: bool,
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    let out = a.out.clone();
    let job = EvalJob {
        data: a.data,
        protocol: a.protocol.name(),
        noise: a.noise,
        observed: a.observed,
        split: a.split,
        fps: a.fps,
        weights: a.weights,
        samples: a.samples,
        seed: a.seed,
        stride: a.stride,
        scenes: a.scenes == SceneArg::Synthetic,
        rooms: a.room,
        near_obstacles: a.near_obstacles,
        scene_ablation: a.scene_ablation,
        smooth_sigma: a.smooth_sigma,
        bodies: a.bodies,
        follow_prior: a.follow_prior,
        follow_sigma: a.follow_sigma,
        follow_ablation: a.follow_ablation,
    };
    let run = job.run(report)?;
    println!("{}", run.markdown);
    println!("{}", run.summary);
    run.write(&out)?;
    println!(
        "wrote {}/{}.json and {}.md",
        out.display(),
        run.stem,
        run.stem
    );
    Ok(())
}
