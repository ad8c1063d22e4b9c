//! The policy through the episode runner: the shipped policy flies, is refused on another motion
//! model's latents, stays within the vehicle's limits; the best-of-K safety layer's rollout
//! check, fallbacks, brake and escapes; the time-to-goal pairing; the past-joints ablation; and
//! the episode picture.

use humanflow_lab::synth::SceneSettings;
use humanflow_navigation::episodes::{draw_episodes, fly, EpisodeSettings, Scenes, Summary};
use humanflow_navigation::mav::{MavModel, MavParams};
use humanflow_navigation::mpc::Joints;
use humanflow_navigation::planners::{DcBaseline, DcPlanner, HumanCheck, PolicyPlanner};
use humanflow_navigation::sim::{run_episode, Outcome, Plan, PlanInput, Planner, SimSettings};

use super::episodes::{along_x, clip, room, standing};
use crate::common;

/// The shipped motion model, whose latents the shipped policy was trained on.
const SHIPPED_MOTION: &str = "weights/humanflow-default.safetensors.gz";
const SHIPPED_POLICY: &str = "weights/humanflow-policy.safetensors.gz";

/// The shipped policy drawing `samples` per step on the shipped motion weights' encoders,
/// on a device of its own.
fn shipped_policy_planner(samples: usize) -> humanflow_navigation::Result<PolicyPlanner> {
    let gpu = humanflow::gpu::Gpu::new().unwrap();
    let (motion, policy) = (
        common::shipped(&gpu, SHIPPED_MOTION),
        common::shipped(&gpu, SHIPPED_POLICY),
    );
    let mean = motion.motion().unwrap().mean_frame();
    PolicyPlanner::best_of(gpu, &motion, &policy, mean, 1, samples)
}

/// The shipped policy flies on the shipped motion weights' encoders, through the same episode
/// runner as every planner: act() planned once, a whole control sequence per step.
/// One episode of the bundled walk in the bundled room (seed 5, no noise), `max_steps` long,
/// flown by `planner`: its setup and flight.
fn one_room_episode(
    planner: &mut dyn Planner,
    max_steps: usize,
) -> (
    humanflow_navigation::episodes::EpisodeSetup,
    humanflow_navigation::sim::Episode,
) {
    let clip = clip();
    let rooms = [room()];
    let s = EpisodeSettings {
        episodes: 1,
        seed: 5,
        noise: 0.0,
        scenes: Scenes::Around {
            rooms: &rooms,
            settings: SceneSettings::default(),
        },
        sim: SimSettings {
            max_steps,
            ..SimSettings::default()
        },
    };
    let mut setups = draw_episodes(&[&clip], &s).unwrap();
    let model = MavModel::new(MavParams::default());
    let mut eps = fly(planner, &model, &setups, &s.sim, |_, _| {}).unwrap();
    (setups.remove(0), eps.remove(0))
}

#[test]
fn the_shipped_policy_flies() {
    let mut planner = shipped_policy_planner(1).unwrap();
    let (_, ep) = one_room_episode(&mut planner, 12);
    let ep = &ep;
    assert!(ep.planner_failures.is_empty(), "{:?}", ep.planner_failures);
    assert!(ep.path.len() >= 2);
    // It moves towards the goal in its first steps.
    let d = |p: [f64; 3]| {
        ((p[0] - ep.goal[0]).powi(2) + (p[1] - ep.goal[1]).powi(2) + (p[2] - ep.goal[2]).powi(2))
            .sqrt()
    };
    assert!(d(*ep.path.last().unwrap()) < d(ep.start), "{:?}", ep.path);
}

