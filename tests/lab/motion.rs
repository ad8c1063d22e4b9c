//! Motion input: every clip of ../shared/data loads through the BVH reader and the Bandai joint
//! map, bone lengths stay constant across the frames of a clip, malformed files give typed
//! errors that say where, and the metrics agree with hand-computed cases.
//!
//! The data tests read `../shared/data` (or `HUMANFLOW_DATA`); without it they fail, unless
//! `HUMANFLOW_SKIP_DATA_TESTS=1` says to leave them out.

use crate::common;

use common::data_dir;
use std::path::{Path, PathBuf};

use humanflow::motion::bvh::{Bvh, BvhError};
use humanflow::motion::clip::{MotionError, SkeletalClip};
use humanflow::motion::skeleton::{JointMap, SMPL_PARENTS};
use humanflow_lab::metrics;

fn clips(dir: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for set in ["bandai-1/data", "bandai-2/data"] {
        for e in std::fs::read_dir(dir.join(set)).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if name.ends_with(".bvh") || name.ends_with(".bvh.gz") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

#[test]
fn every_clip_loads_and_keeps_its_bone_lengths() {
    let Some(dir) = data_dir() else { return };
    let paths = clips(&dir);
    assert_eq!(
        paths.len(),
        174 + 1012,
        "clip count under {}",
        dir.display()
    );
    let map = JointMap::bandai();
    let (mut frames, mut seconds, mut worst) = (0usize, 0.0f64, 0.0f64);
    let mut shortest = usize::MAX;
    for p in &paths {
        let clip = SkeletalClip::load(p, &map).unwrap_or_else(|e| panic!("{e}"));
        let joints = clip.joints(None).unwrap();
        assert_eq!(joints.len(), clip.frames());
        frames += joints.len();
        shortest = shortest.min(joints.len());
        seconds += clip.duration();
        // Floor at z = 0: the lowest joint of the clip.
        let low = joints
            .iter()
            .flat_map(|f| f.iter().map(|q| q[2]))
            .fold(f64::INFINITY, f64::min);
        assert!(low.abs() < 1e-9, "{}: lowest joint at {low}", p.display());
        for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
            let len = |f: &[[f64; 3]; 22]| {
                let (a, b) = (f[j], f[parent as usize]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            };
            let l0 = len(&joints[0]);
            for f in &joints {
                worst = worst.max((len(f) - l0).abs());
            }
        }
    }
    eprintln!(
        "{} clips, {} frames at 10 fps, {:.1} min, shortest {} frames; largest bone-length change {:.2e} m",
        paths.len(),
        frames,
        seconds / 60.0,
        shortest,
        worst
    );
    assert!(
        worst < 1e-9,
        "a bone length changes by {worst} m within a clip"
    );
}

#[test]
fn skeleton_is_metres_z_up_and_not_mirrored() {
    // The conversion is a rotation (determinant +1), so it cannot mirror.
    let m = JointMap::bandai();
    let e = |v: [f64; 3]| m.convert(glam::DVec3::from_array(v)) / m.units;
    let det = glam::DMat3::from_cols(e([1.0, 0.0, 0.0]), e([0.0, 1.0, 0.0]), e([0.0, 0.0, 1.0]))
        .determinant();
    assert!((det - 1.0).abs() < 1e-12, "axes determinant {det}");
    let Some(dir) = data_dir() else { return };
    let clip =
        SkeletalClip::load(dir.join("bandai-1/data/dataset-1_walk_normal_001.bvh"), &m).unwrap();
    let frames = clip.joints(None).unwrap();
    let f = frames[0];
    let height = f[15][2] - f[0][2];
    assert!(
        (0.4..0.9).contains(&height),
        "head {height} m above the pelvis"
    );
    // A walk goes the way the body faces: facing = (left_hip − right_hip) × up (SPEC §1).
    let (first, last) = (frames[0][0], frames[frames.len() - 1][0]);
    let walked = [last[0] - first[0], last[1] - first[1]];
    assert!(
        walked[0].hypot(walked[1]) > 1.0,
        "the walk covers {walked:?}"
    );
    let agree = frames
        .iter()
        .filter(|f| {
            let across = [f[1][0] - f[2][0], f[1][1] - f[2][1]];
            across[1] * walked[0] - across[0] * walked[1] > 0.0
        })
        .count();
    assert!(
        agree * 10 > frames.len() * 9,
        "the body faces the walking direction in only {agree} of {} frames",
        frames.len()
    );
}

const TINY: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Leg
  {
    OFFSET 0 -10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
0 100 0 90 0 0 0 0 0
0 100 0 0 0 0 0 0 0
";

#[test]
fn forward_kinematics_of_a_tiny_skeleton() {
    let b = Bvh::parse("tiny", TINY).unwrap();
    assert_eq!((b.joints.len(), b.frames(), b.channels), (2, 2, 9));
    // Frame 0: the root rotated 90° about z takes the leg's offset (0, −10, 0) to (10, 0, 0).
    let p = b.forward_kinematics(&b.local_pose(0));
    assert!(
        (p[1] - glam::DVec3::new(10.0, 100.0, 0.0)).length() < 1e-9,
        "{:?}",
        p[1]
    );
    let p = b.forward_kinematics(&b.local_pose(1));
    assert!(
        (p[1] - glam::DVec3::new(0.0, 90.0, 0.0)).length() < 1e-9,
        "{:?}",
        p[1]
    );
}

fn err(text: &str) -> BvhError {
    match Bvh::parse("bad.bvh", text) {
        Err(e) => e,
        Ok(_) => panic!("malformed BVH must not parse"),
    }
}

#[test]
fn malformed_bvh_names_file_and_line_or_frame() {
    let e = err("MOTION\n").to_string();
    assert!(e.contains("bad.bvh:1") && e.contains("HIERARCHY"), "{e}");
    let e = err(&TINY.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation")).to_string();
    assert!(
        e.contains("bad.bvh:9") && e.contains("CHANNELS says 4 but lists 3"),
        "{e}"
    );
    let e = err(&TINY.replace("  }\n}\nMOTION", "  }\nMOTION")).to_string();
    assert!(e.contains("MOTION inside the hierarchy"), "{e}");
    let e = err(&TINY.replace("0 100 0 0 0 0 0 0 0\n", "")).to_string();
    assert!(
        e.contains("frame 1") && e.contains("ends after 1 of the 2 frames"),
        "{e}"
    );
    let e = err(&TINY.replace("0 100 0 0 0 0 0 0 0", "0 100 0 0 0 zero 0 0 0")).to_string();
    assert!(
        e.contains("bad.bvh:20: frame 1") && e.contains("\"zero\" in column 6"),
        "{e}"
    );
    let e = err(&TINY.replace("0 100 0 0 0 0 0 0 0", "0 100 0 0 0 0 0 0")).to_string();
    assert!(
        e.contains("frame 1") && e.contains("8 values, the hierarchy has 9 channels"),
        "{e}"
    );
    let e = err(&TINY.replace("Yrotation\n    End", "Wrotation\n    End")).to_string();
    assert!(e.contains("unknown channel \"Wrotation\""), "{e}");
}

#[test]
fn a_map_naming_joints_the_skeleton_lacks_is_an_error() {
    let b = Bvh::parse("tiny.bvh", TINY).unwrap();
    match SkeletalClip::new("tiny.bvh".into(), b, &JointMap::bandai()) {
        Err(MotionError::UnknownJoints { file, missing }) => {
            assert_eq!(file, "tiny.bvh");
            assert!(
                missing.contains(&"UpperLeg_L".to_string())
                    && !missing.contains(&"Hips".to_string()),
                "{missing:?}"
            );
        }
        other => panic!("expected UnknownJoints, got {other:?}"),
    }
    let e = JointMap::parse("broken", "units: -1\nhead: lerp A B\nelbow: X\n").unwrap_err();
    let all = e.problems.join("\n");
    assert!(
        all.contains("line 1: units")
            && all.contains("line 2")
            && all.contains("\"elbow\" is not an SMPL joint"),
        "{all}"
    );
    assert!(all.contains("no source for SMPL joint pelvis"), "{all}");
}

fn still(z: f64) -> [[f64; 3]; 22] {
    let mut f = [[0.0; 3]; 22];
    for (j, p) in f.iter_mut().enumerate() {
        *p = [0.01 * j as f64, 0.0, z];
    }
    f
}

#[test]
fn metrics_on_hand_computed_cases() {
    let gt: Vec<_> = (0..4).map(|_| still(0.0)).collect();
    // Every joint 3 cm off along x and 4 cm along y: 50 mm.
    let pred: Vec<_> = gt
        .iter()
        .map(|f| f.map(|p| [p[0] + 0.03, p[1] + 0.04, p[2]]))
        .collect();
    assert!((metrics::gmpjpe(&pred, &gt, |_, _| true).unwrap() - 50.0).abs() < 1e-9);
    assert!((metrics::gmpjpe(&pred, &gt, |_, j| j == 0).unwrap() - 50.0).abs() < 1e-9);
    assert!(metrics::gmpjpe(&pred, &gt, |_, _| false).is_none());
    assert!(
        metrics::accel_error(&pred, &gt, 10.0).unwrap().abs() < 1e-12,
        "a constant offset has no acceleration error"
    );
    // One joint jumps 1 cm up at frame 2: second differences 0.01 and −0.02 → frames 1 and 2.
    let mut jump = gt.clone();
    jump[2][5][2] += 0.01;
    let a = metrics::accel_error(&jump, &gt, 10.0).unwrap();
    let want = (0.01 + 0.02) / (2.0 * 22.0) * 100.0;
    assert!((a - want).abs() < 1e-12, "{a} vs {want}");
    // Feet gliding at 0.2 m/s along x on the ground skate in every transition; at 0.05 m/s not.
    let glide = |v: f64| -> Vec<[[f64; 3]; 22]> {
        (0..5)
            .map(|k| still(0.02).map(|p| [p[0] + v * k as f64 / 10.0, p[1], p[2]]))
            .collect()
    };
    assert_eq!(metrics::foot_skating(&glide(0.2), 0.0, 10.0), Some(1.0));
    assert_eq!(metrics::foot_skating(&glide(0.05), 0.0, 10.0), Some(0.0));
    // Gliding above 0.15 m is not skating.
    let high: Vec<_> = glide(0.2)
        .iter()
        .map(|f| f.map(|p| [p[0], p[1], p[2] + 0.2]))
        .collect();
    assert_eq!(metrics::foot_skating(&high, 0.0, 10.0), Some(0.0));
    // Toes 2 cm below the ground in half of the frames: 10 mm on average; above it: 0.
    let mut sink = gt.clone();
    for f in sink.iter_mut().take(2) {
        f[10][2] = -0.02;
        f[11][2] = -0.02;
    }
    assert!((metrics::penetration(&sink, 0.0).unwrap() - 10.0).abs() < 1e-9);
    assert_eq!(metrics::penetration(&gt, -1.0), Some(0.0));
    assert_eq!(metrics::ground_height(&sink), -0.02);
    // Forecasting: error grows 10 mm a frame from frame 2 on.
    let drift: Vec<_> = (0..4)
        .map(|k| gt[k].map(|p| [p[0] + 0.01 * (k as f64 - 1.0).max(0.0), p[1], p[2]]))
        .collect();
    let (ade, fde) = metrics::ade_fde(&drift, &gt, 2).unwrap();
    assert!(
        (ade - 15.0).abs() < 1e-9 && (fde - 20.0).abs() < 1e-9,
        "{ade} {fde}"
    );
    let (bade, bfde) = metrics::best_of(&[drift.clone(), gt.clone()], &gt, 2).unwrap();
    assert!(bade.abs() < 1e-12 && bfde.abs() < 1e-12);
}

#[test]
fn plain_joint_files() {
    use humanflow::motion::joints_file::JointsFile;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/joints");
    let want = |t: usize, k: usize, c: usize| t as f64 + 0.01 * k as f64 + 0.001 * c as f64;
    let a = JointsFile::load(dir.join("ramp_f32.npy")).unwrap();
    assert_eq!((a.frames.len(), a.fps), (7, None));
    assert!((a.frames[3][21][2] - want(3, 21, 2)).abs() < 1e-6);
    let b = JointsFile::load(dir.join("ramp_30fps.npz")).unwrap();
    assert_eq!(b.fps, Some(30.0));
    assert_eq!(b.frames[6][5][1], want(6, 5, 1));
    // 7 frames at 30 fps last 0.2 s: 3 frames at 10 fps, every third source frame.
    let r = b.resampled(30.0);
    assert_eq!(r.len(), 3);
    assert_eq!(r[2][0][0], want(6, 0, 0));
    let e = JointsFile::load(dir.join("wrong_shape.npy"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("wrong_shape.npy")
            && e.contains("[7, 21, 3]")
            && e.contains("expected [T, 22, 3]"),
        "{e}"
    );
    let e = JointsFile::load(dir.join("int.npy"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("dtype \"<i4\""), "{e}");
}

// ---- Other bodies, mirror images and speeds (motion::body) ----

use humanflow::motion::skeleton::MIRROR;
use humanflow_lab::body::{hip_distance, stature, Augment, Body, BodyRanges};

fn bundled() -> SkeletalClip {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz");
    SkeletalClip::load(p, &JointMap::bandai()).unwrap()
}

fn bone_lengths(f: &[[f64; 3]; 22]) -> Vec<f64> {
    (1..22)
        .map(|j| {
            let p = SMPL_PARENTS[j] as usize;
            (0..3)
                .map(|k| (f[j][k] - f[p][k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect()
}

#[test]
fn the_rigs_own_body_leaves_the_motion_alone() {
    let clip = bundled();
    let a = clip.joints(None).unwrap();
    let b = Body::rig().apply(&clip).unwrap().joints(None).unwrap();
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .flat_map(|(x, y)| {
            x.iter()
                .zip(y)
                .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        })
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "the rig's body moved a joint by {worst} m");
    let s = stature(&a[0]);
    assert!(
        (1.45..1.75).contains(&s),
        "the Bandai rig's stature reads {s} m"
    );
    let h = hip_distance(&a[0]);
    assert!(
        (0.06..0.075).contains(&h),
        "the Bandai rig's hips are {h} m from the pelvis"
    );
}

#[test]
fn random_bodies_are_whole_bodies_within_their_ranges() {
    let clip = bundled();
    let r = BodyRanges::OTHER_PROPORTIONS;
    let base = clip.joints(None).unwrap();
    let mut rng = humanflow::rng::Rng::salted(3, humanflow_lab::synth::SALT);
    let mut statures = Vec::new();
    for _ in 0..12 {
        let body = Body::draw(&r, &mut rng);
        let c = body.apply(&clip).unwrap();
        let f = c.joints(None).unwrap();
        assert_eq!(f.len(), base.len());
        let first = bone_lengths(&f[0]);
        for (k, fr) in f.iter().enumerate() {
            for (a, b) in bone_lengths(fr).iter().zip(&first) {
                assert!(
                    (a - b).abs() < 1e-6,
                    "frame {k}: a bone changed length ({a} vs {b})"
                );
            }
        }
        let s = stature(&f[0]);
        let want = body.height.unwrap();
        assert!((s - want).abs() < 1e-3, "stature {s}, asked for {want}");
        assert!((r.height[0]..=r.height[1]).contains(&want));
        let h = hip_distance(&f[0]);
        let want = body.hip_distance.unwrap();
        assert!(
            (h - want).abs() < 1e-3,
            "hips {h} m from the pelvis, asked for {want}"
        );
        assert!((r.hip_distance[0]..=r.hip_distance[1]).contains(&want));
        let floor = f
            .iter()
            .flat_map(|x| x.iter().map(|p| p[2]))
            .fold(f64::INFINITY, f64::min);
        assert!(floor.abs() < 1e-9, "lowest joint at {floor}");
        statures.push(s);
    }
    let spread =
        statures.iter().cloned().fold(0.0, f64::max) - statures.iter().cloned().fold(9.0, f64::min);
    assert!(spread > 0.15, "12 bodies span only {spread} m of stature");
}

#[test]
fn a_mirrored_clip_swaps_left_and_right_and_twice_is_the_clip() {
    let clip = bundled();
    let a = clip.joints(None).unwrap();
    let m = clip.mirrored().joints(None).unwrap();
    for (fa, fm) in a.iter().zip(&m) {
        for j in 0..22 {
            let p = fa[MIRROR[j]];
            assert_eq!(fm[j], [p[0], -p[1], p[2]]);
        }
    }
    assert_eq!(clip.mirrored().mirrored().joints(None).unwrap(), a);
}

#[test]
fn a_faster_clip_is_the_same_motion_in_fewer_frames() {
    let clip = bundled();
    let a = clip.joints(None).unwrap();
    let f = clip.at_speed(2.0).unwrap().joints(None).unwrap();
    assert_eq!(f.len(), (a.len() - 1) / 2 + 1);
    for (k, fr) in f.iter().enumerate() {
        for j in 0..22 {
            for c in 0..3 {
                assert!(
                    (fr[j][c] - a[2 * k][j][c]).abs() < 1e-9,
                    "frame {k} joint {j}"
                );
            }
        }
    }
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = clip.at_speed(bad).unwrap_err().to_string();
        assert!(e.contains("speed"), "{e}");
    }
}

#[test]
fn bad_bodies_and_augmentations_are_refused_by_name() {
    let clip = bundled();
    let mut b = Body::rig();
    b.bone[4] = 0.0;
    assert!(b
        .apply(&clip)
        .unwrap_err()
        .to_string()
        .contains("bone scale 0 of joint 4"));
    let b = Body {
        height: Some(f64::NAN),
        ..Body::rig()
    };
    assert!(b.apply(&clip).unwrap_err().to_string().contains("height"));
    assert!(Augment::NONE.check().is_ok() && Augment::NONE.is_none());
    assert!(Augment::TRAINING.check().is_ok() && !Augment::TRAINING.is_none());
    let bad = Augment {
        p_mirror: 1.5,
        ..Augment::TRAINING
    };
    assert!(bad.check().unwrap_err().contains("mirror probability"));
    let bad = Augment {
        speed: [1.4, 0.7],
        ..Augment::TRAINING
    };
    assert!(bad.check().unwrap_err().contains("speed range"));
    let mut r = BodyRanges::TRAINING;
    r.height = [0.2, 1.0];
    assert!(r.check().unwrap_err().contains("height"));
}

#[test]
fn augmentation_draws_every_kind_and_is_repeatable() {
    let clip = bundled();
    let (mut bodies, mut mirrors, mut speeds) = (0, 0, 0);
    for s in 0..40 {
        let mut r1 = humanflow::rng::Rng::salted(s, humanflow_lab::synth::SALT);
        let mut r2 = humanflow::rng::Rng::salted(s, humanflow_lab::synth::SALT);
        let (c1, what) = Augment::TRAINING.draw(&clip, &mut r1).unwrap();
        let (c2, again) = Augment::TRAINING.draw(&clip, &mut r2).unwrap();
        assert_eq!(what, again);
        assert_eq!(c1.joints(None).unwrap(), c2.joints(None).unwrap());
        bodies += what.body.is_some() as usize;
        mirrors += what.mirrored as usize;
        if what.speed != 1.0 {
            speeds += 1;
            assert!((0.7..=1.4).contains(&what.speed), "speed {}", what.speed);
        }
        let (_, none) = Augment::NONE.draw(&clip, &mut r1).unwrap();
        assert_eq!(none.body, None);
        assert!(!none.mirrored && none.speed == 1.0);
    }
    assert!(
        (20..=38).contains(&bodies),
        "{bodies} of 40 on a random body (75 % asked)"
    );
    assert!(
        (10..=30).contains(&mirrors),
        "{mirrors} of 40 mirrored (50 % asked)"
    );
    assert!(
        (10..=30).contains(&speeds),
        "{speeds} of 40 at another speed (50 % asked)"
    );
}
