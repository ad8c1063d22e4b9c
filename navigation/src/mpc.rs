//! Scenario MPC (SPEC §5, the paper's §V): S human futures, one control sequence per scenario
//! over the horizon with the first control shared, the mean over scenarios of the goal cost,
//! body-distance (joints and bones) and ESDF constraints, input and state bounds — solved as a
//! sequence of convex QPs with Clarabel, the distance constraints linearised around the previous
//! iterate. With [`MpcSettings::recover`], a start that no control keeps inside the speed and
//! tilt bounds (a policy flew there) gets the bounds of the hardest braking instead
//! ([`braking_envelope`]), so the expert can say how to come back.
//!
//! The body-distance linearisation n̂ᵀ(p − c) ≥ d, per bone (c the bone's point nearest the
//! previous iterate, n̂ the unit direction from c to it), is a half-space inside the non-convex
//! feasible set dist(p, bone) ≥ d (the bone is convex), so every QP solution already keeps
//! every scenario's MAV at least d from every bone, and so from every joint. The ESDF constraint
//! is linearised as ESDF(p̄) + ∇ᵀ(p − p̄) ≥ d and checked exactly on the result.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::mav::{MavModel, MavParams, NU, NX};
use crate::esdf::Esdf;
use humanflow::motion::skeleton::SMPL_PARENTS;

/// Slack above the braking rollout's speed or tilt where it leaves the envelope, so that the
/// bound it gives is reachable.
const ENVELOPE_SLACK: f64 = 0.05;

/// The envelope's bounds on |velocity| (x, y, z) and |pitch|, |roll| (state indices 3..8).
pub fn state_envelope(p: &MavParams) -> [f64; 5] {
    [
        p.max_speed,
        p.max_speed,
        p.max_speed,
        p.max_tilt,
        p.max_tilt,
    ]
}

/// The bounds on |velocity| (x, y, z) and |pitch|, |roll| at steps 1..=t from `x0`: the
/// envelope's (speed and tilt limits), except where braking as hard as the command limits
/// allow (full tilt and thrust against each axis's motion, from `x0`) still leaves it: there
/// that braking's value plus a slack. From a start inside the envelope that braking keeps
/// inside, these are the envelope's bounds.
pub fn braking_envelope(m: &MavModel, x0: &[f64; NX], t: usize) -> Vec<[f64; 5]> {
    let p = &m.params;
    let envelope = state_envelope(p);
    let mut x = x0.to_vec();
    (0..t)
        .map(|_| {
            // ẍ = gθ − c ẋ, ÿ = −gφ − c ẏ: tilt against the motion, thrust against the climb.
            let against = |v: f64, limit: f64| if v > 0.0 { -limit } else { limit };
            let u = [
                against(x[5], p.thrust[1].min(-p.thrust[0])),
                against(x[3], p.max_tilt),
                -against(x[4], p.max_tilt),
            ];
            x = m.step(&x, &u);
            std::array::from_fn(|j| {
                let v = x[3 + j].abs();
                if v > envelope[j] + ENVELOPE_SLACK {
                    v + ENVELOPE_SLACK
                } else {
                    envelope[j]
                }
            })
        })
        .collect()
}