#[test]
fn a_policy_on_another_motion_models_latents_is_refused_by_name() {
    // The path fixture's E_B and E_S write 88-wide latents; the shipped policy reads 256.
    let gpu = humanflow::gpu::Gpu::new().unwrap();
    let motion = common::shipped(&gpu, "tests/fixtures/path/model.safetensors");
    let policy = common::shipped(&gpu, SHIPPED_POLICY);
    let mean = motion.motion().unwrap().mean_frame();
    let err = match PolicyPlanner::best_of(gpu, &motion, &policy, mean, 1, 1) {
        Ok(_) => panic!("a policy of 256-wide latents was planned on an 88-wide motion model"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("z_noisy of 12 tokens × 256"), "{err}");
    assert!(err.contains("E_B writes 12 × 88"), "{err}");
    assert!(err.contains("z_S of 256 features"), "{err}");
}

#[test]
fn commands_beyond_the_vehicle_limits_are_saturated_and_counted() {
    let model = MavModel::new(MavParams::default());
    let p = model.params;
    /// Commands twice the tilt limit and thrust beyond its bound on every step but the first.
    struct Wild(usize);
    impl Planner for Wild {
        fn name(&self) -> String {
            "wild".into()
        }
        fn plan(
            &mut self,
            _: &PlanInput,
            m: &MavModel,
            _: &SimSettings,
        ) -> humanflow_navigation::Result<Plan> {
            self.0 += 1;
            let t = if self.0 == 1 {
                0.1
            } else {
                2.0 * m.params.max_tilt
            };
            Ok(Plan {
                controls: vec![[if self.0 == 1 { 0.0 } else { 9.0 }, t, -t]],
                seconds: 0.0,
                fallback: false,
                unverified: false,
            })
        }
    }
    let s = SimSettings {
        max_steps: 12,
        ..SimSettings::default()
    };
    let far = [standing(50.0, 50.0)];
    let ep = along_x(&mut Wild(0), &model, &far, None, &s);
    assert_eq!(ep.saturated_steps, 11, "{ep:?}");
    // Flown saturated: the same path as commanding the limits themselves.
    let mut x = [0.0; humanflow_navigation::mav::NX];
    x[..3].copy_from_slice(&[-1.0, 0.0, 1.2]);
    for (k, want) in ep.path.iter().enumerate().skip(1) {
        let u = if k == 1 {
            [0.0, 0.1, -0.1]
        } else {
            [p.thrust[1], p.max_tilt, -p.max_tilt]
        };
        let next = model.step(&x, &u);
        x.copy_from_slice(&next);
        for a in 0..3 {
            assert!((x[a] - want[a]).abs() < 1e-9, "step {k}");
        }
    }
    let sum = Summary::of("wild", std::slice::from_ref(&ep));
    assert_eq!((sum.saturated_steps, sum.steps), (11, 12));
    assert!(Summary::table(&[sum]).contains("| 11 of 12 |"));
}

/// The human of the constant-velocity check: the last pose moving on with the pelvis's
/// horizontal velocity over the last 5 steps, height unchanged.
#[test]
fn constant_velocity_future_moves_the_last_pose_on() {
    use humanflow_navigation::planners::constant_velocity_future;
    assert!(constant_velocity_future(&[], 20).is_empty());
    // 8 frames walking +x at 0.1 m a step and rising 0.05 m a step (ignored: z stays).
    let frames: Vec<Joints> = (0..8)
        .map(|k| {
            let mut j = standing(0.1 * k as f64, 1.0);
            for p in &mut j {
                p[2] += 0.05 * k as f64;
            }
            j
        })
        .collect();
    let f = constant_velocity_future(&frames, 20);
    assert_eq!(f.len(), 20);
    let last = frames.last().unwrap();
    for (k, pose) in f.iter().enumerate() {
        for (p, q) in pose.iter().zip(last) {
            assert!((p[0] - (q[0] + 0.1 * (k + 1) as f64)).abs() < 1e-12);
            assert!((p[1] - q[1]).abs() < 1e-12 && (p[2] - q[2]).abs() < 1e-12);
        }
    }
    // One frame: no velocity, the pose held.
    assert_eq!(
        constant_velocity_future(&frames[..1], 3),
        vec![frames[0]; 3]
    );
}

/// The state after flying `controls` from `x`, each checked to be within the command limits.
fn fly_within_limits(model: &MavModel, x: &[f64], controls: &[[f64; 3]]) -> Vec<f64> {
    let mut s = x.to_vec();
    for c in controls {
        assert_eq!(model.saturate(c), *c, "a command outside the limits: {c:?}");
        s = model.step(&s, c);
    }
    s
}

/// The fallback of the best-of-K policy brings a fast MAV to a hover within the horizon,
/// inside the command limits.
#[test]
fn the_brake_sequence_stops_the_mav() {
    use humanflow_navigation::planners::brake_sequence;
    let model = MavModel::new(MavParams::default());
    let mut x = vec![0.0; humanflow_navigation::mav::NX];
    x[2] = 1.5;
    x[3] = 3.0;
    x[4] = -2.5;
    x[5] = 1.0;
    let u = brake_sequence(&model, &x, 20);
    assert_eq!(u.len(), 20);
    let s = fly_within_limits(&model, &x, &u);
    let speed = (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]).sqrt();
    assert!(speed < 0.1, "still {speed} m/s after 2 s of braking: {s:?}");
}

