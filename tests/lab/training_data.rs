//! Training material, synthetic scenes, the smoothing baseline, joint arrays with NaNs and
//! masks, and whole-clip tracking.

use crate::common;

use humanflow::motion::clip::SkeletalClip;
use humanflow::motion::input::load_motion;
use humanflow::motion::joints_file::{write_npz, JointsFile};
use humanflow::motion::skeleton::{JointMap, J};
use humanflow::motion::window::{build_observation, CanonicalTransform, Frame, WINDOW};
use humanflow::rng::Rng;
use humanflow::weights::config::SceneConfig;
use humanflow_lab::baselines::{Baseline, Fill, Smoothed};
use humanflow_lab::synth::{scene_around, RoomScan, SceneSettings, UprightBox, SALT};
use humanflow_lab::training::{clip_samples, sample_visibility, TrainDataSettings};

fn walking(frames: usize) -> Vec<Frame> {
    // A rigid T-ish pose moving along +x at 1 m/s with the hips across y.
    (0..frames)
        .map(|t| {
            let x = t as f64 * 0.1;
            std::array::from_fn(|j| {
                let side = match j {
                    1 | 4 | 7 | 10 | 13 | 16 | 18 | 20 => 0.15,
                    2 | 5 | 8 | 11 | 14 | 17 | 19 | 21 => -0.15,
                    _ => 0.0,
                };
                [x, side, 0.1 + 0.07 * j as f64]
            })
        })
        .collect()
}

#[test]
fn visibility_augmentations_follow_their_probabilities() {
    let settings = TrainDataSettings::default();
    let mut rng = Rng::salted(3, SALT);
    let n = 4000;
    let (mut forecast, mut any_hidden, mut shortest) = (0, 0, WINDOW);
    for _ in 0..n {
        let (vis, t_obs) = sample_visibility(&settings, 1.0, &mut rng);
        assert_eq!(vis.len(), WINDOW);
        assert!((1..=WINDOW).contains(&t_obs));
        if t_obs < WINDOW {
            forecast += 1;
            shortest = shortest.min(t_obs);
        }
        if vis.iter().any(|f| f.iter().any(|v| !v)) {
            any_hidden += 1;
        }
    }
    let p = forecast as f64 / n as f64;
    assert!(
        (p - 0.8).abs() < 0.03,
        "forecast masking in {p} of the draws"
    );
    let hidden = any_hidden as f64 / n as f64;
    // 1 − (1 − 0.3)(1 − 0.2) = 0.44 of the draws drop frames or a body part.
    assert!(
        (hidden - 0.44).abs() < 0.03,
        "dropout in {hidden} of the draws"
    );
    assert!(
        shortest <= 6,
        "at full strength the observation can end early ({shortest})"
    );
    // At strength 0 a forecast hides at most 8 frames.
    for _ in 0..500 {
        let (_, t_obs) = sample_visibility(&settings, 0.0, &mut rng);
        assert!(t_obs >= WINDOW - 8, "{t_obs}");
    }
}

