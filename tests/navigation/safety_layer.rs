//! The policy's safety layer and its promise: the reachable set it checks against bounds every
//! motion within the speed bound; a person who walks and then turns on the MAV at that speed
//! defeats a constant-velocity check but no sound one; a person waving in the way is passed,
//! not waited out.

use humanflow::motion::clip::SkeletalClip;
use humanflow_navigation::mav::{MavModel, MavParams};
use humanflow_navigation::mpc::{body_distance, Joints};
use humanflow_navigation::planners::{
    check_sample_reachable, Clearances, DcBaseline, DcPlanner, HumanCheck, PolicyPlanner,
    ReachableHuman,
};
use humanflow_navigation::sim::{run_episode, Episode, Outcome, Planner, SimSettings};

use crate::common;

/// A standing pose of the bundled walk, its pelvis at (x, y).
fn pose_at(x: f64, y: f64) -> Joints {
    let clip = SkeletalClip::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz"),
        &humanflow::motion::skeleton::JointMap::bandai(),
    )
    .unwrap();
    let mut pose = clip.joints(None).unwrap()[0];
    let pelvis = pose[0];
    for j in pose.iter_mut() {
        j[0] += x - pelvis[0];
        j[1] += y - pelvis[1];
    }
    pose
}

/// A uniform draw in lo..hi.
fn u(rng: &mut humanflow::rng::Rng, lo: f64, hi: f64) -> f64 {
    f64::from(rng.uniform(lo as f32, hi as f32))
}

/// The shipped policy, best of 16, on the default motion model's latents (its training data's).
fn layer(check: HumanCheck, mpc: bool) -> PolicyPlanner {
    let gpu = humanflow::gpu::Gpu::new().unwrap();
    let motion = common::shipped(&gpu, "weights/humanflow-default.safetensors.gz");
    let policy = common::shipped(&gpu, "weights/humanflow-policy.safetensors.gz");
    let mean = motion.motion().unwrap().mean_frame();
    let p = PolicyPlanner::best_of(gpu, &motion, &policy, mean, 1, 16)
        .unwrap()
        .with_check(check);
    if mpc {
        p.with_mpc_fallback()
    } else {
        p
    }
}

const START: [f64; 3] = [0.0, 0.0, 1.2];
const GOAL: [f64; 3] = [6.0, 0.0, 1.2];

fn settings() -> SimSettings {
    SimSettings {
        max_steps: 120,
        ..SimSettings::default()
    }
}

fn fly(planner: &mut dyn Planner, human: &[Joints]) -> Episode {
    fly_with(planner, human, &settings())
}

fn fly_with(planner: &mut dyn Planner, human: &[Joints], s: &SimSettings) -> Episode {
    let model = MavModel::new(MavParams::default());
    run_episode(planner, &model, human, None, None, START, GOAL, s).unwrap()
}

