//! The closed-loop evaluation's episodes: drawn once by seed for every planner, the start and
//! goal on opposite sides of the human's path in free space, the scene's distance field built,
//! and the outcomes kept apart (collision, goal, time-out; planner failures counted, flown on).

use humanflow::motion::clip::SkeletalClip;
use humanflow_lab::synth::{RoomScan, SceneSettings};
use humanflow_navigation::episodes::{draw_episodes, fly, EpisodeSettings, Scenes, Summary};
use humanflow_navigation::mav::{MavModel, MavParams};
use humanflow_navigation::mpc::{body_distance, Joints};
use humanflow_navigation::planners::{DcBaseline, DcPlanner, HumanCheck, PolicyPlanner};
use humanflow_navigation::sim::{run_episode, Outcome, Plan, PlanInput, Planner, SimSettings};

use crate::common;

fn clip() -> SkeletalClip {
    SkeletalClip::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz"),
        &humanflow::motion::skeleton::JointMap::bandai(),
    )
    .unwrap()
}

fn room() -> RoomScan {
    let cloud = humanflow::scene::load_points(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/room_scan1.pcd"),
    )
    .unwrap();
    RoomScan::new("room_scan1", &cloud.points).unwrap()
}

fn standing(x: f64, y: f64) -> Joints {
    let mut j = [[0.0; 3]; 22];
    for (k, p) in j.iter_mut().enumerate() {
        *p = [x, y, 1.7 * k as f64 / 21.0];
    }
    j
}

#[test]
fn episodes_cross_the_path_in_free_space_and_repeat() {
    let clip = clip();
    let rooms = [room()];
    for p_room in [0.0, 1.0] {
        let s = EpisodeSettings {
            episodes: 4,
            seed: 7,
            noise: 0.0,
            scenes: Scenes::Around {
                rooms: &rooms,
                settings: SceneSettings {
                    p_room,
                    ..SceneSettings::default()
                },
            },
            sim: SimSettings {
                max_steps: 60,
                ..SimSettings::default()
            },
        };
        let a = draw_episodes(&[&clip], &s).unwrap();
        let b = draw_episodes(&[&clip], &s).unwrap();
        assert_eq!(a.len(), 4);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                (x.start, x.goal, x.human_start),
                (y.start, y.goal, y.human_start)
            );
            let scene = x.scene.as_ref().expect("a scene per episode");
            assert_eq!(
                scene.kind.starts_with("room"),
                p_room == 1.0,
                "{}",
                scene.kind
            );
            // The distance field holds the scene (obstacles within the episode's area).
            assert!(
                scene.esdf.distance_at(x.start) < 1e9,
                "{}: an empty ESDF",
                scene.kind
            );
            let free = scene.esdf.distance_at(x.start);
            assert!(free > s.sim.scene_margin, "start {free} m from the scene");
            assert!(scene.esdf.distance_at(x.goal) > s.sim.scene_margin);
            for i in 0..=20 {
                let f = i as f64 / 20.0;
                let p = [0, 1, 2].map(|a| x.start[a] + (x.goal[a] - x.start[a]) * f);
                assert!(
                    scene.esdf.distance_at(p) > s.sim.scene_margin,
                    "the scene walls the goal off"
                );
            }
            // Start and goal clear of the body at every frame the episode can meet.
            for k in 0..=s.sim.max_steps {
                assert!(body_distance(x.start, x.human_at(k)) > s.sim.margin);
            }
            // Opposite sides of the human's path (the pelvis's way over the first 6 s).
            let p0 = x.human_at(0)[0];
            let p1 = x.human_at(60)[0];
            let way = [p1[0] - p0[0], p1[1] - p0[1]];
            if (way[0] * way[0] + way[1] * way[1]).sqrt() > 0.5 {
                let side = |q: [f64; 3]| way[0] * (q[1] - p0[1]) - way[1] * (q[0] - p0[0]);
                assert!(
                    side(x.start) * side(x.goal) < 0.0,
                    "episode {}: start and goal on one side",
                    x.index
                );
            }
        }
    }
    // The human's start frame is drawn over the whole clip, not only where a full episode fits.
    let s = EpisodeSettings {
        episodes: 30,
        seed: 2,
        noise: 0.0,
        scenes: Scenes::None,
        sim: SimSettings::default(),
    };
    let late = draw_episodes(&[&clip], &s)
        .unwrap()
        .iter()
        .filter(|e| e.human_start + SimSettings::default().max_steps >= clip.frames())
        .count();
    assert!(late > 0, "no episode starts within 15 s of the clip's end");
}

