//! The scenario MPC on known geometry: it goes around a standing human, certifies u0 safe for
//! every scenario, stops before a wall, and reports an infeasible start as a solver failure.

use humanflow::scene::grid::{occupancy_from_points, GridSpec};
use humanflow_navigation::esdf::Esdf;
use humanflow_navigation::mav::{MavModel, MavParams, NX};
use humanflow_navigation::mpc::{solve, Joints, MpcError, MpcSettings, ScenarioProblem};

fn standing(x: f64, y: f64) -> Joints {
    let mut j = [[0.0; 3]; 22];
    for (k, p) in j.iter_mut().enumerate() {
        *p = [x, y, 1.7 * k as f64 / 21.0];
    }
    j
}

fn state(p: [f64; 3]) -> [f64; NX] {
    let mut x = [0.0; NX];
    x[..3].copy_from_slice(&p);
    x
}

/// Three futures over `t` steps: the human at the origin stays, or walks `side` metres to
/// either side.
fn stay_or_step_aside(side: f64, t: usize) -> Vec<Vec<Joints>> {
    [0.0, side, -side]
        .iter()
        .map(|&dy| {
            (1..=t)
                .map(|k| standing(0.0, dy * k as f64 / t as f64))
                .collect()
        })
        .collect()
}

/// From (−1.5, 0.05, 1) at rest to (1.5, 0, 1) past those futures, no scene.
fn across<'a>(model: &'a MavModel, humans: &'a [Vec<Joints>], t: usize) -> ScenarioProblem<'a> {
    ScenarioProblem {
        model,
        x0: state([-1.5, 0.05, 1.0]),
        goal: [1.5, 0.0, 1.0],
        horizon: t,
        humans,
        esdf: None,
        margin: 0.5,
        scene_margin: 0.3,
        growth: &[],
        warm_start: &[],
    }
}

#[test]
fn goes_around_a_standing_human_in_every_scenario() {
    let model = MavModel::new(MavParams::default());
    let t = 20;
    // Three futures: the human stays, or steps 0.3 m to either side.
    let humans = stay_or_step_aside(0.3, t);
    let problem = across(&model, &humans, t);
    let sol = solve(&problem, &MpcSettings::default()).unwrap();
    eprintln!(
        "iterations {}, {:.1} ms, min distance {:.3} m, converged {}",
        sol.iterations,
        sol.solve_time * 1e3,
        sol.min_body_distance,
        sol.converged
    );
    assert!(sol.certified && sol.converged, "{sol:?}");
    assert!(sol.min_body_distance >= 0.5 - 1e-6);
    for c in &sol.controls {
        assert_eq!(&c[..3], &sol.u0, "u0 is shared by every scenario");
    }
    // It makes progress towards the goal, and does not fly through the human.
    for pos in &sol.positions {
        let last = pos[t - 1];
        assert!(last[0] > -1.0, "moved towards the goal: {last:?}");
    }
    let alone = ScenarioProblem {
        humans: &[vec![standing(10.0, 10.0); t]],
        ..problem
    };
    let free = solve(&alone, &MpcSettings::default()).unwrap();
    let gap = |s: &humanflow_navigation::mpc::MpcSolution| {
        s.positions[0]
            .iter()
            .map(|p| p[1].abs())
            .fold(0.0, f64::max)
    };
    assert!(
        gap(&sol) > gap(&free) + 0.2,
        "the human pushes the path sideways"
    );
}

#[test]
fn stops_before_a_wall() {
    let model = MavModel::new(MavParams::default());
    let spec = GridSpec {
        origin: [-3.0, -3.0, -0.5],
        voxel: 0.1,
        dims: [60, 60, 30],
    };
    let wall: Vec<[f32; 3]> = (0..60)
        .flat_map(|j| {
            (0..30).map(move |k| {
                [
                    1.05f32,
                    -3.0 + 0.1 * j as f32 + 0.05,
                    -0.5 + 0.1 * k as f32 + 0.05,
                ]
            })
        })
        .collect();
    let (occ, _) = occupancy_from_points(&spec, &wall);
    let esdf = Esdf::new(spec, &occ);
    let t = 20;
    let humans = vec![vec![standing(-2.5, 2.5); t]];
    let problem = ScenarioProblem {
        model: &model,
        x0: state([-1.0, 0.0, 1.0]),
        goal: [2.5, 0.0, 1.0],
        horizon: t,
        humans: &humans,
        esdf: Some(&esdf),
        margin: 0.5,
        scene_margin: 0.5,
        growth: &[],
        warm_start: &[],
    };
    let sol = solve(&problem, &MpcSettings::default()).unwrap();
    assert!(sol.certified, "{sol:?}");
    assert!(
        sol.positions[0].iter().all(|p| p[0] < 1.05 - 0.5 + 0.05),
        "crossed the margin of the wall"
    );
    assert!(sol.positions[0][t - 1][0] > 0.0, "but went up to it");
}