/// Every body point of `pose` moved by at most `reach` (random directions and lengths, the
/// same for a joint's whole bone ends), then: the true distance is never below the bound.
#[test]
fn the_reachable_set_bounds_every_motion_within_the_speed() {
    let mut rng = common::rng("reachable-set");
    let pose = pose_at(0.0, 0.0);
    let mut visible = vec![[true; 22]; 6];
    // Joints 20 and 21 (the wrists) hidden for the last 3 frames: older, wider.
    for v in visible.iter_mut().skip(3) {
        v[20] = false;
        v[21] = false;
    }
    let observed = vec![pose; 6];
    let set = ReachableHuman::new(&observed, &visible, 0.1, 1.5).unwrap();
    assert_eq!(set.age[0], 0.0);
    assert!((set.age[20] - 0.3).abs() < 1e-12 && (set.age[21] - 0.3).abs() < 1e-12);
    let mut tightest = f64::INFINITY;
    for trial in 0..4000 {
        let t = 0.1 * (1 + trial % 20) as f64;
        let p = [
            u(&mut rng, -2.5, 2.5),
            u(&mut rng, -2.5, 2.5),
            u(&mut rng, 0.0, 2.2),
        ];
        let mut moved = pose;
        for (j, q) in moved.iter_mut().enumerate() {
            let r = set.speed * (t + set.age[j]) * u(&mut rng, 0.0, 1.0).sqrt();
            let dir = [
                u(&mut rng, -1.0, 1.0),
                u(&mut rng, -1.0, 1.0),
                u(&mut rng, -1.0, 1.0),
            ];
            let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2])
                .sqrt()
                .max(1e-9);
            for i in 0..3 {
                q[i] += r * dir[i] / n;
            }
        }
        let bound = set.distance(p, t);
        let truth = body_distance(p, &moved);
        assert!(
            truth >= bound - 1e-12,
            "trial {trial}: true distance {truth} below the bound {bound}"
        );
        tightest = tightest.min(truth - bound);
    }
    // The bound is reached: the whole body moved straight at p by speed·t (ages 0).
    let fresh = ReachableHuman::new(&observed, &[], 0.1, 1.5).unwrap();
    let p = [3.0, 0.4, 1.0];
    let (near, d) = humanflow_navigation::mpc::closest_body_point(p, &pose);
    let t = 0.8;
    let step = fresh.speed * t / d;
    let shifted = pose.map(|q| {
        [
            q[0] + step * (p[0] - near[0]),
            q[1] + step * (p[1] - near[1]),
            q[2] + step * (p[2] - near[2]),
        ]
    });
    let bound = fresh.distance(p, t);
    assert!((bound - (d - 1.2)).abs() < 1e-12, "{bound} vs {}", d - 1.2);
    assert!((body_distance(p, &shifted) - bound).abs() < 1e-9);
    assert!(tightest.is_finite());
}