#[test]
fn a_failing_planner_is_counted_and_the_mav_brakes() {
    /// Plans once, then fails at every step.
    struct OnceThenFail(usize);
    impl Planner for OnceThenFail {
        fn name(&self) -> String {
            "once".into()
        }
        fn plan(
            &mut self,
            _: &PlanInput,
            _: &MavModel,
            _: &SimSettings,
        ) -> humanflow_navigation::Result<Plan> {
            self.0 += 1;
            if self.0 == 1 {
                // Three steps of full forward pitch, then the plan runs out.
                Ok(Plan {
                    controls: vec![[0.0, 0.3, 0.0]; 3],
                    seconds: 0.0,
                    fallback: false,
                    unverified: false,
                })
            } else if self.0 == 2 {
                Ok(Plan {
                    controls: vec![[f64::NAN, 0.0, 0.0]],
                    seconds: 0.0,
                    fallback: false,
                    unverified: false,
                })
            } else {
                Err(humanflow_navigation::Error::Input {
                    call: "test".into(),
                    problem: "no plan".into(),
                })
            }
        }
    }
    let model = MavModel::new(MavParams::default());
    let human = vec![standing(0.0, 5.0); 10];
    let s = SimSettings {
        max_steps: 40,
        ..SimSettings::default()
    };
    let ep = run_episode(
        &mut OnceThenFail(0),
        &model,
        &human,
        None,
        None,
        [-2.0, 0.0, 1.0],
        [2.0, 0.0, 1.0],
        &s,
    )
    .unwrap();
    assert_eq!(ep.outcome, Outcome::TimedOut);
    assert_eq!(ep.planner_failures.len(), 39);
    assert!(ep.planner_failures[0].reason.contains("non-finite"));
    // The previous plan's next controls first (two left), then the brake.
    let prev: Vec<bool> = ep
        .planner_failures
        .iter()
        .map(|f| f.previous_plan)
        .collect();
    assert_eq!(&prev[..3], &[true, true, false]);
    assert!(prev[3..].iter().all(|p| !p));
    // Braked towards hover: it moved forward, then stopped moving.
    let n = ep.path.len();
    let last = ep.path[n - 1];
    let before = ep.path[n - 2];
    assert!(last[0] > -2.0 + 0.05, "it flew forward first");
    assert!((last[0] - before[0]).abs() < 0.02, "and then hovers");
    assert_eq!(ep.planning_seconds.len(), 40);
}

/// One episode from (−1, 0, 1.2) to (9, 0, 1.2): the straight line the collision tests cross.
fn along_x(
    planner: &mut dyn Planner,
    model: &MavModel,
    human: &[Joints],
    scene: Option<&humanflow_navigation::sim::EpisodeScene>,
    s: &SimSettings,
) -> humanflow_navigation::sim::Episode {
    run_episode(
        planner,
        model,
        human,
        None,
        scene,
        [-1.0, 0.0, 1.2],
        [9.0, 0.0, 1.2],
        s,
    )
    .unwrap()
}

#[test]
fn collisions_with_the_body_and_the_scene_are_told_apart() {
    let model = MavModel::new(MavParams::default());
    /// Flies straight at +x, ignoring everything.
    struct Straight;
    impl Planner for Straight {
        fn name(&self) -> String {
            "straight".into()
        }
        fn plan(
            &mut self,
            _: &PlanInput,
            _: &MavModel,
            _: &SimSettings,
        ) -> humanflow_navigation::Result<Plan> {
            Ok(Plan {
                controls: vec![[0.0, 0.2, 0.0]],
                seconds: 0.0,
                fallback: false,
                unverified: false,
            })
        }
    }
    let s = SimSettings {
        max_steps: 60,
        ..SimSettings::default()
    };
    // A human whose forearm (elbow → wrist) crosses the MAV's line at z = 1.2 m between two
    // joints that are both farther than the margin: only the bone catches it.
    let mut h = standing(10.0, 10.0);
    h[19] = [1.5, -0.9, 1.2];
    h[21] = [1.5, 0.9, 1.2];
    let ep = along_x(&mut Straight, &model, &[h], None, &s);
    assert_eq!(ep.outcome, Outcome::HumanCollision, "{:?}", ep.collision);
    // A wall across the line.
    let mut pts = Vec::new();
    for i in 0..40 {
        for j in 0..30 {
            pts.push([2.0, -2.0 + 0.1 * i as f64, 0.1 * j as f64]);
        }
    }
    let far = [standing(20.0, 20.0)];
    let esdf = humanflow_navigation::episodes::esdf_around(&pts, &[standing(0.0, 0.0)], 4.0);
    let scene = humanflow_navigation::sim::EpisodeScene {
        kind: "wall".into(),
        points: pts,
        sensor: [0.0, 0.0, 1.5],
        esdf,
    };
    let ep = along_x(&mut Straight, &model, &far, Some(&scene), &s);
    assert_eq!(ep.outcome, Outcome::SceneCollision, "{:?}", ep.collision);
    assert!(ep.min_scene_distance < s.scene_margin);
    // The DC baseline keeps the wall's margin and flies around or stops before it.
    let mut dc = DcPlanner::new(DcBaseline::Static);
    let ep = along_x(&mut dc, &model, &far, Some(&scene), &s);
    assert_ne!(ep.outcome, Outcome::SceneCollision, "{:?}", ep.collision);
    assert!(ep.min_scene_distance >= s.scene_margin);
    let sum = Summary::of("dc", std::slice::from_ref(&ep));
    assert_eq!(sum.scene_collisions, 0);
    assert_eq!(sum.episodes, 1);
    assert!(Summary::table(&[sum]).contains("| dc | 1 |"));
}