#[test]
fn an_infeasible_start_is_reported() {
    let model = MavModel::new(MavParams::default());
    let t = 10;
    let humans = vec![vec![standing(0.0, 0.0); t]];
    let problem = ScenarioProblem {
        model: &model,
        x0: state([0.1, 0.0, 1.0]),
        goal: [2.0, 0.0, 1.0],
        horizon: t,
        humans: &humans,
        esdf: None,
        margin: 0.5,
        scene_margin: 0.3,
        growth: &[],
        warm_start: &[],
    };
    match solve(&problem, &MpcSettings::default()) {
        Err(MpcError::Solver { iteration, status }) => {
            assert_eq!(iteration, 1);
            assert!(status.contains("Infeasible"), "{status}");
        }
        other => panic!("expected an infeasible QP, got {other:?}"),
    }
}

#[test]
fn closed_loop_among_a_walking_human() {
    use humanflow_navigation::planners::{DcBaseline, DcPlanner};
    use humanflow_navigation::sim::{percentile, run_episode, SimSettings};
    let model = MavModel::new(MavParams::default());
    // The human walks along +y at 1 m/s through the MAV's straight route from −x to +x.
    let human: Vec<Joints> = (0..80)
        .map(|k| standing(0.0, -2.0 + 0.1 * k as f64))
        .collect();
    // No body buffer here: this is the MPC's own margin in closed loop. (With the 0.2 m buffer of
    // SimSettings::default, the static baseline's QP has no solution for two steps as the walker
    // closes in, and it flies on its previous plan; the buffer has its own test below.)
    let settings = SimSettings {
        max_steps: 60,
        body_buffer: 0.0,
        ..SimSettings::default()
    };
    for kind in [
        DcBaseline::Static,
        DcBaseline::ConstantVelocity,
        DcBaseline::Reachable,
    ] {
        let mut planner = DcPlanner::new(kind);
        let ep = run_episode(
            &mut planner,
            &model,
            &human,
            None,
            None,
            [-2.5, 0.0, 1.2],
            [2.5, 0.0, 1.2],
            &settings,
        )
        .unwrap();
        eprintln!(
            "{kind:?}: {:?}, min distance {:.3}, time to goal {:?}, {:.1} ms/step",
            ep.outcome,
            ep.min_distance,
            ep.time_to_goal,
            ep.mean_planning_seconds() * 1e3
        );
        // Re-planning at 10 Hz keeps even the static-human baseline clear of a walker this slow.
        assert!(
            ep.outcome == humanflow_navigation::sim::Outcome::GoalReached
                && ep.planner_failures.is_empty(),
            "{kind:?}: {:?} {:?}",
            ep.outcome,
            ep.planner_failures
        );
        assert!(ep.min_distance >= settings.margin);
        assert!(
            ep.time_to_goal.is_some_and(|t| t < 4.0),
            "{kind:?} reaches the goal"
        );
    }
    assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0, 5.0], 25.0), Some(2.0));
    assert_eq!(percentile(&[1.0, 2.0], 50.0), Some(1.5));
    assert_eq!(percentile(&[], 50.0), None);
}