/// The set through the bones: a left arm hidden for 3 s (elbow, wrist) with its shoulder seen
/// now. For random rigid motions (each bone turned about its parent, the whole body moved)
/// within the speed bound of every joint's own reach, the true distance is never below the
/// tighter bound; the bound is tighter than the joints-only one near the hidden arm, and the
/// same where everything is seen.
#[test]
fn the_reachable_set_through_the_bones_bounds_every_rigid_motion() {
    use humanflow::motion::skeleton::SMPL_PARENTS;
    let mut rng = common::rng("reachable-bones");
    let pose = pose_at(0.0, 0.0);
    let (elbow, wrist) = (18, 20);
    let mut visible = vec![[true; 22]; 31];
    for v in visible.iter_mut().skip(1) {
        v[elbow] = false;
        v[wrist] = false;
    }
    let observed = vec![pose; 31];
    let joints = ReachableHuman::new(&observed, &visible, 0.1, 1.5).unwrap();
    let bones = joints.clone().through_bones();
    assert!((joints.age[wrist] - 3.0).abs() < 1e-9);
    // The wrist is anchored at the shoulder (seen now), through the upper and lower arm.
    let shoulder = SMPL_PARENTS[elbow] as usize;
    let arm = bones.bones[elbow].unwrap() + bones.bones[wrist].unwrap();
    assert_eq!(bones.anchor[wrist].0, shoulder);
    assert!(
        (bones.anchor[wrist].1 - arm).abs() < 1e-9,
        "{:?}",
        bones.anchor[wrist]
    );
    let rot = |v: [f64; 3], axis: [f64; 3], a: f64| {
        // Rodrigues: v turned by a about the unit axis.
        let (c, s) = (a.cos(), a.sin());
        let d = axis[0] * v[0] + axis[1] * v[1] + axis[2] * v[2];
        let x = [
            axis[1] * v[2] - axis[2] * v[1],
            axis[2] * v[0] - axis[0] * v[2],
            axis[0] * v[1] - axis[1] * v[0],
        ];
        [0, 1, 2].map(|i| v[i] * c + x[i] * s + axis[i] * d * (1.0 - c))
    };
    let (mut tried, mut kept, mut tighter) = (0, 0, 0);
    while kept < 3000 {
        tried += 1;
        assert!(tried < 200_000, "too few rigid motions within the bound");
        let t = 0.1 * (1 + tried % 20) as f64;
        let shift = [0, 1, 2].map(|_| u(&mut rng, -1.0, 1.0) * 0.5 * bones.speed * t);
        let mut moved = pose;
        moved[0] = [0, 1, 2].map(|i| pose[0][i] + shift[i]);
        for j in 1..22 {
            let p = SMPL_PARENTS[j] as usize;
            let axis = {
                let a = [0, 1, 2].map(|_| u(&mut rng, -1.0, 1.0));
                let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-9);
                a.map(|x| x / n)
            };
            // The hidden arm may swing far (it had 3 s); the rest a little.
            let amp = if j == elbow || j == wrist { 2.5 } else { 0.25 };
            let bone = [0, 1, 2].map(|i| pose[j][i] - pose[p][i]);
            let turned = rot(bone, axis, u(&mut rng, -amp, amp));
            moved[j] = [0, 1, 2].map(|i| moved[p][i] + turned[i]);
        }
        // Within every joint's own reach (the motions the joints-only set covers).
        let ok = (0..22).all(|j| {
            let d = [0, 1, 2].map(|i| moved[j][i] - pose[j][i]);
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() <= joints.speed * (t + joints.age[j])
        });
        if !ok {
            continue;
        }
        kept += 1;
        let p = [
            u(&mut rng, -2.5, 2.5),
            u(&mut rng, -2.5, 2.5),
            u(&mut rng, 0.0, 2.2),
        ];
        let (b, j) = (bones.distance(p, t), joints.distance(p, t));
        let truth = body_distance(p, &moved);
        assert!(
            truth >= b - 1e-9,
            "try {tried}: true distance {truth} below the bound {b}"
        );
        assert!(
            b >= j - 1e-9,
            "through the bones is never looser: {b} < {j}"
        );
        tighter += usize::from(b > j + 0.1);
    }
    assert!(
        tighter > 100,
        "only {tighter} of {kept} draws tighter by 0.1 m"
    );
    // Everything seen: the two sets are the same.
    let fresh = ReachableHuman::new(&observed, &[], 0.1, 1.5).unwrap();
    let p = [1.3, 0.2, 1.1];
    assert_eq!(
        fresh.distance(p, 0.7),
        fresh.clone().through_bones().distance(p, 0.7)
    );
}

