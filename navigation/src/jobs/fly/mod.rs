//! Closed-loop MAV episodes among replayed people, every planner on the same episodes (the
//! paper's Tables III and IV), with pictures: [`FlyJob::run`], behind `humanflow fly`. The rows
//! and their planners are in `choices`, the record and pictures in `record`.

use std::path::PathBuf;

use humanflow::motion::window::Frame;
use humanflow::weights::Weights;
use humanflow_lab::inputs::{self, load_weights, weights_mean_pose};
use humanflow_lab::provenance::MotionDigests;
use humanflow_lab::report::Report;

use super::bad;
use crate::episodes::{
    draw_episodes, draw_episodes_in_the_way, fly, EpisodeSettings, EpisodeSetup, PairedTime,
    Scenes, Summary,
};
use crate::mav::{MavModel, MavParams};
pub use crate::planners::Replan;
use crate::sim::{Episode, SimSettings};
use crate::Result;

mod choices;
mod record;

pub use choices::{Check, DrawSet, Fallback, PlannerKind};

/// What to fly; the fields are `fly`'s flags.
#[derive(Debug, Clone)]
pub struct FlyJob {
    /// The rows, each flying the same episodes.
    pub planners: Vec<PlannerKind>,
    /// Episodes.
    pub episodes: usize,
    /// Seed of clips, start frames, scenes, starts, goals and noise.
    pub seed: u64,
    /// A BVH clip or a folder of them, or the folder a split's names are relative to.
    pub data: PathBuf,
    /// A split file: its validation clips are replayed.
    pub split: Option<PathBuf>,
    /// Metres kept beyond the 0.5 m collision distance from the body.
    pub body_buffer: f64,
    /// Steps (0.1 s) before an episode times out.
    pub max_steps: usize,
    /// Observation noise level of the person as the planner sees them.
    pub noise: f64,
    /// The body hides joints from the MAV.
    pub occlusion: bool,
    /// Scenes around the motion (room scans or walls and boxes), else open space.
    pub scenes: bool,
    /// Room scans to place around the motion.
    pub rooms: Vec<PathBuf>,
    /// Probability that a scene is a placed room scan.
    pub p_room: f64,
    /// Motion-model weights (forecasts, and the policy's encoders).
    pub weights: PathBuf,
    /// Policy files, one row each.
    pub policy: Vec<PathBuf>,
    /// Human futures of the scenario planner.
    pub samples: usize,
    /// Control sequences the policy draws per step, one row each.
    pub policy_samples: Vec<usize>,
    /// How the one-draw rows (the policy alone) replan, one row each.
    pub policy_replan: Vec<Replan>,
    /// Fallbacks of the best-of-K rows, one row each.
    pub policy_fallback: Vec<Fallback>,
    /// Checks of the best-of-K rows, one row each.
    pub policy_check: Vec<Check>,
    /// Speed bound of the person's body points (m/s).
    pub human_speed: f64,
    /// Seconds over which the reachable check verifies a candidate.
    pub verify_horizon: f64,
    /// The reachable check bounds joints through their bones.
    pub reach_through_bones: bool,
    /// The reachable check's bound is at least this times the fastest seen speed.
    pub observed_speed_margin: f64,
    /// Only episodes with the person in the way.
    pub in_the_way: bool,
    /// Episodes to draw.
    pub draw: DrawSet,
    /// Output folder.
    pub output: PathBuf,
}

/// The flights' table, record and pictures.
#[derive(Debug, Clone)]
pub struct FlyRun {
    /// The table (and the paired time-to-goal table), Markdown.
    pub markdown: String,
    /// The files written: JSON, Markdown.
    pub written: [PathBuf; 2],
    /// Episodes drawn (pictures and their `.npz`).
    pub pictures: usize,
    /// The stem of every file, under the output folder.
    pub stem: PathBuf,
}

/// The motion weights a job reads once: for the mean pose, every model row and the policies'
/// check.
struct Motion {
    weights: Weights,
    mean: Frame,
}