#[test]
fn the_body_hides_joints_behind_it() {
    use humanflow_navigation::sim::visible_joints;
    // A person standing at the origin, facing +x: hips at ±0.1 m in y; a wrist behind the back.
    let mut h = standing(0.0, 0.0);
    h[1] = [0.0, 0.1, 0.9];
    h[2] = [0.0, -0.1, 0.9];
    h[20] = [-0.25, 0.0, 1.0]; // left wrist behind the spine (whose bones run along z at x = y = 0)
    let front = visible_joints([2.0, 0.0, 1.0], &h);
    assert!(
        !front[20],
        "the wrist behind the spine is hidden from the front"
    );
    let back = visible_joints([-2.0, 0.0, 1.0], &h);
    assert!(back[20], "and seen from behind");
    assert!(front[15], "the head is seen");
}

#[test]
fn non_finite_inputs_are_refused() {
    let model = MavModel::new(MavParams::default());
    let t = 5;
    let mut human = vec![standing(0.0, 0.0); t];
    let humans = vec![human.clone()];
    let base = ScenarioProblem {
        model: &model,
        x0: state([-1.5, 0.05, 1.0]),
        goal: [1.5, 0.0, 1.0],
        horizon: t,
        humans: &humans,
        esdf: None,
        margin: 0.5,
        scene_margin: 0.3,
        growth: &[],
        warm_start: &[],
    };
    assert!(solve(&base, &MpcSettings::default()).is_ok());
    let nan_goal = ScenarioProblem {
        goal: [f64::NAN, 0.0, 1.0],
        ..base
    };
    assert!(matches!(
        solve(&nan_goal, &MpcSettings::default()),
        Err(MpcError::Input(m)) if m.contains("must be finite")
    ));
    human[3][7][1] = f64::INFINITY;
    let bad = vec![human];
    let nan_human = ScenarioProblem {
        humans: &bad,
        ..base
    };
    assert!(matches!(
        solve(&nan_human, &MpcSettings::default()),
        Err(MpcError::Input(m)) if m.contains("scenario 0, frame 3")
    ));
}

/// `SimSettings::body_buffer`: the DC planner keeps the collision distance plus the buffer
/// from the (static) human along its whole plan, where without it the plan may go to d.
#[test]
fn the_body_buffer_widens_what_the_dc_planner_keeps() {
    use humanflow_navigation::planners::{DcBaseline, DcPlanner};
    use humanflow_navigation::sim::{body_distance, PlanInput, Planner, SimSettings};
    let model = MavModel::new(MavParams::default());
    let human = standing(2.0, 0.05);
    let observed = vec![human; 3];
    let visible = vec![[true; 22]; 3];
    let closest = |buffer: f64| {
        let s = SimSettings {
            body_buffer: buffer,
            ..SimSettings::default()
        };
        let input = PlanInput {
            x: state([0.0, 0.0, 1.2]),
            goal: [4.0, 0.0, 1.2],
            observed: &observed,
            visible: &visible,
            scene: None,
        };
        let plan = DcPlanner::new(DcBaseline::Static)
            .plan(&input, &model, &s)
            .unwrap();
        let mut x = input.x.to_vec();
        let mut d = f64::INFINITY;
        for u in &plan.controls {
            x = model.step(&x, u);
            d = d.min(body_distance([x[0], x[1], x[2]], &human));
        }
        (d, s.margin)
    };
    let (plain, margin) = closest(0.0);
    let (wide, _) = closest(0.15);
    assert!(plain >= margin - 1e-3, "without a buffer: {plain} m");
    assert!(
        wide >= margin + 0.15 - 1e-3,
        "with a 0.15 m buffer: {wide} m"
    );
    assert!(
        plain < margin + 0.1,
        "the goal lies behind the human, so the plain plan goes close: {plain} m"
    );
}