/// The reference row: the same episode with the person lifted out of reach keeps the scene,
/// start and goal, and flies straight where DC-static has to go round the person, sooner.
#[test]
fn without_the_human_the_same_episode_is_flown_unobstructed() {
    use humanflow_navigation::episodes::{EpisodeSetup, OUT_OF_REACH};
    let model = MavModel::new(MavParams::default());
    let s = SimSettings {
        max_steps: 80,
        body_buffer: 0.2,
        ..SimSettings::default()
    };
    // A person standing on the line from start to goal, observed with a shift.
    let human = vec![standing(4.0, 0.1); 30];
    let observed: Vec<Joints> = human
        .iter()
        .map(|f| f.map(|p| [p[0] + 0.05, p[1], p[2]]))
        .collect();
    let setup = EpisodeSetup {
        index: 3,
        clip: "standing".into(),
        human_start: 5,
        human: human.clone(),
        observed: Some(observed.clone()),
        scene: None,
        start: [-1.0, 0.0, 1.2],
        goal: [9.0, 0.0, 1.2],
        draws: 1,
    };
    let free = setup.without_human();
    assert_eq!(
        (free.index, free.human_start, free.start, free.goal),
        (3, 5, setup.start, setup.goal)
    );
    assert_eq!(free.human.len(), human.len());
    for (lifted, truth) in [
        (&free.human, &human),
        (free.observed.as_ref().unwrap(), &observed),
    ] {
        for (a, b) in lifted.iter().zip(truth.iter()) {
            for (p, q) in a.iter().zip(b) {
                assert_eq!((p[0], p[1]), (q[0], q[1]));
                assert!((p[2] - OUT_OF_REACH - q[2]).abs() < 1e-9, "{p:?} {q:?}");
            }
        }
    }
    let fly_one = |setup: &EpisodeSetup| {
        fly(
            &mut DcPlanner::new(DcBaseline::Static),
            &model,
            std::slice::from_ref(setup),
            &s,
            |_, _| {},
        )
        .unwrap()
        .remove(0)
    };
    let among = fly_one(&setup);
    let alone = fly_one(&free);
    assert_eq!(among.outcome, Outcome::GoalReached, "{:?}", among.collision);
    assert_eq!(alone.outcome, Outcome::GoalReached, "{:?}", alone.collision);
    // Among people it goes round (leaves the line by more than the safety distance); alone it
    // keeps to the line and arrives sooner.
    let off_line = |ep: &humanflow_navigation::sim::Episode| {
        ep.path
            .iter()
            .map(|p| p[1].hypot(p[2] - 1.2))
            .fold(0.0, f64::max)
    };
    assert!(off_line(&among) > s.margin, "{}", off_line(&among));
    assert!(off_line(&alone) < 0.05, "{}", off_line(&alone));
    let (t_among, t_alone) = (among.time_to_goal.unwrap(), alone.time_to_goal.unwrap());
    assert!(
        t_alone < t_among,
        "{t_alone} s alone, {t_among} s among people"
    );
    assert!(alone.min_distance > OUT_OF_REACH - 10.0);
}

