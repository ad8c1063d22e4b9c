//! The streaming tracker: each push equals one offline window (the last `history` frames, built
//! by `build_observation`, run through its own plan with the same seed), the window fills up as
//! the stream starts, and bad frames are typed errors naming the frame. And the `Model` facade:
//! its builder runs `tracking::track` with a kept plan, and two threads on one model get what
//! one thread gets, bit for bit.

use crate::common;

use common::{gpu, rng};
use humanflow::motion::skeleton::{J, LEFT_HIP, PELVIS, RIGHT_HIP};
use humanflow::motion::window::{build_observation, Frame, WINDOW};
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::streaming::{Tracker, TrackerSettings};
use humanflow::weights::Weights;
use humanflow::HumanFlow;

fn model() -> HumanFlow {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/small/model.safetensors"
    );
    HumanFlow::load(gpu(), &Weights::load(path).unwrap()).unwrap()
}

/// A person walking along x at 1 m/s (10 fps) with swinging limbs; some joints hidden at random,
/// the pelvis and hips always seen (so every window has a canonical frame, whatever the seed).
fn stream(frames: usize, r: &mut humanflow::rng::Rng) -> Vec<(Frame, [bool; J])> {
    (0..frames)
        .map(|t| {
            let x = 0.1 * t as f64;
            let f: Frame = std::array::from_fn(|j| {
                let swing = 0.1 * ((t as f64 * 0.8) + j as f64).sin();
                [x + swing, 0.05 * j as f64 - 0.5, 0.9 + 0.03 * j as f64]
            });
            let v: [bool; J] = std::array::from_fn(|j| {
                let torso = [PELVIS, LEFT_HIP, RIGHT_HIP].contains(&j);
                // Draw for every joint so the hidden pattern does not depend on the torso rule.
                r.uniform(0.0, 1.0) > 0.2 || torso
            });
            (f, v)
        })
        .collect()
}

#[test]
fn each_push_is_the_offline_window_ending_at_it() {
    let model = model();
    let m = model.motion().unwrap();
    let settings = TrackerSettings {
        history: 9,
        samples: 3,
        seed: 40,
        ..TrackerSettings::default()
    };
    let mut tracker = Tracker::new(gpu(), m, settings).unwrap();
    let reference = TrackForecastPlan::new(gpu(), m, 3).unwrap();
    let mean = m.mean_pose();
    let mean_pose: Frame = std::array::from_fn(|j| std::array::from_fn(|a| mean[3 * j + a] as f64));
    let unknown = vec![
        m.config().scene_encoder.values.unknown;
        m.config().scene_encoder.grid.iter().product()
    ];
    let mut r = rng("streaming");
    let frames = stream(14, &mut r);
    // The settings leave the following to the weights file, and the tracker takes the file's.
    assert!(settings.follow.is_none());
    assert_eq!(tracker.follow(), m.config().follow_default());
    let dispatches = tracker.plan().program().len();
    for (k, (f, v)) in frames.iter().enumerate() {
        let e = tracker.push(f, v).unwrap();
        assert_eq!(e.frame, k as u64);
        let observed = (k + 1).min(settings.history);
        assert_eq!(e.observed, observed);
        assert_eq!(e.forecast.len(), WINDOW - observed);
        assert_eq!(e.forecast_spread.len(), WINDOW - observed);
        assert_eq!(e.samples.len(), 3);
        // The same window offline.
        let first = k + 1 - observed;
        let mut wf: Vec<Frame> = frames[first..=k].iter().map(|(f, _)| *f).collect();
        let mut wv: Vec<[bool; J]> = frames[first..=k].iter().map(|(_, v)| *v).collect();
        wf.resize(WINDOW, [[0.0; 3]; J]);
        wv.resize(WINDOW, [false; J]);
        let obs = build_observation(&wf, &wv, observed, &mean_pose).unwrap();
        let mut out = reference
            .run(gpu(), &obs.encoder_input(), &unknown, 40 + k as u64)
            .unwrap();
        m.config()
            .follow_default()
            .apply(&mut out, 3, &obs)
            .unwrap();
        let want = obs.transform.motions_to_world(&out, 3);
        let mut worst = 0.0f64;
        for (s, w) in e.samples.iter().zip(&want) {
            for (a, b) in s.iter().zip(w) {
                for j in 0..J {
                    for c in 0..3 {
                        worst = worst.max((a[j][c] - b[j][c]).abs());
                    }
                }
            }
        }
        assert!(
            worst < 1e-9,
            "frame {k}: streaming and offline differ by {worst} m"
        );
        // The current estimate is the samples' mean at the pushed frame.
        for j in 0..J {
            for c in 0..3 {
                let m: f64 = want.iter().map(|s| s[observed - 1][j][c]).sum::<f64>() / 3.0;
                assert!((e.current[j][c] - m).abs() < 1e-9);
            }
            assert!(e.current_spread[j].is_finite() && e.current_spread[j] >= 0.0);
        }
    }
    assert_eq!(tracker.plan().program().len(), dispatches);
    // Same seed, same stream after a reset: the same estimates.
    tracker.reset();
    let again = tracker.push(&frames[0].0, &frames[0].1).unwrap();
    assert_eq!(again.frame, 0);
    assert_eq!(again.observed, 1);
}