#[test]
fn a_start_beyond_the_speed_bound_comes_back_within_the_braking_envelope() {
    use humanflow_navigation::mpc::braking_envelope;
    let model = MavModel::new(MavParams::default());
    let p = model.params;
    let envelope = [
        p.max_speed,
        p.max_speed,
        p.max_speed,
        p.max_tilt,
        p.max_tilt,
    ];
    // At rest the braking envelope is the envelope itself.
    assert!(braking_envelope(&model, &state([0.0, 0.0, 1.0]), 20)
        .iter()
        .all(|b| *b == envelope));
    // 5 m/s along x, above the 3 m/s bound: the bound on vx starts above 3, never grows, and
    // is the envelope's again within the horizon; the other axes keep theirs.
    let mut x = state([-4.0, 0.0, 1.2]);
    x[3] = 5.0;
    let b = braking_envelope(&model, &x, 20);
    assert!(b[0][0] > p.max_speed + 0.5 && b[0][0] < 5.1, "{:?}", b[0]);
    assert!(b.windows(2).all(|w| w[1][0] <= w[0][0] + 1e-12));
    assert_eq!(b[19][0], p.max_speed);
    assert!(b.iter().all(|r| r[1..] == envelope[1..]));
    let humans = vec![vec![standing(10.0, 10.0); 20]];
    let problem = ScenarioProblem {
        model: &model,
        x0: x,
        goal: [3.0, 0.0, 1.2],
        horizon: 20,
        humans: &humans,
        esdf: None,
        margin: 0.5,
        scene_margin: 0.3,
        growth: &[],
        warm_start: &[],
    };
    // The bounds from step 1 on leave no solution; with `recover` the plan brakes back into
    // them, every step within its bound.
    assert!(solve(&problem, &MpcSettings::default()).is_err());
    let recover = MpcSettings {
        recover: true,
        ..MpcSettings::default()
    };
    let sol = solve(&problem, &recover).unwrap();
    let mut s = x.to_vec();
    for (k, u) in sol.controls[0].chunks_exact(3).enumerate() {
        s = model.step(&s, u);
        for (j, r) in (3..8).enumerate() {
            assert!(s[r].abs() <= b[k][j] + 1e-5, "step {k}: x[{r}] = {}", s[r]);
        }
    }
    assert!(s[3].abs() <= p.max_speed + 1e-5);
}

