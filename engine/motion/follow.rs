//! Following what is seen (decision beyond SPEC): after the decoder, each visible joint of each
//! sample is drawn toward its observation in proportion to how clean the observation is.
//!
//! For joint j of a window, the observation's noise variance per coordinate is estimated from
//! its own second differences: σ_o² = median over visible triples (k − 1, k, k + 1) of
//! |x\[k+1\] − 2x\[k\] + x\[k−1\]|² / 18 (white noise of σ per coordinate gives a second difference of
//! variance 6σ² per coordinate, three coordinates). A clean motion's second differences at 10
//! fps are a few millimetres, a noisy one's centimetres. With the model's prior error σ_m
//! ([`Follow::prior`]) the joint's weight is w = σ_m² / (σ_m² + σ_o²), and every sample moves by
//! w times its residual to the observation, smoothed over the visible frames with a Gaussian
//! of [`Follow::sigma`] frames (so that the observation's own jitter is not passed through):
//! `out += w · G_σ(obs − out)` on the frames where the joint is visible. In frames where it is
//! hidden, within the kernel's reach of frames where it is seen, the correction is the same sum
//! divided by the whole kernel's mass rather than the seen frames' (it fades out over about 3σ
//! instead of stopping in a step); farther away the output is the model's. Joints with fewer
//! than 4 visible triples in the window are left alone.
//!
//! Without noise the weight is near 1 and the output keeps the joints it sees; under heavy noise
//! it is small and the model's estimate stands.
//!
//! σ_m belongs to a model, not to the engine: a weights file carries its own in its config
//! (`motion.follow`, chosen on validation by `eval --follow-prior A,B,…` and written by
//! `tools/export.py --follow-prior`), and every command and the API use it unless told
//! otherwise. A file without one gets [`Follow::default`].

use super::skeleton::J;
use super::window::Observation;

/// How the output follows the observation. A weights file may carry its own
/// (`motion.follow` of its config, [`crate::weights::config::MotionConfig::follow_default`]);
/// [`Follow::default`] is the setting for files without one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Follow {
    /// The model's prior error σ_m on a visible joint, metres (0 turns following off).
    pub prior: f64,
    /// Width of the residual's smoothing over time, frames (0: no smoothing).
    pub sigma: f64,
}

impl Default for Follow {
    /// σ_m 0.02 m, σ 1.5 frames: chosen for the first default weights on training material;
    /// the setting of a file whose config has no `motion.follow`.
    fn default() -> Self {
        Follow {
            prior: 0.02,
            sigma: 1.5,
        }
    }
}

impl Follow {
    /// No following: the model's output as it is.
    pub const OFF: Follow = Follow {
        prior: 0.0,
        sigma: 0.0,
    };

    /// This following with the values given in its place (a flag or an argument left out keeps
    /// this one's): how a caller's settings go over a weights file's own.
    pub fn with_given(self, prior: Option<f64>, sigma: Option<f64>) -> Follow {
        Follow {
            prior: prior.unwrap_or(self.prior),
            sigma: sigma.unwrap_or(self.sigma),
        }
    }

    /// Whether it changes anything.
    pub fn is_off(&self) -> bool {
        self.prior == 0.0
    }

    /// An error naming the setting that is negative or not finite.
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [("prior", self.prior), ("sigma", self.sigma)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("follow {name} {v}: must be finite and ≥ 0"));
            }
        }
        Ok(())
    }

    /// Each joint's weight w for the observation `obs` (0 where a joint has fewer than 4
    /// visible triples).
    pub fn weights(&self, obs: &Observation) -> [f64; J] {
        let t = obs.joints.len();
        std::array::from_fn(|j| {
            if self.is_off() {
                return 0.0;
            }
            let mut d2: Vec<f64> = (1..t.saturating_sub(1))
                .filter(|&k| obs.visible[k - 1][j] && obs.visible[k][j] && obs.visible[k + 1][j])
                .map(|k| {
                    (0..3)
                        .map(|a| {
                            let (p, q, r) = (
                                obs.joints[k - 1][j][a],
                                obs.joints[k][j][a],
                                obs.joints[k + 1][j][a],
                            );
                            (r - 2.0 * q + p).powi(2)
                        })
                        .sum::<f64>()
                })
                .collect();
            if d2.len() < 4 {
                return 0.0;
            }
            d2.sort_by(f64::total_cmp);
            let n = d2.len();
            let median = if n % 2 == 1 {
                d2[n / 2]
            } else {
                0.5 * (d2[n / 2 - 1] + d2[n / 2])
            };
            let so2 = median / 18.0;
            let sm2 = self.prior * self.prior;
            sm2 / (sm2 + so2)
        })
    }

    /// Apply it to `out`, `samples` canonical motions `[S][T][J][3]` (what the decoder writes)
    /// of the window whose observation is `obs`; errors when `out` is not that size.
    pub fn apply(&self, out: &mut [f32], samples: usize, obs: &Observation) -> crate::Result<()> {
        let t = obs.joints.len();
        if out.len() != samples * t * J * 3 {
            return Err(crate::Error::Input {
                call: "Follow::apply".into(),
                problem: format!(
                    "{} values for {samples} samples of {t} frames of {J} joints",
                    out.len()
                ),
            });
        }
        if self.is_off() {
            return Ok(());
        }
        let w = self.weights(obs);
        let radius = (3.0 * self.sigma).ceil() as isize;
        let g: Vec<f64> = (-radius..=radius)
            .map(|i| {
                if self.sigma > 0.0 {
                    (-0.5 * (i as f64 / self.sigma).powi(2)).exp()
                } else {
                    1.0
                }
            })
            .collect();
        let g_sum: f64 = g.iter().sum();
        for s in 0..samples {
            let at = |k: usize, j: usize| ((s * t + k) * J + j) * 3;
            for (j, &wj) in w.iter().enumerate() {
                if wj == 0.0 {
                    continue;
                }
                let residual: Vec<[f64; 3]> = (0..t)
                    .map(|k| {
                        std::array::from_fn(|a| obs.joints[k][j][a] - out[at(k, j) + a] as f64)
                    })
                    .collect();
                let moves: Vec<Option<[f64; 3]>> = (0..t)
                    .map(|k| {
                        let (mut num, mut den) = ([0.0; 3], 0.0);
                        for (gi, i) in g.iter().zip(-radius..=radius) {
                            let q = k as isize + i;
                            if q < 0 || q >= t as isize || !obs.visible[q as usize][j] {
                                continue;
                            }
                            den += gi;
                            for a in 0..3 {
                                num[a] += gi * residual[q as usize][a];
                            }
                        }
                        if den == 0.0 {
                            return None;
                        }
                        // A hidden frame near seen ones moves by the share of the kernel that
                        // falls on them, so that the correction fades out instead of ending in a
                        // step where the joint leaves view.
                        let norm = if obs.visible[k][j] { den } else { g_sum };
                        Some(num.map(|v| wj * v / norm))
                    })
                    .collect();
                for (k, m) in moves.iter().enumerate() {
                    if let Some(m) = m {
                        for a in 0..3 {
                            out[at(k, j) + a] += m[a] as f32;
                        }
                    }
                }
            }
        }
        Ok(())
    }
}