/// A person seen running faster than the bound is bounded at their own pace (times the
/// margin): the set's speed follows the fastest joint of the last 0.5 s, a walker's stays at
/// the bound, a margin of 0 leaves it, and a joint seen in only one of the frames counts for
/// nothing.
#[test]
fn the_reachable_set_follows_a_person_faster_than_the_bound() {
    let run: Vec<Joints> = (0..8).map(|k| pose_at(0.26 * k as f64, 0.0)).collect();
    let walk: Vec<Joints> = (0..8).map(|k| pose_at(0.1 * k as f64, 0.0)).collect();
    let at = |frames: &[Joints], vis: &[[bool; 22]], margin: f64| {
        ReachableHuman::new(frames, vis, 0.1, 1.5)
            .unwrap()
            .at_least_observed_speed(frames, vis, 0.1, margin)
            .speed
    };
    assert!(
        (at(&run, &[], 1.2) - 1.2 * 2.6).abs() < 1e-9,
        "{}",
        at(&run, &[], 1.2)
    );
    assert_eq!(at(&walk, &[], 1.2), 1.5);
    assert_eq!(at(&run, &[], 0.0), 1.5);
    // Only the wrist seen in the newest frame: it has no earlier sighting, so nothing moves.
    let mut vis = vec![[true; 22]; 8];
    for v in vis.iter_mut().take(7) {
        *v = [false; 22];
    }
    assert_eq!(at(&run, &vis, 1.2), 1.5);
    // A joint hidden for 0.3 s reaches at the raised bound too: at its last seen place, the
    // bound at t = 0 is at most −(raised speed × its age).
    let mut hidden = vec![[true; 22]; 8];
    for v in hidden.iter_mut().skip(5) {
        v[20] = false;
    }
    let raised = ReachableHuman::new(&run, &hidden, 0.1, 1.5)
        .unwrap()
        .at_least_observed_speed(&run, &hidden, 0.1, 1.2);
    assert!((raised.speed - 1.2 * 2.6).abs() < 1e-9 && (raised.age[20] - 0.3).abs() < 1e-9);
    let d = raised.distance(run[7][20], 0.0);
    assert!(d <= -raised.speed * 0.3 + 1e-9, "{d}");
    // A hover 2.6 m ahead of the runner, checked over 1 s: at their own pace the set leaves it
    // less clearance than the fixed bound does.
    let model = MavModel::new(MavParams::default());
    let mut x = vec![0.0; humanflow_navigation::mav::NX];
    x[0] = 0.26 * 7.0 + 2.6;
    x[2] = 1.0;
    let hover = humanflow_navigation::planners::brake_sequence(&model, &x, 20);
    let clear = Clearances {
        body: 0.7,
        scene: 0.4,
    };
    let fixed = ReachableHuman::new(&run, &[], 0.1, 1.5)
        .unwrap()
        .within(1.0);
    let own = fixed.clone().at_least_observed_speed(&run, &[], 0.1, 1.2);
    let a = check_sample_reachable(&model, &x, &hover, &fixed, GOAL, None, clear);
    let b = check_sample_reachable(&model, &x, &hover, &own, GOAL, None, clear);
    assert!(b.body < a.body, "{a:?} {b:?}");
}

/// A rollout checked against the reachable set needs the clearance plus the distance the
/// person can cover by each step: a hover about 2.3 m from a standing person passes at 0.5 m/s,
/// not at 1.5 m/s over 2 s.
#[test]
fn the_reachable_check_grows_with_the_horizon() {
    let model = MavModel::new(MavParams::default());
    let mut x = vec![0.0; humanflow_navigation::mav::NX];
    x[0] = 0.5;
    x[2] = 1.2;
    let observed = vec![pose_at(3.0, 0.0); 3];
    let hover = humanflow_navigation::planners::brake_sequence(&model, &x, 20);
    let clear = Clearances {
        body: 0.7,
        scene: 0.4,
    };
    let slow = ReachableHuman::new(&observed, &[], 0.1, 0.5).unwrap();
    let fast = ReachableHuman::new(&observed, &[], 0.1, 1.5).unwrap();
    let a = check_sample_reachable(&model, &x, &hover, &slow, GOAL, None, clear);
    let b = check_sample_reachable(&model, &x, &hover, &fast, GOAL, None, clear);
    assert!(a.is_clear(), "{a:?}");
    assert!(!b.is_clear() && b.body < 0.7, "{b:?}");
    // Verified over its first 0.8 s only, the same hover passes the fast bound: the person can
    // reach 1.2 m by then, not 3 m.
    let c = check_sample_reachable(&model, &x, &hover, &fast.within(0.8), GOAL, None, clear);
    assert!(c.is_clear() && c.body > b.body, "{c:?}");
}

