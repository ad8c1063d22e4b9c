//! `humanflow split`: a folder of motion files into training and validation by clip, with the training clips' mean pose.

use super::*;

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of motion files (.bvh, .bvh.gz, .npy, .npz; searched recursively).
    #[arg(long)]
    pub(crate) data: std::path::PathBuf,
    /// Output file.
    #[arg(short, long, default_value = "weights/splits/bandai.json")]
    pub(crate) output: std::path::PathBuf,
    /// Percent of the clips for validation (1–99).
    #[arg(long, default_value_t = 10)]
    pub(crate) val_percent: u64,
    /// Replace OUTPUT when it holds a different split.
    #[arg(long)]
    pub(crate) force: bool,
    /// Frame rate of .npy files (and .npz files without an fps entry).
    #[arg(long, default_value_t = 30.0)]
    pub(crate) fps: f64,
}

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    split(&a.data, &a.output, a.val_percent, a.force, a.fps)
}

pub(crate) fn split(
    data: &std::path::Path,
    output: &std::path::Path,
    val_percent: u64,
    force: bool,
    fps: f64,
) -> CliResult {
    use humanflow::motion::split::{find_clips, is_validation, mean_configuration, Split};
    if !(1..=99).contains(&val_percent) {
        return Err(format!(
            "--val-percent {val_percent}: must be in 1..=99 (a split needs training clips for the mean pose, and validation clips)"
        ).into());
    }
    let all = find_clips(data)?;
    if all.is_empty() {
        return Err(format!(
            "{}: no motion files (.bvh, .bvh.gz, .npy, .npz)",
            data.display()
        )
        .into());
    }
    let (val, train): (Vec<String>, Vec<String>) =
        all.into_iter().partition(|c| is_validation(c, val_percent));
    if train.is_empty() || val.is_empty() {
        return Err(format!(
            "{}: {} training and {} validation clips at --val-percent {val_percent}; both must be ≥ 1",
            data.display(),
            train.len(),
            val.len()
        ).into());
    }
    let (clips, left) = load_eval_clips(data, &train, fps);
    for l in &left {
        eprintln!("left out of the mean pose: {}: {}", l.clip, l.reason);
    }
    if clips.is_empty() {
        return Err(format!(
            "{}: none of the {} training clips loaded, so there is no mean pose",
            data.display(),
            train.len()
        )
        .into());
    }
    let mean = mean_configuration(&clips)?;
    let s = Split {
        rule: format!("validation when a hash of the file name falls in the lowest {val_percent} % (humanflow split)"),
        train,
        val,
        mean_pose: mean.to_vec(),
    };
    let text = serde_json::to_string_pretty(&s)?;
    if let Ok(old) = std::fs::read_to_string(output) {
        if old != text && !force {
            return Err(format!(
                "{} exists and holds a different split; write elsewhere with -o, or pass --force to replace it",
                output.display()
            ).into());
        }
    }
    if let Some(dir) = output.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(output, text).map_err(|e| format!("{}: {e}", output.display()))?;
    println!(
        "{}: {} training clips, {} validation clips",
        output.display(),
        s.train.len(),
        s.val.len()
    );
    Ok(())
}
