//! Closed-loop evaluation over many episodes (the paper's Tables III and IV).
//!
//! [`draw_episodes`] draws the episodes once, by seed, so that every planner flies the same
//! ones: a clip, the human's start frame anywhere in it (after the clip's end the human stands
//! at its last frame), optional observation noise through forward kinematics, a scene around
//! the human's motion (a placed room scan or walls and furniture-sized boxes, the training
//! scenes of the default weights) with its distance field, and a start and goal on opposite
//! sides of the human's path, so that the MAV must cross it, in free space, with the straight
//! line between them clear of the scene (the human is in the way, the scene around it). [`fly`] flies one
//! planner over them and [`Summary`] ([`crate::summary`]) makes its row of the table.

use super::mav::MavModel;
use super::mpc::{body_distance, dist, Joints};
use super::planners::{DcBaseline, DcPlanner};
use super::sim::{run_episode, Episode, EpisodeScene, Planner, SimSettings};
use crate::esdf::Esdf;
pub use crate::summary::{PairedTime, Summary, PAIRED_RESAMPLES};
use humanflow::motion::clip::{MotionError, SkeletalClip};
use humanflow::rng::hashed_uniform as uniform;
use humanflow::scene::grid::{occupancy_from_points, GridSpec};
use humanflow_lab::protocol::GaussianPoseNoise;
use humanflow_lab::synth::{scene_around, RoomScan, SceneSettings};

/// Where the episodes' scenes come from.
#[derive(Debug, Clone, Copy)]
pub enum Scenes<'a> {
    /// Open space: no scene, no ESDF constraint.
    None,
    /// Around each episode's motion: with probability `settings.p_room` one of `rooms` placed
    /// so that the motion stays in free space, else walls and boxes (as the training scenes).
    Around {
        /// Room scans to place (may be empty: boxes only).
        rooms: &'a [RoomScan],
        /// Clearance, room probability, point spacing.
        settings: SceneSettings,
    },
}

/// How the episodes are drawn.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeSettings<'a> {
    /// Episodes.
    pub episodes: usize,
    /// Seed of the clip, start frame, scene, start/goal and noise draws.
    pub seed: u64,
    /// Observation noise level k (0 for none).
    pub noise: f64,
    /// The scenes.
    pub scenes: Scenes<'a>,
    /// The closed loop's settings (horizon, margins, step budget).
    pub sim: SimSettings,
}

/// Voxel edge of the episodes' distance fields, metres.
pub const ESDF_VOXEL: f64 = 0.1;
/// How far from the human's path the start and goal lie, metres.
pub const START_GOAL_DISTANCE: [f64; 2] = [2.0, 3.5];
/// Extra room a start or goal keeps beyond the safety distances, metres.
const CLEAR: f64 = 0.3;
/// Draws tried per episode before giving up.
const DRAWS: u64 = 40;

/// One drawn episode: what every planner flies.
#[derive(Debug, Clone)]
pub struct EpisodeSetup {
    /// Index of the episode.
    pub index: usize,
    /// The clip's file.
    pub clip: String,
    /// The human's first frame in the clip.
    pub human_start: usize,
    /// The human from that frame to the clip's end (world frame, 10 fps).
    pub human: Vec<Joints>,
    /// The human as the planner observes it (with noise), as long as `human`; `None` when the
    /// planner sees the truth.
    pub observed: Option<Vec<Joints>>,
    /// The scene, if any.
    pub scene: Option<EpisodeScene>,
    /// MAV start (at rest).
    pub start: [f64; 3],
    /// Goal.
    pub goal: [f64; 3],
    /// Draws it took to find a start and goal in free space (1 = the first).
    pub draws: u64,
}

/// How far [`EpisodeSetup::without_human`] lifts the human out of the way, metres: beyond any
/// flight's reach, so that no distance constraint binds and no collision can happen.
pub const OUT_OF_REACH: f64 = 1.0e4;

impl EpisodeSetup {
    /// The human at step `k` (standing at the last frame after the clip's end).
    pub fn human_at(&self, k: usize) -> &Joints {
        &self.human[k.min(self.human.len() - 1)]
    }

    /// The same episode (clip, scene, start, goal) with the human, as it is and as the
    /// planner observes it, lifted [`OUT_OF_REACH`] metres up: what a planner flies when nobody
    /// is in the way. DC-static's time-to-goal on it is the reference for the time the planners
    /// among people lose to them (not a lower bound: the MPC's goal cost is not minimum-time).
    pub fn without_human(&self) -> EpisodeSetup {
        let lift = |frames: &[Joints]| -> Vec<Joints> {
            frames
                .iter()
                .map(|f| f.map(|p| [p[0], p[1], p[2] + OUT_OF_REACH]))
                .collect()
        };
        EpisodeSetup {
            human: lift(&self.human),
            observed: self.observed.as_deref().map(lift),
            ..self.clone()
        }
    }
}