/// Full avoidance (the paper's ablation): one control sequence for every scenario, whose one
/// trajectory keeps the distance from all the futures; the scenario MPC's sequences differ
/// after u₀ where its futures differ, and its mean cost is no higher.
#[test]
fn full_avoidance_flies_one_sequence_clear_of_every_future() {
    let model = MavModel::new(MavParams::default());
    let t = 20;
    // Three futures: the human stays, or walks 1 m to either side.
    let humans = stay_or_step_aside(1.0, t);
    let problem = across(&model, &humans, t);
    let full = MpcSettings {
        full_avoidance: true,
        ..MpcSettings::default()
    };
    let one = solve(&problem, &full).unwrap();
    assert!(one.certified, "{one:?}");
    for c in &one.controls {
        assert_eq!(c, &one.controls[0], "one sequence for every scenario");
    }
    // Its one trajectory keeps d from every future's body at every step.
    for h in &humans {
        for (k, p) in one.positions[0].iter().enumerate() {
            let d = humanflow_navigation::mpc::body_distance(*p, &h[k]);
            assert!(d >= 0.5 - 1e-6, "step {k}: {d} m");
        }
    }
    let scen = solve(&problem, &MpcSettings::default()).unwrap();
    assert!(scen.certified);
    let differ = scen.controls.iter().any(|c| {
        c.iter()
            .zip(&scen.controls[0])
            .any(|(a, b)| (a - b).abs() > 1e-3)
    });
    assert!(differ, "the scenario MPC plans each future apart");
    let cost = |s: &humanflow_navigation::mpc::MpcSolution| {
        s.positions
            .iter()
            .flatten()
            .map(|p| {
                (0..3)
                    .map(|a| (p[a] - problem.goal[a]).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / s.positions.len() as f64
    };
    assert!(
        cost(&scen) <= cost(&one) + 1e-6,
        "sharing only u0 costs no more: {} vs {}",
        cost(&scen),
        cost(&one)
    );
}

/// Round limits (issue 36): the same problem turned about the vertical gives the same plan,
/// turned, within the solver's tolerance, where the per-axis box gives another (its corners
/// lie along the world's diagonals); every planned step keeps |(θ, φ)| ≤ 25° and the flown
/// horizontal speed ≤ 3 m/s. A start at the box's corner (3 m/s on both axes, both tilts at the
/// limit) brakes into the disc within the bounds of [`disc_envelope`].
#[test]
fn round_limits_plan_the_same_in_every_yaw_and_brake_a_corner_start_into_the_disc() {
    use humanflow_navigation::mpc::disc_envelope;
    let model = MavModel::new(MavParams::default());
    let p = model.params;
    let t = 20;
    let turn = |a: f64, v: [f64; 2]| {
        [
            a.cos() * v[0] - a.sin() * v[1],
            a.sin() * v[0] + a.cos() * v[1],
        ]
    };
    // u₀'s horizontal acceleration (θ, −φ), of the problem turned by `a` and turned back.
    let u0_in = |a: f64, settings: &MpcSettings| {
        let humans = vec![(1..=t)
            .map(|_| {
                let c = turn(a, [0.0, 0.0]);
                standing(c[0], c[1])
            })
            .collect::<Vec<_>>()];
        let s = turn(a, [-2.5, 0.15]);
        let g = turn(a, [2.5, 0.0]);
        let problem = ScenarioProblem {
            x0: state([s[0], s[1], 1.0]),
            goal: [g[0], g[1], 1.0],
            ..across(&model, &humans, t)
        };
        let sol = solve(&problem, settings).unwrap();
        assert!(sol.certified, "turned by {a}: {sol:?}");
        if settings.round_limits {
            let mut x = problem.x0.to_vec();
            for u in sol.controls[0].chunks_exact(3) {
                assert!(u[1].hypot(u[2]) <= p.max_tilt + 1e-6, "{u:?}");
                x = model.step(&x, u);
                assert!(x[3].hypot(x[4]) <= p.max_speed + 1e-6, "{x:?}");
                assert!(x[6].hypot(x[7]) <= p.max_tilt + 1e-6, "{x:?}");
            }
        }
        let back = turn(-a, [sol.u0[1], -sol.u0[2]]);
        [sol.u0[0], back[0], back[1]]
    };
    let spread = |settings: &MpcSettings| {
        let base = u0_in(0.0, settings);
        [0.4f64, 0.8, 2.0, 3.5]
            .iter()
            .map(|&a| {
                let u = u0_in(a, settings);
                (0..3).map(|c| (u[c] - base[c]).abs()).fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    };
    let round = spread(&MpcSettings::default());
    let boxed = spread(&MpcSettings {
        round_limits: false,
        ..MpcSettings::default()
    });
    eprintln!("u0 spread over yaw: round {round:.2e}, box {boxed:.2e}");
    assert!(round < 2e-3, "round limits: {round}");
    assert!(boxed > 20.0 * round.max(1e-4), "the box: {boxed}");

    // A corner start: beyond the disc, within the box (both tilts at the limit, braking).
    let mut x0 = state([-4.0, -4.0, 1.2]);
    [x0[3], x0[4], x0[6], x0[7]] = [p.max_speed, p.max_speed, -p.max_tilt, p.max_tilt];
    let bounds = disc_envelope(&model, &x0, t);
    assert!(bounds[0][0] > p.max_speed, "{:?}", bounds[0]);
    assert!(bounds.windows(2).all(|w| w[1][0] <= w[0][0] + 1e-12));
    assert_eq!(bounds[t - 1], [p.max_speed, p.max_tilt]);
    // At rest the bounds are the limits.
    assert!(disc_envelope(&model, &state([0.0, 0.0, 1.0]), t)
        .iter()
        .all(|b| *b == [p.max_speed, p.max_tilt]));
    let humans = vec![vec![standing(10.0, -10.0); t]];
    let problem = ScenarioProblem {
        x0,
        goal: [4.0, 4.0, 1.2],
        ..across(&model, &humans, t)
    };
    let sol = solve(&problem, &MpcSettings::default()).unwrap();
    let mut x = x0.to_vec();
    for (k, u) in sol.controls[0].chunks_exact(3).enumerate() {
        assert!(u[1].hypot(u[2]) <= p.max_tilt + 1e-6, "step {k}: {u:?}");
        x = model.step(&x, u);
        assert!(x[3].hypot(x[4]) <= bounds[k][0] + 1e-5, "step {k}: {x:?}");
        assert!(x[6].hypot(x[7]) <= bounds[k][1] + 1e-5, "step {k}: {x:?}");
        assert!(
            x[3].abs().max(x[4].abs()) <= p.max_speed + 1e-5,
            "the box: {x:?}"
        );
    }
}