#[test]
fn bad_frames_are_errors_naming_the_frame() {
    let model = model();
    let m = model.motion().unwrap();
    for history in [0, WINDOW] {
        let e = Tracker::new(
            gpu(),
            m,
            TrackerSettings {
                history,
                samples: 1,
                seed: 0,
                ..TrackerSettings::default()
            },
        )
        .err()
        .expect("history out of range");
        assert!(e.to_string().contains("history"), "{e}");
    }
    let mut t = Tracker::new(gpu(), m, TrackerSettings::default()).unwrap();
    let hidden = [false; J];
    let e = t.push(&[[0.0; 3]; J], &hidden).expect_err("nothing seen");
    assert!(e.to_string().contains("frame 0"), "{e}");
    // The unestimable frame stays in the history: the next frame that sees the torso gives an
    // estimate over both.
    let mut r = rng("streaming recovery");
    let good = stream(1, &mut r);
    let e = t.push(&good[0].0, &good[0].1).unwrap();
    assert_eq!((e.frame, e.observed), (1, 2));
    t.reset();
    let mut r = rng("streaming errors");
    let frames = stream(3, &mut r);
    t.push(&frames[0].0, &[true; J]).unwrap();
    let mut bad = frames[1].0;
    bad[5][1] = f64::NAN;
    let e = t.push(&bad, &[true; J]).expect_err("NaN");
    assert!(e.to_string().contains("frame 1, joint 5"), "{e}");
    // A frame with nothing visible once the stream has seen one is held, not an error.
    let held = t.push(&[[f64::NAN; 3]; J], &hidden).unwrap();
    assert!(held.current.iter().flatten().all(|v| v.is_finite()));
}

const SMALL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/small/model.safetensors"
);

/// `stream` as the facade takes it: hidden joints as NaN.
fn nan_hidden(frames: &[(Frame, [bool; J])]) -> Vec<Frame> {
    frames
        .iter()
        .map(|(f, v)| std::array::from_fn(|j| if v[j] { f[j] } else { [f64::NAN; 3] }))
        .collect()
}

fn same(a: &humanflow::tracking::Track, b: &humanflow::tracking::Track) -> bool {
    let bits = |t: &humanflow::tracking::Track| -> Vec<u64> {
        t.samples
            .iter()
            .flatten()
            .chain(&t.mean)
            .flatten()
            .flatten()
            .map(|v| v.to_bits())
            .chain(t.spread.iter().flatten().map(|v| v.to_bits()))
            .collect()
    };
    bits(a) == bits(b) && a.observed == b.observed && a.windows == b.windows
}

#[test]
fn the_model_facade_is_track_with_a_kept_plan_and_threads_agree() {
    use humanflow::tracking::{track, TrackSettings};
    let hf = humanflow::Model::open_on(common::shared_gpu().clone(), SMALL).unwrap();
    let mut r = rng("facade");
    let frames = stream(30, &mut r);
    let joints = nan_hidden(&frames);
    let call = |seed: u64| {
        hf.track(&joints)
            .samples(3)
            .forecast(4)
            .seed(seed)
            .run()
            .unwrap()
    };
    let one = call(7);
    assert_eq!(one.mean.len(), 34);
    assert_eq!(one.samples.len(), 3);
    // The same as the seven-argument call with a fresh plan, and visibility from the NaNs.
    let m = hf.model().motion().unwrap();
    let plan = TrackForecastPlan::new(hf.gpu(), m, 3).unwrap();
    let visible: Vec<[bool; J]> = frames.iter().map(|(_, v)| *v).collect();
    let settings = TrackSettings {
        forecast: 4,
        seed: 7,
        ..TrackSettings::default()
    };
    let low = track(hf.gpu(), m, &plan, &joints, &visible, None, &settings).unwrap();
    assert!(same(&one, &low), "facade and track() differ");
    // The kept plan gives the same again; another seed gives another draw.
    assert!(same(&call(7), &one));
    let other = call(8);
    assert!(!same(&other, &one), "the seed changes nothing");
    // Two threads at once on one model, each its own plan from the pool.
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| (0..3).map(|_| call(7)).collect::<Vec<_>>());
        let b = s.spawn(|| (0..3).map(|_| call(8)).collect::<Vec<_>>());
        (a.join().unwrap(), b.join().unwrap())
    });
    assert!(
        a.iter().all(|t| same(t, &one)),
        "thread A differs from one thread"
    );
    assert!(
        b.iter().all(|t| same(t, &other)),
        "thread B differs from one thread"
    );
}

#[test]
fn the_model_facade_names_bad_input() {
    let e = humanflow::Model::open("no/such/weights.safetensors")
        .err()
        .expect("missing file");
    assert!(e.to_string().contains("no/such/weights.safetensors"), "{e}");
    let hf = humanflow::Model::open_on(common::shared_gpu().clone(), SMALL).unwrap();
    let e = hf.track(&[]).run().expect_err("no frames");
    assert!(e.to_string().contains("joints: 0 frames"), "{e}");
    let mut r = rng("facade errors");
    let joints = nan_hidden(&stream(10, &mut r));
    let e = hf.track(&joints).samples(0).run().expect_err("0 samples");
    assert!(e.to_string().contains("samples: 0"), "{e}");
    let e = hf
        .track(&joints)
        .forecast(41)
        .run()
        .expect_err("forecast 41");
    assert!(e.to_string().contains("forecast"), "{e}");
    let short = [[true; J]; 3];
    let e = hf
        .track(&joints)
        .visible(&short)
        .run()
        .expect_err("mask length");
    assert!(
        e.to_string().contains("10") && e.to_string().contains("3"),
        "{e}"
    );
}
