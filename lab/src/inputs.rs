//! The one place the jobs read their inputs: weights files, motion files and folders of them
//! (every format of [`humanflow::motion::input::MOTION_FORMATS`]), a split's clips, room scans;
//! and what names a file's outputs. Files that do not load are listed with why, never dropped
//! without a word.

use std::path::{Path, PathBuf};

use humanflow::motion::clip::SkeletalClip;
use humanflow::motion::input::{
    find_motion_files, is_skeletal_file, load_motion, motion_formats, strip_motion_format,
};
use humanflow::motion::skeleton::{JointMap, J};
use humanflow::motion::window::Frame;
use humanflow::weights::Weights;

use crate::eval::{EvalClip, LeftOut};
use crate::report::Report;
use crate::synth::RoomScan;
use crate::{Error, Result};

/// A setting error, as the command line names it.
pub(crate) fn bad(problem: impl Into<String>) -> Error {
    Error::Setting(problem.into())
}

/// Load a weights file. A relative path under `weights/` that is not under the working
/// directory is taken from the source tree the crate was built from (the shipped files). Says
/// so when the file carries no training record (test fixtures with random weights), so that
/// nobody reads its numbers as a model's.
pub fn load_weights(path: &Path, report: &dyn Report) -> Result<Weights> {
    let shipped = humanflow::source_tree().join(path);
    let path = if !path.exists() && path.starts_with("weights") && shipped.is_file() {
        shipped.as_path()
    } else {
        path
    };
    let w = Weights::load(path)?;
    if w.training().is_none() {
        report.say(&format!(
            "warning: {} has no training record: these are untrained weights (e.g. a test fixture with random weights), and what the model outputs means nothing",
            path.display()
        ));
    }
    Ok(w)
}

/// The mean pose a weights file holds (SPEC §1), as a frame; `path` names the file in errors.
pub fn weights_mean_pose(w: &Weights, path: &Path) -> Result<Frame> {
    let spec = w.manifest().motion.as_ref().ok_or_else(|| {
        bad(format!(
            "{}: the file holds no motion model, so no mean pose",
            path.display()
        ))
    })?;
    let m = w.get(&spec.mean_pose.name)?.to_vec();
    if m.len() != 3 * J {
        return Err(bad(format!(
            "{}: mean_pose holds {} values, not {}",
            path.display(),
            m.len(),
            3 * J
        )));
    }
    Ok(std::array::from_fn(|j| {
        [m[3 * j] as f64, m[3 * j + 1] as f64, m[3 * j + 2] as f64]
    }))
}

/// A scan's points (PCD, PLY or OBJ); points with a non-finite coordinate are left out, and
/// said so. A scan with no finite point is an error.
pub fn load_scan_points(path: &Path, report: &dyn Report) -> Result<Vec<[f32; 3]>> {
    let cloud = humanflow::scene::load_points(path)?;
    if cloud.non_finite > 0 {
        report.say(&format!(
            "note: {}: {} point(s) with a NaN or infinite coordinate (no return) left out; {} used",
            path.display(),
            cloud.non_finite,
            cloud.points.len()
        ));
    }
    if cloud.points.is_empty() {
        return Err(bad(format!(
            "{}: the scan has no finite point",
            path.display()
        )));
    }
    Ok(cloud.points)
}

/// Room scans to place around motion, each named by its file stem.
pub fn load_rooms(paths: &[PathBuf], report: &dyn Report) -> Result<Vec<RoomScan>> {
    paths
        .iter()
        .map(|r| {
            let pts = load_scan_points(r, report)?;
            let name = r
                .file_stem()
                .map_or("room".into(), |s| s.to_string_lossy().into_owned());
            RoomScan::new(&name, &pts)
                .ok_or_else(|| bad(format!("{}: fewer than 100 finite points", r.display())))
        })
        .collect()
}

/// Every motion file under `data` (a file or a folder, searched recursively); none is an
/// error naming the formats.
pub fn motion_files(data: &Path) -> Result<Vec<PathBuf>> {
    let files = find_motion_files(data)?;
    if files.is_empty() {
        return Err(bad(format!(
            "{}: no motion file ({}) found",
            data.display(),
            motion_formats()
        )));
    }
    Ok(files)
}

/// Skeletal clips `names` (relative to `data`) through the Bandai Namco map; the ones that do
/// not load are listed with why.
pub fn load_clips(
    data: &Path,
    names: &[String],
    report: &dyn Report,
) -> (Vec<SkeletalClip>, Vec<LeftOut>) {
    let map = JointMap::bandai();
    let stage = report.stage("loading clips", names.len() as u64);
    let mut clips = Vec::new();
    let mut left = Vec::new();
    for n in names {
        match SkeletalClip::load(data.join(n), &map) {
            Ok(c) => clips.push(c),
            Err(e) => left.push(LeftOut {
                clip: n.clone(),
                reason: e.to_string(),
            }),
        }
        stage.inc(1);
    }
    (clips, left)
}

