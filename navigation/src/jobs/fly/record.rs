//! What `fly` writes: the record of every flight (JSON), the table (Markdown), and a picture
//! with its arrays for each episode asked for.

use std::path::Path;

use humanflow_lab::inputs;
use humanflow_lab::provenance;

use super::{bad, Check, Fallback, FlyJob, FlyRun, PlannerKind, Replan};
use crate::episodes::{EpisodeSetup, PairedTime, Summary};
use crate::sim::{Episode, Outcome, SimSettings};
use crate::Result;

/// What was flown, for the record.
pub(super) struct Flown {
    pub(super) markdown: String,
    pub(super) clips_used: Vec<String>,
    pub(super) sim: SimSettings,
    /// (row label, row name, its episodes).
    pub(super) flown: Vec<(String, String, Vec<Episode>)>,
    pub(super) rows: Vec<Summary>,
    pub(super) paired: Vec<PairedTime>,
    pub(super) drawn: usize,
    pub(super) setups: Vec<EpisodeSetup>,
    pub(super) dt: f64,
}

impl FlyJob {
    /// Write the record, the table and the pictures.
    pub(super) fn write(&self, f: Flown) -> Result<FlyRun> {
        let Flown {
            markdown: md,
            clips_used,
            sim,
            flown,
            rows,
            paired,
            drawn,
            setups,
            dt,
        } = f;
        let first = setups.first().map_or(0, |s| s.index);
        std::fs::create_dir_all(&self.output)
            .map_err(|e| bad(format!("{}: {e}", self.output.display())))?;
        let stem = self.stem(&clips_used, &sim);
        let json = serde_json::json!({
            "command": provenance::command(),
            "planners": flown.iter().map(|(n, full, _)| serde_json::json!({"planner": n, "name": full})).collect::<Vec<_>>(),
            "summary": rows,
            "paired_time_to_goal": paired,
            "seed": self.seed,
            "episodes": self.episodes,
            "in_the_way": self.in_the_way,
            "episodes_drawn": drawn,
            "noise": self.noise,
            "occlusion": self.occlusion,
            "max_steps": self.max_steps,
            "sim": sim,
            "scenes": if self.scenes { "around" } else { "none" },
            "rooms": self.rooms.iter().map(|r| r.display().to_string()).collect::<Vec<_>>(),
            "p_room": self.p_room,
            "samples": self.samples,
            "policy_samples": self.has(PlannerKind::Policy).then_some(&self.policy_samples),
            "policy_fallback": self.has(PlannerKind::Policy).then(|| self.fallback_names()),
            "policy_replan": self.has(PlannerKind::Policy).then(|| self.replan_names()),
            "policy_check": self.has(PlannerKind::Policy).then(|| self.check_names()),
            "weights": self.needs_motion().then(|| provenance::weights(&self.weights)),
            "policy": self.has(PlannerKind::Policy).then(|| self.policy.iter().map(|f| provenance::weights(f)).collect::<Vec<_>>()),
            "data": self.data.display().to_string(),
            "split": self.split.as_ref().map(|p| serde_json::json!({"path": p.display().to_string(), "sha256": provenance::sha256_file(p)})),
            "clips": clips_used,
            "engine": {"version": env!("CARGO_PKG_VERSION")},
            "setups": setups.iter().map(|s| serde_json::json!({
                "episode": s.index, "clip": s.clip, "human_start": s.human_start,
                "start": s.start, "goal": s.goal, "draws": s.draws,
                "scene": s.scene.as_ref().map(|sc| sc.kind.clone()),
            })).collect::<Vec<_>>(),
            "flights": flown.iter().map(|(n, _, eps)| serde_json::json!({"planner": n, "episodes": eps})).collect::<Vec<_>>(),
        });
        let json_path = self.output.join(format!("{stem}.json"));
        let text = serde_json::to_string_pretty(&json).map_err(|e| bad(e.to_string()))?;
        std::fs::write(&json_path, text)
            .map_err(|e| bad(format!("{}: {e}", json_path.display())))?;
        let md_path = self.output.join(format!("{stem}.md"));
        let header = format!(
            "<!-- {} -->\n{} episodes of validation motion, seed {}, noise {}, occlusion {}, scenes {}; every row on the same episodes.\n\n",
            provenance::command().join(" "),
            self.episodes,
            self.seed,
            self.noise,
            self.occlusion,
            if self.scenes { "around" } else { "none" }
        );
        std::fs::write(&md_path, header + &md)
            .map_err(|e| bad(format!("{}: {e}", md_path.display())))?;
        let mut pictures = 0;
        for (name, full, episodes) in &flown {
            // The reference flew with nobody there: a picture of it among the person would lie.
            if name == "no-human" {
                continue;
            }
            for (setup, ep) in setups.iter().zip(episodes) {
                let failed = ep.outcome != Outcome::GoalReached;
                if !self.draw.wants(setup.index, first, failed) {
                    continue;
                }
                let img = crate::picture::episode_picture(setup, ep, full, dt).map_err(bad)?;
                let png = self
                    .output
                    .join(format!("{stem}-{name}-episode{}.png", setup.index));
                img.save(&png)
                    .map_err(|e| bad(format!("{}: {e}", png.display())))?;
                let npz = self
                    .output
                    .join(format!("{stem}-{name}-episode{}.npz", setup.index));
                write_episode_npz(&npz, setup, ep, dt)?;
                pictures += 1;
            }
        }
        Ok(FlyRun {
            markdown: md,
            written: [json_path, md_path],
            pictures,
            stem: self.output.join(&stem),
        })
    }

