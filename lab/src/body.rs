//! Other bodies for the same motion: skeletons of other proportions, mirror images and other
//! speeds, all made through forward kinematics on the file's own skeleton, so that every frame
//! stays a whole body with constant bone lengths and the pose noise of the protocols still acts
//! on the rotations. The training material draws them as augmentations
//! (`make-train-data --augment`), and `eval --bodies SEED` evaluates on them (the
//! other-proportions validation set, [`BodyRanges::OTHER_PROPORTIONS`]).
//!
//! **Stature** (a definition of this project): the straight chain from the ankle to the head
//! joint (shin + thigh, the mean of both legs, + the hips' drop below the pelvis along the
//! spine + pelvis → spine1 → spine2 → spine3 → neck → head) plus [`STATURE_MARGIN`] for the
//! ankle's height above the sole and the head above its joint. The Bandai rig reads about
//! 1.60 m.

use glam::{DMat3, DVec3};

use humanflow::motion::clip::{MotionError, Shape, SkeletalClip};
use humanflow::motion::skeleton::{J, LEFT_HIP, PELVIS, RIGHT_HIP, SMPL_PARENTS};
use humanflow::motion::window::Frame;
use humanflow::rng::Rng;

/// Bone groups, each drawn with one scale (left and right together, ±3 % apart): the SMPL
/// joints at the bones' ends. The hips (their width) are drawn apart, with their distance.
pub const BONE_GROUPS: [(&str, &[usize]); 10] = [
    ("hip width", &[LEFT_HIP, RIGHT_HIP]),
    ("lower spine", &[3, 6]),
    ("upper spine and neck", &[9, 12]),
    ("head", &[15]),
    ("collars (shoulder width)", &[13, 14, 16, 17]),
    ("upper arms", &[18, 19]),
    ("forearms", &[20, 21]),
    ("thighs", &[4, 5]),
    ("shins", &[7, 8]),
    ("feet", &[10, 11]),
];

/// What the ankle's height above the sole and the head above its joint add to the straight
/// chain of [`stature`], metres.
pub const STATURE_MARGIN: f64 = 0.30;

const SPINE1: usize = 3;

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    DVec3::from(a).distance(DVec3::from(b))
}

/// The legs' part of the stature: shin + thigh (mean of both legs) + the hips' drop below the
/// pelvis along the spine.
fn leg_chain(f: &Frame) -> f64 {
    let p = |j: usize| DVec3::from(f[j]);
    let up = (p(SPINE1) - p(PELVIS)).normalize_or_zero();
    let leg = |hip: usize, knee: usize, ankle: usize| {
        dist(f[ankle], f[knee]) + dist(f[knee], f[hip]) - (p(hip) - p(PELVIS)).dot(up)
    };
    0.5 * (leg(LEFT_HIP, 4, 7) + leg(RIGHT_HIP, 5, 8))
}

/// The stature of the body in a frame of SMPL joints, metres (the module's definition). Bone
/// lengths are the same in every frame of a skeletal clip, so any frame gives it.
pub fn stature(f: &Frame) -> f64 {
    let torso: f64 = [SPINE1, 6, 9, 12, 15]
        .iter()
        .map(|&j| dist(f[j], f[SMPL_PARENTS[j] as usize]))
        .sum();
    leg_chain(f) + torso + STATURE_MARGIN
}

/// The distance from the pelvis joint to each hip joint, metres (mean of the two).
pub fn hip_distance(f: &Frame) -> f64 {
    0.5 * (dist(f[LEFT_HIP], f[PELVIS]) + dist(f[RIGHT_HIP], f[PELVIS]))
}

/// A body for a clip's motion.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Body {
    /// Scale of the bone ending at each SMPL joint (the pelvis's entry is unused; an
    /// interpolated joint such as spine3 follows the bone it lies on). For the hips it scales
    /// their sideways offset, the hip width.
    pub bone: [f64; J],
    /// The hips' distance from the pelvis joint, metres: the hips drop below the pelvis along
    /// the spine until they are this far from it (where it is shorter than their sideways
    /// offset, they sit level with the pelvis at this distance). None keeps the rig's drop.
    pub hip_distance: Option<f64>,
    /// Stature after the bone scales, metres (one overall scale of the skeleton); None keeps
    /// the scale the bones give.
    pub height: Option<f64>,
}

/// Ranges of random bodies.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BodyRanges {
    /// Scale of each bone group (uniform).
    pub bone: [f64; 2],
    /// Hip distance from the pelvis, metres (uniform).
    pub hip_distance: [f64; 2],
    /// Stature, metres (uniform).
    pub height: [f64; 2],
}

