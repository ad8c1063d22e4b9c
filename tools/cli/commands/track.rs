//! `humanflow track`: track and forecast a person from the user's own motion file, optionally
//! in a scanned scene, on the shipped default weights unless told otherwise.

use std::path::PathBuf;

use humanflow_lab::jobs::TrackJob;
use humanflow_lab::report::Report;

use crate::CliResult;

/// Arguments of `track`.
#[derive(clap::Args)]
pub struct Args {
    /// Motion: .bvh / .bvh.gz (through --map), or .npy / .npz joints [T, 22, 3] in metres,
    /// z up (NaN = unobserved, or a `mask` [T, 22] array in the .npz); or a folder of them
    /// (searched recursively), each tracked in turn.
    input: PathBuf,
    /// Scene scan or mesh (.pcd, .ply, .obj) in the motion's world frame.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Sensor position, `x,y,z` in the scan file's frame (rays are cast from it).
    #[arg(long, default_value = "0,0,0", value_parser = parse_point)]
    sensor: [f64; 3],
    /// Where the scan sits in the motion's world frame: rotation about z (degrees), applied
    /// before --scene-offset.
    #[arg(long, default_value_t = 0.0)]
    scene_yaw: f64,
    /// Translation of the scan into the world frame, `x,y,z` metres.
    #[arg(long, default_value = "0,0,0", value_parser = parse_point)]
    scene_offset: [f64; 3],
    /// Instead of --scene-yaw/--scene-offset, place the scan around the motion so that the
    /// motion stays in free space (for demos with a scan from elsewhere; its floor is found and
    /// moved to z = 0); the value seeds the search, and the placement found is printed.
    #[arg(long)]
    place_scene: Option<u64>,
    /// Only the first N frames (10 fps) are observed; the rest is forecast (and compared with
    /// the input in the picture).
    #[arg(long)]
    observed: Option<usize>,
    /// Frames (10 fps) to forecast past the end of the input (0–40).
    #[arg(long, default_value_t = 0)]
    forecast: usize,
    /// Samples per window.
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Engine weights.
    #[arg(long, default_value = crate::DEFAULT_WEIGHTS)]
    weights: PathBuf,
    /// Joint map of BVH input (default: the Bandai Namco map).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Frame rate of .npy input (and of .npz input that does not store one).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Frames between window starts (1–48).
    #[arg(long, default_value_t = 24)]
    stride: usize,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// How closely the output follows the joints it sees: the model's prior error on a visible
    /// joint in metres, weighed against each joint's observation noise measured in the window
    /// (0: the model's output as it is; `humanflow::motion::follow`). Default: the weights
    /// file's own (`motion.follow` of its config), else 0.02.
    #[arg(long)]
    follow_prior: Option<f64>,
    /// Width (frames) of the smoothing of the residual to the observation when following it.
    /// Default: the weights file's own, else 1.5.
    #[arg(long)]
    follow_sigma: Option<f64>,
    /// Output folder.
    #[arg(short, long, default_value = "out/track")]
    output: PathBuf,
}

/// `x,y,z`: three finite numbers.
fn parse_point(s: &str) -> CliResult<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| format!("{x:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("{s:?}: expected three finite numbers x,y,z").into()),
    }
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    let job = TrackJob {
        input: a.input,
        scene: a.scene,
        sensor: a.sensor,
        scene_yaw: a.scene_yaw,
        scene_offset: a.scene_offset,
        place_scene: a.place_scene,
        observed: a.observed,
        forecast: a.forecast,
        samples: a.samples,
        weights: a.weights,
        map: a.map,
        fps: a.fps,
        stride: a.stride,
        seed: a.seed,
        follow_prior: a.follow_prior,
        follow_sigma: a.follow_sigma,
        output: a.output,
    };
    job.run(report, &mut |t| println!("{}", t.lines(job.samples)))?;
    Ok(())
}