/// A drawn sequence is checked by rolling it out: straight at a standing human it comes too
/// close, the brake keeps clear; the shortfall sums what each step lacks of the clearances.
#[test]
fn samples_are_checked_by_rollout_against_the_clearances() {
    use humanflow_navigation::planners::{brake_sequence, check_sample, Clearances};
    let model = MavModel::new(MavParams::default());
    let mut x = vec![0.0; humanflow_navigation::mav::NX];
    x[2] = 1.2;
    x[3] = 2.0;
    let human = vec![standing(2.5, 0.0); 20];
    let goal = [6.0, 0.0, 1.2];
    let ahead = vec![[0.0, 0.2, 0.0]; 20];
    let clear = Clearances {
        body: 0.5,
        scene: 0.3,
    };
    let go = check_sample(&model, &x, &ahead, &human, goal, None, clear);
    let stop = check_sample(
        &model,
        &x,
        &brake_sequence(&model, &x, 20),
        &human,
        goal,
        None,
        clear,
    );
    assert!(go.body < 0.5 && !go.is_clear(), "{go:?}");
    assert!(stop.body > 0.6 && stop.is_clear(), "{stop:?}");
    assert_eq!(go.scene, f64::INFINITY);
    // The cost is the MPC objective of the rollout, the shortfall its clearance deficit.
    let mut s = x.clone();
    let (mut cost, mut short) = (0.0, 0.0);
    for (k, c) in ahead.iter().enumerate() {
        s = model.step(&s, c);
        cost += (0..3).map(|i| (s[i] - goal[i]).powi(2)).sum::<f64>();
        let d = humanflow_navigation::mpc::body_distance([s[0], s[1], s[2]], &human[k]);
        short += (0.5 - d).max(0.0);
    }
    assert!((go.cost - cost).abs() < 1e-9 * cost);
    assert!(short > 0.0 && (go.shortfall - short).abs() < 1e-9 * short);
}

/// The selection flies the clear draw nearest the goal; only where no draw is clear a clear
/// fallback (the candidates after the draws), nearest the goal; where nothing is clear the
/// least shortfall.
#[test]
fn the_clear_draw_nearest_the_goal_is_flown_else_a_fallback() {
    use humanflow_navigation::planners::{select_sample, SampleCheck};
    let c = |cost, shortfall| SampleCheck {
        body: 1.0,
        scene: 1.0,
        cost,
        shortfall,
    };
    // Draws 0..3, fallbacks 3..: the clear draw of least cost, though a fallback costs less.
    let checks = [c(5.0, 0.0), c(1.0, 0.2), c(3.0, 0.0), c(0.5, 0.0)];
    assert_eq!(select_sample(&checks, 3), Some(2));
    // No draw clear: the clear fallback of least cost.
    let checks = [
        c(5.0, 0.1),
        c(1.0, 0.2),
        c(9.0, 0.0),
        c(4.0, 0.0),
        c(0.1, 0.3),
    ];
    assert_eq!(select_sample(&checks, 2), Some(3));
    // Nothing clear: the least shortfall, draw or fallback.
    let checks = [c(5.0, 0.4), c(1.0, 0.2), c(9.0, 0.05), c(0.1, 0.3)];
    assert_eq!(select_sample(&checks, 2), Some(2));
    assert_eq!(select_sample(&[], 2), None);
    // More draws than candidates: all are draws.
    assert_eq!(select_sample(&[c(2.0, 0.0), c(1.0, 0.0)], 5), Some(1));
}

