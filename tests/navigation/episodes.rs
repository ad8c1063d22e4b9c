//! The closed-loop evaluation's episodes: drawn once by seed for every planner, the start and
//! goal on opposite sides of the human's path in free space, the scene's distance field built,
//! and the outcomes kept apart (collision, goal, time-out; planner failures counted, flown on).

use humanflow::motion::clip::SkeletalClip;
use humanflow_lab::synth::{RoomScan, SceneSettings};
use humanflow_navigation::episodes::{draw_episodes, fly, EpisodeSettings, Scenes, Summary};
use humanflow_navigation::mav::{MavModel, MavParams};
use humanflow_navigation::mpc::{body_distance, Joints};
use humanflow_navigation::planners::{DcBaseline, DcPlanner};
use humanflow_navigation::sim::{run_episode, Outcome, Plan, PlanInput, Planner, SimSettings};

pub(crate) fn clip() -> SkeletalClip {
    SkeletalClip::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz"),
        &humanflow::motion::skeleton::JointMap::bandai(),
    )
    .unwrap()
}

pub(crate) fn room() -> RoomScan {
    let cloud = humanflow::scene::load_points(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/room_scan1.pcd"),
    )
    .unwrap();
    RoomScan::new("room_scan1", &cloud.points).unwrap()
}

pub(crate) fn standing(x: f64, y: f64) -> Joints {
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
pub(crate) fn along_x(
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
