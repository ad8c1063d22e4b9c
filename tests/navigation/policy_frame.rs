//! The policy's frame (navigation/src/policy_frame.rs): controls rotated into it fly the rotated
//! trajectory (the MAV model is the same along x and y), the state is the rotated one, and E_B's
//! input is the canonical observation moved so that the MAV sits at the origin.

use crate::common;

use humanflow::motion::skeleton::J;
use humanflow::motion::window::{build_observation, Frame, WINDOW};
use humanflow_navigation::mav::{MavModel, MavParams, NX};
use humanflow_navigation::policy_frame::PolicyFrame;

fn walking(yaw: f64) -> Vec<Frame> {
    let (s, c) = yaw.sin_cos();
    (0..WINDOW)
        .map(|t| {
            let fwd = 0.1 * t as f64;
            std::array::from_fn(|j| {
                // Hips at ±0.1 m to the left/right of the walking direction.
                let side = match j {
                    1 => 0.1,
                    2 => -0.1,
                    _ => 0.02 * (j as f64 - 10.0),
                };
                let (x, y) = (fwd, side);
                [
                    1.0 + c * x - s * y,
                    -2.0 + s * x + c * y,
                    0.9 + 0.02 * j as f64,
                ]
            })
        })
        .collect()
}

#[test]
fn rotated_controls_fly_the_rotated_trajectory() {
    let model = MavModel::new(MavParams::default());
    let mut r = common::rng("policy frame");
    let frames = walking(0.7);
    let obs = build_observation(&frames, &vec![[true; J]; WINDOW], 28, &[[0.0; 3]; J]).unwrap();
    assert!(
        (obs.transform.yaw - 0.7).abs() < 1e-9,
        "{}",
        obs.transform.yaw
    );
    let mav = [3.0, 1.0, 1.4];
    let frame = PolicyFrame::new(&obs, mav);
    let mut x = [0.0; NX];
    x[..3].copy_from_slice(&mav);
    for v in x.iter_mut().skip(3) {
        *v = r.uniform(-0.3, 0.3) as f64;
    }
    // The same flight in the world and in the policy frame.
    let mut xf = [0.0; NX];
    let p0 = frame.vector([0.0; 3]);
    xf[..3].copy_from_slice(&p0);
    let v = frame.vector([x[3], x[4], x[5]]);
    xf[3..6].copy_from_slice(&v);
    let (th, ph) = frame.tilt(x[6], x[7]);
    let (dth, dph) = frame.tilt(x[8], x[9]);
    xf[6..].copy_from_slice(&[th, ph, dth, dph]);
    let (mut xw, mut xp) = (x.to_vec(), xf.to_vec());
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let u = [
            r.uniform(-2.0, 2.0),
            r.uniform(-0.3, 0.3),
            r.uniform(-0.3, 0.3),
        ]
        .map(f64::from);
        let uf = frame.control(u);
        let back = frame.control_to_world(uf);
        for c in 0..3 {
            assert!((back[c] - u[c]).abs() < 1e-12);
        }
        xw = model.step(&xw, &u);
        xp = model.step(&xp, &uf);
        let want = frame.vector([xw[0] - mav[0], xw[1] - mav[1], xw[2] - mav[2]]);
        for c in 0..3 {
            worst = worst.max((want[c] - xp[c]).abs());
        }
    }
    assert!(worst < 1e-9, "the frames' flights differ by {worst} m");
    // The state: goal − position and velocity rotated, tilt rotated.
    let goal = [0.0, 0.0, 1.2];
    let s = frame.state(&x, goal);
    let g = frame.vector([goal[0] - mav[0], goal[1] - mav[1], goal[2] - mav[2]]);
    for c in 0..3 {
        assert!((s[c] as f64 - g[c]).abs() < 1e-6);
        assert!((s[3 + c] as f64 - v[c]).abs() < 1e-6);
    }
    assert!((s[6] as f64 - th).abs() < 1e-6 && (s[7] as f64 - ph).abs() < 1e-6);
}