impl BodyRanges {
    /// The other-proportions validation set: hips 10–16 cm from the pelvis (SMPL-style
    /// placement; the Bandai rig's are 6.8 cm), each bone group ×0.8–1.25, statures 1.5–1.95 m.
    pub const OTHER_PROPORTIONS: BodyRanges = BodyRanges {
        bone: [0.8, 1.25],
        hip_distance: [0.10, 0.16],
        height: [1.5, 1.95],
    };
    /// The training augmentation: wider than the validation set on every axis, and including
    /// the rig's own hip placement.
    pub const TRAINING: BodyRanges = BodyRanges {
        bone: [0.8, 1.25],
        hip_distance: [0.06, 0.17],
        height: [1.45, 2.0],
    };

    /// An error naming the first range that is empty, reversed, not finite or not positive.
    pub fn check(&self) -> Result<(), String> {
        for (name, r) in [
            ("bone scale", self.bone),
            ("hip distance", self.hip_distance),
            ("height", self.height),
        ] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] > 0.0 && r[0] <= r[1]) {
                return Err(format!("{name} range {r:?}: needs finite 0 < low ≤ high"));
            }
        }
        if self.height[0] <= STATURE_MARGIN {
            return Err(format!(
                "height range {:?}: statures must exceed the {STATURE_MARGIN} m margin",
                self.height
            ));
        }
        Ok(())
    }
}

impl Body {
    /// The rig's own body: no change.
    pub fn rig() -> Self {
        Body {
            bone: [1.0; J],
            hip_distance: None,
            height: None,
        }
    }

    /// A random body within `ranges`.
    pub fn draw(ranges: &BodyRanges, rng: &mut Rng) -> Self {
        let mut bone = [1.0; J];
        for (_, joints) in BONE_GROUPS {
            let s = rng.range(ranges.bone[0], ranges.bone[1]);
            for &j in joints {
                bone[j] = s * rng.range(0.985, 1.015);
            }
        }
        Body {
            bone,
            hip_distance: Some(rng.range(ranges.hip_distance[0], ranges.hip_distance[1])),
            height: Some(rng.range(ranges.height[0], ranges.height[1])),
        }
    }

    /// `clip`'s motion on this body. The root's trajectory is scaled with the legs (strides and
    /// the pelvis's height follow them), about its first frame's position on the floor. Errors
    /// where the skeleton lacks what the change needs (the hips and spine1 read from joints
    /// right below the pelvis's, for a hip distance) or a value is not finite and positive.
    pub fn apply(&self, clip: &SkeletalClip) -> Result<SkeletalClip, MotionError> {
        let fail = |message: String| MotionError::File {
            file: clip.file.clone(),
            message,
        };
        if let Some((j, s)) = self
            .bone
            .iter()
            .enumerate()
            .find(|(_, s)| !(s.is_finite() && **s > 0.0))
        {
            return Err(fail(format!(
                "body: bone scale {s} of joint {j} must be finite and > 0"
            )));
        }
        for (name, v) in [("hip distance", self.hip_distance), ("height", self.height)] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(fail(format!("body: {name} {v} must be finite and > 0")));
                }
            }
        }
        let bvh = clip.bvh();
        let rest = bvh.local_pose(0);
        let root = clip.root_joint();
        let units = clip.map().units;
        // The joints' changes before the overall scale, with the hips placed at `d_pre`.
        let place = |d_pre: Option<f64>| -> Result<Vec<(DMat3, DVec3)>, MotionError> {
            let mut joint = vec![(DMat3::IDENTITY, DVec3::ZERO); bvh.joints.len()];
            for k in 1..J {
                let (b, alone) = clip.source_joint(k);
                if alone && b != root && clip.in_body(b) {
                    joint[b] = (
                        DMat3::from_diagonal(DVec3::splat(self.bone[k])),
                        DVec3::ZERO,
                    );
                }
            }
            let Some(d) = d_pre else { return Ok(joint) };
            let below_root = |k: usize, what: &str| -> Result<usize, MotionError> {
                let (b, alone) = clip.source_joint(k);
                if alone && bvh.joints[b].parent == Some(root) {
                    Ok(b)
                } else {
                    Err(fail(format!(
                        "body: a hip distance needs {what} read from a joint right below the pelvis's"
                    )))
                }
            };
            let up = rest[below_root(SPINE1, "spine1")?].0.normalize_or_zero();
            if up == DVec3::ZERO {
                return Err(fail(
                    "body: spine1 sits on the pelvis, so the spine has no direction".into(),
                ));
            }
            let along = DMat3::from_cols(up * up.x, up * up.y, up * up.z);
            for k in [LEFT_HIP, RIGHT_HIP] {
                let b = below_root(k, "the hips")?;
                let m = (DMat3::IDENTITY - along) * self.bone[k];
                let side = (m * rest[b].0).length();
                let d = d / units;
                joint[b] = if d > side {
                    (m, -up * (d * d - side * side).sqrt())
                } else if side > 0.0 {
                    (m * (d / side), DVec3::ZERO)
                } else {
                    (m, DVec3::ZERO)
                };
            }
            Ok(joint)
        };
        let first = |c: &SkeletalClip| -> Result<Frame, MotionError> {
            c.joints(None)?
                .into_iter()
                .next()
                .ok_or_else(|| fail("body: the clip has no frame".into()))
        };
        let before = first(clip)?;
        let shape = |joint: Vec<(DMat3, DVec3)>, root_scale: f64| {
            let up_axis = clip.map().axes[2].0;
            let mut root_ref = rest[root].0;
            root_ref[up_axis] = 0.0;
            Shape {
                joint,
                root_scale,
                root_ref,
            }
        };
        // The overall scale follows the stature, and the hips' distance is the scaled body's:
        // a few rounds of the fixed point (the stature hardly depends on the hips' drop).
        let mut overall = 1.0;
        let mut joint = place(self.hip_distance)?;
        let mut mid = first(&clip.with_shape(shape(joint.clone(), 1.0))?)?;
        if let Some(h) = self.height {
            for _ in 0..4 {
                overall *= (h - STATURE_MARGIN) / (stature(&mid) - STATURE_MARGIN);
                if !(overall.is_finite() && overall > 0.0) {
                    return Err(fail(format!("body: height {h} gives no overall scale")));
                }
                joint = place(self.hip_distance.map(|d| d / overall))?;
                let scaled: Vec<_> = joint
                    .iter()
                    .map(|(m, c)| (*m * overall, *c * overall))
                    .collect();
                mid = first(&clip.with_shape(shape(scaled, 1.0))?)?;
            }
        }
        for (m, c) in joint.iter_mut() {
            *m *= overall;
            *c *= overall;
        }
        let legs = leg_chain(&mid) / leg_chain(&before);
        if !(legs.is_finite() && legs > 0.0) {
            return Err(fail("body: the rig's legs have no length".into()));
        }
        clip.with_shape(shape(joint, legs))
    }
}