/// `--in-the-way`: the kept episodes are the plain draws of the same index in which the flight
/// that ignores the person passes within the planners' clearance of them; the skipped ones are
/// not; a count that cannot be found is an error naming it.
#[test]
fn episodes_in_the_way_are_those_the_unobstructed_flight_meets() {
    use humanflow_navigation::episodes::{
        draw_episodes_in_the_way, unobstructed_approach, IN_THE_WAY_DRAWS,
    };
    let clip = clip();
    let rooms = [room()];
    let model = MavModel::new(MavParams::default());
    let s = EpisodeSettings {
        episodes: 3,
        seed: 5,
        noise: 0.0,
        scenes: Scenes::Around {
            rooms: &rooms,
            settings: SceneSettings::default(),
        },
        sim: SimSettings {
            max_steps: 60,
            body_buffer: 0.2,
            ..SimSettings::default()
        },
    };
    let clearance = s.sim.margin + s.sim.body_buffer;
    let mut calls = 0;
    let found = draw_episodes_in_the_way(&[&clip], &s, &model, |drawn, kept| {
        calls += 1;
        assert_eq!(drawn, calls);
        assert!(kept <= drawn);
    })
    .unwrap();
    assert_eq!(found.setups.len(), 3);
    assert_eq!(calls, found.drawn);
    let plain = draw_episodes(
        &[&clip],
        &EpisodeSettings {
            episodes: found.drawn,
            ..s
        },
    )
    .unwrap();
    let kept: Vec<usize> = found.setups.iter().map(|e| e.index).collect();
    assert_eq!(*kept.last().unwrap(), found.drawn - 1, "{kept:?}");
    let mut skipped = 0;
    for p in &plain {
        let approach = unobstructed_approach(p, &model, &s.sim).unwrap();
        match found.setups.iter().find(|e| e.index == p.index) {
            Some(e) => {
                assert_eq!(
                    (e.start, e.goal, e.human_start, &e.clip),
                    (p.start, p.goal, p.human_start, &p.clip)
                );
                assert!(approach < clearance, "episode {}: {approach}", p.index);
            }
            None => {
                assert!(approach >= clearance, "episode {}: {approach}", p.index);
                skipped += 1;
            }
        }
    }
    assert_eq!(skipped + 3, found.drawn);
    eprintln!("{} drawn for 3 in the way", found.drawn);
    // A person who is never in the way: every draw rejected, and the error says how many.
    let far = SimSettings {
        margin: 0.01,
        body_buffer: 0.0,
        ..s.sim
    };
    let none = EpisodeSettings {
        episodes: 1,
        sim: far,
        scenes: Scenes::None,
        ..s
    };
    match draw_episodes_in_the_way(&[&clip], &none, &model, |_, _| {}) {
        Err(e) => assert!(
            e.to_string().contains(&format!(
                "{IN_THE_WAY_DRAWS} episodes drawn, 0 with the person in the way"
            )),
            "{e}"
        ),
        Ok(f) => {
            // Only if the unobstructed flight really passed within 1 cm of the body.
            let d = unobstructed_approach(&f.setups[0], &model, &far).unwrap();
            assert!(d < 0.01, "{d}");
        }
    }
}

#[test]
fn every_planner_flies_the_same_episodes() {
    let clip = clip();
    let s = EpisodeSettings {
        episodes: 2,
        seed: 3,
        noise: 3.0,
        scenes: Scenes::None,
        sim: SimSettings {
            max_steps: 30,
            ..SimSettings::default()
        },
    };
    let setups = draw_episodes(&[&clip], &s).unwrap();
    let model = MavModel::new(MavParams::default());
    let mut seen = 0;
    let a = fly(
        &mut DcPlanner::new(DcBaseline::Static),
        &model,
        &setups,
        &s.sim,
        |_, _| seen += 1,
    )
    .unwrap();
    let b = fly(
        &mut DcPlanner::new(DcBaseline::Static),
        &model,
        &setups,
        &s.sim,
        |_, _| {},
    )
    .unwrap();
    assert_eq!(seen, 2);
    for ((x, y), setup) in a.iter().zip(&b).zip(&setups) {
        assert_eq!(x.path, y.path, "same episodes, same flight");
        assert_eq!(x.start, setup.start);
        assert_eq!(x.human_start, setup.human_start);
        assert!(
            setup.observed.is_some(),
            "noise 3: the planner sees a noisy human"
        );
    }
    let sum = Summary::of("dc-static", &a);
    assert_eq!(
        (sum.goal_percent / 50.0).round() as usize,
        a.iter()
            .filter(|e| e.outcome == Outcome::GoalReached)
            .count()
    );
}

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
    // 30 frames of the bundled walk, its first pelvis moved to (2, 0.3).
    let mut human: Vec<Joints> = clip().joints(None).unwrap()[..30].to_vec();
    let p0 = human[0][0];
    for f in human.iter_mut() {
        for j in f.iter_mut() {
            j[0] += 2.0 - p0[0];
            j[1] += 0.3 - p0[1];
        }
    }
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