/// Each element of `values` once, or an error naming the flag.
fn each_once<T: PartialEq + Copy>(
    flag: &str,
    values: &[T],
    name: impl Fn(T) -> String,
) -> Result<()> {
    for (i, v) in values.iter().enumerate() {
        if values[..i].contains(v) {
            return Err(bad(format!(
                "{flag}: {} is given twice (each once)",
                name(*v)
            )));
        }
    }
    if values.is_empty() {
        return Err(bad(format!("{flag}: give at least one")));
    }
    Ok(())
}
impl FlyJob {
    /// The settings refused before anything is flown, each naming its flag; the verification
    /// horizon in steps.
    fn check(&self) -> Result<usize> {
        if self.episodes == 0 {
            return Err(bad(
                "--episodes 0: a run of no episode measures nothing (≥ 1)",
            ));
        }
        if self.max_steps == 0 {
            return Err(bad("--max-steps 0: an episode needs ≥ 1 step"));
        }
        if !(0.0..=10.0).contains(&self.noise) {
            return Err(bad(format!(
                "--noise {}: the noise level must be in 0..=10",
                self.noise
            )));
        }
        if !(self.body_buffer.is_finite() && self.body_buffer >= 0.0) {
            return Err(bad(format!(
                "--body-buffer {}: metres ≥ 0",
                self.body_buffer
            )));
        }
        if self.samples == 0 {
            return Err(bad("--samples must be ≥ 1"));
        }
        each_once("--planner", &self.planners, |p| p.name().into())?;
        each_once("--policy-samples", &self.policy_samples, |k| k.to_string())?;
        if let Some(k) = self.policy_samples.iter().find(|k| !(1..=256).contains(*k)) {
            return Err(bad(format!("--policy-samples {k}: a count in 1..=256")));
        }
        each_once("--policy-replan", &self.policy_replan, |r| r.name())?;
        if self.policy_replan != [Replan::Every] && !self.policy_samples.contains(&1) {
            return Err(bad(format!(
                "--policy-replan {:?}: only the policy alone (one draw) replans otherwise; add 1 to --policy-samples (now {:?})",
                self.replan_names().join(","),
                self.samples_text()
            )));
        }
        each_once("--policy-fallback", &self.policy_fallback, |f| {
            f.name().into()
        })?;
        each_once("--policy-check", &self.policy_check, |c| c.name().into())?;
        let best_of = self.policy_samples.iter().any(|&k| k > 1);
        let samples = self.samples_text();
        if self.policy_fallback != [Fallback::Compete] && !best_of {
            return Err(bad(format!(
                "--policy-fallback {:?}: only the best-of-K rows have fallbacks; add a count above 1 to --policy-samples (now {samples:?})",
                self.fallback_names().join(",")
            )));
        }
        if self.policy_check != [Check::Reachable] && !best_of {
            return Err(bad(format!(
                "--policy-check {:?}: only the best-of-K rows check candidates; add a count above 1 to --policy-samples (now {samples:?})",
                self.check_names().join(",")
            )));
        }
        if !(self.human_speed.is_finite() && self.human_speed > 0.0) {
            return Err(bad(format!("--human-speed {}: m/s > 0", self.human_speed)));
        }
        if !(self.observed_speed_margin.is_finite() && self.observed_speed_margin >= 0.0) {
            return Err(bad(format!(
                "--observed-speed-margin {}: must be finite and ≥ 0",
                self.observed_speed_margin
            )));
        }
        let (horizon, dt) = (SimSettings::default().horizon, MavParams::default().dt);
        let steps = (self.verify_horizon / dt).round();
        if !(self.verify_horizon.is_finite()
            && steps >= 1.0
            && steps <= horizon as f64
            && (steps * dt - self.verify_horizon).abs() < 1e-9)
        {
            return Err(bad(format!(
                "--verify-horizon {}: seconds, a multiple of the {dt} s step from {dt} to the {} s horizon",
                self.verify_horizon,
                horizon as f64 * dt
            )));
        }
        if !(0.0..=1.0).contains(&self.p_room) {
            return Err(bad(format!(
                "--p-room {}: a probability is in 0..=1",
                self.p_room
            )));
        }
        Ok(steps as usize)
    }