/// The augmentations of the training material, drawn once per clip and variant.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Augment {
    /// Probability of a random body (else the rig's).
    pub p_body: f64,
    /// Ranges of the random bodies.
    pub bodies: BodyRanges,
    /// Probability of the mirror image.
    pub p_mirror: f64,
    /// Probability of another speed (else 1).
    pub p_speed: f64,
    /// Speed range, log-uniform.
    pub speed: [f64; 2],
}

/// What [`Augment::draw`] chose.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Augmented {
    /// The random body, if one was drawn.
    pub body: Option<Body>,
    /// Mirrored.
    pub mirrored: bool,
    /// Playback speed.
    pub speed: f64,
}

impl Augment {
    /// No augmentation.
    pub const NONE: Augment = Augment {
        p_body: 0.0,
        bodies: BodyRanges::TRAINING,
        p_mirror: 0.0,
        p_speed: 0.0,
        speed: [1.0, 1.0],
    };
    /// The default's recipe: a random body in 75 % of the copies, the mirror image in half,
    /// another speed (0.7–1.4×) in half.
    pub const TRAINING: Augment = Augment {
        p_body: 0.75,
        bodies: BodyRanges::TRAINING,
        p_mirror: 0.5,
        p_speed: 0.5,
        speed: [0.7, 1.4],
    };

    /// An error naming the first setting out of range.
    pub fn check(&self) -> Result<(), String> {
        for (name, p) in [
            ("body probability", self.p_body),
            ("mirror probability", self.p_mirror),
            ("speed probability", self.p_speed),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} {p}: must be within 0–1"));
            }
        }
        self.bodies.check()?;
        let s = self.speed;
        if !(s[0].is_finite() && s[1].is_finite() && s[0] > 0.0 && s[0] <= s[1]) {
            return Err(format!("speed range {s:?}: needs finite 0 < low ≤ high"));
        }
        Ok(())
    }

    /// Whether it changes anything.
    pub fn is_none(&self) -> bool {
        self.p_body == 0.0
            && self.p_mirror == 0.0
            && (self.p_speed == 0.0 || self.speed == [1.0, 1.0])
    }

    /// Draw one augmentation and apply it to `clip`. The draws are made in a fixed order
    /// whatever is chosen, so one setting's change leaves the others' draws alone.
    pub fn draw(
        &self,
        clip: &SkeletalClip,
        rng: &mut Rng,
    ) -> Result<(SkeletalClip, Augmented), MotionError> {
        let body = Body::draw(&self.bodies, rng);
        let (use_body, mirror, use_speed) = (
            rng.chance(self.p_body),
            rng.chance(self.p_mirror),
            rng.chance(self.p_speed),
        );
        let speed = (self.speed[0].ln() + (self.speed[1] / self.speed[0]).ln() * rng.unit()).exp();
        let mut out = if use_body {
            body.apply(clip)?
        } else {
            clip.clone()
        };
        if mirror {
            out = out.mirrored();
        }
        let speed = if use_speed { speed } else { 1.0 };
        if speed != 1.0 {
            out = out.at_speed(speed)?;
        }
        Ok((
            out,
            Augmented {
                body: use_body.then_some(body),
                mirrored: mirror,
                speed,
            },
        ))
    }
}