/// The round limits' bounds at steps 1..=t from `x0` ([`MpcSettings::round_limits`]): per
/// step (horizontal speed radius, tilt radius). The speed and tilt limits, except where braking
/// within the disc (full tilt against the horizontal motion, full thrust against the climb,
/// from `x0`) still leaves them: there that braking's value plus a slack,
/// so that a start outside the disc (a flight at the box's corners) has a feasible plan.
pub fn disc_envelope(m: &MavModel, x0: &[f64; NX], t: usize) -> Vec<[f64; 2]> {
    let p = &m.params;
    let mut x = x0.to_vec();
    let bound = |v: f64, limit: f64| {
        if v > limit + ENVELOPE_SLACK {
            v + ENVELOPE_SLACK
        } else {
            limit
        }
    };
    (0..t)
        .map(|_| {
            // ẍ = gθ − c ẋ, ÿ = −gφ − c ẏ: the tilt (θ, −φ) points against (ẋ, ẏ).
            let speed = x[3].hypot(x[4]);
            let (ux, uy) = if speed > 1e-12 {
                (-x[3] / speed, -x[4] / speed)
            } else {
                (0.0, 0.0)
            };
            let climb = p.thrust[1].min(-p.thrust[0]);
            let u = [
                if x[5] > 0.0 { -climb } else { climb },
                p.max_tilt * ux,
                -p.max_tilt * uy,
            ];
            x = m.step(&x, &u);
            [
                bound(x[3].hypot(x[4]), p.max_speed),
                bound(x[6].hypot(x[7]), p.max_tilt),
            ]
        })
        .collect()
}

/// Joint positions of one human frame, metres, world frame.
pub type Joints = [[f64; 3]; 22];

/// One planning problem.
pub struct ScenarioProblem<'a> {
    /// The MAV model (discretised).
    pub model: &'a MavModel,
    /// Current state.
    pub x0: [f64; NX],
    /// Goal position.
    pub goal: [f64; 3],
    /// Horizon T (steps).
    pub horizon: usize,
    /// S scenarios, each T frames of human joints at steps 1..=T.
    pub humans: &'a [Vec<Joints>],
    /// Scene distance field, if any.
    pub esdf: Option<&'a Esdf>,
    /// Safety distance d to every human body point (joints and the bones between them).
    pub margin: f64,
    /// Safety distance to the scene (ESDF ≥ it).
    pub scene_margin: f64,
    /// Extra margin per step k = 1..=T added to d for the joints (a forward-reachable set's
    /// growth); empty for none.
    pub growth: &'a [f64],
    /// Controls `[T·3]` to linearise around first (e.g. the previous step's plan shifted by
    /// one), for every scenario; empty: hover (all zero).
    pub warm_start: &'a [f64],
}

/// Solver settings.
#[derive(Debug, Clone, Copy)]
pub struct MpcSettings {
    /// Largest number of QPs.
    pub max_iterations: usize,
    /// Convergence: largest change of any control between QPs.
    pub tolerance: f64,
    /// Weight of ‖u‖² (keeps the QP strictly convex).
    pub regularisation: f64,
    /// State bounds from [`braking_envelope`] where a start leaves no control within them
    /// (labelling a policy's own flights); off: the bounds hold from step 1 on.
    pub recover: bool,
    /// One control sequence for every scenario (the paper's "full avoidance" ablation): every
    /// control is shared, so the one trajectory keeps d from all the futures. Off: only u₀ is
    /// shared (the paper's expert).
    pub full_avoidance: bool,
    /// Plan the tilt (command and state) and the horizontal velocity within the discs inscribed
    /// in the vehicle's per-axis box (|(θ, φ)| ≤ the tilt limit, |(ẋ, ẏ)| ≤ the speed limit,
    /// second-order cones): a plan is then the same in every yaw. Off: the per-axis box, whose
    /// corners a minimum-time plan rides (both tilts at the limit, a diagonal at √2 times the
    /// speed limit), so the plan depends on how the world's axes lie. With `recover` the box is
    /// kept (its braking envelope is per axis).
    pub round_limits: bool,
}

impl Default for MpcSettings {
    fn default() -> Self {
        MpcSettings {
            max_iterations: 15,
            tolerance: 1e-4,
            regularisation: 1e-3,
            recover: false,
            full_avoidance: false,
            round_limits: true,
        }
    }
}

