//! Protocols, pose noise, baselines, the split and the evaluation loop.

use crate::common;

use common::data_dir;
use std::path::Path;

use humanflow::motion::clip::SkeletalClip;
use humanflow::motion::skeleton::{JointMap, J, LOWER_BODY};
use humanflow::motion::window::{CanonicalTransform, Frame};
use humanflow_lab::baselines::Baseline;
use humanflow_lab::eval::{baseline_methods, evaluate, EvalClip, EvalSettings};
use humanflow_lab::protocol::{GaussianPoseNoise, Protocol};
use humanflow_lab::split::Split;

#[test]
fn occlusion_protocols() {
    let (v, t_obs) = Protocol::OccL.visibility(48, 1);
    assert_eq!(t_obs, 48);
    for f in &v {
        for (j, seen) in f.iter().enumerate() {
            assert_eq!(*seen, !LOWER_BODY.contains(&j));
        }
    }
    for seed in 0..50 {
        let (v, t_obs) = Protocol::Occ10.visibility(48, seed);
        assert_eq!(t_obs, 48);
        let hidden: Vec<usize> = (0..48).filter(|&k| v[k].iter().all(|x| !x)).collect();
        assert_eq!(hidden.len(), 5, "10 % of 48 frames, rounded up");
        assert_eq!(hidden[4] - hidden[0], 4, "contiguous");
        assert!((0..48)
            .filter(|k| !hidden.contains(k))
            .all(|k| v[k].iter().all(|&x| x)));
        assert_eq!(Protocol::Occ10.visibility(48, seed), (v, 48), "repeatable");
    }
    let starts: std::collections::BTreeSet<usize> = (0..50)
        .map(|s| {
            Protocol::Occ10
                .visibility(48, s)
                .0
                .iter()
                .position(|f| !f[0])
                .unwrap()
        })
        .collect();
    assert!(starts.len() > 10, "the gap moves with the seed");
    assert_eq!(Protocol::Forecast { observed: 24 }.visibility(48, 0).1, 24);
}

fn line(k: usize) -> Frame {
    let mut f = [[0.0; 3]; J];
    for (j, p) in f.iter_mut().enumerate() {
        *p = [
            0.1 * k as f64 + 0.01 * j as f64,
            0.02 * j as f64,
            0.05 * j as f64 + 0.5,
        ];
    }
    // Hips across y so that the body faces +x.
    f[1] = [0.1 * k as f64, 0.1, 0.5];
    f[2] = [0.1 * k as f64, -0.1, 0.5];
    f
}

#[test]
fn baselines_on_linear_motion() {
    let t = 8;
    let truth: Vec<Frame> = (0..t).map(line).collect();
    let mut vis = vec![[true; J]; t];
    for v in vis.iter_mut().take(4).skip(1) {
        *v = [false; J]; // frames 1..=3 unseen
    }
    let tr = CanonicalTransform::from_observation(&truth[..6], &vis[..6]).unwrap();
    let mean = [[0.0; 3]; J];
    let close = |a: &[f64; 3], b: &[f64; 3]| (0..3).all(|c| (a[c] - b[c]).abs() < 1e-9);
    // Track frames 0..6, forecast 6 and 7.
    let lin = Baseline::Linear.predict(&truth, &vis, 6, &tr, &mean);
    for k in 0..t {
        assert!(
            close(&lin[k][5], &truth[k][5]),
            "linear is exact on linear motion at frame {k}"
        );
    }
    let zoh = Baseline::ZeroOrderHold.predict(&truth, &vis, 6, &tr, &mean);
    assert!(close(&zoh[2][5], &truth[0][5]) && close(&zoh[7][5], &truth[5][5]));
    let cv = Baseline::ConstantVelocity.predict(&truth, &vis, 6, &tr, &mean);
    for k in 6..t {
        for j in 0..J {
            assert!(
                close(&cv[k][j], &truth[k][j]),
                "constant velocity is exact on a translating body (frame {k}, joint {j})"
            );
        }
    }
    // A joint never seen takes the mean configuration at the pelvis.
    let mut no_head = vis.clone();
    for v in no_head.iter_mut() {
        v[15] = false;
    }
    let mut m = [[0.0; 3]; J];
    m[15] = [0.0, 0.0, 0.6];
    let p = Baseline::Linear.predict(&truth, &no_head, 6, &tr, &m);
    for k in 0..t {
        let pel = truth[k][0];
        assert!(
            close(&p[k][15], &[pel[0], pel[1], pel[2] + 0.6]),
            "frame {k}: {:?}",
            p[k][15]
        );
    }
}

