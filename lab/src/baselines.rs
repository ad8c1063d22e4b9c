//! Baselines that need no learning, reported beside the model (issue: tracking evaluation):
//! they see what the model sees — the visible joints of the observed frames — and fill the
//! whole window.
//!
//! - zero-order hold: each joint keeps its last observed position (its first one before it);
//! - linear: each joint interpolates linearly between observations, and extrapolates the line
//!   through its last two observations past the end (forecasting);
//! - constant velocity: interior gaps are interpolated; past the end, the last observed pose
//!   moves rigidly with the pelvis's velocity over the last observed frames.
//!
//! Joints never observed (Occ-L's lower body) take the mean configuration at the pelvis, as the
//! observation builder fills them (SPEC §1), in the canonical frame.

use humanflow::motion::skeleton::{J, PELVIS};
use humanflow::motion::window::{CanonicalTransform, Frame};

/// A non-learned method that fills a window from what is observed of it.
pub trait Fill {
    /// Name as in tables.
    fn label(&self) -> String;
    /// Predict the whole window `[T][J]` in the world frame (as [`Baseline::predict`]).
    fn fill(
        &self,
        observed: &[Frame],
        visible: &[[bool; J]],
        t_obs: usize,
        transform: &CanonicalTransform,
        mean_pose: &Frame,
    ) -> Vec<Frame>;
}

impl Fill for Baseline {
    fn label(&self) -> String {
        self.name().into()
    }
    fn fill(
        &self,
        observed: &[Frame],
        visible: &[[bool; J]],
        t_obs: usize,
        transform: &CanonicalTransform,
        mean_pose: &Frame,
    ) -> Vec<Frame> {
        self.predict(observed, visible, t_obs, transform, mean_pose)
    }
}

impl Fill for Smoothed {
    fn label(&self) -> String {
        format!("smoothed + linear (σ = {} frames)", self.sigma)
    }
    fn fill(
        &self,
        observed: &[Frame],
        visible: &[[bool; J]],
        t_obs: usize,
        transform: &CanonicalTransform,
        mean_pose: &Frame,
    ) -> Vec<Frame> {
        let smooth = self.smooth(observed, visible, t_obs);
        Baseline::Linear.predict(&smooth, visible, t_obs, transform, mean_pose)
    }
}

/// A baseline method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    /// Zero-order hold.
    ZeroOrderHold,
    /// Linear interpolation and extrapolation.
    Linear,
    /// Constant velocity of the pelvis past the end.
    ConstantVelocity,
}

impl Baseline {
    /// All baselines, in table order.
    pub const ALL: [Baseline; 3] = [
        Baseline::ZeroOrderHold,
        Baseline::Linear,
        Baseline::ConstantVelocity,
    ];

