//! Motion from any supported file: `.bvh` / `.bvh.gz` through a joint map, or `.npy` / `.npz`
//! joint arrays `[T, 22, 3]` (metres, z up; NaN = unobserved, or a `mask` array in the `.npz`),
//! all resampled to 10 fps; and folders of them, searched recursively.

use std::path::{Path, PathBuf};

use super::clip::{MotionError, SkeletalClip, FPS};
use super::joints_file::JointsFile;
use super::skeleton::{JointMap, J};
use super::window::Frame;

/// Motion read from a file, at 10 fps.
#[derive(Debug, Clone)]
pub struct MotionInput {
    /// Where it came from.
    pub file: String,
    /// Joints, world frame, `[T][J]` (NaN where unobserved).
    pub frames: Vec<Frame>,
    /// Observed joints.
    pub visible: Vec<[bool; J]>,
    /// The skeletal clip, for BVH input (pose noise needs its rotations).
    pub clip: Option<SkeletalClip>,
    /// The caller's frame rate where the file stores none (a `.npy`, or an `.npz` without an
    /// `fps` entry): the rate it was read at, which callers should report.
    pub fps_assumed: Option<f64>,
}

/// The motion file formats every command and call reads, by file-name ending: skeletal clips
/// (BVH, plain or gzipped) and joint arrays. The one list of them.
pub const MOTION_FORMATS: [&str; 4] = [".bvh", ".bvh.gz", ".npy", ".npz"];

/// The endings of [`MOTION_FORMATS`] that are skeletal clips (BVH).
pub const SKELETAL_FORMATS: [&str; 2] = [".bvh", ".bvh.gz"];

/// [`MOTION_FORMATS`] for a message: `.bvh, .bvh.gz, .npy, .npz`.
pub fn motion_formats() -> String {
    MOTION_FORMATS.join(", ")
}

fn ends_with_any(path: &Path, endings: &[&str]) -> bool {
    let n = path.to_string_lossy().to_ascii_lowercase();
    endings.iter().any(|e| n.ends_with(e))
}

/// Whether a path names a motion file this crate reads.
pub fn is_motion_file(path: &Path) -> bool {
    ends_with_any(path, &MOTION_FORMATS)
}

/// Whether a path names a skeletal clip (BVH, plain or gzipped).
pub fn is_skeletal_file(path: &Path) -> bool {
    ends_with_any(path, &SKELETAL_FORMATS)
}

/// `name` without its motion-format ending (the longest that matches), if it has one.
pub fn strip_motion_format(name: &str) -> &str {
    let lower = name.to_ascii_lowercase();
    let mut endings = MOTION_FORMATS;
    endings.sort_by_key(|e| std::cmp::Reverse(e.len()));
    endings
        .iter()
        .find(|e| lower.ends_with(*e))
        .map_or(name, |e| &name[..name.len() - e.len()])
}

/// Every motion file under `dir` (recursively), or `dir` itself when it is a file; sorted.
pub fn find_motion_files(path: &Path) -> Result<Vec<PathBuf>, MotionError> {
    let fail = |p: &Path, message: String| MotionError::File {
        file: p.display().to_string(),
        message,
    };
    if path.is_file() {
        return if is_motion_file(path) {
            Ok(vec![path.to_path_buf()])
        } else {
            Err(fail(
                path,
                format!("not a motion file ({})", motion_formats()),
            ))
        };
    }
    let mut out = Vec::new();
    let mut stack = vec![path.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|e| fail(&d, e.to_string()))?;
        for e in entries {
            let p = e.map_err(|e| fail(&d, e.to_string()))?.path();
            if p.is_dir() {
                stack.push(p);
            } else if is_motion_file(&p) {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// [`load_motion`] with the Bandai Namco joint map for BVH input: a BVH, or a joint array
/// (`.npy` at `fps`, `.npz` at its stored rate or `fps`) of `[T, 22, 3]` metres, z up.
pub fn load_joints(path: impl AsRef<Path>, fps: f64) -> Result<MotionInput, MotionError> {
    load_motion(path.as_ref(), &JointMap::bandai(), fps)
}

/// Load one motion file. `map` binds BVH skeletons; `fps` is the frame rate of `.npy` files
/// (and of `.npz` files that do not say), resampled to 10 fps.
pub fn load_motion(path: &Path, map: &JointMap, fps: f64) -> Result<MotionInput, MotionError> {
    let file = path.display().to_string();
    let fail = |message: String| MotionError::File {
        file: file.clone(),
        message,
    };
    if is_motion_file(path) && !is_skeletal_file(path) {
        let jf = JointsFile::load(path)?;
        let rate = jf.fps.unwrap_or(fps);
        use super::joints_file::{MAX_FPS, MIN_FPS};
        if !(MIN_FPS..=MAX_FPS).contains(&rate) {
            return Err(fail(format!(
                "frame rate {rate} must be in [{MIN_FPS}, {MAX_FPS}] frames per second"
            )));
        }
        let (frames, visible) = if (rate - FPS).abs() < 1e-9 {
            (jf.frames, jf.visible)
        } else {
            jf.resampled_with_visibility(rate)
        };
        if frames.is_empty() {
            return Err(fail("no frames".into()));
        }
        return Ok(MotionInput {
            file,
            frames,
            visible,
            clip: None,
            fps_assumed: jf.fps.is_none().then_some(rate),
        });
    }
    if !is_skeletal_file(path) {
        return Err(fail(format!("not a motion file ({})", motion_formats())));
    }
    let clip = SkeletalClip::load(path, map)?;
    let frames = clip.joints(None)?;
    Ok(MotionInput {
        file,
        visible: vec![[true; J]; frames.len()],
        frames,
        clip: Some(clip),
        fps_assumed: None,
    })
}