fn episode_error(index: usize, message: String) -> MotionError {
    MotionError::File {
        file: format!("episode {index}"),
        message,
    }
}

/// The distance field of `points` over a box around the joints of `frames` (padded by `pad`
/// metres), from 0.3 m under the floor to 3 m.
pub fn esdf_around(points: &[[f64; 3]], frames: &[Joints], pad: f64) -> Esdf {
    let area = frames.iter().flatten();
    let lo = [0, 1].map(|a| area.clone().map(|p| p[a]).fold(f64::INFINITY, f64::min) - pad);
    let hi = [0, 1].map(|a| area.clone().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max) + pad);
    let spec = GridSpec {
        origin: [lo[0], lo[1], -0.3],
        voxel: ESDF_VOXEL,
        dims: [
            ((hi[0] - lo[0]) / ESDF_VOXEL).ceil() as usize,
            ((hi[1] - lo[1]) / ESDF_VOXEL).ceil() as usize,
            (3.3 / ESDF_VOXEL).ceil() as usize,
        ],
    };
    let pts: Vec<[f32; 3]> = points
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    // Points beyond the box are farther than `pad` from the area: they shape no constraint
    // the MAV meets while it stays in the box.
    let (occupied, _beyond) = occupancy_from_points(&spec, &pts);
    Esdf::new(spec, &occupied)
}

/// A start and goal on opposite sides of the human's path over `frames` (the pelvis's way from
/// the first to the last frame; a random line through the pelvis when it hardly moves), 2–3.5 m
/// from the crossing point, 1–1.8 m high, each at least `margin + 0.3` from the body at every
/// frame and `scene_margin + scene_buffer + 0.3` from the scene, the straight line between
/// them clear of the scene (only the human is in the way).
/// Else why not.
fn start_goal_across(
    frames: &[Joints],
    scene: Option<&EpisodeScene>,
    s: &SimSettings,
    u: impl Fn(u64) -> f64,
) -> Result<([f64; 3], [f64; 3]), &'static str> {
    let first = frames[0][0];
    let last = frames[frames.len() - 1][0];
    let way = [last[0] - first[0], last[1] - first[1]];
    let len = (way[0] * way[0] + way[1] * way[1]).sqrt();
    let along = if len > 0.5 {
        [way[0] / len, way[1] / len]
    } else {
        let a = std::f64::consts::TAU * u(0);
        [a.cos(), a.sin()]
    };
    let normal = [-along[1], along[0]];
    // Cross where the human is during the first half of the path.
    let m = frames[(u(1) * 0.5 * frames.len() as f64) as usize][0];
    let side = if u(2) < 0.5 { 1.0 } else { -1.0 };
    let [r_lo, r_hi] = START_GOAL_DISTANCE;
    let point = |sign: f64, r: f64, a: f64, h: f64| {
        [
            m[0] + sign * side * r * normal[0] + a * along[0],
            m[1] + sign * side * r * normal[1] + a * along[1],
            h,
        ]
    };
    let start = point(
        1.0,
        r_lo + (r_hi - r_lo) * u(3),
        2.0 * u(4) - 1.0,
        1.0 + 0.8 * u(5),
    );
    let goal = point(
        -1.0,
        r_lo + (r_hi - r_lo) * u(6),
        2.0 * u(7) - 1.0,
        1.0 + 0.8 * u(8),
    );
    let why = |p: [f64; 3]| -> Option<&'static str> {
        if frames
            .iter()
            .any(|f| body_distance(p, f) <= s.margin + CLEAR)
        {
            return Some("near the human");
        }
        let sc = scene?;
        if sc.esdf.distance_at(p) <= s.scene_margin + s.scene_buffer + CLEAR {
            return Some("near the scene");
        }
        None
    };
    match (why(start), why(goal)) {
        (None, None) => {}
        (Some(w), _) | (None, Some(w)) => return Err(w),
    }
    // The straight line from start to goal keeps the scene margin: the scene constrains the
    // flight but does not wall the goal off (a wall between them would ask for a global
    // planner, which none of the planners is).
    if let Some(sc) = scene {
        let len = dist(start, goal);
        let n = (len / 0.1).ceil() as usize;
        for i in 0..=n {
            let f = i as f64 / n.max(1) as f64;
            let p = [0, 1, 2].map(|a| start[a] + (goal[a] - start[a]) * f);
            if sc.esdf.distance_at(p) <= s.scene_margin + s.scene_buffer {
                return Err("walled off from the other by the scene");
            }
        }
    }
    Ok((start, goal))
}