    /// Name as in tables.
    pub fn name(&self) -> &'static str {
        match self {
            Baseline::ZeroOrderHold => "zero-order hold",
            Baseline::Linear => "linear interp./extrap.",
            Baseline::ConstantVelocity => "constant velocity",
        }
    }

    /// Predict the whole window `[T][J]` in the world frame from `observed` (world frame; only
    /// entries with `visible[t][j]` and t < `t_obs` are read).
    pub fn predict(
        &self,
        observed: &[Frame],
        visible: &[[bool; J]],
        t_obs: usize,
        transform: &CanonicalTransform,
        mean_pose: &Frame,
    ) -> Vec<Frame> {
        let t = observed.len();
        let seen = |k: usize, j: usize| k < t_obs && visible[k][j];
        let mut out = vec![[[f64::NAN; 3]; J]; t];
        let mut missing = [false; J];
        for j in 0..J {
            let obs: Vec<usize> = (0..t).filter(|&k| seen(k, j)).collect();
            if obs.is_empty() {
                missing[j] = true;
                continue;
            }
            for k in 0..t {
                let next = obs.iter().position(|&o| o >= k);
                let p = match next {
                    Some(i) if obs[i] == k => observed[k][j],
                    Some(0) => observed[obs[0]][j],
                    Some(i) => {
                        let (a, b) = (obs[i - 1], obs[i]);
                        match self {
                            Baseline::ZeroOrderHold => observed[a][j],
                            _ => lerp(
                                observed[a][j],
                                observed[b][j],
                                (k - a) as f64 / (b - a) as f64,
                            ),
                        }
                    }
                    None => {
                        let last = *obs.last().unwrap();
                        match self {
                            Baseline::Linear if obs.len() >= 2 => {
                                let prev = obs[obs.len() - 2];
                                lerp(
                                    observed[prev][j],
                                    observed[last][j],
                                    (k - prev) as f64 / (last - prev) as f64,
                                )
                            }
                            _ => observed[last][j],
                        }
                    }
                };
                out[k][j] = p;
            }
        }
        if *self == Baseline::ConstantVelocity && !missing[PELVIS] {
            let obs: Vec<usize> = (0..t).filter(|&k| seen(k, PELVIS)).collect();
            let last = *obs.last().unwrap();
            let first = obs[obs.len().saturating_sub(5)];
            if last > first {
                let v: Vec<f64> = (0..3)
                    .map(|c| {
                        (observed[last][PELVIS][c] - observed[first][PELVIS][c])
                            / (last - first) as f64
                    })
                    .collect();
                for (k, frame) in out.iter_mut().enumerate().skip(last + 1) {
                    let dt = (k - last) as f64;
                    for p in frame.iter_mut() {
                        for c in 0..3 {
                            p[c] += v[c] * dt;
                        }
                    }
                }
            }
        }
        // Never-observed joints: the mean configuration at the (predicted) pelvis, canonical
        // orientation; if even the pelvis is unseen, at the transform's origin.
        if missing.iter().any(|&m| m) {
            for frame in out.iter_mut() {
                let pelvis = if missing[PELVIS] {
                    [0.0, 0.0, mean_pose[PELVIS][2]]
                } else {
                    transform.to_canonical(frame[PELVIS])
                };
                for j in 0..J {
                    if missing[j] {
                        let m = mean_pose[j];
                        frame[j] = transform.to_world([
                            pelvis[0] + m[0],
                            pelvis[1] + m[1],
                            pelvis[2] + m[2],
                        ]);
                    }
                }
            }
        }
        out
    }
}

fn lerp(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// The stronger non-learned baseline: each joint's observed positions smoothed over time by a
/// Gaussian of `sigma` frames (over its observed frames only, so gaps are not averaged in),
/// then filled by [`Baseline::Linear`]. Pose noise is independent per frame, so smoothing
/// removes part of it; `sigma` is chosen on training clips ([`super::eval::choose_smoothing`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothed {
    /// Standard deviation of the temporal Gaussian, frames (0: no smoothing).
    pub sigma: f64,
}

impl Smoothed {
    /// The observed joints with every visible entry replaced by its smoothed value.
    pub fn smooth(&self, observed: &[Frame], visible: &[[bool; J]], t_obs: usize) -> Vec<Frame> {
        let mut out = observed.to_vec();
        if self.sigma <= 0.0 {
            return out;
        }
        let reach = (3.0 * self.sigma).ceil() as usize;
        let t = observed.len().min(t_obs);
        for j in 0..J {
            for k in 0..t {
                if !visible[k][j] {
                    continue;
                }
                let (mut sum, mut w_sum) = ([0.0; 3], 0.0);
                for o in k.saturating_sub(reach)..(k + reach + 1).min(t) {
                    if !visible[o][j] {
                        continue;
                    }
                    let d = o as f64 - k as f64;
                    let w = (-0.5 * d * d / (self.sigma * self.sigma)).exp();
                    for c in 0..3 {
                        sum[c] += w * observed[o][j][c];
                    }
                    w_sum += w;
                }
                out[k][j] = sum.map(|s| s / w_sum);
            }
        }
        out
    }
}
