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
    // The mean configuration is the test body's own (so the fill's scale is 1; the scaled
    // fill has its own test below).
    let mean = body([0.0; 3], 0.0);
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
    assert!(close(obs.joints[0][7], [p1[0], p1[1], p1[2] + 0.35]));
    let p2 = c(2, 0);
    assert!(close(obs.joints[2][5], [p2[0], p2[1], p2[2] + 0.25]));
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
fn the_fill_is_the_mean_scaled_to_the_persons_visible_bones() {
    use humanflow::motion::window::fill_scale;
    // A mean configuration with bones of unequal lengths, and a person 1.2 times its size.
    let mut mean = body([0.0; 3], 0.0);
    for (j, m) in mean.iter_mut().enumerate().skip(3) {
        *m = [
            0.01 * (j % 3) as f64,
            0.02 * (j % 2) as f64,
            0.04 * j as f64,
        ];
    }
    let person: Frame = mean.map(|m| [1.2 * m[0] + 0.5, 1.2 * m[1], 1.2 * m[2] + 1.0]);
    let t = 4;
    let frames = vec![person; t];
    let mut vis = vec![[true; J]; t];
    for v in vis.iter_mut() {
        for j in [4, 5, 7, 8, 10, 11, 18, 20] {
            v[j] = false; // the legs and one arm unseen
        }
    }
    assert!((fill_scale(&frames, &vis, &mean) - 1.2).abs() < 1e-12);
    let obs = build_observation(&frames, &vis, t, &mean).unwrap();
    let pelvis = obs.joints[1][0];
    for j in [4, 7, 18, 20] {
        let want = [
            pelvis[0] + 1.2 * mean[j][0],
            pelvis[1] + 1.2 * mean[j][1],
            pelvis[2] + 1.2 * mean[j][2],
        ];
        assert!(
            close(obs.joints[1][j], want),
            "joint {j}: {:?} against {want:?}",
            obs.joints[1][j]
        );
    }
    // One bone far off (a bad detection) does not move the median.
    let mut odd = frames.clone();
    odd[0][21] = [9.0, 9.0, 9.0];
    assert!((fill_scale(&odd, &vis, &mean) - 1.2).abs() < 1e-12);
    // No bone seen whole: the rig's size.
    let lone = vec![
        [[true; J]; 1].map(|mut v| {
            v.iter_mut().skip(1).for_each(|b| *b = false);
            v
        })[0];
        t
    ];
    assert_eq!(fill_scale(&frames, &lone, &mean), 1.0);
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

// ---- Following what is seen (motion::follow) ----

use humanflow::motion::follow::Follow;

/// An observation of `frames` (all joints visible but joint 21 unseen), with the model's output
/// `out` as one sample `[T][J][3]`.
fn observed(frames: &[Frame]) -> humanflow::motion::window::Observation {
    let mut vis = vec![[true; J]; frames.len()];
    for v in vis.iter_mut() {
        v[21] = false;
    }
    let mean = body([0.0; 3], 0.0);
    build_observation(frames, &vis, frames.len(), &mean).unwrap()
}

fn flat(frames: &[Frame]) -> Vec<f32> {
    frames
        .iter()
        .flat_map(|f| f.iter().flat_map(|p| p.map(|c| c as f32)))
        .collect()
}

#[test]
fn a_clean_observation_is_followed_and_a_noisy_one_hardly() {
    let t = 48;
    let truth: Vec<Frame> = (0..t)
        .map(|k| body([0.05 * k as f64, 0.0, 0.9], 0.0))
        .collect();
    // The model is 5 cm off on every joint.
    let model: Vec<Frame> = truth
        .iter()
        .map(|f| f.map(|p| [p[0], p[1] + 0.05, p[2]]))
        .collect();
    let obs = observed(&truth);
    let canon = |f: &[Frame]| -> Vec<Frame> {
        f.iter()
            .map(|x| obs.transform.frame_to_canonical(x))
            .collect()
    };
    let mut out = flat(&canon(&model));
    let before = out.clone();
    Follow::default().apply(&mut out, 1, &obs).unwrap();
    let c_truth = canon(&truth);
    for (k, frame) in c_truth.iter().enumerate() {
        for (j, p) in frame.iter().enumerate() {
            for (a, want) in p.iter().enumerate() {
                let o = (k * J + j) * 3 + a;
                if j == 21 {
                    assert_eq!(out[o], before[o], "an unseen joint moved");
                } else {
                    assert!(
                        (out[o] as f64 - want).abs() < 1e-4,
                        "frame {k} joint {j}: not followed"
                    );
                }
            }
        }
    }
    // White noise of 5 cm per coordinate on the observation: the weight is small, and the
    // output moves by a fraction of the offset.
    let mut r = 0x1234_5678u64;
    let mut gauss = || {
        let mut u = || {
            r = r
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((r >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos()
    };
    let noisy: Vec<Frame> = truth
        .iter()
        .map(|f| f.map(|p| p.map(|c| c + 0.05 * gauss())))
        .collect();
    let obs = observed(&noisy);
    let w = Follow::default().weights(&obs);
    for (j, &wj) in w.iter().enumerate().take(21) {
        // σ_m² / (σ_m² + σ_o²) with σ_m 2 cm, σ_o about 5 cm: about 0.14.
        assert!((0.05..0.3).contains(&wj), "joint {j}: weight {wj}");
    }
    assert_eq!(w[21], 0.0, "an unseen joint has no weight");
    // Off: nothing moves; a wrong size is an error.
    let mut out = flat(&canon(&model));
    let same = out.clone();
    Follow::OFF.apply(&mut out, 1, &obs).unwrap();
    assert_eq!(out, same);
    let e = Follow::default()
        .apply(&mut out[1..], 1, &obs)
        .unwrap_err()
        .to_string();
    assert!(e.contains("values for 1 samples"), "{e}");
    assert!(Follow {
        prior: f64::NAN,
        sigma: 1.0
    }
    .check()
    .unwrap_err()
    .contains("prior"));
    assert!(Follow {
        prior: 0.02,
        sigma: -1.0
    }
    .check()
    .unwrap_err()
    .contains("sigma"));
}

#[test]
fn following_weights_are_the_median_second_difference_formula() {
    // One joint's track with a known second-difference sequence: x = k² · c on one axis, so
    // every second difference is 2c; the median is that, σ_o² = (2c)² / 18.
    let t = 20;
    let c = 0.01;
    let frames: Vec<Frame> = (0..t)
        .map(|k| {
            let mut f = body([0.0, 0.0, 0.9], 0.0);
            f[20][2] += c * (k * k) as f64;
            f
        })
        .collect();
    let obs = observed(&frames);
    let w = Follow {
        prior: 0.02,
        sigma: 0.0,
    }
    .weights(&obs);
    let so2 = (2.0 * c) * (2.0 * c) / 18.0;
    let want = 0.0004 / (0.0004 + so2);
    assert!((w[20] - want).abs() < 1e-12, "{} against {want}", w[20]);
    assert_eq!(w[3], 1.0, "a still joint is followed fully");
}

#[test]
fn the_correction_fades_out_where_a_joint_leaves_view() {
    let t = 48;
    let truth: Vec<Frame> = (0..t)
        .map(|k| body([0.05 * k as f64, 0.0, 0.9], 0.0))
        .collect();
    let mut vis = vec![[true; J]; t];
    for v in vis.iter_mut().skip(20) {
        v[20] = false; // the left wrist leaves view after frame 19
    }
    let mean = body([0.0; 3], 0.0);
    let obs = build_observation(&truth, &vis, t, &mean).unwrap();
    let canon: Vec<Frame> = truth
        .iter()
        .map(|f| obs.transform.frame_to_canonical(f))
        .collect();
    // The model is 5 cm off on the wrist.
    let model: Vec<Frame> = canon
        .iter()
        .map(|f| {
            let mut g = *f;
            g[20][1] += 0.05;
            g
        })
        .collect();
    let mut out = flat(&model);
    let f = Follow::default();
    f.apply(&mut out, 1, &obs).unwrap();
    let off = |k: usize| out[(k * J + 20) * 3 + 1] as f64 - canon[k][20][1];
    assert!(off(19).abs() < 1e-4, "seen: followed ({})", off(19));
    let reach = (3.0 * f.sigma).ceil() as usize;
    let mut last = off(19);
    for k in 20..20 + reach {
        assert!(
            off(k) > last && off(k) < 0.05,
            "frame {k}: {} after {last}",
            off(k)
        );
        last = off(k);
    }
    for k in 20 + reach..t {
        assert!(
            (off(k) - 0.05).abs() < 1e-6,
            "frame {k}, out of reach, moved ({})",
            off(k)
        );
    }
}
