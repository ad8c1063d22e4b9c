//! A folder of motion files into training and validation by clip, or with one style held
//! out, with the training clips' mean pose: [`SplitJob::run`], behind `humanflow split`.

use std::path::PathBuf;

use crate::inputs::{bad, load_eval_clips};
use crate::report::Report;
use crate::split::{find_clips, is_validation, mean_configuration, Split};
use crate::Result;

/// How to split; the fields are `split`'s flags.
#[derive(Debug, Clone)]
pub struct SplitJob {
    /// Folder of motion files (searched recursively).
    pub data: PathBuf,
    /// The split file to write.
    pub output: PathBuf,
    /// Percent of the clips for validation (1–99).
    pub val_percent: u64,
    /// Replace `output` where it holds a different split.
    pub force: bool,
    /// Frame rate of joint arrays that store none.
    pub fps: f64,
    /// Every clip of this style is validation (the third `_`-separated field of the name).
    pub hold_out_style: Option<String>,
}

/// The style of a clip named `dataset_content_style_take` (the third `_`-separated field of the
/// file name), if it has one.
pub fn style_of(clip: &str) -> Option<&str> {
    let name = std::path::Path::new(clip).file_name()?.to_str()?;
    name.split('_').nth(2)
}

impl SplitJob {
    /// Split, and write the split file; returns its line for the user.
    pub fn run(&self, report: &dyn Report) -> Result<String> {
        let (data, output, val_percent) = (&self.data, &self.output, self.val_percent);
        if !(1..=99).contains(&val_percent) {
            return Err(bad(format!(
                "--val-percent {val_percent}: must be in 1..=99 (a split needs training clips for the mean pose, and validation clips)"
            )));
        }
        let all = find_clips(data)?;
        if all.is_empty() {
            return Err(bad(format!(
                "{}: no motion files ({})",
                data.display(),
                humanflow::motion::input::motion_formats()
            )));
        }
        let (val, train): (Vec<String>, Vec<String>) = match self.hold_out_style.as_deref() {
            None => all.into_iter().partition(|c| is_validation(c, val_percent)),
            Some(style) => {
                let (val, rest): (Vec<String>, Vec<String>) =
                    all.into_iter().partition(|c| style_of(c) == Some(style));
                if val.is_empty() {
                    return Err(bad(format!(
                        "--hold-out-style {style}: no clip under {} has that style (the third `_`-separated field of the file name)",
                        data.display()
                    )));
                }
                let train = rest
                    .into_iter()
                    .filter(|c| !is_validation(c, val_percent))
                    .collect();
                (val, train)
            }
        };
        if train.is_empty() || val.is_empty() {
            return Err(bad(format!(
                "{}: {} training and {} validation clips at --val-percent {val_percent}; both must be ≥ 1",
                data.display(),
                train.len(),
                val.len()
            )));
        }
        let (clips, left) = load_eval_clips(data, &train, self.fps, report);
        for l in &left {
            report.say(&format!(
                "left out of the mean pose: {}: {}",
                l.clip, l.reason
            ));
        }
        if clips.is_empty() {
            return Err(bad(format!(
                "{}: none of the {} training clips loaded, so there is no mean pose",
                data.display(),
                train.len()
            )));
        }
        let mean = mean_configuration(&clips)?;
        let rule = match self.hold_out_style.as_deref() {
            None => format!("validation when a hash of the file name falls in the lowest {val_percent} % (humanflow split)"),
            Some(style) => format!("validation: every clip of style {style} (the third _-separated field of the file name); training: the other clips whose hash falls outside the lowest {val_percent} % (humanflow split --hold-out-style)"),
        };
        let s = Split {
            rule,
            train,
            val,
            mean_pose: mean.to_vec(),
        };
        let text = serde_json::to_string_pretty(&s).map_err(|e| bad(e.to_string()))?;
        if let Ok(old) = std::fs::read_to_string(output) {
            if old != text && !self.force {
                return Err(bad(format!(
                    "{} exists and holds a different split; write elsewhere with -o, or pass --force to replace it",
                    output.display()
                )));
            }
        }
        if let Some(dir) = output.parent() {
            std::fs::create_dir_all(dir).map_err(|e| bad(format!("{}: {e}", dir.display())))?;
        }
        std::fs::write(output, text).map_err(|e| bad(format!("{}: {e}", output.display())))?;
        Ok(format!(
            "{}: {} training clips, {} validation clips",
            output.display(),
            s.train.len(),
            s.val.len()
        ))
    }
}