/// The escape manoeuvres fly the velocity they are built for (within 0.1 m/s after 3 s, from
/// 2 m/s forward), within the command limits; the first heads for the goal.
#[test]
fn escape_manoeuvres_reach_their_velocity() {
    use humanflow_navigation::planners::{escape_velocities, steer_sequence};
    let model = MavModel::new(MavParams::default());
    let mut x = vec![0.0; humanflow_navigation::mav::NX];
    x[2] = 1.5;
    x[3] = 2.0;
    let goal = [-3.0, 4.0, 1.5];
    let v = escape_velocities([0.0, 0.0, 1.5], goal);
    assert_eq!(v.len(), 58);
    let bearing = [-0.6, 0.8];
    assert!((v[0][0] - bearing[0]).abs() < 1e-12 && (v[0][1] - bearing[1]).abs() < 1e-12);
    for target in [v[0], v[13], v[30], v[57]] {
        let s = fly_within_limits(&model, &x, &steer_sequence(&model, &x, 30, target));
        for axis in 0..3 {
            assert!(
                (s[3 + axis] - target[axis]).abs() < 0.1,
                "axis {axis}: {} m/s after 3 s towards {target:?}: {s:?}",
                s[3 + axis]
            );
        }
    }
}

/// Best of K on the shipped weights: K control sequences in one act() batch, the row named
/// for it, the same episode runner.
#[test]
fn the_shipped_policy_flies_best_of_k() {
    let e = shipped_policy_planner(0).err().unwrap();
    assert!(e.to_string().contains("0 samples"), "{e}");
    let mut planner = shipped_policy_planner(4).unwrap();
    assert!(planner.name().contains("best of 4"), "{}", planner.name());
    let clip = clip();
    let s = EpisodeSettings {
        episodes: 1,
        seed: 5,
        noise: 0.0,
        scenes: Scenes::None,
        sim: SimSettings {
            max_steps: 8,
            ..SimSettings::default()
        },
    };
    let setups = draw_episodes(&[&clip], &s).unwrap();
    let model = MavModel::new(MavParams::default());
    let eps = fly(&mut planner, &model, &setups, &s.sim, |_, _| {}).unwrap();
    assert!(eps[0].planner_failures.is_empty());
    assert!(eps[0].path.len() >= 2);
}

/// A person standing still on the line from (0, 0, 1.2) to the goal (6, 0, 1.2), flown by
/// `planner` for up to 10 s with a 0.2 m body buffer: the episode and its settings. Checks
/// what every safety layer must give there: no planner failure, the goal reached, and every
/// flown rollout clear of the safety distance plus the buffer (the human stands still, so the
/// constant-velocity future the layer checks against is exact).
fn past_a_standing_person(planner: &mut dyn Planner) -> humanflow_navigation::sim::Episode {
    let model = MavModel::new(MavParams::default());
    let s = SimSettings {
        max_steps: 100,
        body_buffer: 0.2,
        ..SimSettings::default()
    };
    // The first pose of the bundled walk, its pelvis moved to (3, 0), held still.
    let mut pose = clip().joints(None).unwrap()[0];
    let pelvis = pose[0];
    for j in pose.iter_mut() {
        j[0] += 3.0 - pelvis[0];
        j[1] -= pelvis[1];
    }
    let human = vec![pose; 60];
    let ep = run_episode(
        planner,
        &model,
        &human,
        None,
        None,
        [0.0, 0.0, 1.2],
        [6.0, 0.0, 1.2],
        &s,
    )
    .unwrap();
    assert!(
        ep.planner_failures.is_empty(),
        "{:?}",
        ep.planner_failures.first()
    );
    assert_eq!(
        ep.outcome,
        Outcome::GoalReached,
        "{:?} {:?}",
        ep.collision,
        ep.path
    );
    assert!(
        ep.min_distance >= s.margin + s.body_buffer - 1e-9,
        "{}",
        ep.min_distance
    );
    assert!(ep.fallback_steps <= ep.planning_seconds.len());
    eprintln!(
        "{}: goal after {:?} s, {} of {} steps on a fallback, closest {:.2} m",
        planner.name(),
        ep.time_to_goal,
        ep.fallback_steps,
        ep.planning_seconds.len(),
        ep.min_distance
    );
    ep
}