/// Draw `s.episodes` episodes over `clips` by seed (see the module). Every clip must have a
/// frame; an episode for which no draw finds a start and goal in free space is an error naming it.
pub fn draw_episodes(
    clips: &[&SkeletalClip],
    s: &EpisodeSettings,
) -> Result<Vec<EpisodeSetup>, MotionError> {
    if clips.is_empty() {
        return Err(episode_error(0, "no clip to replay".into()));
    }
    if s.episodes == 0 {
        return Err(episode_error(0, "0 episodes measure nothing".into()));
    }
    (0..s.episodes).map(|e| draw_episode(clips, s, e)).collect()
}

/// Draw episode `e` of `s` (see [`draw_episodes`]): the same episode whatever else is drawn.
fn draw_episode(
    clips: &[&SkeletalClip],
    s: &EpisodeSettings,
    e: usize,
) -> Result<EpisodeSetup, MotionError> {
    let mut found = None;
    let mut rejected = std::collections::BTreeMap::<&str, usize>::new();
    for draw in 0..DRAWS {
        let u = |c: u64| uniform(s.seed, e as u64, draw, c);
        let clip = clips[((u(1) * clips.len() as f64) as usize).min(clips.len() - 1)];
        let joints = clip.joints(None)?;
        if joints.is_empty() {
            return Err(MotionError::TooShort {
                file: clip.file.clone(),
                frames: 0,
                needed: 1,
            });
        }
        let human_start = ((u(2) * joints.len() as f64) as usize).min(joints.len() - 1);
        let human: Vec<Joints> = joints[human_start..].to_vec();
        // The frames an episode can meet: to the time-out, standing still after the end.
        let steps = s.sim.max_steps + 1;
        let met: Vec<Joints> = (0..steps).map(|k| human[k.min(human.len() - 1)]).collect();
        let scene = match s.scenes {
            Scenes::None => None,
            Scenes::Around { rooms, settings } => {
                // The floor of box scenes reaches past where a start or goal can lie.
                let n = met.len() as f64;
                let c = [0, 1].map(|a| met.iter().map(|f| f[0][a]).sum::<f64>() / n);
                let reach = met
                    .iter()
                    .map(|f| (f[0][0] - c[0]).abs().max((f[0][1] - c[1]).abs()))
                    .fold(0.0, f64::max);
                let settings = SceneSettings {
                    floor_half: settings
                        .floor_half
                        .max(reach + START_GOAL_DISTANCE[1] + 1.5),
                    ..settings
                };
                let sc = scene_around(&met, rooms, &settings, u(3).to_bits());
                let pad = START_GOAL_DISTANCE[1] + 2.0;
                // The distance field from every surface point (the truth the collision check
                // and the constraints use); the points a sensor at the scene's sensor pose
                // sees for the occupancy grids of the models, as the training material.
                let esdf = esdf_around(&sc.points, &met, pad);
                let seen = if sc.kind.starts_with("room") {
                    sc.points.clone()
                } else {
                    sc.visible_points(1.0)
                };
                Some(EpisodeScene {
                    kind: sc.kind,
                    points: seen,
                    sensor: sc.sensor,
                    esdf,
                })
            }
        };
        // The path the MAV crosses: the human's first 6 s.
        let path = &met[..met.len().min(61)];
        let (start, goal) = match start_goal_across(path, scene.as_ref(), &s.sim, |c| u(10 + c)) {
            Ok(p) => p,
            Err(why) => {
                *rejected.entry(why).or_insert(0) += 1;
                continue;
            }
        };
        // Also clear of the human for the rest of the episode at the start (it stays
        // there at first) — checked on every frame above for the path; the rest here.
        if met.iter().any(|f| body_distance(start, f) <= s.sim.margin) {
            *rejected.entry("start met by the human later").or_insert(0) += 1;
            continue;
        }
        let observed = if s.noise > 0.0 {
            let mut n = GaussianPoseNoise {
                level: s.noise,
                seed: s.seed ^ ((e as u64) << 8) ^ draw,
                units_per_metre: 1.0 / clip.map().units,
            };
            Some(clip.joints(Some(&mut n))?[human_start..].to_vec())
        } else {
            None
        };
        found = Some(EpisodeSetup {
            index: e,
            clip: clip.file.clone(),
            human_start,
            human,
            observed,
            scene,
            start,
            goal,
            draws: draw + 1,
        });
        break;
    }
    found.ok_or_else(|| {
        episode_error(
            e,
            format!(
                "{DRAWS} draws found no start and goal in free space on both sides of the human's path (a start or goal {rejected:?})"
            ),
        )
    })
}

