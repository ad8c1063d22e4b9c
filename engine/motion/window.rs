//! Windows, the canonical human-centric frame, and the observation the noisy encoder reads
//! (SPEC §1).
//!
//! Canonical frame: the reference frame is the last frame whose pelvis and both hips are
//! observed; translate so that its pelvis is at x = y = 0 (z unchanged, so the floor stays at
//! z = 0) and rotate about z so that its facing, (left_hip − right_hip) × up on the floor, is +x
//! (then the left hip lies at +y).
//!
//! **(decision, beyond SPEC §1)** When no frame observes the pelvis and both hips — Occ-L masks
//! the hips in every frame — the reference frame is the last one observing the pelvis and both
//! shoulders, and the facing is (left_shoulder − right_shoulder) × up. Where the SPEC's rule
//! applies, it is the one used.
//!
//! Filling: a missing joint of a frame with observed joints is the mean configuration
//! (pelvis-relative, canonical) placed at the last known pelvis, **scaled to the person**
//! (decision, beyond SPEC §1): by the median, over every bone observed whole in the observed
//! frames, of its length over the mean configuration's (1 when no bone is observed whole), so
//! that a person larger or smaller than the training rig is not filled with the rig's body; a wholly missing frame repeats
//! the last valid frame (zero-order hold); frames before any valid frame take the mean
//! configuration at the first observed pelvis. Frames after T_obs (the forecast part) are masked
//! and filled the same way.

use super::skeleton::{
    J, LEFT_HIP, LEFT_SHOULDER, PELVIS, RIGHT_HIP, RIGHT_SHOULDER, SMPL_PARENTS,
};

/// Frames per window T.
pub const WINDOW: usize = 48;

/// Frames per second of every clip the engine uses (SPEC §1).
pub const FPS: f64 = 10.0;

/// One frame of joints, metres.
pub type Frame = [[f64; 3]; J];

/// The world ↔ canonical transform of a window: p_c = Rz(−yaw)·(p − (x, y, 0)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanonicalTransform {
    /// Facing angle of the reference frame in the world, radians (atan2 of the facing).
    pub yaw: f64,
    /// World x, y of the reference pelvis.
    pub origin: [f64; 2],
    /// The reference frame's index in the window.
    pub reference_frame: usize,
}

/// A problem building an observation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WindowError {
    /// No frame has the pelvis and both hips (or both shoulders) observed.
    #[error("no frame of the window observes the pelvis and both hips (or both shoulders), so it has no canonical frame")]
    NoReferenceFrame,
    /// The hips of the reference frame coincide on the floor, so there is no facing.
    #[error("frame {0}: the hips coincide on the floor plane, the facing is undefined")]
    NoFacing(usize),
    /// Inputs of inconsistent lengths.
    #[error("{0}")]
    Shape(String),
    /// A non-finite observed coordinate.
    #[error("frame {frame}, joint {joint}: observed position is not finite")]
    NotFinite {
        /// Frame.
        frame: usize,
        /// Joint.
        joint: usize,
    },
}

impl CanonicalTransform {
    /// The transform of a window from its observed joints and visibility.
    pub fn from_observation(joints: &[Frame], visible: &[[bool; J]]) -> Result<Self, WindowError> {
        let n = joints.len().min(visible.len());
        let with = |l: usize, r: usize| {
            (0..n)
                .rev()
                .find(|&t| visible[t][PELVIS] && visible[t][l] && visible[t][r])
                .map(|t| (t, l, r))
        };
        let (r, left, right) = with(LEFT_HIP, RIGHT_HIP)
            .or_else(|| with(LEFT_SHOULDER, RIGHT_SHOULDER))
            .ok_or(WindowError::NoReferenceFrame)?;
        let f = &joints[r];
        let across = [f[left][0] - f[right][0], f[left][1] - f[right][1]];
        // (across, 0) × (0, 0, 1) = (across_y, −across_x, 0).
        let facing = [across[1], -across[0]];
        if facing[0].hypot(facing[1]) < 1e-9 {
            return Err(WindowError::NoFacing(r));
        }
        Ok(CanonicalTransform {
            yaw: facing[1].atan2(facing[0]),
            origin: [f[PELVIS][0], f[PELVIS][1]],
            reference_frame: r,
        })
    }

    /// World → canonical.
    pub fn to_canonical(&self, p: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.yaw.sin_cos();
        let (x, y) = (p[0] - self.origin[0], p[1] - self.origin[1]);
        [c * x + s * y, -s * x + c * y, p[2]]
    }

    /// Canonical → world.
    pub fn to_world(&self, p: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.yaw.sin_cos();
        [
            c * p[0] - s * p[1] + self.origin[0],
            s * p[0] + c * p[1] + self.origin[1],
            p[2],
        ]
    }

    /// A whole frame to the canonical frame.
    pub fn frame_to_canonical(&self, f: &Frame) -> Frame {
        f.map(|p| self.to_canonical(p))
    }

    /// A whole frame back to the world.
    pub fn frame_to_world(&self, f: &Frame) -> Frame {
        f.map(|p| self.to_world(p))
    }