/// A person standing on the line from the start to the goal: best of 16 on the shipped
/// weights, checked on the constant-velocity human, goes round or over them to the goal with
/// the brake and escapes alone, flying a fallback where no draw is clear, and keeps the safety
/// distance; it does not hover in front of them until the time runs out. (The sound check's
/// counterpart, with its MPC fallback: tests/navigation/safety_layer.rs.)
#[test]
fn best_of_k_gets_past_a_person_standing_in_the_way() {
    let ep = past_a_standing_person(
        &mut shipped_policy_planner(16)
            .unwrap()
            .with_check(HumanCheck::ConstantVelocity),
    );
    assert!(ep.fallback_steps > 0, "no draw was ever refused");
}

/// With the DC-CV MPC as its first fallback, best of 16 gets past the same standing person,
/// as safely, and sooner than with the brake and escapes alone (they fly at most 2.5 m/s).
#[test]
fn the_mpc_fallback_gets_past_a_standing_person_sooner() {
    let mut planner = shipped_policy_planner(16)
        .unwrap()
        .with_check(HumanCheck::ConstantVelocity)
        .with_mpc_fallback();
    assert!(
        planner
            .name()
            .contains("best of 16 + DC-CV MPC, brake or escape"),
        "{}",
        planner.name()
    );
    let with_mpc = past_a_standing_person(&mut planner);
    let escapes = past_a_standing_person(
        &mut shipped_policy_planner(16)
            .unwrap()
            .with_check(HumanCheck::ConstantVelocity),
    );
    assert!(with_mpc.fallback_steps > 0);
    let (t_mpc, t_esc) = (
        with_mpc.time_to_goal.unwrap(),
        escapes.time_to_goal.unwrap(),
    );
    assert!(t_mpc < t_esc, "MPC fallback {t_mpc} s, escapes {t_esc} s");
}

/// The paired time-to-goal compares the episodes that both planners reached the goal in, and
/// only those: differences, their mean, a bootstrap interval that collapses on a constant
/// difference, and an error for different episode counts.
#[test]
fn paired_time_to_goal_uses_the_episodes_both_reached() {
    use humanflow_navigation::episodes::PairedTime;
    let clip = clip();
    let s = EpisodeSettings {
        episodes: 1,
        seed: 3,
        noise: 0.0,
        scenes: Scenes::None,
        sim: SimSettings {
            max_steps: 5,
            ..SimSettings::default()
        },
    };
    let setups = draw_episodes(&[&clip], &s).unwrap();
    let model = MavModel::new(MavParams::default());
    let one = fly(
        &mut DcPlanner::new(DcBaseline::Static),
        &model,
        &setups,
        &s.sim,
        |_, _| {},
    )
    .unwrap()
    .remove(0);
    let with = |times: &[Option<f64>]| -> Vec<_> {
        times
            .iter()
            .map(|&t| {
                let mut e = one.clone();
                e.time_to_goal = t;
                e
            })
            .collect()
    };
    let reference = with(&[Some(2.0), Some(2.5), None, Some(3.0), Some(1.0)]);
    let planner = with(&[Some(1.8), Some(2.9), Some(2.0), None, Some(1.0)]);
    let p = PairedTime::of(("ref", &reference), ("new", &planner)).unwrap();
    assert_eq!(p.pairs, 3);
    assert!((p.mean_difference.unwrap() - 0.2 / 3.0).abs() < 1e-12);
    assert_eq!((p.faster, p.slower), (1, 1));
    let [lo, hi] = p.ci95.unwrap();
    assert!(lo < p.mean_difference.unwrap() && p.mean_difference.unwrap() < hi);
    assert!(lo >= -0.2 - 1e-12 && hi <= 0.4 + 1e-12, "{lo} {hi}");
    assert_eq!(p.median_difference, Some(0.0));
    let table = PairedTime::table(&[p]);
    assert!(table.contains("| new | ref | 3 | +0.067 |"), "{table}");
    assert!(table.contains("| +0.000 | 1 / 1 |"), "{table}");
    // A constant difference: the interval is that difference.
    let slower = with(&[Some(2.1), Some(2.6), None, Some(3.1), Some(1.1)]);
    let p = PairedTime::of(("ref", &reference), ("slower", &slower)).unwrap();
    let [lo, hi] = p.ci95.unwrap();
    assert!(
        (lo - 0.1).abs() < 1e-9 && (hi - 0.1).abs() < 1e-9,
        "{lo} {hi}"
    );
    assert_eq!((p.pairs, p.faster, p.slower), (4, 0, 4));
    // No pairs: nothing to compare, said as such.
    let none = with(&[None; 5]);
    let p = PairedTime::of(("ref", &reference), ("none", &none)).unwrap();
    assert_eq!((p.pairs, p.mean_difference, p.ci95), (0, None, None));
    assert!(PairedTime::table(&[p]).contains("| none | ref | 0 | – | – | – | 0 / 0 |"));
    let err = PairedTime::of(("ref", &reference), ("short", &planner[..2])).unwrap_err();
    assert!(err.to_string().contains("short flew 2"), "{err}");
}

