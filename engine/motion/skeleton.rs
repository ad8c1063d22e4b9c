//! The 22 SMPL body joints (SPEC §1) and joint maps from other skeletons to them. A map is data
//! (`maps/*.map`): other skeletons need only a new map.

/// SMPL joint names, in order.
pub const SMPL_JOINTS: [&str; 22] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
];

/// Parent of each SMPL joint (−1 for the pelvis).
pub const SMPL_PARENTS: [i32; 22] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
];

/// Number of joints J.
pub const J: usize = 22;

/// Each joint's mirror image: left and right swapped, the spine and head kept.
pub const MIRROR: [usize; J] = [
    0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20,
];

/// Lower-body joints (Occ-L masks them).
pub const LOWER_BODY: [usize; 8] = [1, 2, 4, 5, 7, 8, 10, 11];

/// Ankles, for foot skating.
pub const ANKLES: [usize; 2] = [7, 8];

/// Toes (SMPL's feet), for foot skating and ground penetration.
pub const TOES: [usize; 2] = [10, 11];

/// Pelvis and hips: the reference frame needs them observed.
pub const PELVIS: usize = 0;
/// Left hip.
pub const LEFT_HIP: usize = 1;
/// Right hip.
pub const RIGHT_HIP: usize = 2;
/// Left shoulder (the canonical frame's fallback when the hips are unseen).
pub const LEFT_SHOULDER: usize = 16;
/// Right shoulder.
pub const RIGHT_SHOULDER: usize = 17;

/// Where one SMPL joint comes from in the source skeleton.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A source joint's position.
    Joint(String),
    /// `from + t·(to − from)`.
    Lerp {
        /// Start joint.
        from: String,
        /// End joint.
        to: String,
        /// Fraction.
        t: f64,
    },
}

/// A map from a source skeleton to SMPL-22, with the source's units and axes.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMap {
    /// Metres per source unit.
    pub units: f64,
    /// For each output axis (x, y, z up): the source axis and its sign.
    pub axes: [(usize, f64); 3],
    /// One source per SMPL joint, in SMPL order.
    pub sources: Vec<Source>,
}

/// A problem with a joint map.
#[derive(Debug, thiserror::Error)]
#[error("joint map {map}: {problems:?}")]
pub struct MapError {
    /// The map's name.
    pub map: String,
    /// Every problem (line and what).
    pub problems: Vec<String>,
}

impl JointMap {
    /// The Bandai Namco map of SPEC §7.
    pub fn bandai() -> Self {
        Self::parse("bandai", include_str!("maps/bandai.map"))
            .expect("the shipped Bandai map parses")
    }

    /// Parse a map file.
    pub fn parse(name: &str, text: &str) -> Result<Self, MapError> {
        let mut problems = Vec::new();
        let mut units = 1.0;
        let mut axes = [(0, 1.0), (1, 1.0), (2, 1.0)];
        let mut sources: Vec<Option<Source>> = vec![None; J];
        for (n, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let Some((key, value)) = line.split_once(':') else {
                problems.push(format!("line {}: expected `key: value`", n + 1));
                continue;
            };
            let (key, value) = (key.trim(), value.trim());
            let toks: Vec<&str> = value.split_whitespace().collect();
            match key {
                "units" => match value.parse::<f64>() {
                    Ok(u) if u > 0.0 => units = u,
                    _ => problems.push(format!(
                        "line {}: units {value:?} must be a positive number",
                        n + 1
                    )),
                },
                "axes" => {
                    let parsed: Option<Vec<(usize, f64)>> = toks
                        .iter()
                        .map(|t| {
                            let (sign, axis) = t.strip_prefix('-').map_or((1.0, *t), |a| (-1.0, a));
                            let i = ["x", "y", "z"].iter().position(|a| *a == axis)?;
                            Some((i, sign))
                        })
                        .collect();
                    match parsed {
                        Some(v)
                            if v.len() == 3
                                && v.iter()
                                    .map(|a| a.0)
                                    .collect::<std::collections::BTreeSet<_>>()
                                    .len()
                                    == 3 =>
                        {
                            axes = [v[0], v[1], v[2]];
                        }
                        _ => problems.push(format!(
                            "line {}: axes {value:?} must be a permutation of x y z with signs",
                            n + 1
                        )),
                    }
                }
                smpl => {
                    let Some(j) = SMPL_JOINTS.iter().position(|s| *s == smpl) else {
                        problems.push(format!(
                            "line {}: {smpl:?} is not an SMPL joint name",
                            n + 1
                        ));
                        continue;
                    };
                    let src = match toks.as_slice() {
                        [one] => Some(Source::Joint(one.to_string())),
                        ["lerp", a, b, t] => t.parse().ok().map(|t| Source::Lerp {
                            from: a.to_string(),
                            to: b.to_string(),
                            t,
                        }),
                        _ => None,
                    };
                    match src {
                        Some(s) if sources[j].is_none() => sources[j] = Some(s),
                        Some(_) => problems.push(format!("line {}: {smpl} is mapped twice", n + 1)),
                        None => problems.push(format!(
                            "line {}: {value:?} is neither `Joint` nor `lerp A B t`",
                            n + 1
                        )),
                    }
                }
            }
        }
        for (j, s) in sources.iter().enumerate() {
            if s.is_none() {
                problems.push(format!("no source for SMPL joint {}", SMPL_JOINTS[j]));
            }
        }
        if !problems.is_empty() {
            return Err(MapError {
                map: name.into(),
                problems,
            });
        }
        Ok(JointMap {
            units,
            axes,
            sources: sources.into_iter().map(Option::unwrap).collect(),
        })
    }

    /// Source joint names the map needs.
    pub fn needed(&self) -> Vec<&str> {
        let mut v = Vec::new();
        for s in &self.sources {
            match s {
                Source::Joint(a) => v.push(a.as_str()),
                Source::Lerp { from, to, .. } => {
                    v.push(from.as_str());
                    v.push(to.as_str());
                }
            }
        }
        v
    }

    /// Convert a source-frame point to metres, z up.
    pub fn convert(&self, p: glam::DVec3) -> glam::DVec3 {
        let c = |k: usize| self.axes[k].1 * p[self.axes[k].0] * self.units;
        glam::DVec3::new(c(0), c(1), c(2))
    }
}
