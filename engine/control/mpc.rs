//! Scenario MPC (SPEC §5, the paper's §V): S human futures, one control sequence per scenario
//! over the horizon with the first control shared, the mean over scenarios of the goal cost,
//! joint-distance and ESDF constraints with margin d, input and state bounds — solved as a
//! sequence of convex QPs with Clarabel, the distance constraints linearised around the previous
//! iterate.
//!
//! The joint-distance linearisation n̂ᵀ(p − h) ≥ d (n̂ the unit direction from the joint to the
//! previous iterate) is a half-space inside the non-convex feasible set ‖p − h‖ ≥ d, so every QP
//! solution already keeps every scenario's MAV at least d from every joint. The ESDF constraint
//! is linearised as ESDF(p̄) + ∇ᵀ(p − p̄) ≥ d and checked exactly on the result.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::mav::{Mat, MavModel, NU, NX};
use crate::scene::esdf::Esdf;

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
    /// Safety margin d.
    pub margin: f64,
    /// Extra margin per step k = 1..=T added to d for the joints (a forward-reachable set's
    /// growth); empty for none.
    pub growth: &'a [f64],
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
}

impl Default for MpcSettings {
    fn default() -> Self {
        MpcSettings {
            max_iterations: 15,
            tolerance: 1e-4,
            regularisation: 1e-3,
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
    /// Smallest MAV–joint distance over all scenarios and steps (less the step's growth).
    pub min_joint_distance: f64,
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

fn csc(dense: &Mat, upper_only: bool) -> CscMatrix<f64> {
    let (m, n) = (dense.rows, dense.cols);
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..n {
        for i in 0..m {
            if upper_only && i > j {
                break;
            }
            let v = dense[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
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
    if !(problem.margin.is_finite() && problem.margin >= 0.0 && finite(problem.growth)) {
        return Err(MpcError::Input(format!(
            "the margin {} must be finite and ≥ 0, and the growth terms finite",
            problem.margin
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
    let (phi, gamma) = problem.model.stacked(t);
    let free = phi.apply(&problem.x0);
    // Decision vector: [u0 (3) | scenario 0's u_1..u_{T−1} | scenario 1's … ].
    let per = NU * (t - 1);
    let n = NU + s * per;
    let col = |i: usize, c: usize| if c < NU { c } else { NU + i * per + (c - NU) };
    // Row r of the stacked state at step k, as a row over the decision vector for scenario i.
    let state_row = |i: usize, k: usize, r: usize| -> (f64, Vec<(usize, f64)>) {
        let row = k * NX + r;
        let coeffs = (0..NU * t).filter_map(|c| {
            let g = gamma[(row, c)];
            (g != 0.0).then(|| (col(i, c), g))
        });
        (free[row], coeffs.collect())
    };
    // Cost: mean over scenarios of Σ_k ‖p_k − g‖², plus regularisation.
    let mut hess = Mat::zeros(n, n);
    let mut lin = vec![0.0; n];
    for i in 0..s {
        for k in 1..=t {
            for a in 0..3 {
                let (c0, coeffs) = state_row(i, k, a);
                let r = c0 - problem.goal[a];
                for &(ci, vi) in &coeffs {
                    lin[ci] += vi * r / s as f64;
                    for &(cj, vj) in &coeffs {
                        hess[(ci, cj)] += vi * vj / s as f64;
                    }
                }
            }
        }
    }
    for d in 0..n {
        hess[(d, d)] += settings.regularisation;
    }
    let pm = csc(
        &Mat {
            rows: n,
            cols: n,
            data: hess.data.iter().map(|v| 2.0 * v).collect(),
        },
        true,
    );
    let q: Vec<f64> = lin.iter().map(|v| 2.0 * v).collect();

    // Fixed rows: input and state bounds (G z ≤ h).
    let mut fixed: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
    for i in 0..s {
        for step in 0..t {
            if step == 0 && i > 0 {
                continue; // u0 is shared: bound it once
            }
            let base = step * NU;
            fixed.push((vec![(col(i, base), 1.0)], p.thrust[1]));
            fixed.push((vec![(col(i, base), -1.0)], -p.thrust[0]));
            for c in 1..3 {
                fixed.push((vec![(col(i, base + c), 1.0)], p.max_tilt));
                fixed.push((vec![(col(i, base + c), -1.0)], p.max_tilt));
            }
        }
        for k in 1..=t {
            for (r, bound) in [
                (3, p.max_speed),
                (4, p.max_speed),
                (5, p.max_speed),
                (6, p.max_tilt),
                (7, p.max_tilt),
            ] {
                let (c0, coeffs) = state_row(i, k, r);
                fixed.push((coeffs.clone(), bound - c0));
                fixed.push((coeffs.iter().map(|&(c, v)| (c, -v)).collect(), bound + c0));
            }
        }
    }

    let mut z = vec![0.0; n];
    let positions_of = |z: &[f64]| -> Vec<Vec<[f64; 3]>> {
        (0..s)
            .map(|i| {
                (1..=t)
                    .map(|k| {
                        let mut pos = [0.0; 3];
                        for (a, pa) in pos.iter_mut().enumerate() {
                            let (c0, coeffs) = state_row(i, k, a);
                            *pa = c0 + coeffs.iter().map(|&(c, v)| v * z[c]).sum::<f64>();
                        }
                        pos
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
        let mut rows = fixed.clone();
        for i in 0..s {
            for k in 1..=t {
                let pk = bar[i][k - 1];
                let pos_rows: Vec<(f64, Vec<(usize, f64)>)> =
                    (0..3).map(|a| state_row(i, k, a)).collect();
                let mut add = |normal: [f64; 3], rhs_const: f64| {
                    // normalᵀ p ≥ rhs_const  →  −normalᵀ G z ≤ normalᵀ c − rhs_const
                    let mut coeffs: Vec<(usize, f64)> = Vec::new();
                    let mut c_dot = 0.0;
                    for a in 0..3 {
                        c_dot += normal[a] * pos_rows[a].0;
                        for &(c, v) in &pos_rows[a].1 {
                            coeffs.push((c, -normal[a] * v));
                        }
                    }
                    rows.push((coeffs, c_dot - rhs_const));
                };
                for h in &problem.humans[i][k - 1] {
                    let mut nrm = [pk[0] - h[0], pk[1] - h[1], pk[2] - h[2]];
                    let len = dist(pk, *h);
                    if len < 1e-9 {
                        nrm = [1.0, 0.0, 0.0];
                    } else {
                        nrm = nrm.map(|v| v / len);
                    }
                    let extra = problem.growth.get(k - 1).copied().unwrap_or(0.0);
                    let rhs =
                        nrm[0] * h[0] + nrm[1] * h[1] + nrm[2] * h[2] + problem.margin + extra;
                    add(nrm, rhs);
                }
                if let Some(e) = problem.esdf {
                    let (d, g) = e.query(pk);
                    // Every step, also far from obstacles: near planar walls the linearisation
                    // from afar is already the right half-space. Grids without any obstacle
                    // report 1e10 and add nothing.
                    if d < 1e9 {
                        let rhs = problem.margin - d + g[0] * pk[0] + g[1] * pk[1] + g[2] * pk[2];
                        add(g, rhs);
                    }
                }
            }
        }
        let mut gm = Mat::zeros(rows.len(), n);
        let mut hv = Vec::with_capacity(rows.len());
        for (r, (coeffs, h)) in rows.iter().enumerate() {
            for &(c, v) in coeffs {
                gm[(r, c)] += v;
            }
            hv.push(*h);
        }
        let a = csc(&gm, false);
        let cones = [SupportedConeT::NonnegativeConeT(rows.len())];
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
            other => {
                return Err(MpcError::Solver {
                    iteration: iterations,
                    status: format!("{other:?}"),
                })
            }
        }
        let new = solver.solution.x.clone();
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
            for h in &problem.humans[i][k] {
                min_joint = min_joint.min(dist(bar[i][k], *h) - extra);
            }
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
        certified: min_joint >= problem.margin - 1e-6 && min_scene >= problem.margin - 1e-3,
        min_joint_distance: min_joint,
        min_scene_distance: min_scene,
    })
}