/// A person walking at 1 m/s towards the MAV's start beside its line (0.9 m to the side),
/// who at step `turn` turns on `target` and goes straight at it at 1.45 m/s (every body point
/// within the 1.5 m/s bound), 120 frames.
fn turner(turn: Option<(usize, [f64; 2])>) -> Vec<Joints> {
    let mut frames = Vec::with_capacity(120);
    let mut at = [4.5, 0.9];
    let mut heading = [-1.0, 0.0];
    let mut speed = 1.0;
    for k in 0..120 {
        if let Some((t, target)) = turn {
            if k == t {
                let d = [target[0] - at[0], target[1] - at[1]];
                let n = d[0].hypot(d[1]).max(1e-9);
                heading = [d[0] / n, d[1] / n];
                speed = 1.45;
            }
        }
        frames.push(pose_at(at[0], at[1]));
        at[0] += heading[0] * speed * 0.1;
        at[1] += heading[1] * speed * 0.1;
    }
    frames
}

/// Makes a fresh planner (from any thread).
type MakePlanner = Box<dyn Fn() -> Box<dyn Planner> + Sync>;

/// The adversary for one planner: given its flight past the walking person (`calm`), the same
/// person turning on the place of that flight's closest pass `lead` steps before it, at the
/// bound; and the planner's flight against them.
fn adversary(
    make: &dyn Fn() -> Box<dyn Planner>,
    calm: &Episode,
    lead: usize,
) -> (Vec<Joints>, Episode) {
    let k = calm.min_distance_step;
    let target = calm.path[k + 1];
    let human = turner(Some((k.saturating_sub(lead), [target[0], target[1]])));
    let ep = fly(&mut *make(), &human);
    (human, ep)
}