#[test]
fn pose_noise_accumulates_along_the_tree_and_is_repeatable() {
    let Some(dir) = data_dir() else { return };
    let clip = SkeletalClip::load(
        dir.join("bandai-1/data/dataset-1_walk_normal_001.bvh"),
        &JointMap::bandai(),
    )
    .unwrap();
    let clean = clip.joints(None).unwrap();
    let err = |level: f64, seed: u64| {
        let mut n = GaussianPoseNoise {
            level,
            seed,
            units_per_metre: 100.0,
        };
        let noisy = clip.joints(Some(&mut n)).unwrap();
        let per_joint = |j: usize| {
            noisy
                .iter()
                .zip(&clean)
                .map(|(a, b)| {
                    (0..3)
                        .map(|c| (a[j][c] - b[j][c]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .sum::<f64>()
                / clean.len() as f64
        };
        (per_joint(0), per_joint(20), noisy)
    };
    let (pelvis3, wrist3, a) = err(3.0, 9);
    let (_, _, b) = err(3.0, 9);
    assert_eq!(a, b, "same seed, same noise");
    let (pelvis7, wrist7, _) = err(7.0, 9);
    assert!(
        wrist3 > 1.5 * pelvis3,
        "noise accumulates: wrist {wrist3} vs pelvis {pelvis3}"
    );
    assert!(
        wrist7 > 2.0 * wrist3 && pelvis7 > 2.0 * pelvis3,
        "level 7 vs 3: {wrist7} {wrist3}"
    );
    // 3 cm per axis on the root: about 3·√3·√(2/π)·… ≈ 4.8 cm mean displacement.
    assert!(
        (0.03..0.07).contains(&pelvis3),
        "pelvis moved {pelvis3} m on average"
    );
}

#[test]
fn committed_split_separates_clips_and_covers_the_data() {
    let split: Split = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/splits/bandai.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let train: std::collections::BTreeSet<&String> = split.train.iter().collect();
    assert!(
        split.val.iter().all(|v| !train.contains(v)),
        "a clip is in both parts"
    );
    assert!(split.val.len() * 20 > split.train.len() && split.val.len() * 5 < split.train.len());
    assert_eq!(split.mean_pose.len(), J);
    assert_eq!(split.mean_pose[0], [0.0, 0.0, 0.0], "pelvis-relative");
    assert!(
        split.mean_pose[1][1] > 0.0 && split.mean_pose[2][1] < 0.0,
        "canonical: left hip at +y"
    );
    if let Some(dir) = data_dir() {
        let all = humanflow_lab::split::find_clips(&dir).unwrap();
        assert_eq!(
            all.len(),
            split.train.len() + split.val.len(),
            "the split covers every clip"
        );
    }
}

#[test]
fn evaluation_walks_windows_and_reports_what_it_left_out() {
    let Some(dir) = data_dir() else { return };
    let map = JointMap::bandai();
    let names = [
        "bandai-1/data/dataset-1_walk_normal_001.bvh",
        "bandai-1/data/dataset-1_run_normal_001.bvh",
        "bandai-2/data/dataset-2_walk_active_030.bvh.gz",
    ];
    let clips: Vec<SkeletalClip> = names
        .iter()
        .map(|n| SkeletalClip::load(dir.join(n), &map).unwrap())
        .collect();
    let mean = [[0.0; 3]; J];
    let mut methods = baseline_methods(mean);
    let settings = EvalSettings {
        protocol: Protocol::Forecast { observed: 24 },
        noise: 0.0,
        seed: 1,
        stride: 48,
        near_obstacles: None,
    };
    let mut calls = 0;
    let skeletal: Vec<EvalClip> = clips.iter().cloned().map(EvalClip::from).collect();
    let (results, left) =
        evaluate(&skeletal, &settings, &mean, &mut methods, |_| calls += 1).unwrap();
    assert_eq!(calls, 3);
    // The same clips as joint arrays (what a .npy of them holds) give the same table.
    let arrays: Vec<EvalClip> = clips
        .iter()
        .map(|c| {
            let frames = c.joints(None).unwrap();
            EvalClip::Joints {
                file: c.file.clone(),
                visible: vec![[true; J]; frames.len()],
                frames,
            }
        })
        .collect();
    let (again, left_again) = evaluate(&arrays, &settings, &mean, &mut methods, |_| {}).unwrap();
    assert_eq!(left_again.len(), left.len());
    let metrics = |r: &humanflow_lab::eval::MethodResult| {
        let mut v = serde_json::to_value(r).unwrap();
        v.as_object_mut().unwrap().remove("runtime_ms");
        v
    };
    for (a, b) in results.iter().zip(&again) {
        assert_eq!(metrics(a), metrics(b), "joint arrays vs skeletal clips");
    }
    // Pose noise needs rotations: a joints array at noise > 0 is a named error.
    let noisy = EvalSettings {
        noise: 3.0,
        ..settings
    };
    let e = evaluate(&arrays, &noisy, &mean, &mut methods, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("pose noise") && e.contains("--noise 0"), "{e}");
    // A window where the file leaves a joint unobserved has no ground truth: left out, said so.
    let mut holes = arrays[0].clone();
    if let EvalClip::Joints {
        visible, frames, ..
    } = &mut holes
    {
        visible[5][3] = false;
        frames[5][3] = [f64::NAN; 3];
    }
    let (_, l) = evaluate(&[holes], &settings, &mean, &mut methods, |_| {}).unwrap();
    assert!(
        l.iter().any(|l| l.reason.contains("no ground truth")),
        "{l:?}"
    );
    assert_eq!(left.len(), 1, "{left:?}");
    assert!(
        left[0].clip.contains("run_normal")
            && left[0].reason.contains("shorter than a 48-frame window")
    );
    let windows: usize = clips
        .iter()
        .filter(|c| c.frames() >= 48)
        .map(|c| (c.frames() - 48) / 48 + 1)
        .sum();
    for r in &results {
        assert_eq!(r.windows, windows);
        assert!(
            r.gmpjpe_visible.unwrap().abs() < 1e-9,
            "noise-free observed frames are exact"
        );
        assert!(r.ade.unwrap() > 0.0 && r.fde.unwrap() >= 0.0);
        assert_eq!(
            (r.min_ade, r.min_fde),
            (r.ade, r.fde),
            "one sample: best of one is the mean"
        );
    }
    let md = humanflow_lab::eval::markdown("t", &results);
    assert!(md.contains("| zero-order hold |") && md.contains("GMPJPE vis"));
}

#[test]
fn render_draws_truth_observation_and_prediction() {
    use humanflow_lab::render::{panel, strip, write_gif, Scene};
    let truth = line(0);
    let mut pred = line(0);
    for p in pred.iter_mut() {
        p[1] += 0.4; // beside the truth, so both show
    }
    let mut vis = [true; J];
    vis[15] = false;
    let scene = Scene {
        truth: Some(&truth),
        observed: Some((&truth, &vis)),
        predicted: std::slice::from_ref(&pred),
        points: &[],
    };
    let img = panel(&scene, [0.0, 0.0], "t=3");
    let count = |f: &dyn Fn(&image::Rgba<u8>) -> bool| img.pixels().filter(|p| f(p)).count();
    assert!(
        count(&|p| p[0] > 180 && p[1] < 90 && p[2] < 90) > 100,
        "red prediction drawn"
    );
    assert!(
        count(&|p| p[2] > 180 && p[0] < 90) > 100,
        "blue observation drawn"
    );
    let s = strip(&[img.clone(), img.clone()]);
    assert_eq!(s.width(), 2 * img.width());
    let dir = std::env::temp_dir().join(format!("humanflow-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gif = dir.join("a.gif");
    write_gif(&gif, vec![img.clone(), img], 10).unwrap();
    let bytes = std::fs::read(&gif).unwrap();
    assert!(bytes.starts_with(b"GIF89a") && bytes.len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `eval --follow-prior A,B,…`: the rows of a follow sweep share one run of the model per
/// window, and each row's table is the one a separate model row with that following gives
/// (same seeds); a row called before the first on a window is a named error.
#[test]
fn a_follow_sweep_equals_one_model_row_per_following() {
    use humanflow::motion::follow::Follow;
    use humanflow::tracking::TrackingMethod;
    use humanflow_lab::eval::{follow_rows, Method};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let clip = SkeletalClip::load(
        root.join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz"),
        &JointMap::bandai(),
    )
    .unwrap();
    let weights = "tests/fixtures/small/model.safetensors";
    let method = || {
        let gpu = humanflow::Gpu::new().unwrap();
        let model = common::shipped(&gpu, weights);
        TrackingMethod::new(gpu, model.motion().unwrap(), 2, 0).unwrap()
    };
    let follows = [
        Follow::OFF,
        Follow::default(),
        Follow {
            prior: 0.05,
            sigma: 0.0,
        },
    ];
    let settings = EvalSettings {
        protocol: Protocol::Occ10,
        noise: 0.0,
        seed: 3,
        stride: 4,
        near_obstacles: None,
    };
    let clips = [EvalClip::from(clip)];
    let mean = [[0.0; 3]; J];
    let mut separate: Vec<Box<dyn Method>> = follows
        .iter()
        .map(|&f| Box::new(method().with_follow(f).unwrap()) as Box<dyn Method>)
        .collect();
    let mut sweep: Vec<Box<dyn Method>> = follow_rows(method(), &follows)
        .into_iter()
        .map(|r| Box::new(r) as Box<dyn Method>)
        .collect();
    assert!(
        sweep[2].name().contains("following σm 0.05 m"),
        "{}",
        sweep[2].name()
    );
    assert!(
        sweep[0].name().contains("not following"),
        "{}",
        sweep[0].name()
    );
    let (a, _) = evaluate(&clips, &settings, &mean, &mut separate, |_| {}).unwrap();
    let (b, _) = evaluate(&clips, &settings, &mean, &mut sweep, |_| {}).unwrap();
    let metrics = |r: &humanflow_lab::eval::MethodResult| {
        let mut v = serde_json::to_value(r).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("runtime_ms");
        o.remove("method");
        v
    };
    assert!(a[0].windows >= 3, "{} windows", a[0].windows);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(metrics(x), metrics(y), "following {:?}", follows[i]);
    }
    // The followings differ (else the test could not tell the rows apart).
    assert_ne!(metrics(&a[0]), metrics(&a[1]));
    // Out of order: the second row alone on a window.
    let mut out_of_order: Vec<Box<dyn Method>> = follow_rows(method(), &follows)
        .into_iter()
        .skip(1)
        .map(|r| Box::new(r) as Box<dyn Method>)
        .collect();
    let e = evaluate(&clips, &settings, &mean, &mut out_of_order, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("before row 0"), "{e}");
}