/// Files (path, name to report) as evaluation clips through the motion loader (BVH, or joint
/// arrays with `.npy` at `fps`); the ones that do not load are listed with why, and the
/// arrays read at `fps` for want of a stored rate are said.
pub fn load_eval_files(
    files: &[(PathBuf, String)],
    fps: f64,
    report: &dyn Report,
) -> (Vec<EvalClip>, Vec<LeftOut>) {
    let map = JointMap::bandai();
    let stage = report.stage("loading clips", files.len() as u64);
    let (mut clips, mut left, mut assumed) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (path, name)) in files.iter().enumerate() {
        match load_motion(path, &map, fps) {
            Ok(m) => {
                if m.fps_assumed.is_some() {
                    assumed.push(name.clone());
                }
                clips.push(EvalClip::from_input(m))
            }
            Err(e) => left.push(LeftOut {
                clip: name.clone(),
                reason: e.to_string(),
            }),
        }
        stage.set(i as u64 + 1);
    }
    drop(stage);
    if !assumed.is_empty() {
        let shown: Vec<&str> = assumed.iter().take(3).map(String::as_str).collect();
        report.say(&format!(
            "note: {} of the joint arrays store no frame rate and were read at {fps} fps (--fps): {}{}",
            assumed.len(),
            shown.join(", "),
            if assumed.len() > 3 { ", …" } else { "" }
        ));
    }
    (clips, left)
}

/// `names` (relative to `data`) as evaluation clips ([`load_eval_files`]).
pub fn load_eval_clips(
    data: &Path,
    names: &[String],
    fps: f64,
    report: &dyn Report,
) -> (Vec<EvalClip>, Vec<LeftOut>) {
    let files: Vec<_> = names.iter().map(|n| (data.join(n), n.clone())).collect();
    load_eval_files(&files, fps, report)
}

/// Every motion file under `data` as evaluation clips ([`load_eval_files`]); returns the
/// clips, those left out and the number of files found.
pub fn load_motion_clips(
    data: &Path,
    fps: f64,
    report: &dyn Report,
) -> Result<(Vec<EvalClip>, Vec<LeftOut>, usize)> {
    let files = motion_files(data)?;
    let named: Vec<_> = files
        .iter()
        .map(|f| (f.clone(), f.display().to_string()))
        .collect();
    let (clips, left) = load_eval_files(&named, fps, report);
    Ok((clips, left, files.len()))
}

/// The skeletal clips (BVH, plain or gzipped) under `data` (a folder, searched recursively,
/// or one file): the folder [`load_clips`] reads them from and their names relative to it.
/// None is an error.
pub fn skeletal_clips_under(data: &Path, why: &str) -> Result<(PathBuf, Vec<String>)> {
    let files = find_motion_files(data)?;
    let base = if data.is_file() {
        data.parent().unwrap_or(Path::new("")).to_path_buf()
    } else {
        data.to_path_buf()
    };
    let names: Vec<String> = files
        .iter()
        .filter(|f| is_skeletal_file(f))
        .filter_map(|f| f.strip_prefix(&base).ok())
        .map(|rel| rel.display().to_string())
        .collect();
    if names.is_empty() {
        return Err(bad(format!(
            "--data {}: no BVH clip ({}) found; {why}",
            data.display(),
            humanflow::motion::input::SKELETAL_FORMATS.join(", ")
        )));
    }
    Ok((base, names))
}

/// What names a file's outputs: its path below `root` when `root` is a folder (so that equal
/// names in different subfolders never collide), else its file name; without the motion
/// format's ending, `/` as `_`.
pub fn output_label(root: &Path, f: &Path) -> String {
    let name = if root.is_dir() {
        f.strip_prefix(root)
            .unwrap_or(f)
            .to_string_lossy()
            .into_owned()
    } else {
        f.file_name()
            .map_or("input".into(), |n| n.to_string_lossy().into_owned())
    };
    strip_motion_format(&name).replace(['/', '\\'], "_")
}

/// Run `one` on every file; a single file's error is the job's, and in a folder every failure
/// is said, the others go on, and the job fails at the end naming them.
pub fn for_each_file(
    files: &[PathBuf],
    done: &str,
    report: &dyn Report,
    mut one: impl FnMut(&Path) -> Result<()>,
) -> Result<()> {
    let mut failed = Vec::new();
    for f in files {
        if let Err(e) = one(f) {
            if files.len() == 1 {
                return Err(e);
            }
            report.say(&format!("error: {e}"));
            failed.push(f.display().to_string());
        }
    }
    if !failed.is_empty() {
        return Err(bad(format!(
            "{} of {} files could not be {done}: {}",
            failed.len(),
            files.len(),
            failed.join(", ")
        )));
    }
    Ok(())
}

/// The scene points within `reach` metres (in x and y) of any of `path`'s points, at most
/// `most` of them, evenly taken: what the pictures and recordings draw of a scene.
pub fn points_near(
    points: &[[f64; 3]],
    path: &[[f64; 2]],
    reach: f64,
    most: usize,
) -> Vec<[f64; 3]> {
    let close: Vec<[f64; 3]> = points
        .iter()
        .filter(|q| {
            path.iter()
                .any(|p| (q[0] - p[0]).abs() <= reach && (q[1] - p[1]).abs() <= reach)
        })
        .copied()
        .collect();
    let every = close.len().div_ceil(most).max(1);
    close.into_iter().step_by(every).collect()
}

/// The model as an evaluation method on its own adapter, from a weights file read once (see
/// [`humanflow::tracking::TrackingMethod`]).
pub fn model_method(
    w: &Weights,
    samples: usize,
    first_seed: u64,
) -> Result<humanflow::tracking::TrackingMethod> {
    let gpu = humanflow::Gpu::new()?;
    let model = humanflow::HumanFlow::load(&gpu, w)?;
    let m = model.motion()?;
    Ok(humanflow::tracking::TrackingMethod::new(
        gpu, m, samples, first_seed,
    )?)
}