/// Walks, then turns on the MAV at 1.45 m/s: the constant-velocity MPC, which plans for the
/// person walking on, is caught (inside the 0.5 m collision distance), so the scenario is one a
/// check must be sound to survive; the safety layer on the reachable set (with the brake and
/// escapes, or with the reachable MPC first), and the reachable MPC itself, keep clear, and the
/// layer never flies an unverified step.
#[test]
fn a_person_who_turns_on_the_mav_is_survived_only_by_a_sound_check() {
    let s = settings();
    let dc_cv = || -> Box<dyn Planner> { Box::new(DcPlanner::new(DcBaseline::ConstantVelocity)) };
    let calm = fly(&mut *dc_cv(), &turner(None));
    let caught = (1..=6).any(|lead| {
        let (_, ep) = adversary(&dc_cv, &calm, lead);
        eprintln!("DC-CV, lead {lead}: {:?} {:?}", ep.outcome, ep.collision);
        ep.outcome == Outcome::HumanCollision
    });
    assert!(
        caught,
        "the turning person never caught the constant-velocity MPC: not an adversary"
    );
    let sound: [(&str, MakePlanner); 4] = [
        (
            "layer, reachable, escapes",
            Box::new(|| Box::new(layer(HumanCheck::Reachable, false))),
        ),
        (
            "layer, reachable, competing MPC",
            Box::new(|| Box::new(layer(HumanCheck::Reachable, false).with_competing_mpc())),
        ),
        (
            "layer, reachable, MPC fallback",
            Box::new(|| Box::new(layer(HumanCheck::Reachable, true))),
        ),
        (
            "reachable MPC",
            Box::new(|| Box::new(DcPlanner::new(DcBaseline::Reachable))),
        ),
    ];
    // Each planner's calm flight once, and its adversaries after it; the planners on threads
    // of their own (each flight is sequential).
    let flights: Vec<Vec<(usize, Episode)>> = std::thread::scope(|scope| {
        let runs: Vec<_> = sound
            .iter()
            .map(|(name, make)| {
                scope.spawn(move || {
                    let leads: &[usize] = if name.starts_with("layer") {
                        &[1, 4]
                    } else {
                        &[1, 3, 6]
                    };
                    let calm = fly(&mut *make(), &turner(None));
                    leads
                        .iter()
                        .map(|&lead| (lead, adversary(make.as_ref(), &calm, lead).1))
                        .collect()
                })
            })
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    for ((name, _), eps) in sound.iter().zip(&flights) {
        for (lead, ep) in eps {
            let lead = *lead;
            eprintln!(
                "{name}, lead {lead}: {:?}, closest {:.3} m, {} fallback and {} unverified of {} steps",
                ep.outcome,
                ep.min_distance,
                ep.fallback_steps,
                ep.unverified_steps,
                ep.planning_seconds.len()
            );
            assert!(
                !ep.outcome.is_collision(),
                "{name}, lead {lead}: {:?}",
                ep.collision
            );
            if name.starts_with("layer") {
                assert_eq!(ep.unverified_steps, 0, "{name}, lead {lead}");
                assert!(
                    ep.min_distance >= s.margin + s.body_buffer - 1e-9,
                    "{name}, lead {lead}: {} m",
                    ep.min_distance
                );
            }
        }
    }
}

/// A person standing on the MAV's line and waving both hands over their head (each wrist on
/// a 0.2 m circle once a second, 1.26 m/s): the layer on the reachable set, with the reachable
/// MPC as its first fallback (the default), goes round or over, every step verified, and
/// reaches the goal well before the time-out. (With the brake and escapes alone it keeps clear
/// but does not get past: the hover and every fixed-velocity escape come within the person's
/// reach over 2 s. The navigation guide reports it.)
#[test]
fn the_layer_goes_past_a_person_waving_in_the_way() {
    let base = pose_at(3.0, 0.0);
    let human: Vec<Joints> = (0..120)
        .map(|k| {
            let mut p = base;
            let a = std::f64::consts::TAU * k as f64 * 0.1;
            for (wrist, shoulder, side) in [(20usize, 16usize, 1.0), (21, 17, -1.0)] {
                let s = base[shoulder];
                p[wrist] = [
                    s[0] + 0.2 * a.cos(),
                    s[1] + side * 0.15 + 0.2 * a.sin(),
                    s[2] + 0.45,
                ];
                p[wrist - 2] = [
                    0.5 * (s[0] + p[wrist][0]),
                    0.5 * (s[1] + p[wrist][1]),
                    s[2] + 0.25,
                ];
            }
            p
        })
        .collect();
    let ep = fly(&mut layer(HumanCheck::Reachable, true), &human);
    eprintln!(
        "waving: {:?} after {:?} s, closest {:.3} m, {} fallback and {} unverified of {} steps",
        ep.outcome,
        ep.time_to_goal,
        ep.min_distance,
        ep.fallback_steps,
        ep.unverified_steps,
        ep.planning_seconds.len()
    );
    let s = settings();
    assert_eq!(ep.outcome, Outcome::GoalReached, "{:?}", ep.collision);
    assert_eq!(ep.unverified_steps, 0);
    assert!(ep.min_distance >= s.margin + s.body_buffer - 1e-9);
    assert!(ep.time_to_goal.unwrap() < 0.5 * s.max_steps as f64 * 0.1);
    // Verified over 1 s instead of 2, with the MPC's plan competing at every step: still
    // every step verified and clear, and well before the time-out (here 3.61 s against 3.58 s:
    // the lever pays on the card's episodes, not on a person standing on the line).
    let short = SimSettings {
        verify_horizon: 10,
        ..settings()
    };
    let mut competing = layer(HumanCheck::Reachable, false).with_competing_mpc();
    let quick = fly_with(&mut competing, &human, &short);
    eprintln!(
        "waving, 1 s verified, competing MPC: {:?} after {:?} s, closest {:.3} m, {} fallback and {} unverified of {} steps",
        quick.outcome,
        quick.time_to_goal,
        quick.min_distance,
        quick.fallback_steps,
        quick.unverified_steps,
        quick.planning_seconds.len()
    );
    assert_eq!(quick.outcome, Outcome::GoalReached, "{:?}", quick.collision);
    assert_eq!(quick.unverified_steps, 0);
    assert!(quick.min_distance >= s.margin + s.body_buffer - 1e-9);
    assert!(quick.time_to_goal.unwrap() < 0.5 * s.max_steps as f64 * 0.1);
}