#[test]
fn training_samples_are_the_inference_observation_and_its_canonical_target() {
    let Some(dir) = common::data_dir() else {
        return;
    };
    let clip = SkeletalClip::load(
        dir.join("bandai-2/data/dataset-2_walk_normal_001.bvh.gz"),
        &JointMap::bandai(),
    )
    .unwrap();
    let mean: Frame = std::array::from_fn(|j| [0.0, 0.0, 0.05 * j as f64]);
    let settings = TrainDataSettings {
        stride: 12,
        variants: 3,
        max_noise: 0.0,
        ..TrainDataSettings::default()
    };
    let cfg = SceneConfig::spec_default();
    let samples = clip_samples(&clip, 0, &settings, &mean, &cfg, &[]).unwrap();
    let clean = clip.joints(None).unwrap();
    let windows = (clean.len() - WINDOW) / 12 + 1;
    assert_eq!(samples.len(), 3 * windows);
    let mut with_scene = 0;
    for s in &samples {
        assert_eq!(s.target.len(), WINDOW * 3 * J);
        assert_eq!(s.observation.len(), WINDOW * 4 * J);
        assert_eq!(s.grid.len(), cfg.grid.iter().product::<usize>());
        assert!((s.strength as f64) >= s.variant as f64 / 3.0 - 1e-6);
        assert!((s.strength as f64) < (s.variant + 1) as f64 / 3.0 + 1e-6);
        // Rebuild the observation from the sample's own mask with the inference code: the
        // same numbers (max_noise 0, so the observed joints are the clean ones).
        let window = &clean[s.start..s.start + WINDOW];
        let vis: Vec<[bool; J]> = (0..WINDOW)
            .map(|k| std::array::from_fn(|j| s.observation[k * 4 * J + 3 * J + j] == 1.0))
            .collect();
        let mut input_vis = vis.clone();
        // Frames after T_obs are masked by the builder; mark them visible in its input.
        for f in input_vis.iter_mut().skip(s.t_obs) {
            *f = [true; J];
        }
        let obs = build_observation(window, &input_vis, s.t_obs, &mean).unwrap();
        let again = obs.encoder_input();
        let diff = again
            .iter()
            .zip(&s.observation)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-6, "observation differs by {diff}");
        for (k, f) in window.iter().enumerate() {
            let c = obs.transform.frame_to_canonical(f);
            for (j, p) in c.iter().enumerate() {
                for (a, v) in p.iter().enumerate() {
                    let t = s.target[(k * J + j) * 3 + a] as f64;
                    assert!((t - v).abs() < 1e-5);
                }
            }
        }
        if s.grid.iter().any(|&v| v != 0) {
            with_scene += 1;
            assert!(s.grid.iter().all(|&v| (-1..=1).contains(&v)));
        }
    }
    assert!(
        with_scene > samples.len() / 2,
        "{with_scene} of {} samples have a scene",
        samples.len()
    );
}

#[test]
fn synthetic_scenes_keep_the_motion_in_free_space() {
    let motion = walking(48);
    let settings = SceneSettings::default();
    for seed in 0..40 {
        let scene = scene_around(&motion, &[], &settings, seed);
        for b in &scene.boxes {
            for f in &motion {
                for p in f {
                    assert!(b.distance(*p) >= settings.clearance - 1e-9);
                }
            }
            // The sensor is outside every box.
            assert!(b.distance(scene.sensor) > 0.3 - 1e-9);
        }
        assert!(scene.clearance(&motion) >= settings.clearance - 1e-9);
        // The nearest point per direction: never more points than seen, each one a scene point.
        let seen = scene.visible_points(1.0);
        assert!(!seen.is_empty() && seen.len() <= scene.points.len());
    }
}

#[test]
fn a_box_hides_what_is_behind_it_from_the_sensor() {
    let b = UprightBox {
        centre: [2.0, 0.0],
        half: [0.2, 0.5],
        height: 2.0,
        yaw: 0.0,
    };
    let mut points = Vec::new();
    b.surface(0.02, &mut points);
    // A wall behind the box, seen from the origin through it.
    let n_box = points.len();
    for i in 0..50 {
        for k in 0..50 {
            points.push([4.0, -0.25 + 0.01 * i as f64, 0.5 + 0.01 * k as f64]);
        }
    }
    let scene = humanflow_lab::synth::Scene {
        points: points.clone(),
        floor_points: 0,
        boxes: vec![b],
        sensor: [0.0, 0.0, 1.0],
        kind: "test".into(),
    };
    let seen = scene.visible_points(1.0);
    let behind = seen.iter().filter(|p| p[0] > 3.0).count();
    assert_eq!(behind, 0, "wall points behind the box are hidden");
    assert!(seen.iter().all(|p| points[..n_box].contains(p)));
}