/// The result of a scenario MPC solve.
#[derive(Debug, Clone)]
pub struct MpcSolution {
    /// The shared first control [τ, θʳ, φʳ].
    pub u0: [f64; 3],
    /// Each scenario's controls, T·3.
    pub controls: Vec<Vec<f64>>,
    /// Each scenario's positions at steps 1..=T.
    pub positions: Vec<Vec<[f64; 3]>>,
    /// QPs solved.
    pub iterations: usize,
    /// Wall-clock of the whole solve, seconds.
    pub solve_time: f64,
    /// Whether the controls stopped changing within the tolerance.
    pub converged: bool,
    /// Whether every scenario's trajectory keeps d from every joint and from the scene, checked
    /// exactly on the result: then u₀ is safe for the whole set of futures.
    pub certified: bool,
    /// Smallest MAV–body distance (joints and bones) over all scenarios and steps (less the
    /// step's growth).
    pub min_body_distance: f64,
    /// Smallest scene distance over all scenarios and steps (∞ without a scene).
    pub min_scene_distance: f64,
}

/// Why a solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MpcError {
    /// Inconsistent inputs.
    #[error("scenario MPC: {0}")]
    Input(String),
    /// A QP had no solution (infeasible, or the solver failed).
    #[error("scenario MPC: QP {iteration} ended {status}")]
    Solver {
        /// Which QP (1-based).
        iteration: usize,
        /// Clarabel's status.
        status: String,
    },
}

/// The point of the segment `a`–`b` nearest `p`.
pub fn closest_on_segment(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1] + (p[2] - a[2]) * d[2]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [0, 1, 2].map(|c| a[c] + d[c] * t)
}

/// Distance from `p` to the human's body: the nearest point of its bones (each joint to its
/// parent), which holds every joint too.
pub fn body_distance(p: [f64; 3], human: &Joints) -> f64 {
    closest_body_point(p, human).1
}

/// The point of the human's body (its bones, each joint to its parent) nearest to `p`, and its
/// distance.
pub fn closest_body_point(p: [f64; 3], human: &Joints) -> ([f64; 3], f64) {
    let mut best = (human[0], dist(p, human[0]));
    for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
        let c = closest_on_segment(p, human[j], human[parent as usize]);
        let d = dist(p, c);
        if d < best.1 {
            best = (c, d);
        }
    }
    best
}

/// Whether positions `bar[scenario][step]` keep the body margin (plus the step's growth) and
/// the scene margin, checked exactly.
fn keeps_margins(problem: &ScenarioProblem, bar: &[Vec<[f64; 3]>]) -> bool {
    bar.iter().enumerate().all(|(i, steps)| {
        steps.iter().enumerate().all(|(k, &pk)| {
            let extra = problem.growth.get(k).copied().unwrap_or(0.0);
            body_distance(pk, &problem.humans[i][k]) >= problem.margin + extra - 1e-6
                && problem
                    .esdf
                    .is_none_or(|e| e.distance_at(pk) >= problem.scene_margin - 1e-3)
        })
    })
}