    /// Every parameter that tells runs apart, so that no run overwrites another's.
    fn stem(&self, clips_used: &[String], sim: &SimSettings) -> String {
        let tag = |p: &Path, pre: &str| {
            provenance::sha256_file(p).map_or(String::new(), |h| format!("-{pre}{}", &h[..8]))
        };
        let names: Vec<&str> = self.planners.iter().map(|p| p.name()).collect();
        let mut stem = format!(
            "fly-{}-noise{}{}-scenes-{}-seed{}-n{}-steps{}",
            names.join("+"),
            self.noise,
            if self.occlusion { "-occlusion" } else { "" },
            if self.scenes { "around" } else { "none" },
            self.seed,
            self.episodes,
            self.max_steps
        );
        stem += &format!("-buffer{}", self.body_buffer);
        // The clips flown: the split's, or those found under --data.
        stem += &format!(
            "-clips{}",
            &provenance::sha256_bytes(clips_used.join("\n").as_bytes())[..8]
        );
        if self.in_the_way {
            stem += "-in-the-way";
        }
        if self.has(PlannerKind::Scenario) {
            stem += &format!("-s{}", self.samples);
        }
        if self.needs_motion() {
            stem += &tag(&self.weights, "w");
        }
        if self.has(PlannerKind::Policy) {
            for f in &self.policy {
                stem += &tag(f, "p");
            }
            if self.policy_samples != [1] {
                let k: Vec<String> = self.policy_samples.iter().map(|k| k.to_string()).collect();
                stem += &format!("-k{}", k.join("+"));
            }
            if self.policy_replan != [Replan::Every] {
                stem += &format!("-rp{}", self.replan_names().join("+"));
            }
            // (Checked: a fallback other than the default comes with a best-of-K row.)
            if self.policy_fallback != [Fallback::Compete] {
                stem += &format!("-fb{}", self.fallback_names().join("+"));
            }
            if self.policy_check != [Check::Reachable] {
                stem += &format!("-chk{}", self.check_names().join("+"));
            }
        }
        let d = SimSettings::default();
        if self.human_speed != d.human_speed {
            stem += &format!("-v{}", self.human_speed);
        }
        if sim.verify_horizon != d.verify_horizon {
            stem += &format!("-vh{}", self.verify_horizon);
        }
        if sim.observed_speed_margin != d.observed_speed_margin {
            stem += &format!("-osm{}", sim.observed_speed_margin);
        }
        if sim.reach_through_bones != d.reach_through_bones {
            stem += if sim.reach_through_bones {
                "-bones"
            } else {
                "-nobones"
            };
        }
        stem
    }
}

/// A policy file's name without its extensions, for its row.
pub(super) fn file_label(f: &Path) -> String {
    let name = f
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    name.split('.').next().unwrap_or(&name).to_string()
}

/// One flown episode's arrays, for a recording (`python -m humanflow.recording`): the person
/// at every step of the flight `[S + 1, 22, 3]`, the MAV's path `[S + 1, 3]`, start, goal, the
/// step of the closest approach, the scene's points within 2 m of the path (at most 20,000,
/// evenly taken) and the step length.
fn write_episode_npz(path: &Path, setup: &EpisodeSetup, ep: &Episode, dt: f64) -> Result<()> {
    let steps = ep.path.len();
    let human: Vec<f32> = (0..steps)
        .flat_map(|k| setup.human_at(k).iter().flat_map(|p| p.map(|c| c as f32)))
        .collect();
    let mav: Vec<f32> = ep.path.iter().flat_map(|p| p.map(|c| c as f32)).collect();
    let flown: Vec<[f64; 2]> = ep.path.iter().step_by(3).map(|p| [p[0], p[1]]).collect();
    let near = setup.scene.as_ref().map_or_else(Vec::new, |sc| {
        inputs::points_near(&sc.points, &flown, 2.0, 20_000)
    });
    let points: Vec<f32> = near.iter().flat_map(|q| q.map(|c| c as f32)).collect();
    let f = |v: [f64; 3]| v.map(|c| c as f32);
    humanflow::motion::joints_file::write_npz(
        path,
        &[
            ("human", vec![steps, 22, 3], &human),
            ("mav", vec![steps, 3], &mav),
            ("start", vec![3], &f(setup.start)),
            ("goal", vec![3], &f(setup.goal)),
            (
                "closest_step",
                vec![1],
                &[(ep.min_distance_step + 1) as f32],
            ),
            ("scene_points", vec![near.len(), 3], &points),
            ("dt", vec![1], &[dt as f32]),
        ],
    )?;
    Ok(())
}
