//! The canonical frame and the observation builder (SPEC §1) on hand-built cases.

use humanflow::motion::skeleton::J;
use humanflow::motion::window::{build_observation, CanonicalTransform, Frame, WindowError};

/// A body at `pelvis` facing the world direction `yaw`: hips ±0.1 m to its sides, the other
/// joints stacked 0.1 m apart in height.
fn body(pelvis: [f64; 3], yaw: f64) -> Frame {
    let (s, c) = yaw.sin_cos();
    let left = [-s, c]; // the body's left: facing rotated +90°
    let mut f = [[0.0; 3]; J];
    for (j, p) in f.iter_mut().enumerate() {
        *p = [pelvis[0], pelvis[1], pelvis[2] + 0.05 * j as f64];
    }
    f[0] = pelvis;
    f[1] = [
        pelvis[0] + 0.1 * left[0],
        pelvis[1] + 0.1 * left[1],
        pelvis[2],
    ];
    f[2] = [
        pelvis[0] - 0.1 * left[0],
        pelvis[1] - 0.1 * left[1],
        pelvis[2],
    ];
    f
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() < 1e-12)
}

#[test]
fn reference_body_faces_plus_x_with_the_left_hip_at_plus_y() {
    let yaw = 2.1;
    let frames = vec![body([1.0, 2.0, 0.9], 0.3), body([3.0, 4.0, 0.9], yaw)];
    let vis = vec![[true; J]; 2];
    let t = CanonicalTransform::from_observation(&frames, &vis).unwrap();
    assert_eq!(t.reference_frame, 1);
    assert!((t.yaw - yaw).abs() < 1e-12);
    let c = t.frame_to_canonical(&frames[1]);
    assert!(close(c[0], [0.0, 0.0, 0.9]), "pelvis {:?}", c[0]);
    assert!(
        close(c[1], [0.0, 0.1, 0.9]) && close(c[2], [0.0, -0.1, 0.9]),
        "hips {:?} {:?}",
        c[1],
        c[2]
    );
    for f in &frames {
        for p in f {
            assert!(close(t.to_world(t.to_canonical(*p)), *p));
        }
    }
}

#[test]
fn reference_frame_is_the_last_with_pelvis_and_hips_observed() {
    let frames = vec![
        body([0.0; 3], 0.0),
        body([1.0, 0.0, 0.0], 1.0),
        body([2.0, 0.0, 0.0], 2.0),
    ];
    let mut vis = vec![[true; J]; 3];
    vis[2][2] = false; // right hip missing in the last frame
    let t = CanonicalTransform::from_observation(&frames, &vis).unwrap();
    assert_eq!(t.reference_frame, 1);
    // Without the hips anywhere (Occ-L), the last frame with the pelvis and both shoulders.
    let mut occ_l = vec![[true; J]; 3];
    for v in occ_l.iter_mut() {
        v[1] = false;
        v[2] = false;
    }
    let mut shoulders = frames.clone();
    for f in shoulders.iter_mut() {
        f[16] = f[1];
        f[17] = f[2];
    }
    let t = CanonicalTransform::from_observation(&shoulders, &occ_l).unwrap();
    assert_eq!(t.reference_frame, 2);
    assert!((t.yaw - 2.0).abs() < 1e-12);
    for v in vis.iter_mut() {
        v[0] = false;
    }
    assert_eq!(
        CanonicalTransform::from_observation(&frames, &vis),
        Err(WindowError::NoReferenceFrame)
    );
}

#[test]
fn filling_follows_the_spec() {
    let mut mean = [[0.0; 3]; J];
    for (j, m) in mean.iter_mut().enumerate() {
        *m = [0.0, 0.0, 0.01 * j as f64];
    }
    let t = 6;
    let frames: Vec<Frame> = (0..t)
        .map(|k| body([k as f64 * 0.1, 0.0, 0.9], 0.0))
        .collect();
    let mut vis = vec![[true; J]; t];
    vis[0] = [false; J]; // before any valid frame: the mean at the first observed pelvis
    vis[2][5] = false; // a missing joint: the mean at this frame's pelvis
    vis[3] = [false; J]; // a wholly missing frame: hold frame 2
    vis[4][0] = false; // pelvis missing: the mean at the last known pelvis (frame 2's)
    let t_obs = 5; // frame 5 is forecast: masked and held
    let obs = build_observation(&frames, &vis, t_obs, &mean).unwrap();
    let c = |k: usize, j: usize| obs.transform.to_canonical(frames[k][j]);
    assert_eq!(
        obs.transform.reference_frame, 2,
        "frame 4 lacks its pelvis, so frame 2 is the last complete one"
    );
    let p1 = c(1, 0);
    assert!(close(obs.joints[0][7], [p1[0], p1[1], p1[2] + 0.07]));
    let p2 = c(2, 0);
    assert!(close(obs.joints[2][5], [p2[0], p2[1], p2[2] + 0.05]));
    assert!(close(obs.joints[2][6], c(2, 6)));
    assert_eq!(obs.joints[3], obs.joints[2]);
    assert!(close(obs.joints[4][0], p2) && close(obs.joints[4][1], c(4, 1)));
    assert_eq!(obs.joints[5], obs.joints[4]);
    assert!(obs.visible[5].iter().all(|v| !v));
    let row = obs.encoder_input();
    assert_eq!(row.len(), t * 4 * J);
    assert_eq!(row[3 * J + 5 + 2 * 4 * J], 0.0, "mask of the missing joint");
    assert_eq!(row[3 * J + 6 + 2 * 4 * J], 1.0);
    assert!((row[2 * 4 * J + 3 * 6] as f64 - c(2, 6)[0]).abs() < 1e-6);
}

#[test]
fn bad_observations_are_typed_errors() {
    let mean = [[0.0; 3]; J];
    let frames = vec![body([0.0; 3], 0.0); 3];
    let e = build_observation(&frames, &[[true; J]; 2], 3, &mean).unwrap_err();
    assert!(matches!(e, WindowError::Shape(_)), "{e}");
    let mut bad = frames.clone();
    bad[1][4][2] = f64::NAN;
    let e = build_observation(&bad, &[[true; J]; 3], 3, &mean).unwrap_err();
    assert_eq!(e, WindowError::NotFinite { frame: 1, joint: 4 });
    let mut flat = frames.clone();
    flat[2][1] = flat[2][2];
    let e = build_observation(&flat, &[[true; J]; 3], 3, &mean).unwrap_err();
    assert_eq!(e, WindowError::NoFacing(2));
}