/// The CSC matrix of sparse rows (each a list of (column, value)) over `n` columns.
fn csc_rows(rows: &[(Vec<(usize, f64)>, f64)], n: usize) -> CscMatrix<f64> {
    let mut per_col: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (r, (coeffs, _)) in rows.iter().enumerate() {
        for &(c, v) in coeffs {
            per_col[c].push((r, v));
        }
    }
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for entries in &mut per_col {
        entries.sort_by_key(|e| e.0);
        // Merge repeated entries of one row.
        let mut last: Option<usize> = None;
        for &(r, v) in entries.iter() {
            if last == Some(r) {
                *nzval.last_mut().expect("an entry was pushed") += v;
            } else {
                rowval.push(r);
                nzval.push(v);
                last = Some(r);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows.len(), n, colptr, rowval, nzval)
}

/// Euclidean distance of two points.
pub(crate) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Solve the scenario MPC.
#[allow(clippy::needless_range_loop)] // scenario/step indices address several arrays at once
pub fn solve(problem: &ScenarioProblem, settings: &MpcSettings) -> Result<MpcSolution, MpcError> {
    let t0 = Instant::now();
    let (t, s) = (problem.horizon, problem.humans.len());
    if t == 0 || s == 0 {
        return Err(MpcError::Input(
            "needs a horizon ≥ 1 and ≥ 1 scenario".into(),
        ));
    }
    if let Some((i, h)) = problem.humans.iter().enumerate().find(|(_, h)| h.len() < t) {
        return Err(MpcError::Input(format!(
            "scenario {i} has {} human frames, the horizon is {t}",
            h.len()
        )));
    }
    // Finite inputs only: a NaN state, goal or human joint would give a "solution" (or a
    // constraint that is silently always satisfied).
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&problem.x0) || !finite(&problem.goal) {
        return Err(MpcError::Input(format!(
            "the state {:?} and goal {:?} must be finite",
            problem.x0, problem.goal
        )));
    }
    if !problem.warm_start.is_empty()
        && (problem.warm_start.len() != NU * t || !finite(problem.warm_start))
    {
        return Err(MpcError::Input(format!(
            "the warm start holds {} values (finite), not {}",
            problem.warm_start.len(),
            NU * t
        )));
    }
    if !(problem.margin.is_finite()
        && problem.margin >= 0.0
        && problem.scene_margin.is_finite()
        && problem.scene_margin >= 0.0
        && finite(problem.growth))
    {
        return Err(MpcError::Input(format!(
            "the margins {} and {} must be finite and ≥ 0, and the growth terms finite",
            problem.margin, problem.scene_margin
        )));
    }
    for (i, h) in problem.humans.iter().enumerate() {
        if let Some(k) = h.iter().position(|f| f.iter().any(|j| !finite(j))) {
            return Err(MpcError::Input(format!(
                "scenario {i}, frame {k}: a human joint is not finite"
            )));
        }
    }
    let p = &problem.model.params;
    let m = problem.model;
    // Decision vector (sparse form: the states are variables, the dynamics equalities):
    // [u0 (3) | scenario 0's u_1..u_{T−1} | … | scenario 0's x_1..x_T | …]. With full
    // avoidance every scenario reads scenario 0's controls.
    let per = NU * (t - 1);
    let sequences = if settings.full_avoidance { 1 } else { s };
    let nu = NU + sequences * per;
    let n = nu + s * NX * t;
    let col = move |i: usize, c: usize| {
        let i = if sequences == 1 { 0 } else { i };
        if c < NU {
            c
        } else {
            NU + i * per + (c - NU)
        }
    };
    let xcol = |i: usize, k: usize, r: usize| nu + (i * t + (k - 1)) * NX + r;

    // Cost: mean over scenarios of Σ_k ‖p_k − g‖², plus regularisation of the controls.
    // Clarabel minimises ½ zᵀPz + qᵀz (P upper triangular; here diagonal).
    let mut p_diag = vec![0.0; n];
    let mut q = vec![0.0; n];
    for d in p_diag.iter_mut().take(nu) {
        *d = 2.0 * settings.regularisation;
    }
    for i in 0..s {
        for k in 1..=t {
            for a in 0..3 {
                p_diag[xcol(i, k, a)] = 2.0 / s as f64;
                q[xcol(i, k, a)] = -2.0 * problem.goal[a] / s as f64;
            }
        }
    }
    let pm = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), p_diag);

    // Equalities: x_1 − B u_0 = A x_0; x_{k+1} − A x_k − B u_k = 0.
    let ax0 = m.a.apply(&problem.x0);
    let mut eq: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
    for i in 0..s {
        for k in 1..=t {
            for r in 0..NX {
                let mut row = vec![(xcol(i, k, r), 1.0)];
                if k > 1 {
                    for c in 0..NX {
                        let v = m.a[(r, c)];
                        if v != 0.0 {
                            row.push((xcol(i, k - 1, c), -v));
                        }
                    }
                }
                for c in 0..NU {
                    let v = m.b[(r, c)];
                    if v != 0.0 {
                        row.push((col(i, (k - 1) * NU + c), -v));
                    }
                }
                eq.push((row, if k == 1 { ax0[r] } else { 0.0 }));
            }
        }
    }
    // State bounds per step: the envelope, or with `recover` the braking envelope.
    let envelope = state_envelope(p);
    let bounds: Vec<[f64; 5]> = if settings.recover {
        braking_envelope(m, &problem.x0, t)
    } else {
        vec![envelope; t]
    };
    // Fixed inequalities (G z ≤ h): input and state bounds, one variable each; with round
    // limits the commanded tilt pair goes to a second-order cone instead, and the state's tilt
    // and horizontal-velocity pairs to cones as well.
    let round = settings.round_limits && !settings.recover;
    let disc_bounds = if round {
        disc_envelope(m, &problem.x0, t)
    } else {
        Vec::new()
    };
    let mut fixed: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
    // Each cone: (radius, first column, second column), ‖(z_a, z_b)‖ ≤ radius.
    let mut discs: Vec<(f64, usize, usize)> = Vec::new();
    for i in 0..s {
        for step in 0..t {
            if (step == 0 || sequences == 1) && i > 0 {
                continue; // a shared control: bound it once
            }
            let base = step * NU;
            fixed.push((vec![(col(i, base), 1.0)], p.thrust[1]));
            fixed.push((vec![(col(i, base), -1.0)], -p.thrust[0]));
            if round {
                discs.push((p.max_tilt, col(i, base + 1), col(i, base + 2)));
            } else {
                for c in 1..3 {
                    fixed.push((vec![(col(i, base + c), 1.0)], p.max_tilt));
                    fixed.push((vec![(col(i, base + c), -1.0)], p.max_tilt));
                }
            }
        }
        for k in 1..=t {
            if round {
                // The discs, and the box's bounds below as well: a start beyond the box has
                // no plan without `recover`, one in the box beyond the disc brakes into it.
                let [speed, tilt] = disc_bounds[k - 1];
                discs.push((speed, xcol(i, k, 3), xcol(i, k, 4)));
                discs.push((tilt, xcol(i, k, 6), xcol(i, k, 7)));
            }
            for (j, r) in (3..8).enumerate() {
                let bound = bounds[k - 1][j];
                fixed.push((vec![(xcol(i, k, r), 1.0)], bound));
                fixed.push((vec![(xcol(i, k, r), -1.0)], bound));
            }
        }
    }

    // The iterate: controls, and the positions they fly (forward simulation, exact).
    let mut z = vec![0.0; nu];
    if !problem.warm_start.is_empty() {
        for i in 0..sequences {
            for c in 0..NU * t {
                z[col(i, c)] = problem.warm_start[c];
            }
        }
    }
    let positions_of = |z: &[f64]| -> Vec<Vec<[f64; 3]>> {
        (0..s)
            .map(|i| {
                let mut x = problem.x0.to_vec();
                (0..t)
                    .map(|k| {
                        let u: Vec<f64> = (0..NU).map(|c| z[col(i, k * NU + c)]).collect();
                        x = m.step(&x, &u);
                        [x[0], x[1], x[2]]
                    })
                    .collect()
            })
            .collect()
    };
    let mut bar = positions_of(&z);
    let mut iterations = 0;
    let mut converged = false;
    while iterations < settings.max_iterations {
        iterations += 1;
        let mut rows = eq.clone();
        rows.extend(fixed.iter().cloned());
        for i in 0..s {
            for k in 1..=t {
                let pk = bar[i][k - 1];
                // normalᵀ p ≥ rhs  →  −normalᵀ p ≤ −rhs
                let mut add = |normal: [f64; 3], rhs: f64| {
                    let coeffs = (0..3)
                        .filter(|&a| normal[a] != 0.0)
                        .map(|a| (xcol(i, k, a), -normal[a]))
                        .collect();
                    rows.push((coeffs, -rhs));
                };
                let human = &problem.humans[i][k - 1];
                let extra = problem.growth.get(k - 1).copied().unwrap_or(0.0);
                for (j, &parent) in SMPL_PARENTS.iter().enumerate().skip(1) {
                    // The half-space through the bone's point nearest the previous iterate:
                    // every point of the (convex) bone lies behind it, so it keeps d from all.
                    let c = closest_on_segment(pk, human[j], human[parent as usize]);
                    let len = dist(pk, c);
                    let nrm = if len < 1e-9 {
                        [1.0, 0.0, 0.0]
                    } else {
                        [0, 1, 2].map(|a| (pk[a] - c[a]) / len)
                    };
                    add(
                        nrm,
                        nrm[0] * c[0] + nrm[1] * c[1] + nrm[2] * c[2] + problem.margin + extra,
                    );
                }
                if let Some(e) = problem.esdf {
                    let (d, g) = e.query(pk);
                    // Every step, also far from obstacles: near planar walls the linearisation
                    // from afar is already the right half-space. Grids without any obstacle
                    // report 1e10 and add nothing.
                    if d < 1e9 {
                        add(
                            g,
                            problem.scene_margin - d + g[0] * pk[0] + g[1] * pk[1] + g[2] * pk[2],
                        );
                    }
                }
            }
        }
        let linear = rows.len();
        // A cone's rows: s = h − A z = (radius, z_a, z_b).
        for &(radius, a, b) in &discs {
            rows.push((Vec::new(), radius));
            rows.push((vec![(a, -1.0)], 0.0));
            rows.push((vec![(b, -1.0)], 0.0));
        }
        let a = csc_rows(&rows, n);
        let hv: Vec<f64> = rows.iter().map(|r| r.1).collect();
        let mut cones = vec![
            SupportedConeT::ZeroConeT(eq.len()),
            SupportedConeT::NonnegativeConeT(linear - eq.len()),
        ];
        cones.extend(discs.iter().map(|_| SupportedConeT::SecondOrderConeT(3)));
        let settings_qp = DefaultSettings {
            verbose: false,
            ..DefaultSettings::default()
        };
        let mut solver =
            DefaultSolver::new(&pm, &q, &a, &hv, &cones, settings_qp).map_err(|e| {
                MpcError::Solver {
                    iteration: iterations,
                    status: format!("{e:?}"),
                }
            })?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            // A later QP of the sequence can be infeasible where the ESDF's linearisation
            // around a non-convex obstacle contradicts itself; the last iterate, a QP solution,
            // stands if it keeps every margin exactly (and is reported as not converged).
            _ if iterations > 1 && keeps_margins(problem, &bar) => break,
            other => {
                return Err(MpcError::Solver {
                    iteration: iterations,
                    status: format!("{other:?}"),
                })
            }
        }
        let new = solver.solution.x[..nu].to_vec();
        let change = new
            .iter()
            .zip(&z)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        z = new;
        bar = positions_of(&z);
        if change < settings.tolerance {
            converged = true;
            break;
        }
    }
    let mut min_joint = f64::INFINITY;
    let mut min_scene = f64::INFINITY;
    for i in 0..s {
        for k in 0..t {
            let extra = problem.growth.get(k).copied().unwrap_or(0.0);
            min_joint = min_joint.min(body_distance(bar[i][k], &problem.humans[i][k]) - extra);
            if let Some(e) = problem.esdf {
                min_scene = min_scene.min(e.distance_at(bar[i][k]));
            }
        }
    }
    let controls: Vec<Vec<f64>> = (0..s)
        .map(|i| (0..NU * t).map(|c| z[col(i, c)]).collect())
        .collect();
    Ok(MpcSolution {
        u0: [z[0], z[1], z[2]],
        controls,
        positions: bar,
        iterations,
        solve_time: t0.elapsed().as_secs_f64(),
        converged,
        certified: min_joint >= problem.margin - 1e-6 && min_scene >= problem.scene_margin - 1e-3,
        min_body_distance: min_joint,
        min_scene_distance: min_scene,
    })
}
