//! `humanflow convert`: a motion file (BVH through the joint map, or a joint array at any
//! rate) to the SMPL-22 joints at 10 fps, metres, z up, as a `.npz` that every command reads
//! (`joints` [T, 22, 3] with NaN where unobserved, `mask` [T, 22], `fps`).

use crate::CliResult;

use std::path::PathBuf;

use humanflow::motion::input::load_motion;
use humanflow::motion::joints_file::write_npz;
use humanflow::motion::skeleton::{JointMap, J};

/// Arguments of `humanflow convert`.
#[derive(clap::Args)]
pub struct Args {
    /// A .bvh, .bvh.gz, .npy or .npz file.
    input: PathBuf,
    /// Frame rate of a .npy input (and of an .npz without fps).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Output .npz.
    #[arg(short, long)]
    output: PathBuf,
}

/// Run it.
pub fn run(a: Args) -> CliResult {
    if a.output.extension().and_then(|e| e.to_str()) != Some("npz") {
        return Err(format!("-o {}: the output must be a .npz", a.output.display()).into());
    }
    let m = load_motion(&a.input, &JointMap::bandai(), a.fps)?;
    let t = m.frames.len();
    let joints: Vec<f32> = m
        .frames
        .iter()
        .flatten()
        .flatten()
        .map(|&v| v as f32)
        .collect();
    let mask: Vec<f32> = m
        .visible
        .iter()
        .flatten()
        .map(|&v| if v { 1.0 } else { 0.0 })
        .collect();
    if let Some(dir) = a.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    write_npz(
        &a.output,
        &[
            ("joints", vec![t, J, 3], &joints),
            ("mask", vec![t, J], &mask),
            ("fps", vec![1], &[10.0]),
        ],
    )?;
    println!(
        "{}: {t} frames at 10 fps from {}",
        a.output.display(),
        m.file
    );
    Ok(())
}
