//! `humanflow split`: a folder of motion files into training and validation by clip, with the
//! training clips' mean pose.

use std::path::PathBuf;

use humanflow_lab::jobs::SplitJob;
use humanflow_lab::report::Report;

use crate::CliResult;

/// Arguments of `split`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of motion files (.bvh, .bvh.gz, .npy, .npz; searched recursively).
    #[arg(long)]
    data: PathBuf,
    /// Output file.
    #[arg(short, long, default_value = "weights/splits/bandai.json")]
    output: PathBuf,
    /// Percent of the clips for validation (1–99).
    #[arg(long, default_value_t = 10)]
    val_percent: u64,
    /// Replace OUTPUT when it holds a different split.
    #[arg(long)]
    force: bool,
    /// Frame rate of .npy files (and .npz files without an fps entry).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Hold one style out: every clip of this style (the third `_`-separated field of the
    /// file name, as in `dataset-2_walk_youthful_001.bvh.gz`) is validation, and training takes
    /// the other clips outside the hash's validation share (so it shares no clip with the
    /// plain split's validation either).
    #[arg(long)]
    hold_out_style: Option<String>,
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    let job = SplitJob {
        data: a.data,
        output: a.output,
        val_percent: a.val_percent,
        force: a.force,
        fps: a.fps,
        hold_out_style: a.hold_out_style,
    };
    println!("{}", job.run(report)?);
    Ok(())
}