#[test]
fn the_observation_is_seen_from_the_mav() {
    let frames = walking(-1.2);
    let obs = build_observation(&frames, &vec![[true; J]; WINDOW], 28, &[[0.0; 3]; J]).unwrap();
    let mav = [-1.0, 2.5, 1.0];
    let frame = PolicyFrame::new(&obs, mav);
    let input = frame.encoder_input(&obs);
    let plain = obs.encoder_input();
    assert_eq!(input.len(), plain.len());
    for (t, f) in frames.iter().enumerate().take(28) {
        for j in 0..J {
            // The world joint in the policy frame: rotated by the canonical yaw about the MAV.
            let w = f[j];
            let want = frame.vector([w[0] - mav[0], w[1] - mav[1], w[2]]);
            let row = t * 4 * J;
            for c in 0..3 {
                let got = input[row + 3 * j + c] as f64;
                assert!(
                    (got - want[c]).abs() < 1e-5,
                    "frame {t}, joint {j}, axis {c}: {got} vs {}",
                    want[c]
                );
            }
            // The mask is untouched.
            assert_eq!(input[row + 3 * J + j], plain[row + 3 * J + j]);
        }
    }
}

/// The `human_position` policy's vector to the human: from the MAV to the window's canonical
/// origin on the floor, in the frame, so that a world joint is the MAV plus `to_human` plus the
/// joint's canonical coordinates, all rotated back.
#[test]
fn to_human_places_the_canonical_window_relative_to_the_mav() {
    let frames = walking(0.7);
    let obs = build_observation(&frames, &vec![[true; J]; WINDOW], 28, &[[0.0; 3]; J]).unwrap();
    let mav = [2.0, -1.5, 1.3];
    let frame = PolicyFrame::new(&obs, mav);
    let h = frame.to_human(mav[2]).map(|v| v as f64);
    let canonical = obs.encoder_input();
    for (t, f) in frames.iter().enumerate().take(28) {
        for j in 0..J {
            let row = t * 4 * J;
            let c: [f64; 3] = std::array::from_fn(|a| canonical[row + 3 * j + a] as f64);
            let rel = frame.vector_to_world([h[0] + c[0], h[1] + c[1], h[2] + c[2]]);
            for a in 0..3 {
                let got = mav[a] + rel[a];
                assert!(
                    (got - f[j][a]).abs() < 1e-4,
                    "frame {t}, joint {j}, axis {a}: {got} vs {}",
                    f[j][a]
                );
            }
        }
    }
}

/// The past-joints ablation's tokens: observed frames at a stride of 2 ending at the last
/// observed one (the first frame repeated before the window), each E_B's input row in the
/// policy frame, zero-padded; too narrow a width or no observed frame is an error.
#[test]
fn past_joint_tokens_are_the_observed_rows_in_the_policy_frame() {
    let frames = walking(0.3);
    let mut visible = vec![[true; J]; WINDOW];
    visible[27][5] = false;
    let t_obs = 28;
    let obs = build_observation(&frames, &visible, t_obs, &[[0.0; 3]; J]).unwrap();
    let frame = PolicyFrame::new(&obs, [2.0, -1.0, 1.2]);
    let rows = frame.encoder_input(&obs);
    let row = 4 * J;
    let (tokens, width) = (16, 100);
    let t = frame.past_joint_tokens(&obs, t_obs, tokens, width).unwrap();
    assert_eq!(t.len(), tokens * width);
    for k in 0..tokens {
        // Token 15 is frame 27, token 14 frame 25, …, token 2 frame 1; tokens 0 and 1 would
        // be frames −3 and −1: the first frame.
        let f = (27 - 2 * (15 - k as isize)).max(0) as usize;
        let tok = &t[k * width..(k + 1) * width];
        assert_eq!(
            &tok[..row],
            &rows[f * row..(f + 1) * row],
            "token {k}: frame {f}"
        );
        assert!(tok[row..].iter().all(|&v| v == 0.0), "token {k}: padding");
    }
    // The last token holds the hidden joint's mask, 0, and the pelvis where the MAV sees it:
    // the canonical pelvis moved by the offset from the MAV to the human.
    let last = &t[15 * width..];
    assert_eq!(last[3 * J + 5], 0.0);
    assert_eq!(last[3 * J + 4], 1.0);
    let d = frame.vector([
        frame.human_origin[0] - 2.0,
        frame.human_origin[1] + 1.0,
        0.0,
    ]);
    let p = obs.joints[27][0];
    for a in 0..2 {
        assert!((last[a] as f64 - (p[a] + d[a])).abs() < 1e-5);
    }
    assert!(frame.past_joint_tokens(&obs, t_obs, 12, 87).is_err());
    assert!(frame.past_joint_tokens(&obs, 0, 12, 88).is_err());
    assert!(frame.past_joint_tokens(&obs, WINDOW + 1, 12, 88).is_err());
}