/// How close the person comes to the flight that ignores them: DC-static flown on
/// [`EpisodeSetup::without_human`] (the scene only), its positions measured against the
/// person at each step as the closed loop measures them. Below the clearance the planners keep
/// (`sim.margin + sim.body_buffer`), the person is in the way: a planner must go round or wait.
pub fn unobstructed_approach(
    setup: &EpisodeSetup,
    model: &MavModel,
    sim: &SimSettings,
) -> crate::Result<f64> {
    let free = setup.without_human();
    let mut planner = DcPlanner::new(DcBaseline::Static);
    let ep = run_episode(
        &mut planner,
        model,
        &free.human,
        free.observed.as_deref(),
        free.scene.as_ref(),
        free.start,
        free.goal,
        sim,
    )?;
    Ok(ep
        .path
        .iter()
        .enumerate()
        .skip(1)
        .map(|(k, &p)| body_distance(p, setup.human_at(k)))
        .fold(f64::INFINITY, f64::min))
}

/// Episodes in which the person is in the way, and how many were drawn to find them.
#[derive(Debug, Clone)]
pub struct InTheWay {
    /// `settings.episodes` episodes, each keeping the index it was drawn with.
    pub setups: Vec<EpisodeSetup>,
    /// Episodes drawn (indices 0..drawn) to find them.
    pub drawn: usize,
}

/// At most this many draws per episode asked for before [`draw_episodes_in_the_way`] gives up.
pub const IN_THE_WAY_DRAWS: usize = 20;

/// Draw episodes as [`draw_episodes`] (index 0, 1, 2, …) and keep those in which the person is
/// in the way of the flight that ignores them ([`unobstructed_approach`] below the planners'
/// clearance) until `s.episodes` are kept: episodes that measure how a planner gets past a
/// person, which in most of the plain draws nobody has to (the person is elsewhere when the
/// MAV crosses their path). An error after [`IN_THE_WAY_DRAWS`] × `s.episodes` draws.
pub fn draw_episodes_in_the_way(
    clips: &[&SkeletalClip],
    s: &EpisodeSettings,
    model: &MavModel,
    mut progress: impl FnMut(usize, usize),
) -> crate::Result<InTheWay> {
    if clips.is_empty() {
        return Err(episode_error(0, "no clip to replay".into()).into());
    }
    if s.episodes == 0 {
        return Err(episode_error(0, "0 episodes measure nothing".into()).into());
    }
    let clearance = s.sim.margin + s.sim.body_buffer;
    let limit = IN_THE_WAY_DRAWS * s.episodes;
    let mut setups = Vec::with_capacity(s.episodes);
    let mut drawn = 0;
    while setups.len() < s.episodes {
        if drawn == limit {
            return Err(episode_error(
                drawn,
                format!(
                    "{drawn} episodes drawn, {} with the person in the way (within {clearance} m of the unobstructed flight); {} asked for",
                    setups.len(),
                    s.episodes
                ),
            )
            .into());
        }
        let setup = draw_episode(clips, s, drawn)?;
        drawn += 1;
        if unobstructed_approach(&setup, model, &s.sim)? < clearance {
            setups.push(setup);
        }
        progress(drawn, setups.len());
    }
    Ok(InTheWay { setups, drawn })
}

/// Fly `planner` over `setups`; `each` is called after every episode.
pub fn fly(
    planner: &mut dyn Planner,
    model: &MavModel,
    setups: &[EpisodeSetup],
    sim: &SimSettings,
    mut each: impl FnMut(&EpisodeSetup, &Episode),
) -> crate::Result<Vec<Episode>> {
    let mut out = Vec::with_capacity(setups.len());
    for setup in setups {
        let mut ep = run_episode(
            planner,
            model,
            &setup.human,
            setup.observed.as_deref(),
            setup.scene.as_ref(),
            setup.start,
            setup.goal,
            sim,
        )?;
        ep.human_start = setup.human_start;
        each(setup, &ep);
        out.push(ep);
    }
    Ok(out)
}