    fn samples_text(&self) -> String {
        let k: Vec<String> = self.policy_samples.iter().map(|k| k.to_string()).collect();
        k.join(",")
    }
    fn replan_names(&self) -> Vec<String> {
        self.policy_replan.iter().map(|r| r.name()).collect()
    }
    fn fallback_names(&self) -> Vec<&'static str> {
        self.policy_fallback.iter().map(|f| f.name()).collect()
    }
    fn check_names(&self) -> Vec<&'static str> {
        self.policy_check.iter().map(|c| c.name()).collect()
    }
    fn has(&self, kind: PlannerKind) -> bool {
        self.planners.contains(&kind)
    }
    fn needs_motion(&self) -> bool {
        self.planners.iter().any(|p| p.needs_motion())
    }

    /// The clips flown (their folder, the clips, and their names) or an error saying why none.
    fn clips(
        &self,
        report: &dyn Report,
    ) -> Result<(Vec<humanflow::motion::clip::SkeletalClip>, Vec<String>)> {
        let (base, names) = match &self.split {
            Some(path) => (
                self.data.clone(),
                humanflow_lab::split::Split::load(path)?.0.val,
            ),
            None => inputs::skeletal_clips_under(&self.data, "fly replays skeletal clips")?,
        };
        let (clips, left) = inputs::load_clips(&base, &names, report);
        let used: Vec<String> = names
            .into_iter()
            .filter(|n| !left.iter().any(|l| &l.clip == n))
            .collect();
        for l in &left {
            report.say(&format!("left out: {}: {}", l.clip, l.reason));
        }
        if clips.is_empty() {
            return Err(bad(match &self.split {
                Some(path) => format!(
                    "no validation clip of {} loaded from {}",
                    path.display(),
                    self.data.display()
                ),
                None => format!("no BVH clip loaded from {}", self.data.display()),
            }));
        }
        Ok((clips, used))
    }

    /// Fly every row on the same episodes; write the table, the record and the pictures.
    pub fn run(&self, report: &dyn Report) -> Result<FlyRun> {
        let verify_steps = self.check()?;
        let (clips, clips_used) = self.clips(report)?;
        let rooms = if self.scenes {
            inputs::load_rooms(&self.rooms, report)?
        } else {
            Vec::new()
        };
        let scenes = if self.scenes {
            Scenes::Around {
                rooms: &rooms,
                settings: humanflow_lab::synth::SceneSettings {
                    p_room: self.p_room,
                    ..Default::default()
                },
            }
        } else {
            Scenes::None
        };
        let sim = SimSettings {
            max_steps: self.max_steps,
            body_buffer: self.body_buffer,
            occlusion: self.occlusion,
            human_speed: self.human_speed,
            verify_horizon: verify_steps,
            reach_through_bones: self.reach_through_bones,
            observed_speed_margin: self.observed_speed_margin,
            ..SimSettings::default()
        };
        let settings = EpisodeSettings {
            episodes: self.episodes,
            seed: self.seed,
            noise: self.noise,
            scenes,
            sim,
        };
        let clip_refs: Vec<_> = clips.iter().collect();
        let model = MavModel::new(MavParams::default());
        let (setups, drawn) = if self.in_the_way {
            let stage = report.stage(
                "episodes with the person in the way (kept of the drawn)",
                self.episodes as u64,
            );
            let found = draw_episodes_in_the_way(&clip_refs, &settings, &model, |_, kept| {
                stage.set(kept as u64)
            })?;
            drop(stage);
            report.say(&format!(
                "{} episodes with the person in the way, of {} drawn",
                found.setups.len(),
                found.drawn
            ));
            (found.setups, found.drawn)
        } else {
            (draw_episodes(&clip_refs, &settings)?, self.episodes)
        };
        let indices: Vec<usize> = setups.iter().map(|s| s.index).collect();
        self.draw.check(&indices)?;
        // The motion weights, read once for the mean pose and every model-based row; their
        // digests, for checking every policy row against.
        let motion = if self.needs_motion() {
            let weights = load_weights(&self.weights, report)?;
            let mean = weights_mean_pose(&weights, &self.weights)?;
            Some(Motion { weights, mean })
        } else {
            None
        };
        let digests = motion
            .as_ref()
            .filter(|_| self.has(PlannerKind::Policy))
            .map(|m| MotionDigests::of(&self.weights, &m.weights));
        let mut rows = Vec::new();
        let mut flown: Vec<(String, String, Vec<Episode>)> = Vec::new();
        for row in self.rows() {
            let mut p = self.planner(&row, motion.as_ref(), digests.as_ref(), report)?;
            let name = &row.label;
            let stage = report.stage(&format!("{name}: episodes"), setups.len() as u64);
            // The reference row flies the same episodes with nobody in the way.
            let empty: Vec<EpisodeSetup>;
            let flies = if row.kind == PlannerKind::NoHuman {
                empty = setups.iter().map(EpisodeSetup::without_human).collect();
                &empty
            } else {
                &setups
            };
            let episodes = fly(p.as_mut(), &model, flies, &sim, |setup, ep| {
                if let Some(c) = &ep.collision {
                    stage.say(&format!(
                        "{name}: episode {} ({}): {c}",
                        setup.index, setup.clip
                    ));
                }
                stage.inc(1);
            })?;
            drop(stage);
            let full = match row.policy {
                Some(f) if self.policy.len() > 1 => {
                    format!("{} — {}", p.name(), record::file_label(f))
                }
                _ if row.kind == PlannerKind::NoHuman => {
                    format!("{}, nobody in the way (reference)", p.name())
                }
                _ => p.name(),
            };
            rows.push(Summary::of(&full, &episodes));
            flown.push((row.label.clone(), full, episodes));
        }
        let mut md = Summary::table(&rows);
        // Time-to-goal of every other row against the first on the episodes both reached: the
        // medians above are over different episodes.
        let mut paired = Vec::new();
        if let Some(((_, first, first_eps), rest)) = flown.split_first() {
            for (_, full, eps) in rest {
                paired.push(PairedTime::of((first, first_eps), (full, eps))?);
            }
        }
        if !paired.is_empty() {
            md += "\nTime-to-goal on the episodes that both rows reached the goal in, against the first row:\n\n";
            md += &PairedTime::table(&paired);
        }
        self.write(record::Flown {
            markdown: md,
            clips_used,
            sim,
            flown,
            rows,
            paired,
            drawn,
            setups,
            dt: model.params.dt,
        })
    }
}