/// The shipped policy's file as the past-joints ablation (its config's `conditioning` set,
/// the same tensors: the token MLP reads 128-wide tokens either way).
fn shipped_policy_as_past_joints() -> humanflow::weights::Weights {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let bytes = humanflow::io::read_file(&root.join(SHIPPED_POLICY)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta = header.metadata().clone().unwrap();
    let mut cfg: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    cfg["policy"]["conditioning"] = "past_joints".into();
    meta.insert("config".into(), cfg.to_string());
    let tensors: Vec<(String, safetensors::tensor::TensorView)> = st.tensors();
    let out = safetensors::serialize(tensors, Some(meta)).unwrap();
    humanflow::weights::Weights::from_bytes("past-joints policy", &out).unwrap()
}

/// A past-joints policy (the paper's ablation) flies through the same planner, reading the
/// observed joints instead of E_B's latents: the same weights and draws plan otherwise than
/// on latents, and the row says which it is.
#[test]
fn a_past_joints_policy_reads_the_joints_instead_of_the_latents() {
    let mut a = shipped_policy_planner(1).unwrap();
    let gpu = humanflow::gpu::Gpu::new().unwrap();
    let motion = common::shipped(&gpu, SHIPPED_MOTION);
    let joints = humanflow::HumanFlow::load(&gpu, &shipped_policy_as_past_joints()).unwrap();
    let mean = motion.motion().unwrap().mean_frame();
    let mut b = PolicyPlanner::new(gpu, &motion, &joints, mean, 1).unwrap();
    assert!(b.name().contains("past joints"), "{}", b.name());
    assert!(!a.name().contains("past joints"));
    let human = walk_ahead();
    let visible = [[true; 22]; 30];
    let mut x = [0.0; humanflow_navigation::mav::NX];
    x[2] = 1.5;
    let input = PlanInput {
        x,
        goal: [4.0, 0.0, 1.5],
        observed: &human,
        visible: &visible,
        scene: None,
    };
    let model = MavModel::new(MavParams::default());
    let s = SimSettings::default();
    let (pa, pb) = (
        a.plan(&input, &model, &s).unwrap(),
        b.plan(&input, &model, &s).unwrap(),
    );
    assert_eq!(pb.controls.len(), s.horizon);
    assert!(pb.controls.iter().flatten().all(|v| v.is_finite()));
    let diff = pa
        .controls
        .iter()
        .flatten()
        .zip(pb.controls.iter().flatten())
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    assert!(
        diff > 1e-3,
        "the same plan from latents and from joints ({diff})"
    );
}

/// 30 frames of the bundled walk, its first pelvis moved to (2, 0.3): ahead of a MAV at the
/// origin flying to (4, 0).
fn walk_ahead() -> Vec<Joints> {
    let mut human: Vec<Joints> = clip().joints(None).unwrap()[..30].to_vec();
    let p0 = human[0][0];
    for f in human.iter_mut() {
        for j in f.iter_mut() {
            j[0] += 2.0 - p0[0];
            j[1] += 0.3 - p0[1];
        }
    }
    human
}

/// The policy alone replanning otherwise (issue 36, rung 5): `commit3` flies the rest of one
/// plan for two steps and plans afresh on the third; `every` plans afresh at every step; `warm`
/// starts each act() from the last plan (a plan that differs from the fresh-noise one on the
/// same draws and input), and the names parse and print back.
#[test]
fn the_policy_alone_commits_to_its_plan_or_warm_starts_from_it() {
    use humanflow_navigation::planners::Replan;
    for (text, r) in [
        ("every", Replan::Every),
        ("commit1", Replan::Every),
        ("commit7", Replan::Commit(7)),
        ("warm", Replan::WarmStart),
    ] {
        assert_eq!(Replan::parse(text).unwrap(), r, "{text}");
    }
    for bad in ["commit0", "commit21", "commit", "cold", "commit-2"] {
        let e = Replan::parse(bad).unwrap_err().to_string();
        assert!(e.contains(bad), "{bad}: {e}");
    }
    // Each on a device of its own, as the models are loaded onto the planner's device.
    let planner = |r| {
        let gpu = humanflow::gpu::Gpu::new().unwrap();
        let (motion, policy) = (
            common::shipped(&gpu, SHIPPED_MOTION),
            common::shipped(&gpu, SHIPPED_POLICY),
        );
        let mean = motion.motion().unwrap().mean_frame();
        PolicyPlanner::alone(gpu, &motion, &policy, mean, 1, r).unwrap()
    };
    let human = walk_ahead();
    let visible = [[true; 22]; 30];
    let mut x = [0.0; humanflow_navigation::mav::NX];
    x[2] = 1.5;
    let input = PlanInput {
        x,
        goal: [4.0, 0.0, 1.5],
        observed: &human,
        visible: &visible,
        scene: None,
    };
    let model = MavModel::new(MavParams::default());
    let s = SimSettings::default();
    let run = |p: &mut PolicyPlanner| -> Vec<Vec<[f64; 3]>> {
        (0..4)
            .map(|_| p.plan(&input, &model, &s).unwrap().controls)
            .collect()
    };
    let mut commit = planner(Replan::Commit(3));
    assert!(
        commit.name().contains("3 controls of each plan"),
        "{}",
        commit.name()
    );
    let c = run(&mut commit);
    assert_eq!(c[1], c[0][1..].to_vec(), "step 2 flies on the plan");
    assert_eq!(c[2], c[0][2..].to_vec(), "step 3 flies on the plan");
    assert_eq!(c[3].len(), s.horizon, "step 4 plans afresh");
    assert_ne!(
        c[3][..3],
        c[0][3..6],
        "a fresh plan, not the old one's rest"
    );
    let mut every = planner(Replan::Every);
    let e = run(&mut every);
    assert!(e.iter().all(|p| p.len() == s.horizon));
    assert_eq!(e[0], c[0], "the first plan is the same draw");
    assert_ne!(e[1][..5], e[0][1..6], "every step plans afresh");
    let mut warm = planner(Replan::WarmStart);
    assert!(warm.name().contains("warm-started"), "{}", warm.name());
    let w = run(&mut warm);
    assert!(w.iter().flatten().flatten().all(|v| v.is_finite()));
    assert!(w.iter().all(|p| p.len() == s.horizon));
    assert_ne!(
        w[1], e[1],
        "the second plan starts from the first, not from fresh noise"
    );
}

/// An episode's picture: the stated size, and drawn on (not blank).
#[test]
fn an_episode_picture_is_drawn() {
    use humanflow_navigation::picture::{episode_picture, SIZE};
    let (setup, ep) = one_room_episode(&mut DcPlanner::new(DcBaseline::Static), 15);
    let dt = MavModel::new(MavParams::default()).params.dt;
    let img = episode_picture(&setup, &ep, "DC MPC, static human", dt).unwrap();
    assert_eq!(img.dimensions(), SIZE);
    let drawn = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    let share = drawn as f64 / (SIZE.0 * SIZE.1) as f64;
    assert!(share > 0.02, "{:.3} of the pixels drawn", share);
}
