//! BVH motion capture files (plain or `.bvh.gz`): the hierarchy, every channel of every frame,
//! and forward kinematics.
//!
//! Channels may come in any order; a joint's position channels, when present, replace its
//! OFFSET (as in the Bandai Namco files). Rotations compose in the order the channels list them
//! (`Zrotation Xrotation Yrotation` is R = Rz·Rx·Ry), each about the joint's local axes.
//! Malformed files give a [`BvhError`] naming the file and the line (or frame and column).

use std::path::Path;

use glam::{DMat3, DVec3};

/// A problem with a BVH file, with where it is.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    /// The file cannot be read (or un-gzipped).
    #[error("{file}: {message}")]
    Io {
        /// File.
        file: String,
        /// What went wrong.
        message: String,
    },
    /// The hierarchy or header is malformed.
    #[error("{file}:{line}: {message}")]
    Syntax {
        /// File.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A frame of the motion section is malformed.
    #[error("{file}:{line}: frame {frame}: {message}")]
    Frame {
        /// File.
        file: String,
        /// 1-based line.
        line: usize,
        /// 0-based frame.
        frame: usize,
        /// What is wrong.
        message: String,
    },
}

/// One channel of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Translation along x, y or z (0, 1, 2).
    Position(usize),
    /// Rotation about x, y or z (0, 1, 2), in degrees.
    Rotation(usize),
}

/// A joint of the hierarchy.
#[derive(Debug, Clone)]
pub struct Joint {
    /// Name.
    pub name: String,
    /// Parent index (None for the root).
    pub parent: Option<usize>,
    /// OFFSET from the parent, file units.
    pub offset: DVec3,
    /// Channels, in file order.
    pub channels: Vec<Channel>,
    /// Index of the joint's first channel in a frame.
    pub first_channel: usize,
}

/// A parsed BVH file.
#[derive(Debug, Clone)]
pub struct Bvh {
    /// Joints in file order (parents before children). End Sites are not joints.
    pub joints: Vec<Joint>,
    /// Seconds per frame.
    pub frame_time: f64,
    /// Every channel value, frame-major: `frames × channels`.
    pub values: Vec<f64>,
    /// Channels per frame.
    pub channels: usize,
}

/// The longest frame time read, in seconds: slower than 1 frame per second is not motion
/// capture, and resampling it to 10 fps would multiply the frames without bound.
pub const MAX_FRAME_TIME: f64 = 1.0;

fn rotation(axis: usize, degrees: f64) -> DMat3 {
    let a = degrees.to_radians();
    match axis {
        0 => DMat3::from_rotation_x(a),
        1 => DMat3::from_rotation_y(a),
        _ => DMat3::from_rotation_z(a),
    }
}

