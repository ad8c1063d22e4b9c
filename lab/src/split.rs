//! The data split of training and evaluation: which clips are validation (a stable hash of the
//! file name), the split file of `humanflow split`, and the training clips' mean configuration
//! (SPEC §1's `mean_pose`).

use super::eval::EvalClip;
use humanflow::motion::clip::MotionError;
use humanflow::motion::skeleton::J;
use humanflow::motion::window::{CanonicalTransform, Frame};

/// A split of a dataset by clip, so training and evaluation never share a clip.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Split {
    /// How it was made.
    pub rule: String,
    /// Training clips, paths relative to the data folder.
    pub train: Vec<String>,
    /// Validation clips.
    pub val: Vec<String>,
    /// Mean configuration of the training clips (SPEC §1), `[J][3]`.
    pub mean_pose: Vec<[f64; 3]>,
}

impl Split {
    /// Read a split file (from `humanflow split`) and its mean configuration as a frame; errors
    /// name the file.
    pub fn load(path: &std::path::Path) -> Result<(Self, Frame), MotionError> {
        let file = |message: String| MotionError::File {
            file: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| file(format!("{e} (make one with `humanflow split --data DIR`)")))?;
        let split: Split = serde_json::from_str(&text).map_err(|e| file(e.to_string()))?;
        let mean: Frame = split
            .mean_pose
            .clone()
            .try_into()
            .map_err(|_| file("mean_pose must have 22 joints".into()))?;
        Ok((split, mean))
    }
}

/// Every motion file (`.bvh`, `.bvh.gz`, `.npy`, `.npz`) under `dir`, as sorted paths relative to it.
pub fn find_clips(dir: &std::path::Path) -> Result<Vec<String>, MotionError> {
    Ok(humanflow::motion::input::find_motion_files(dir)?
        .iter()
        .map(|p| {
            p.strip_prefix(dir)
                .unwrap_or(p)
                .to_string_lossy()
                .into_owned()
        })
        .collect())
}

/// Whether a clip goes to validation: a stable hash of its file name, about `val_percent` %.
pub fn is_validation(clip: &str, val_percent: u64) -> bool {
    let name = std::path::Path::new(clip)
        .file_name()
        .map_or(clip.to_string(), |n| n.to_string_lossy().into_owned());
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    });
    humanflow::rng::hashed_uniform(h, 0, 0, 0) * 100.0 < val_percent as f64
}

/// The mean configuration of a set of clips: every frame in its own canonical frame (its pelvis
/// at x = y = 0, facing +x), pelvis-relative, averaged. This is the `mean_pose` of SPEC §1.
pub fn mean_configuration(clips: &[EvalClip]) -> Result<Frame, MotionError> {
    let mut sum = [[0.0; 3]; J];
    let mut n = 0usize;
    let vis = [[true; J]];
    for clip in clips {
        let (frames, _) = clip.clean_and_noisy(0.0, 0)?;
        for (k, f) in frames.iter().enumerate() {
            // Only frames with every joint observed (joint arrays may leave some out).
            if !clip.complete(k..k + 1) {
                continue;
            }
            let Ok(t) = CanonicalTransform::from_observation(std::slice::from_ref(f), &vis) else {
                continue;
            };
            let c = t.frame_to_canonical(f);
            for j in 0..J {
                for k in 0..3 {
                    sum[j][k] += c[j][k] - c[0][k];
                }
            }
            n += 1;
        }
    }
    if n == 0 {
        return Err(MotionError::File {
            file: format!("{} clip(s)", clips.len()),
            message: "no frame with every joint observed, so there is no mean pose".into(),
        });
    }
    Ok(sum.map(|p| p.map(|v| v / n as f64)))
}