#[test]
fn room_scans_are_placed_with_the_motion_in_free_space() {
    let Some(dir) = common::data_dir() else {
        return;
    };
    let pts = humanflow::scene::load_points(&dir.join("scenes/room_scan1.pcd"))
        .unwrap()
        .points;
    let room = RoomScan::new("room_scan1", &pts).unwrap();
    let motion = walking(30);
    let settings = SceneSettings::default();
    let placement = room
        .place_around(&motion, &settings, 1)
        .expect("a placement");
    // Every placed obstacle point (0.1–2.2 m above the floor) keeps its distance on the floor
    // plane from every joint.
    let mut nearest = f64::INFINITY;
    for q in &pts {
        let p = placement.apply([q[0] as f64, q[1] as f64, q[2] as f64]);
        if p[2] > 0.1 && p[2] < 2.2 {
            for f in &motion {
                for j in f {
                    nearest = nearest.min((p[0] - j[0]).hypot(p[1] - j[1]));
                }
            }
        }
    }
    assert!(
        nearest >= settings.clearance,
        "nearest obstacle {nearest} m"
    );
    // The floor lands at z = 0.
    let mut z: Vec<f64> = pts
        .iter()
        .map(|q| placement.apply([q[0] as f64, q[1] as f64, q[2] as f64])[2])
        .collect();
    z.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert!(z[z.len() / 50].abs() < 1e-6);
}