impl Bvh {
    /// Read a `.bvh` or `.bvh.gz` file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, BvhError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let io = |message: String| BvhError::Io {
            file: file.clone(),
            message,
        };
        let bytes = crate::io::read_file(path).map_err(io)?;
        let text = String::from_utf8(bytes).map_err(|e| io(format!("not UTF-8 text: {e}")))?;
        Self::parse(&file, &text)
    }

    /// Parse BVH text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Self, BvhError> {
        let syntax = |line: usize, message: String| BvhError::Syntax {
            file: file.into(),
            line,
            message,
        };
        let lines: Vec<&str> = text.lines().collect();
        let mut i = 0;
        let next_nonempty = |i: &mut usize| -> Option<(usize, Vec<&str>)> {
            while *i < lines.len() {
                let toks: Vec<&str> = lines[*i].split_whitespace().collect();
                *i += 1;
                if !toks.is_empty() {
                    return Some((*i, toks));
                }
            }
            None
        };
        match next_nonempty(&mut i) {
            Some((_, t)) if t[0] == "HIERARCHY" => {}
            Some((l, t)) => return Err(syntax(l, format!("expected HIERARCHY, found {:?}", t[0]))),
            None => return Err(syntax(1, "empty file".into())),
        }
        let mut joints: Vec<Joint> = Vec::new();
        // Stack of open blocks: Some(joint index) or None for an End Site.
        let mut stack: Vec<Option<usize>> = Vec::new();
        let mut pending: Option<(String, bool)> = None; // a joint (or End Site) awaiting its `{`
        let mut channels = 0usize;
        let mut saw_root = false;
        loop {
            let Some((l, t)) = next_nonempty(&mut i) else {
                return Err(syntax(
                    lines.len(),
                    "file ends inside the hierarchy (no MOTION section)".into(),
                ));
            };
            match t[0] {
                "ROOT" | "JOINT" => {
                    if t[0] == "ROOT" && (saw_root || !stack.is_empty()) {
                        return Err(syntax(l, "a second ROOT, or ROOT inside a joint".into()));
                    }
                    if t[0] == "JOINT" && stack.last().copied().flatten().is_none() {
                        return Err(syntax(l, "JOINT outside a joint block".into()));
                    }
                    let name = t
                        .get(1)
                        .ok_or_else(|| syntax(l, format!("{} without a name", t[0])))?;
                    saw_root = true;
                    pending = Some((name.to_string(), true));
                }
                "End" => {
                    if stack.last().copied().flatten().is_none() {
                        return Err(syntax(l, "End Site outside a joint block".into()));
                    }
                    pending = Some((String::new(), false));
                }
                "{" => match pending.take() {
                    Some((name, true)) => {
                        if joints.iter().any(|j| j.name == name) {
                            return Err(syntax(l, format!("joint name {name:?} is used twice")));
                        }
                        joints.push(Joint {
                            name,
                            parent: stack.last().copied().flatten(),
                            offset: DVec3::ZERO,
                            channels: Vec::new(),
                            first_channel: channels,
                        });
                        stack.push(Some(joints.len() - 1));
                    }
                    Some((_, false)) => stack.push(None),
                    None => {
                        return Err(syntax(
                            l,
                            "`{` without ROOT, JOINT or End Site before it".into(),
                        ))
                    }
                },
                "}" => {
                    if stack.pop().is_none() {
                        return Err(syntax(l, "unbalanced `}`".into()));
                    }
                }
                "OFFSET" => {
                    if t.len() != 4 {
                        return Err(syntax(
                            l,
                            format!("OFFSET needs 3 numbers, found {}", t.len() - 1),
                        ));
                    }
                    let v: Vec<f64> = t[1..]
                        .iter()
                        .map(|s| {
                            s.parse::<f64>().map_err(|_| {
                                syntax(l, format!("OFFSET value {s:?} is not a number"))
                            })
                        })
                        .collect::<Result<_, _>>()?;
                    if let Some(Some(j)) = stack.last() {
                        joints[*j].offset = DVec3::new(v[0], v[1], v[2]);
                    } else if stack.is_empty() {
                        return Err(syntax(l, "OFFSET outside a block".into()));
                    }
                }
                "CHANNELS" => {
                    let Some(Some(j)) = stack.last().copied() else {
                        return Err(syntax(l, "CHANNELS outside a joint".into()));
                    };
                    let n: usize = t
                        .get(1)
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| syntax(l, "CHANNELS needs a count".into()))?;
                    if t.len().checked_sub(2) != Some(n) {
                        return Err(syntax(
                            l,
                            format!("CHANNELS says {n} but lists {}", t.len() - 2),
                        ));
                    }
                    let mut ch = Vec::with_capacity(n);
                    for name in &t[2..] {
                        ch.push(match name.to_ascii_lowercase().as_str() {
                            "xposition" => Channel::Position(0),
                            "yposition" => Channel::Position(1),
                            "zposition" => Channel::Position(2),
                            "xrotation" => Channel::Rotation(0),
                            "yrotation" => Channel::Rotation(1),
                            "zrotation" => Channel::Rotation(2),
                            _ => return Err(syntax(l, format!("unknown channel {name:?}"))),
                        });
                    }
                    joints[j].first_channel = channels;
                    channels += n;
                    joints[j].channels = ch;
                }
                "MOTION" => {
                    if !stack.is_empty() {
                        return Err(syntax(
                            l,
                            format!(
                                "MOTION inside the hierarchy ({} block(s) still open)",
                                stack.len()
                            ),
                        ));
                    }
                    break;
                }
                other => return Err(syntax(l, format!("unexpected {other:?} in the hierarchy"))),
            }
        }
        if joints.is_empty() {
            return Err(syntax(i, "the hierarchy has no joint".into()));
        }
        let (l, t) =
            next_nonempty(&mut i).ok_or_else(|| syntax(i, "MOTION without Frames".into()))?;
        if t.len() != 2 || t[0] != "Frames:" {
            return Err(syntax(
                l,
                format!("expected `Frames: N`, found {:?}", lines[l - 1].trim()),
            ));
        }
        let frames: usize = t[1]
            .parse()
            .map_err(|_| syntax(l, format!("frame count {:?} is not a number", t[1])))?;
        if frames == 0 {
            return Err(syntax(l, "the file declares 0 frames (`Frames: 0`)".into()));
        }
        if channels == 0 {
            return Err(syntax(l, "the hierarchy has no CHANNELS".into()));
        }
        // Every frame is a line of its own: a count above the lines left is a lie, refused
        // before anything is allocated for it.
        let lines_left = lines.len().saturating_sub(i);
        if frames > lines_left {
            return Err(syntax(
                l,
                format!("`Frames: {frames}` but only {lines_left} line(s) follow"),
            ));
        }
        let (l, t) =
            next_nonempty(&mut i).ok_or_else(|| syntax(i, "MOTION without Frame Time".into()))?;
        if t.len() != 3 || t[0] != "Frame" || t[1] != "Time:" {
            return Err(syntax(
                l,
                format!("expected `Frame Time: S`, found {:?}", lines[l - 1].trim()),
            ));
        }
        let frame_time: f64 = t[2]
            .parse()
            .map_err(|_| syntax(l, format!("frame time {:?} is not a number", t[2])))?;
        if !(frame_time > 0.0 && frame_time <= MAX_FRAME_TIME) {
            return Err(syntax(
                l,
                format!("frame time {frame_time} s must be in (0, {MAX_FRAME_TIME}] (1 frame per second or faster)"),
            ));
        }
        let mut values = Vec::with_capacity(frames.saturating_mul(channels).min(text.len()));
        for f in 0..frames {
            let Some((l, t)) = next_nonempty(&mut i) else {
                return Err(BvhError::Frame {
                    file: file.into(),
                    line: lines.len(),
                    frame: f,
                    message: format!("the file ends after {f} of the {frames} frames it declares"),
                });
            };
            if t.len() != channels {
                return Err(BvhError::Frame {
                    file: file.into(),
                    line: l,
                    frame: f,
                    message: format!("{} values, the hierarchy has {channels} channels", t.len()),
                });
            }
            for (c, s) in t.iter().enumerate() {
                let v: f64 = s.parse().map_err(|_| BvhError::Frame {
                    file: file.into(),
                    line: l,
                    frame: f,
                    message: format!("value {s:?} in column {} is not a number", c + 1),
                })?;
                if !v.is_finite() {
                    return Err(BvhError::Frame {
                        file: file.into(),
                        line: l,
                        frame: f,
                        message: format!("value {s:?} in column {} is not finite", c + 1),
                    });
                }
                values.push(v);
            }
        }
        if let Some((l, _)) = next_nonempty(&mut i) {
            return Err(BvhError::Frame {
                file: file.into(),
                line: l,
                frame: frames,
                message: format!("more frame lines than the {frames} declared"),
            });
        }
        Ok(Bvh {
            joints,
            frame_time,
            values,
            channels,
        })
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.values.len().checked_div(self.channels).unwrap_or(0)
    }

    /// Index of the joint called `name`.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The local (translation, rotation) of every joint at `frame`: the position channels where
    /// present (else OFFSET), and the rotation channels composed in file order.
    pub fn local_pose(&self, frame: usize) -> Vec<(DVec3, DMat3)> {
        let row = &self.values[frame * self.channels..(frame + 1) * self.channels];
        self.joints
            .iter()
            .map(|j| {
                let mut t = j.offset;
                let mut has_pos = [false; 3];
                let mut r = DMat3::IDENTITY;
                for (k, ch) in j.channels.iter().enumerate() {
                    let v = row[j.first_channel + k];
                    match *ch {
                        Channel::Position(a) => {
                            if !has_pos.iter().any(|&h| h) {
                                t = DVec3::ZERO;
                            }
                            has_pos[a] = true;
                            t[a] = v;
                        }
                        Channel::Rotation(a) => r *= rotation(a, v),
                    }
                }
                // A joint with some but not all position channels keeps OFFSET on the others.
                if has_pos.iter().any(|&h| h) {
                    for a in 0..3 {
                        if !has_pos[a] {
                            t[a] = j.offset[a];
                        }
                    }
                }
                (t, r)
            })
            .collect()
    }

    /// Forward kinematics of a local pose: the global position of every joint, file units/axes.
    pub fn forward_kinematics(&self, local: &[(DVec3, DMat3)]) -> Vec<DVec3> {
        let mut rot = vec![DMat3::IDENTITY; self.joints.len()];
        let mut pos = vec![DVec3::ZERO; self.joints.len()];
        for (i, j) in self.joints.iter().enumerate() {
            let (t, r) = local[i];
            match j.parent {
                None => {
                    pos[i] = t;
                    rot[i] = r;
                }
                Some(p) => {
                    pos[i] = pos[p] + rot[p] * t;
                    rot[i] = rot[p] * r;
                }
            }
        }
        pos
    }
}
