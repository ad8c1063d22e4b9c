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
    /// Hold one style out: every clip of this style (the third `_`-separated field of the
    /// file name, as in `dataset-2_walk_youthful_001.bvh.gz`) is validation, and training takes
    /// the other clips outside the hash's validation share (so it shares no clip with the
    /// plain split's validation either).
    #[arg(long)]
    pub(crate) hold_out_style: Option<String>,
}

/// The style of a clip named `dataset_content_style_take` (the third `_`-separated field of the
/// file name), if it has one.
pub(crate) fn style_of(clip: &str) -> Option<&str> {
    let name = std::path::Path::new(clip).file_name()?.to_str()?;
    name.split('_').nth(2)
}

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    split(
        &a.data,
        &a.output,
        a.val_percent,
        a.force,
        a.fps,
        a.hold_out_style.as_deref(),
    )
}

pub(crate) fn split(
    data: &std::path::Path,
    output: &std::path::Path,
    val_percent: u64,
    force: bool,
    fps: f64,
    hold_out_style: Option<&str>,
) -> CliResult {
    use humanflow_lab::split::{find_clips, is_validation, mean_configuration, Split};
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
    let (val, train): (Vec<String>, Vec<String>) = match hold_out_style {
        None => all.into_iter().partition(|c| is_validation(c, val_percent)),
        Some(style) => {
            let (val, rest): (Vec<String>, Vec<String>) =
                all.into_iter().partition(|c| style_of(c) == Some(style));
            if val.is_empty() {
                return Err(format!(
                    "--hold-out-style {style}: no clip under {} has that style (the third `_`-separated field of the file name)",
                    data.display()
                )
                .into());
            }
            (
                val,
                rest.into_iter()
                    .filter(|c| !is_validation(c, val_percent))
                    .collect(),
            )
        }
    };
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
    let rule = match hold_out_style {
        None => format!("validation when a hash of the file name falls in the lowest {val_percent} % (humanflow split)"),
        Some(style) => format!("validation: every clip of style {style} (the third _-separated field of the file name); training: the other clips whose hash falls outside the lowest {val_percent} % (humanflow split --hold-out-style)"),
    };
    let s = Split {
        rule,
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
