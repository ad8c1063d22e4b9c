//! Closed-loop evaluation over many episodes (the paper's Table III): each episode replays a
//! clip drawn by seed from a random start frame, with optional observation noise through
//! forward kinematics, and flies the MAV from a start to a goal around the human with a
//! planner; [`Summary`] aggregates the outcomes.

use super::mav::MavModel;
use super::mpc::Joints;
use super::sim::{percentile, run_episode, sample_start_goal, Episode, Planner, SimSettings};
use crate::motion::clip::{MotionError, SkeletalClip};
use crate::motion::protocol::{uniform, GaussianPoseNoise};

/// What to run.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeSettings {
    /// Episodes.
    pub episodes: usize,
    /// Seed of the clip, start frame, start/goal and noise draws.
    pub seed: u64,
    /// Observation noise level k (0 for none).
    pub noise: f64,
    /// The closed loop's settings.
    pub sim: SimSettings,
}

/// One flown episode, with the clip and the human motion it replayed.
#[derive(Debug, Clone)]
pub struct EpisodeRun {
    /// The clip.
    pub clip: String,
    /// The outcome.
    pub episode: Episode,
    /// The human as replayed (from the start frame on).
    pub human: Vec<Joints>,
}

/// Fly `s.episodes` episodes with `planner` over `clips` (drawn by seed); `each` is called after
/// every episode. Clips must be longer than 4 s (the caller filters them).
pub fn run_episodes(
    planner: &mut dyn Planner,
    model: &MavModel,
    clips: &[&SkeletalClip],
    s: &EpisodeSettings,
    mut each: impl FnMut(usize, &EpisodeRun),
) -> Result<Vec<EpisodeRun>, MotionError> {
    if clips.is_empty() {
        return Err(MotionError::File {
            file: "episodes".into(),
            message: "no clip to replay".into(),
        });
    }
    let mut out = Vec::with_capacity(s.episodes);
    for e in 0..s.episodes {
        let clip = clips[(uniform(s.seed, e as u64, 1, 0) * clips.len() as f64) as usize];
        let joints = clip.joints(None)?;
        let room = joints.len().saturating_sub(s.sim.max_steps + 1);
        let start_frame = (uniform(s.seed, e as u64, 2, 0) * (room + 1) as f64) as usize;
        let human: Vec<Joints> = joints[start_frame..].to_vec();
        // Observation noise of level k through forward kinematics, as in the tracking protocols.
        let noisy = if s.noise > 0.0 {
            let mut n = GaussianPoseNoise {
                level: s.noise,
                seed: s.seed ^ e as u64,
                units_per_metre: 1.0 / clip.map().units,
            };
            Some(clip.joints(Some(&mut n))?[start_frame..].to_vec())
        } else {
            None
        };
        let (start, goal) = sample_start_goal(&human[0], s.seed ^ (e as u64) << 20, s.sim.margin);
        let mut ep = run_episode(
            planner,
            model,
            &human,
            noisy.as_deref(),
            start,
            goal,
            &s.sim,
        );
        ep.human_start = start_frame;
        let run = EpisodeRun {
            clip: clip.file.clone(),
            episode: ep,
            human,
        };
        each(e, &run);
        out.push(run);
    }
    Ok(out)
}

/// The outcomes of a set of episodes, as a row of Table III.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// The planner.
    pub planner: String,
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes without a failure, percent.
    pub collision_free_percent: f64,
    /// Episodes that reached the goal.
    pub reached_goal: usize,
    /// Time to goal percentiles 25/50/75 over the episodes that reached it, seconds.
    pub time_to_goal: [Option<f64>; 3],
    /// Mean planning time per step, milliseconds.
    pub planning_ms_per_step: f64,
}

impl Summary {
    /// Aggregate `runs` flown by `planner`.
    pub fn of(planner: &str, runs: &[EpisodeRun]) -> Self {
        let n = runs.len();
        let safe = runs.iter().filter(|r| r.episode.safe).count();
        let mut ttg: Vec<f64> = runs.iter().filter_map(|r| r.episode.time_to_goal).collect();
        ttg.sort_by(f64::total_cmp);
        Summary {
            planner: planner.into(),
            episodes: n,
            collision_free_percent: 100.0 * safe as f64 / n.max(1) as f64,
            reached_goal: ttg.len(),
            time_to_goal: [25.0, 50.0, 75.0].map(|q| percentile(&ttg, q)),
            planning_ms_per_step: 1e3 * runs.iter().map(|r| r.episode.solver_time).sum::<f64>()
                / n.max(1) as f64,
        }
    }

    /// The Markdown table of this row.
    pub fn markdown(&self) -> String {
        let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.1}"));
        format!(
            "| Planner | episodes | collision-free | reached goal | time-to-goal p25 / p50 / p75 (s) | planning ms/step |\n|---|---|---|---|---|---|\n| {} | {} | {:.0} % | {} | {} / {} / {} | {:.1} |\n",
            self.planner,
            self.episodes,
            self.collision_free_percent,
            self.reached_goal,
            f(self.time_to_goal[0]),
            f(self.time_to_goal[1]),
            f(self.time_to_goal[2]),
            self.planning_ms_per_step
        )
    }
}
