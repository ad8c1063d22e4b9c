//! Evaluation protocols (SPEC §6, following RoHM): which joints of a window are seen, and the
//! pose noise of levels 3/5/7 applied to local joint rotations, root orientation and root
//! translation before forward kinematics, so it accumulates along the kinematic tree. Every
//! draw is a pure function of (seed, frame, joint): repeatable, and the same for the two source
//! frames a resampled frame interpolates.

use glam::{DMat3, DVec3};
use humanflow::rng::{hashed_normal, hashed_uniform};

use humanflow::motion::clip::PoseNoise;
use humanflow::motion::skeleton::{J, LOWER_BODY};

/// Which joints are observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Lower-body joints masked in every frame.
    OccL,
    /// One contiguous 10 % of the frames masked entirely (at a seeded position).
    Occ10,
    /// The first `observed` frames seen, the rest forecast.
    Forecast {
        /// Observed frames T_obs.
        observed: usize,
    },
}

impl Protocol {
    /// Parse `occ-l`, `occ-10`, `forecast` (with `observed` frames).
    pub fn parse(name: &str, observed: usize) -> Option<Self> {
        match name {
            "occ-l" => Some(Protocol::OccL),
            "occ-10" => Some(Protocol::Occ10),
            "forecast" => Some(Protocol::Forecast { observed }),
            _ => None,
        }
    }

    /// The protocol of `eval` and `render`, checked with the noise level and sample count
    /// they take: each bad value is an error naming its flag and range.
    pub fn checked(name: &str, observed: usize, noise: f64, samples: usize) -> crate::Result<Self> {
        use humanflow::motion::window::WINDOW;
        let bad = |s: String| crate::Error::Setting(s);
        let p = Protocol::parse(name, observed).ok_or_else(|| {
            bad(format!(
                "unknown protocol {name:?} (occ-l, occ-10, forecast)"
            ))
        })?;
        if matches!(p, Protocol::Forecast { .. }) && !(1..WINDOW).contains(&observed) {
            return Err(bad(format!(
                "--observed {observed}: the forecast protocol observes 1..={} of the {WINDOW} frames of a window",
                WINDOW - 1
            )));
        }
        if !(0.0..=10.0).contains(&noise) {
            return Err(bad(format!(
                "--noise {noise}: the noise level must be in 0..=10"
            )));
        }
        if samples == 0 {
            return Err(bad("--samples must be ≥ 1".into()));
        }
        Ok(p)
    }

    /// Its name in file names: `occ-l`, `occ-10`, `forecast24`.
    pub fn tag(&self) -> String {
        match self {
            Protocol::OccL => "occ-l".into(),
            Protocol::Occ10 => "occ-10".into(),
            Protocol::Forecast { observed } => format!("forecast{observed}"),
        }
    }

    /// Name as in tables.
    pub fn name(&self) -> String {
        match self {
            Protocol::OccL => "Occ-L".into(),
            Protocol::Occ10 => "Occ-10%".into(),
            Protocol::Forecast { observed } => format!("Forecast (observe {observed})"),
        }
    }

    /// Visibility `[T][J]` and T_obs for a window of `t` frames.
    pub fn visibility(&self, t: usize, seed: u64) -> (Vec<[bool; J]>, usize) {
        match *self {
            Protocol::OccL => {
                let mut v = [true; J];
                for j in LOWER_BODY {
                    v[j] = false;
                }
                (vec![v; t], t)
            }
            Protocol::Occ10 => {
                let len = t.div_ceil(10).max(1).min(t);
                let start = (hashed_uniform(seed, 0, 0, 0) * (t - len + 1) as f64) as usize;
                let mut vis = vec![[true; J]; t];
                for f in vis.iter_mut().skip(start).take(len) {
                    *f = [false; J];
                }
                (vis, t)
            }
            Protocol::Forecast { observed } => (vec![[true; J]; t], observed.min(t)),
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct GaussianPoseNoise {
    /// Level k.
    pub level: f64,
    /// Seed.
    pub seed: u64,
    /// Source file units per metre (100 for centimetres).
    pub units_per_metre: f64,
}

impl PoseNoise for GaussianPoseNoise {
    fn rotation(&mut self, frame: usize, joint: usize) -> Option<DMat3> {
        if self.level == 0.0 {
            return None;
        }
        let s = self.level.to_radians();
        let v = DVec3::new(
            s * hashed_normal(self.seed, frame as u64, joint as u64, 0),
            s * hashed_normal(self.seed, frame as u64, joint as u64, 1),
            s * hashed_normal(self.seed, frame as u64, joint as u64, 2),
        );
        let angle = v.length();
        Some(if angle > 0.0 {
            DMat3::from_axis_angle(v / angle, angle)
        } else {
            DMat3::IDENTITY
        })
    }

    fn root_offset(&mut self, frame: usize) -> DVec3 {
        let s = self.level * 0.01 * self.units_per_metre;
        DVec3::new(
            s * hashed_normal(self.seed, frame as u64, 1 << 20, 0),
            s * hashed_normal(self.seed, frame as u64, 1 << 20, 1),
            s * hashed_normal(self.seed, frame as u64, 1 << 20, 2),
        )
    }
}