#[test]
fn smoothing_removes_independent_noise_and_keeps_a_straight_line() {
    let truth = walking(WINDOW);
    let vis = vec![[true; J]; WINDOW];
    let tr = CanonicalTransform::from_observation(&truth, &vis).unwrap();
    let mean = [[0.0; 3]; J];
    // On a straight line at constant speed a symmetric smoother is exact away from the ends.
    let s = Smoothed { sigma: 1.5 }.fill(&truth, &vis, WINDOW, &tr, &mean);
    for k in 5..WINDOW - 5 {
        for j in 0..J {
            for a in 0..3 {
                assert!((s[k][j][a] - truth[k][j][a]).abs() < 1e-9);
            }
        }
    }
    // Independent noise: smoothing lowers the error against the truth.
    let mut rng = Rng::salted(9, SALT);
    let noisy: Vec<Frame> = truth
        .iter()
        .map(|f| f.map(|p| p.map(|c| c + 0.03 * (rng.unit() - 0.5) * 3.4)))
        .collect();
    let err = |x: &[Frame]| {
        x.iter()
            .zip(&truth)
            .map(|(a, b)| {
                (0..J)
                    .map(|j| {
                        (0..3)
                            .map(|c| (a[j][c] - b[j][c]).powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
                    .sum::<f64>()
            })
            .sum::<f64>()
    };
    let lin = Baseline::Linear.predict(&noisy, &vis, WINDOW, &tr, &mean);
    let sm = Smoothed { sigma: 1.5 }.fill(&noisy, &vis, WINDOW, &tr, &mean);
    assert!(err(&sm) < 0.7 * err(&lin), "{} vs {}", err(&sm), err(&lin));
    // σ = 0 is the linear baseline.
    assert_eq!(
        Smoothed { sigma: 0.0 }.fill(&noisy, &vis, WINDOW, &tr, &mean),
        lin
    );
    // Hidden frames are not averaged in.
    let mut gap = vis.clone();
    for f in gap.iter_mut().skip(10).take(5) {
        *f = [false; J];
    }
    let mut poisoned = noisy.clone();
    for f in poisoned.iter_mut().skip(10).take(5) {
        *f = [[1e6; 3]; J];
    }
    let a = Smoothed { sigma: 2.0 }.smooth(&poisoned, &gap, WINDOW);
    assert!(a
        .iter()
        .enumerate()
        .filter(|(k, _)| !(10..15).contains(k))
        .all(|(_, f)| f[0][0].abs() < 100.0));
}

#[test]
fn joint_arrays_with_nans_and_masks_round_trip_through_npz() {
    let dir = std::env::temp_dir().join(format!("humanflow-npz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let t = 12;
    let mut joints: Vec<f32> = (0..t * J * 3).map(|i| i as f32 * 0.001).collect();
    for c in 0..3 {
        joints[(3 * J + 5) * 3 + c] = f32::NAN; // frame 3, joint 5 unobserved
    }
    let mut mask = vec![1.0f32; t * J];
    mask[7 * J + 2] = 0.0; // frame 7, joint 2 masked out
    let path = dir.join("clip.npz");
    write_npz(
        &path,
        &[
            ("joints", vec![t, J, 3], &joints),
            ("mask", vec![t, J], &mask),
            ("fps", vec![1], &[10.0]),
        ],
    )
    .unwrap();
    let f = JointsFile::load(&path).unwrap();
    assert_eq!(f.frames.len(), t);
    assert_eq!(f.fps, Some(10.0));
    assert!(!f.visible[3][5] && !f.visible[7][2]);
    assert_eq!(f.visible.iter().flatten().filter(|v| !**v).count(), 2);
    assert!((f.frames[4][1][2] - joints[(4 * J + 1) * 3 + 2] as f64).abs() < 1e-9);
    // Through the generic loader (10 fps: no resampling).
    let m = load_motion(&path, &JointMap::bandai(), 10.0).unwrap();
    assert_eq!(m.visible, f.visible);
    // A mask of the wrong shape is a named error.
    let bad = dir.join("bad.npz");
    write_npz(
        &bad,
        &[
            ("joints", vec![t, J, 3], &joints),
            ("mask", vec![t - 1, J], &mask[..(t - 1) * J]),
        ],
    )
    .unwrap();
    let e = JointsFile::load(&bad).unwrap_err().to_string();
    assert!(e.contains("mask.npy has shape [11, 22]"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn tracking_covers_every_frame_and_maps_back_to_the_world() {
    use humanflow::sampling::ddpm::TrackForecastPlan;
    use humanflow::tracking::{track, TrackSettings};
    use humanflow::weights::Weights;
    use humanflow::HumanFlow;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let w = Weights::load(root.join("tests/fixtures/small/model.safetensors")).unwrap();
    let gpu = common::gpu();
    let model = HumanFlow::load(gpu, &w).unwrap();
    let m = model.motion().unwrap();
    let plan = TrackForecastPlan::new(gpu, m, 2).unwrap();
    let motion = walking(70);
    let vis = vec![[true; J]; 70];
    let settings = TrackSettings {
        stride: 20,
        forecast: 6,
        observed: Some(60),
        seed: 4,
        ..TrackSettings::default()
    };
    let tr = track(gpu, m, &plan, &motion, &vis, None, &settings).unwrap();
    assert_eq!(tr.mean.len(), 76);
    assert_eq!(tr.samples.len(), 2);
    assert_eq!(tr.windows, vec![0, 20, 28]);
    assert!(tr.observed[59].iter().all(|&v| v) && tr.observed[60].iter().all(|&v| !v));
    assert!(tr.mean.iter().flatten().flatten().all(|c| c.is_finite()));
    // The mean is the mean of the samples, the spread their RMS distance from it.
    for t in [0, 33, 75] {
        for j in [0, 11, 21] {
            let mu: Vec<f64> = (0..3)
                .map(|a| (tr.samples[0][t][j][a] + tr.samples[1][t][j][a]) / 2.0)
                .collect();
            for (a, m) in mu.iter().enumerate() {
                assert!((tr.mean[t][j][a] - m).abs() < 1e-9);
            }
            let d: f64 = (0..3)
                .map(|a| (tr.samples[0][t][j][a] - mu[a]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!((tr.spread[t][j] - d).abs() < 1e-9);
        }
    }
    // The same seed gives the same track.
    let again = track(gpu, m, &plan, &motion, &vis, None, &settings).unwrap();
    assert_eq!(again.mean, tr.mean);
    // Bad requests are named errors.
    let refused = |s: TrackSettings| {
        track(gpu, m, &plan, &motion, &vis, None, &s)
            .unwrap_err()
            .to_string()
    };
    let e = refused(TrackSettings {
        forecast: 41,
        ..settings
    });
    assert!(e.contains("at most 40"), "{e}");
    let e = refused(TrackSettings {
        observed: Some(0),
        ..settings
    });
    assert!(e.contains("observed 0 frames"), "{e}");
    let e = refused(TrackSettings {
        follow: Some(humanflow::motion::follow::Follow {
            prior: -0.1,
            sigma: 1.5,
        }),
        ..settings
    });
    assert!(e.contains("follow prior -0.1"), "{e}");
    let mut nan = motion.clone();
    nan[3][4] = [f64::NAN; 3];
    let e = track(gpu, m, &plan, &nan, &vis, None, &settings).unwrap_err();
    assert!(e.to_string().contains("frame 3, joint 4"), "{e}");
    // A short clip: one window, the rest of it forecast only as far as asked.
    let short = walking(30);
    let tr = track(
        gpu,
        m,
        &plan,
        &short,
        &vec![[true; J]; 30],
        None,
        &TrackSettings {
            observed: None,
            forecast: 0,
            ..settings
        },
    )
    .unwrap();
    assert_eq!(tr.mean.len(), 30);
}

#[test]
fn augmented_material_puts_each_copy_on_its_own_body_and_speed() {
    use humanflow_lab::body::{Augment, BodyRanges};
    let clip = SkeletalClip::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz"),
        &JointMap::bandai(),
    )
    .unwrap();
    let mean: Frame = std::array::from_fn(|j| [0.0, 0.0, 0.05 * j as f64]);
    let cfg = SceneConfig::spec_default();
    let base = TrainDataSettings {
        stride: 12,
        variants: 4,
        scenes: false,
        ..TrainDataSettings::default()
    };
    // The thigh's length (left hip to left knee) of a sample's first target frame.
    let thigh = |t: &[f32]| {
        let p = |j: usize| [t[j * 3], t[j * 3 + 1], t[j * 3 + 2]];
        let (a, b) = (p(1), p(4));
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let plain = clip_samples(&clip, 0, &base, &mean, &cfg, &[]).unwrap();
    let rig = thigh(&plain[0].target);
    assert!(plain.iter().all(|s| (thigh(&s.target) - rig).abs() < 1e-4));
    let none = TrainDataSettings {
        augment: Augment::NONE,
        ..base.clone()
    };
    let again = clip_samples(&clip, 0, &none, &mean, &cfg, &[]).unwrap();
    assert!(plain
        .iter()
        .zip(&again)
        .all(|(a, b)| a.target == b.target && a.observation == b.observation));
    let bodies = TrainDataSettings {
        augment: Augment {
            p_body: 1.0,
            bodies: BodyRanges::OTHER_PROPORTIONS,
            ..Augment::NONE
        },
        ..base.clone()
    };
    let s = clip_samples(&clip, 0, &bodies, &mean, &cfg, &[]).unwrap();
    assert_eq!(s.len(), plain.len(), "a body change keeps the frames");
    let mut per_variant: Vec<f32> = (0..4)
        .map(|v| thigh(&s.iter().find(|x| x.variant == v).unwrap().target))
        .collect();
    for (v, want) in per_variant.iter().enumerate() {
        // Within a copy, one body; across copies, other bodies.
        assert!(s
            .iter()
            .filter(|x| x.variant == v)
            .all(|x| (thigh(&x.target) - want).abs() < 1e-4));
    }
    per_variant.sort_by(f32::total_cmp);
    assert!(
        per_variant.windows(2).all(|w| w[1] - w[0] > 1e-4),
        "thighs {per_variant:?}"
    );
    assert!(
        per_variant.iter().any(|t| (t - rig).abs() > 0.01),
        "thighs {per_variant:?} against the rig's {rig}"
    );
    let fast = TrainDataSettings {
        augment: Augment {
            p_speed: 1.0,
            speed: [1.35, 1.4],
            ..Augment::NONE
        },
        ..base
    };
    let f = clip_samples(&clip, 0, &fast, &mean, &cfg, &[]).unwrap();
    assert!(
        f.len() < plain.len(),
        "{} windows at 1.35-1.4x against {}",
        f.len(),
        plain.len()
    );
}