    /// Flat canonical motions `[S, T, J, 3]` (what the decoder writes) as S world-frame motions
    /// of T frames.
    pub fn motions_to_world(&self, flat: &[f32], samples: usize) -> Vec<Vec<Frame>> {
        let t = flat.len() / (samples.max(1) * J * 3);
        (0..samples)
            .map(|s| {
                (0..t)
                    .map(|k| {
                        std::array::from_fn(|j| {
                            let o = ((s * t + k) * J + j) * 3;
                            self.to_world([flat[o] as f64, flat[o + 1] as f64, flat[o + 2] as f64])
                        })
                    })
                    .collect()
            })
            .collect()
    }
}

/// What E_B reads, with the transform back to the world.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Filled joints, canonical frame, `[T][J][3]`.
    pub joints: Vec<Frame>,
    /// Visibility used (false for filled joints and for every frame from T_obs on).
    pub visible: Vec<[bool; J]>,
    /// World ↔ canonical.
    pub transform: CanonicalTransform,
}

impl Observation {
    /// E_B's input row-major `[T][3J + J]`: the filled joints, then the mask (1 visible, 0 not).
    pub fn encoder_input(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.joints.len() * 4 * J);
        for (f, v) in self.joints.iter().zip(&self.visible) {
            out.extend(f.iter().flat_map(|p| p.map(|c| c as f32)));
            out.extend(v.iter().map(|&b| if b { 1.0 } else { 0.0 }));
        }
        out
    }
}

/// The scale of the mean configuration for a person (see the module's *Filling*): the median,
/// over every bone (joint and parent both visible) of every frame, of its length over the mean
/// configuration's; 1 when no bone is visible whole. Bones of the mean configuration shorter
/// than 1 mm are left out.
pub fn fill_scale(joints: &[Frame], visible: &[[bool; J]], mean_pose: &Frame) -> f64 {
    let len = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let mut ratios = Vec::new();
    for (f, v) in joints.iter().zip(visible) {
        for j in 1..J {
            let p = SMPL_PARENTS[j] as usize;
            let m = len(mean_pose[j], mean_pose[p]);
            if v[j] && v[p] && m > 1e-3 {
                ratios.push(len(f[j], f[p]) / m);
            }
        }
    }
    if ratios.is_empty() {
        return 1.0;
    }
    ratios.sort_by(f64::total_cmp);
    let n = ratios.len();
    if n % 2 == 1 {
        ratios[n / 2]
    } else {
        0.5 * (ratios[n / 2 - 1] + ratios[n / 2])
    }
}

/// Build the observation of a window: `joints` and `visible` `[T][J]` (world frame; values of
/// invisible joints are ignored), the first `t_obs` frames observed, `mean_pose` the
/// pelvis-relative canonical mean configuration.
pub fn build_observation(
    joints: &[Frame],
    visible: &[[bool; J]],
    t_obs: usize,
    mean_pose: &Frame,
) -> Result<Observation, WindowError> {
    let t = joints.len();
    if visible.len() != t || t_obs > t {
        return Err(WindowError::Shape(format!(
            "{t} frames of joints, {} of visibility, T_obs {t_obs}",
            visible.len()
        )));
    }
    let vis: Vec<[bool; J]> = (0..t)
        .map(|k| if k < t_obs { visible[k] } else { [false; J] })
        .collect();
    for (k, f) in joints.iter().enumerate() {
        for j in 0..J {
            if vis[k][j] && f[j].iter().any(|c| !c.is_finite()) {
                return Err(WindowError::NotFinite { frame: k, joint: j });
            }
        }
    }
    let transform = CanonicalTransform::from_observation(&joints[..t_obs], &vis[..t_obs])?;
    let canon: Vec<Frame> = joints
        .iter()
        .map(|f| transform.frame_to_canonical(f))
        .collect();
    let first_pelvis = (0..t)
        .find(|&k| vis[k][PELVIS])
        .map(|k| canon[k][PELVIS])
        .ok_or(WindowError::NoReferenceFrame)?;
    let k = fill_scale(joints, &vis, mean_pose);
    let place = |pelvis: [f64; 3]| -> Frame {
        mean_pose.map(|m| {
            [
                pelvis[0] + k * m[0],
                pelvis[1] + k * m[1],
                pelvis[2] + k * m[2],
            ]
        })
    };
    let mut out = Vec::with_capacity(t);
    let mut last_valid: Option<Frame> = None;
    let mut last_pelvis = first_pelvis;
    for k in 0..t {
        let any = vis[k].iter().any(|&b| b);
        if !any {
            out.push(last_valid.unwrap_or_else(|| place(first_pelvis)));
            continue;
        }
        if vis[k][PELVIS] {
            last_pelvis = canon[k][PELVIS];
        }
        let mean = place(last_pelvis);
        let mut f = [[0.0; 3]; J];
        for j in 0..J {
            f[j] = if vis[k][j] { canon[k][j] } else { mean[j] };
        }
        last_valid = Some(f);
        out.push(f);
    }
    Ok(Observation {
        joints: out,
        visible: vis,
        transform,
    })
}
