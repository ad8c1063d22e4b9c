//! Clips of human motion as the models see them: the 22 SMPL joints in metres, z up, floor at
//! z = 0, resampled to 10 fps (SPEC §1) — from a BVH file through a [`JointMap`], keeping the
//! skeleton so that noise can be applied to the rotations before forward kinematics.

use std::path::Path;

use glam::{DMat3, DVec3};

use super::bvh::{Bvh, BvhError};
use super::skeleton::{JointMap, Source, J};

pub use super::window::FPS;

/// A problem loading motion.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// The BVH file is malformed.
    #[error(transparent)]
    Bvh(#[from] BvhError),
    /// The skeleton lacks joints the map needs.
    #[error("{file}: the joint map needs joints the skeleton lacks: {missing:?}")]
    UnknownJoints {
        /// File.
        file: String,
        /// Names the map uses that the file has not.
        missing: Vec<String>,
    },
    /// A clip is shorter than what was asked for.
    #[error("{file}: {frames} frames at 10 fps, shorter than the {needed} needed")]
    TooShort {
        /// File.
        file: String,
        /// Frames it has at 10 fps.
        frames: usize,
        /// Frames needed.
        needed: usize,
    },
    /// A window's observation could not be built.
    #[error(transparent)]
    Window(#[from] super::window::WindowError),
    /// A method failed on a window.
    #[error("method {method}: {message}")]
    Method {
        /// The method.
        method: String,
        /// What went wrong.
        message: String,
    },
    /// A motion file that is not one this crate reads, or a joints array that cannot be used.
    #[error("{file}: {message}")]
    File {
        /// File (or folder).
        file: String,
        /// What is wrong.
        message: String,
    },
    /// A `.npy` / `.npz` joints file is malformed.
    #[error(transparent)]
    Joints(#[from] super::joints_file::JointsFileError),
    /// A joint position is not finite.
    #[error("{file}: frame {frame}, joint {joint}: non-finite position")]
    NotFinite {
        /// File.
        file: String,
        /// Frame (10 fps).
        frame: usize,
        /// SMPL joint index.
        joint: usize,
    },
}

/// Perturbation of a skeleton's rotations and root translation before forward kinematics. The
/// body's root is the joint the pelvis maps to; joints above it (a scene root) are left alone.
/// Implementations must return the same value for the same (frame, joint): a 10 fps frame
/// between two source frames asks for both.
pub trait PoseNoise {
    /// Rotation applied after the local rotation of `joint` (None for "no change").
    fn rotation(&mut self, frame: usize, joint: usize) -> Option<DMat3>;
    /// Offset added to the root translation, in file units.
    fn root_offset(&mut self, frame: usize) -> DVec3;
}

/// A BVH clip bound to a joint map: forward kinematics to SMPL-22 at 10 fps on demand.
#[derive(Debug, Clone)]
pub struct SkeletalClip {
    /// Where it came from.
    pub file: String,
    bvh: Bvh,
    map: JointMap,
    indices: Vec<(usize, usize, f64)>,
    root: usize,
    in_body: Vec<bool>,
    floor: f64,
    frame_time: f64,
    shape: Option<Box<Shape>>,
    mirror: bool,
}

/// A change of a clip's body applied in forward kinematics (see `humanflow_lab::body`): every body
/// joint's local translation t becomes `m·t + c`, and the root's translation is scaled by
/// `root_scale` about `root_ref` (its first frame's position on the floor), so that the
/// trajectory's strides and the pelvis's height follow the legs.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// Per BVH joint: (m, c) of its local translation, file units.
    pub joint: Vec<(DMat3, DVec3)>,
    /// Scale of the root's translation.
    pub root_scale: f64,
    /// Fixed point of that scale, file units.
    pub root_ref: DVec3,
}

/// The frame time a file means: files write 1/30 s as `0.0333333`; a frame time within 1 µs of
/// 1/n s for a whole n is taken as exactly 1/n, so 30 fps resamples to 10 fps by taking every
/// third frame instead of interpolating (which would shorten fast-moving bones by up to 0.1 mm).
pub fn effective_frame_time(declared: f64) -> f64 {
    let n = (1.0 / declared).round();
    if n >= 1.0 && (declared - 1.0 / n).abs() < 1e-6 {
        1.0 / n
    } else {
        declared
    }
}

impl SkeletalClip {
    /// Load a `.bvh` / `.bvh.gz` file and bind it to `map`.
    pub fn load(path: impl AsRef<Path>, map: &JointMap) -> Result<Self, MotionError> {
        let file = path.as_ref().display().to_string();
        let bvh = Bvh::load(path)?;
        Self::new(file, bvh, map)
    }

    /// Bind a parsed BVH to `map`.
    pub fn new(file: String, bvh: Bvh, map: &JointMap) -> Result<Self, MotionError> {
        let mut missing: Vec<String> = map
            .needed()
            .into_iter()
            .filter(|n| bvh.joint(n).is_none())
            .map(String::from)
            .collect();
        missing.sort();
        missing.dedup();
        if !missing.is_empty() {
            return Err(MotionError::UnknownJoints { file, missing });
        }
        let idx = |n: &str| bvh.joint(n).expect("checked");
        let indices: Vec<(usize, usize, f64)> = map
            .sources
            .iter()
            .map(|s| match s {
                Source::Joint(a) => (idx(a), idx(a), 0.0),
                Source::Lerp { from, to, t } => (idx(from), idx(to), *t),
            })
            .collect();
        // The body's root is the joint the pelvis maps to (Bandai's files put a dummy root at the
        // scene origin above it): pose noise rotates about it, not about the scene origin.
        let root = indices[super::skeleton::PELVIS].0;
        let mut in_body = vec![false; bvh.joints.len()];
        for (j, joint) in bvh.joints.iter().enumerate() {
            in_body[j] = j == root || joint.parent.is_some_and(|p| in_body[p]);
        }
        let frame_time = effective_frame_time(bvh.frame_time);
        let mut clip = SkeletalClip {
            file,
            bvh,
            map: map.clone(),
            indices,
            root,
            in_body,
            floor: 0.0,
            frame_time,
            shape: None,
            mirror: false,
        };
        clip.refloor()?;
        Ok(clip)
    }

    /// Put the floor at the clean clip's lowest joint again (after a change of body).
    fn refloor(&mut self) -> Result<(), MotionError> {
        self.floor = 0.0;
        let frames = self.joints(None)?;
        self.floor = frames
            .iter()
            .flat_map(|f| f.iter().map(|p| p[2]))
            .fold(f64::INFINITY, f64::min);
        Ok(())
    }

    /// Index of the BVH joint that SMPL joint `smpl` is read from (its `from` joint for an
    /// interpolated one), and whether it is read from that joint alone.
    pub fn source_joint(&self, smpl: usize) -> (usize, bool) {
        let (a, _, t) = self.indices[smpl];
        (a, t == 0.0)
    }

    /// Whether BVH joint `j` belongs to the body (the pelvis's joint and everything below it).
    pub fn in_body(&self, j: usize) -> bool {
        self.in_body[j]
    }

    /// Index of the BVH joint the pelvis maps to (the body's root).
    pub fn root_joint(&self) -> usize {
        self.root
    }

    /// The body change applied, if any.
    pub fn shape(&self) -> Option<&Shape> {
        self.shape.as_deref()
    }

    /// The same motion on another body: `shape` replaces any earlier one (it acts on the file's
    /// own skeleton). The floor is found again. Errors when `shape` does not have one entry per
    /// BVH joint, or the new body's joints are not finite.
    pub fn with_shape(&self, shape: Shape) -> Result<Self, MotionError> {
        if shape.joint.len() != self.bvh.joints.len() {
            return Err(MotionError::File {
                file: self.file.clone(),
                message: format!(
                    "a body change of {} joints for a skeleton of {}",
                    shape.joint.len(),
                    self.bvh.joints.len()
                ),
            });
        }
        let mut c = self.clone();
        c.shape = Some(Box::new(shape));
        c.refloor()?;
        Ok(c)
    }

    /// The mirror image of the motion: the world's y negated and every left joint swapped
    /// with its right one (a left-handed wave becomes a right-handed one). Twice is the clip.
    pub fn mirrored(&self) -> Self {
        let mut c = self.clone();
        c.mirror = !c.mirror;
        c
    }

    /// Whether the clip is mirrored.
    pub fn is_mirrored(&self) -> bool {
        self.mirror
    }

    /// The motion played `speed` times as fast (resampled to 10 fps from the source frames, as
    /// every clip is). Errors on a speed that is not finite and positive.
    pub fn at_speed(&self, speed: f64) -> Result<Self, MotionError> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(MotionError::File {
                file: self.file.clone(),
                message: format!("speed {speed}: must be finite and > 0"),
            });
        }
        let mut c = self.clone();
        c.frame_time /= speed;
        Ok(c)
    }

    /// Frames at 10 fps.
    pub fn frames(&self) -> usize {
        ((self.duration() * FPS + 1e-6).floor() as usize) + 1
    }

    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        (self.bvh.frames().max(1) - 1) as f64 * self.frame_time
    }

    /// Source frames per second.
    pub fn source_fps(&self) -> f64 {
        1.0 / self.frame_time
    }

    /// The joint map.
    pub fn map(&self) -> &JointMap {
        &self.map
    }

    /// The parsed BVH.
    pub fn bvh(&self) -> &Bvh {
        &self.bvh
    }

    fn fk_source(
        &self,
        frame: usize,
        out_frame: usize,
        noise: &mut Option<&mut dyn PoseNoise>,
    ) -> Vec<DVec3> {
        let mut local = self.bvh.local_pose(frame);
        if let Some(shape) = &self.shape {
            for (j, l) in local.iter_mut().enumerate() {
                if j == self.root {
                    l.0 = shape.root_ref + (l.0 - shape.root_ref) * shape.root_scale;
                } else if self.in_body[j] {
                    let (m, c) = shape.joint[j];
                    l.0 = m * l.0 + c;
                }
            }
        }
        if let Some(n) = noise.as_deref_mut() {
            for (j, l) in local.iter_mut().enumerate() {
                if !self.in_body[j] {
                    continue;
                }
                if let Some(r) = n.rotation(out_frame, j) {
                    l.1 *= r;
                }
            }
            local[self.root].0 += n.root_offset(out_frame);
        }
        let g = self.bvh.forward_kinematics(&local);
        self.indices
            .iter()
            .map(|&(a, b, t)| self.map.convert(g[a] + (g[b] - g[a]) * t))
            .collect()
    }

    /// The SMPL-22 joints of every 10 fps frame, metres, z up, floor at z = 0 (the clean clip's
    /// lowest joint), optionally with pose noise applied before forward kinematics.
    pub fn joints(
        &self,
        mut noise: Option<&mut dyn PoseNoise>,
    ) -> Result<Vec<[[f64; 3]; J]>, MotionError> {
        let n = self.frames();
        let last = self.bvh.frames().saturating_sub(1);
        let mut out = Vec::with_capacity(n);
        for k in 0..n {
            let s = k as f64 / FPS / self.frame_time;
            let i0 = (s + 1e-9).floor() as usize;
            let a = s - i0 as f64;
            let p0 = self.fk_source(i0.min(last), k, &mut noise);
            let pts = if a > 1e-6 && i0 < last {
                let p1 = self.fk_source(i0 + 1, k, &mut noise);
                p0.iter()
                    .zip(&p1)
                    .map(|(x, y)| *x + (*y - *x) * a)
                    .collect()
            } else {
                p0
            };
            let mut frame = [[0.0; 3]; J];
            for (j, p) in pts.iter().enumerate() {
                let (j, y) = if self.mirror {
                    (super::skeleton::MIRROR[j], -p.y)
                } else {
                    (j, p.y)
                };
                let v = [p.x, y, p.z - self.floor];
                if v.iter().any(|c| !c.is_finite()) {
                    return Err(MotionError::NotFinite {
                        file: self.file.clone(),
                        frame: k,
                        joint: j,
                    });
                }
                frame[j] = v;
            }
            out.push(frame);
        }
        Ok(out)
    }
}
