//! The policy's training data: scenario-MPC expert controls on HumanFlow's futures in scenes,
//! for random MAV states or for the policy's own flights (DAgger), in resumable safetensors
//! chunks: [`PolicyDataJob::run`], behind `humanflow make-policy-data`.

use std::path::{Path, PathBuf};

use humanflow::motion::clip::SkeletalClip;
use humanflow::motion::window::WINDOW;
use humanflow::weights::Weights;
use humanflow::{Gpu, HumanFlow};
use humanflow_lab::inputs::{self, load_weights};
use humanflow_lab::provenance::{self, MotionDigests};
use humanflow_lab::report::Report;
use humanflow_lab::synth::RoomScan;

use super::bad;
use crate::mav::{MavModel, MavParams};
use crate::policy_data::{replay_item, write_shard, PolicyDataGenerator};
use crate::Result;

/// What to label; the fields are `make-policy-data`'s flags.
#[derive(Debug, Clone)]
pub struct PolicyDataJob {
    /// Folder the split's names are relative to.
    pub data: PathBuf,
    /// Split file: its training clips are used.
    pub split: PathBuf,
    /// Engine weights of the motion model.
    pub weights: PathBuf,
    /// Items in all shards together.
    pub items: usize,
    /// MAV states per window.
    pub states: usize,
    /// Label this policy's own flights instead (DAgger).
    pub dagger: Option<PathBuf>,
    /// With `dagger`: episodes in all shards together.
    pub episodes: usize,
    /// With `dagger`: label every N-th step.
    pub every: usize,
    /// This machine's shard `(i, n)`.
    pub shard: (usize, usize),
    /// The shard as given (`i/n`), recorded.
    pub shard_text: String,
    /// Human futures per window.
    pub samples: usize,
    /// Windows (with `dagger`: episodes) per output file.
    pub chunk: usize,
    /// Room scans placed around the windows.
    pub rooms: Vec<PathBuf>,
    /// Seed.
    pub seed: u64,
    /// Metres the expert keeps beyond the collision distance.
    pub body_buffer: f64,
    /// One sequence avoiding all the futures (the paper's ablation).
    pub full_avoidance: bool,
    /// Share of states drawn with the person in the way.
    pub in_the_way: f64,
    /// The expert's speed bound on each axis, m/s (the vehicle's, 3, by default).
    pub max_speed: f64,
    /// Output folder.
    pub output: PathBuf,
}

/// Manifest entries that runs of earlier versions did not write.
const NEWER_DIGESTS: [&str; 2] = ["weights_content_sha256", "weights_latent_inputs_sha256"];

/// What a run wrote.
#[derive(Debug, Clone, Copy)]
pub struct PolicyDataRun {
    /// Items written now.
    pub written: usize,
    /// Items (or situations) that could not be labelled.
    pub failed: usize,
    /// Windows (with DAgger: episodes) already done by an earlier run.
    pub resumed: usize,
}

/// `shard`'s text `i/n` as `(i, n)`, 0 ≤ i < n.
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    s.split_once('/')
        .and_then(|(x, y)| Some((x.parse::<usize>().ok()?, y.parse::<usize>().ok()?)))
        .filter(|(x, y)| *y > 0 && x < y)
        .ok_or_else(|| bad(format!("--shard {s:?} must be i/n with 0 ≤ i < n")))
}

impl PolicyDataJob {
    fn check(&self) -> Result<()> {
        if self.chunk == 0
            || self.samples == 0
            || self.states == 0
            || self.every == 0
            || self.episodes == 0
        {
            return Err(bad(
                "--chunk, --samples, --states, --episodes and --every must be ≥ 1",
            ));
        }
        if !(self.body_buffer.is_finite() && self.body_buffer >= 0.0) {
            return Err(bad(format!(
                "--body-buffer {}: metres ≥ 0",
                self.body_buffer
            )));
        }
        if !(0.0..=1.0).contains(&self.in_the_way) {
            return Err(bad(format!(
                "--in-the-way {}: a share of the states, 0 to 1",
                self.in_the_way
            )));
        }
        if !(self.max_speed.is_finite() && self.max_speed > 0.0) {
            return Err(bad(format!(
                "--max-speed {}: the expert's speed bound is m/s > 0",
                self.max_speed
            )));
        }
        if self.dagger.is_some() && self.max_speed != MavParams::default().max_speed {
            return Err(bad(
                "--max-speed with --dagger: the policy's own flights keep the vehicle's bound",
            ));
        }
        if self.items == 0 {
            return Err(bad(
                "--items 0: a run that writes no item is an error (≥ 1)",
            ));
        }
        let (i, n) = self.shard;
        if n == 0 || i >= n {
            return Err(bad(format!(
                "--shard {:?} must be i/n with 0 ≤ i < n",
                self.shard_text
            )));
        }
        Ok(())
    }

    /// The run's parameters: a rerun with the same ones resumes (finished files are kept), a
    /// run with others into the same folder is refused, so no file mixes two runs.
    fn manifest(&self, digests: &MotionDigests, clips: usize) -> Result<()> {
        let (si, sn) = self.shard;
        let mut manifest = serde_json::json!({
            "format": "humanflow-policy-data-run",
            "weights_sha256": digests.file(),
            "weights_content_sha256": digests.content(),
            "weights_latent_inputs_sha256": digests.latent_inputs(),
            "split_sha256": provenance::sha256_file(&self.split),
            "items": self.items,
            "states": self.states,
            "samples": self.samples,
            "chunk": self.chunk,
            "shard": self.shard_text,
            "seed": self.seed,
            "body_buffer": self.body_buffer,
            "dagger": self.dagger.as_ref().map(|p| provenance::sha256_file(p)),
            "episodes": self.dagger.as_ref().map(|_| self.episodes),
            "every": self.dagger.as_ref().map(|_| self.every),
            "rooms": self.rooms.iter().map(|r| provenance::sha256_file(r)).collect::<Vec<_>>(),
            "clips": clips,
            // The expert's limits (issue 36): data labelled within the per-axis box, before
            // this key, is not resumed into. The policy's own flights are labelled with
            // `recover`, which keeps the box.
            "planner_limits": if self.dagger.is_some() {
                "box".to_string()
            } else {
                "disc".to_string()
            },
        });
        if self.full_avoidance {
            // Only where on, so that the manifests of earlier runs still match their reruns.
            manifest["full_avoidance"] = serde_json::json!(true);
        }
        if self.in_the_way > 0.0 {
            // Likewise only where drawn.
            manifest["in_the_way"] = serde_json::json!(self.in_the_way);
        }
        if self.max_speed != MavParams::default().max_speed {
            // Likewise only where not the vehicle's.
            manifest["max_speed"] = serde_json::json!(self.max_speed);
        }
        let path = self.output.join(format!("run-{si}of{sn}.json"));
        let io = |e: &dyn std::fmt::Display| bad(format!("{}: {e}", path.display()));
        if !path.exists() {
            let mut m = manifest;
            m["command"] = serde_json::json!(provenance::command());
            let text = serde_json::to_string_pretty(&m).map_err(|e| io(&e))?;
            return std::fs::write(&path, text).map_err(|e| io(&e));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| io(&e))?;
        let old: serde_json::Value = serde_json::from_str(&text).map_err(|e| io(&e))?;
        // The content and latent-input digests are newer than some runs: compared where both
        // manifests have them.
        let differs = |x: &serde_json::Value, y: &serde_json::Value| {
            x.as_object().is_none_or(|o| {
                o.iter()
                    .filter(|(k, _)| {
                        *k != "command"
                            && !(NEWER_DIGESTS.contains(&k.as_str())
                                && old.get(k.as_str()).is_none())
                    })
                    .any(|(k, v)| y.get(k) != Some(v))
            })
        };
        if old.get("format") != manifest.get("format")
            || differs(&old, &manifest)
            || differs(&manifest, &old)
        {
            return Err(bad(format!(
                "{} holds a run with other parameters ({}); choose another --output",
                self.output.display(),
                path.display()
            )));
        }
        Ok(())
    }

    /// Label this shard's windows (or flights) and write its files; finished files are kept.
    pub fn run(&self, report: &dyn Report) -> Result<PolicyDataRun> {
        self.check()?;
        let (split, mean) = humanflow_lab::split::Split::load(&self.split)?;
        let (clips, left) = inputs::load_clips(&self.data, &split.train, report);
        for l in &left {
            report.say(&format!("left out: {}: {}", l.clip, l.reason));
        }
        let clips: Vec<_> = clips.into_iter().filter(|c| c.frames() >= WINDOW).collect();
        if clips.is_empty() {
            return Err(bad("no training clip of 48 frames or more"));
        }
        let rooms = inputs::load_rooms(&self.rooms, report)?;
        std::fs::create_dir_all(&self.output)
            .map_err(|e| bad(format!("{}: {e}", self.output.display())))?;
        let wf = load_weights(&self.weights, report)?;
        // Read once: the manifest records them, and --dagger checks its policy against them.
        let digests = MotionDigests::of(&self.weights, &wf);
        self.manifest(&digests, clips.len())?;
        let gpu = Gpu::new()?;
        let model = HumanFlow::load(&gpu, &wf)?;
        if let Some(policy) = &self.dagger {
            return self.dagger(
                policy,
                &clips,
                &rooms,
                &gpu,
                (&wf, &digests),
                &model,
                report,
            );
        }
        let m = model.motion()?;
        let c = m.config().clone();
        let mut generator = PolicyDataGenerator::new(
            &gpu,
            m,
            &clips,
            &rooms,
            mean,
            self.samples,
            self.states,
            self.seed,
        )?;
        generator.set_body_buffer(self.body_buffer);
        generator.set_full_avoidance(self.full_avoidance);
        generator.set_in_the_way(self.in_the_way)?;
        generator.set_max_speed(self.max_speed)?;
        let (si, sn) = self.shard;
        let windows = self.items.div_ceil(self.states);
        let mine: Vec<usize> = (0..windows).filter(|w| w % sn == si).collect();
        let stage = report.stage(&format!("shard {si}/{sn}: windows"), mine.len() as u64);
        let mut run = PolicyDataRun {
            written: 0,
            failed: 0,
            resumed: 0,
        };
        for (ci, group) in mine.chunks(self.chunk).enumerate() {
            let file = self
                .output
                .join(format!("policy-data-{si}of{sn}-{ci:05}.safetensors"));
            if file.exists() {
                run.resumed += group.len();
                stage.inc(group.len() as u64);
                continue;
            }
            let (mut done, mut failures) = (Vec::new(), Vec::new());
            for &w in group {
                for r in generator
                    .window(w)
                    .map_err(|e| bad(format!("window {w}: {e}")))?
                {
                    match r {
                        Ok(it) => done.push(it),
                        Err(f) => failures.push(f),
                    }
                }
                stage.inc(1);
            }
            run.failed += failures.len();
            run.written += done.len();
            write_shard(
                &file,
                &done,
                &failures,
                c.latent_tokens,
                c.latent_dim,
                self.samples,
                self.states,
            )?;
            for (item, reason) in &failures {
                stage.say(&format!("item {item}: {reason}"));
            }
        }
        drop(stage);
        if run.written + run.resumed == 0 {
            return Err(bad(format!(
                "shard {si}/{sn}: no item written ({} failed, listed above)",
                run.failed
            )));
        }
        Ok(run)
    }

    /// DAgger: the policy flies chunks of episodes of the training clips, the expert labels
    /// every `every`-th step; one file per chunk, resumable like the generator's.
    #[allow(clippy::too_many_arguments)]
    fn dagger(
        &self,
        policy_file: &Path,
        clips: &[SkeletalClip],
        rooms: &[RoomScan],
        gpu: &Gpu,
        (motion_weights, motion_digests): (&Weights, &MotionDigests),
        model: &HumanFlow,
        report: &dyn Report,
    ) -> Result<PolicyDataRun> {
        use crate::dagger::Dagger;
        use crate::episodes::{draw_episodes, fly, EpisodeSettings, Scenes};
        use crate::mav::{MavModel, MavParams};
        use crate::planners::PolicyPlanner;
        use crate::sim::SimSettings;
        use humanflow::rng::hashed_uniform as uniform;
        let (si, sn) = self.shard;
        let m = model.motion()?;
        let c = m.config().clone();
        let mean = m.mean_frame();
        let flight_gpu = Gpu::new()?;
        let motion = HumanFlow::load(&flight_gpu, motion_weights)?;
        let policy_weights = load_weights(policy_file, report)?;
        provenance::check_policy_motion_record(
            &policy_weights,
            policy_file,
            motion_digests,
            report,
        )
        .map_err(|e| bad(format!("--dagger: {e}")))?;
        let policy = HumanFlow::load(&flight_gpu, &policy_weights)
            .map_err(|e| bad(format!("--dagger {}: {e}", policy_file.display())))?;
        let mut planner = PolicyPlanner::new(flight_gpu, &motion, &policy, mean, self.seed)?;
        let flight = SimSettings::default();
        let per_episode = flight.max_steps.div_ceil(self.every);
        let expert = SimSettings {
            body_buffer: self.body_buffer,
            ..SimSettings::default()
        };
        let mut labeller = Dagger::new(
            &mut planner,
            gpu,
            m,
            mean,
            self.samples,
            expert,
            self.every,
            per_episode,
            self.seed,
        )?;
        let mav = MavModel::new(MavParams::default());
        let clip_refs: Vec<_> = clips.iter().collect();
        let chunks = self.episodes.div_ceil(self.chunk);
        let mine: Vec<usize> = (0..chunks).filter(|ci| ci % sn == si).collect();
        let size = |ci: usize| self.chunk.min(self.episodes - ci * self.chunk);
        let stage = report.stage(
            &format!("shard {si}/{sn}: episodes"),
            mine.iter().map(|&ci| size(ci) as u64).sum(),
        );
        let mut run = PolicyDataRun {
            written: 0,
            failed: 0,
            resumed: 0,
        };
        for &ci in &mine {
            let n = size(ci);
            let file = self
                .output
                .join(format!("policy-data-dagger-{si}of{sn}-{ci:05}.safetensors"));
            if file.exists() {
                run.resumed += n;
                stage.inc(n as u64);
                continue;
            }
            // Each file its own noise level (0 half the time) and self-occlusion (half the time).
            let u = |k: u64| uniform(self.seed, ci as u64, k, 7);
            let noise = if u(0) < 0.5 { 0.0 } else { 5.0 * u(1) };
            let sim = SimSettings {
                occlusion: u(2) < 0.5,
                ..flight
            };
            let settings = EpisodeSettings {
                episodes: n,
                seed: self.seed ^ (ci as u64 + 1).wrapping_mul(0x2545_F491_4F6C_DD1D),
                noise,
                scenes: Scenes::Around {
                    rooms,
                    settings: Default::default(),
                },
                sim,
            };
            let setups = draw_episodes(&clip_refs, &settings)?;
            labeller.items.clear();
            labeller.failures.clear();
            labeller.number_from(ci * self.chunk);
            let episodes = fly(&mut labeller, &mav, &setups, &sim, |_, _| {})?;
            stage.inc(n as u64);
            let collisions = episodes.iter().filter(|e| e.outcome.is_collision()).count();
            stage.say(&format!(
                "file {ci}: noise {noise:.1}, occlusion {}: {} items, {} unlabelled, {collisions}/{n} flights collided",
                sim.occlusion,
                labeller.items.len(),
                labeller.failures.len()
            ));
            run.written += labeller.items.len();
            run.failed += labeller.failures.len();
            write_shard(
                &file,
                &labeller.items,
                &labeller.failures,
                c.latent_tokens,
                c.latent_dim,
                self.samples,
                per_episode,
            )?;
        }
        drop(stage);
        if run.written + run.resumed == 0 {
            return Err(bad(format!(
                "shard {si}/{sn}: no item written ({} situations unlabelled, listed in the files)",
                run.failed
            )));
        }
        Ok(run)
    }
}

/// What [`replay`] found: the items of a folder's shards flown open-loop.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayReport {
    /// The shards read.
    pub shards: usize,
    /// Items flown (each with all its scenarios).
    pub items: usize,
    /// Scenario sequences flown.
    pub sequences: usize,
    /// Sequences that come within the 0.5 m collision distance of the person's true body.
    pub collide: usize,
    /// Sequences that come within the collision distance plus the body buffer (the expert's
    /// clearance against its own scenarios).
    pub within_buffer: usize,
    /// Items none of whose sequences comes within the collision distance.
    pub items_clear: usize,
    /// Percentiles 5, 50, 95 of the sequences' closest approach to the true body (m).
    pub min_body_p5_p50_p95: [f64; 3],
    /// The share of sequences that end nearer the goal than they start.
    pub towards_goal: f64,
    /// The median of (distance to the goal after the horizon) / (before).
    pub goal_ratio_p50: f64,
    /// The fastest speed on one axis of any sequence (m/s).
    pub top_speed: f64,
    /// The body buffer of the run (from its manifest), m.
    pub body_buffer: f64,
    /// Items whose straight flight at the expert's pace ([`crate::policy_data::Replay::straight_min_body`], the
    /// closest of its scenarios) comes within the collision distance plus the body buffer:
    /// those whose label the person decides.
    pub person_decides: usize,
    /// Their `item` numbers (as stored), by shard file name: what `train_policy.py
    /// --decides-weight` weights.
    pub person_decides_items: std::collections::BTreeMap<String, Vec<u64>>,
}

/// Fly every item of `folder`'s shards open-loop ([`replay_item`]): each scenario's expert
/// controls, as stored, from the item's stored state against the person's stored true future,
/// on the vehicle's model. Rung 3 of the policy's ladder (issue 36): if these flights collide,
/// the data and the simulator disagree. An error for a folder without shards, shards without
/// the true future (written before it was stored, or by `--dagger`), or no item at all.
pub fn replay(folder: &Path, report: &dyn Report) -> Result<ReplayReport> {
    use safetensors::SafeTensors;
    // The folder listed once: its shards, and a run manifest for the body buffer.
    let mut paths: Vec<_> = std::fs::read_dir(folder)
        .map_err(|e| bad(format!("--replay {}: {e}", folder.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    let named = |p: &Path, prefix: &str, suffix: &str| {
        p.file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with(prefix) && n.ends_with(suffix))
    };
    let names: Vec<_> = paths
        .iter()
        .filter(|p| named(p, "policy-data", ".safetensors"))
        .collect();
    if names.is_empty() {
        return Err(bad(format!(
            "--replay {}: no policy-data shards (run make-policy-data)",
            folder.display()
        )));
    }
    let body_buffer = paths
        .iter()
        .find(|p| named(p, "run-", ".json"))
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|m| m.get("body_buffer").and_then(|b| b.as_f64()))
        .unwrap_or(0.0);
    let mav = MavModel::new(MavParams::default());
    let margin = crate::sim::SimSettings::default().margin;
    let stage = report.stage("replaying shards", names.len() as u64);
    let (mut near, mut ratios) = (Vec::new(), Vec::new());
    let mut r = ReplayReport {
        shards: names.len(),
        items: 0,
        sequences: 0,
        collide: 0,
        within_buffer: 0,
        items_clear: 0,
        min_body_p5_p50_p95: [f64::NAN; 3],
        towards_goal: f64::NAN,
        goal_ratio_p50: f64::NAN,
        top_speed: 0.0,
        body_buffer,
        person_decides: 0,
        person_decides_items: Default::default(),
    };
    let mut towards = 0usize;
    for file in &names {
        let shown = file.display();
        let bytes = std::fs::read(file).map_err(|e| bad(format!("{shown}: {e}")))?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(format!("{shown}: {e}")))?;
        if st.names().is_empty() {
            stage.inc(1);
            continue;
        }
        let get = |name: &str| -> Result<Vec<f32>> {
            let t = st.tensor(name).map_err(|_| {
                bad(format!(
                    "{shown}: no {name:?} tensor (make-policy-data stores the true future since issue 36's replay; not for --dagger flights)"
                ))
            })?;
            if t.dtype() != safetensors::Dtype::F32 {
                return Err(bad(format!(
                    "{shown}: {name:?} is {:?}, not F32",
                    t.dtype()
                )));
            }
            Ok(t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        };
        let (state, controls, future) = (get("state")?, get("controls")?, get("future")?);
        let ids: Vec<u64> = st
            .tensor("item")
            .ok()
            .filter(|t| t.dtype() == safetensors::Dtype::I64)
            .map(|t| {
                t.data()
                    .chunks_exact(8)
                    .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")) as u64)
                    .collect()
            })
            .ok_or_else(|| bad(format!("{shown}: no I64 \"item\" tensor")))?;
        let n = state.len() / 8;
        if n == 0 || controls.len() % n != 0 || future.len() % n != 0 {
            return Err(bad(format!(
                "{shown}: {} states, {} control values and {} future values do not split into items",
                n,
                controls.len(),
                future.len()
            )));
        }
        let (cl, fl) = (controls.len() / n, future.len() / n);
        for i in 0..n {
            let rep = replay_item(
                &mav,
                &state[8 * i..8 * i + 8],
                &controls[cl * i..cl * (i + 1)],
                &future[fl * i..fl * (i + 1)],
            )
            .map_err(|e| bad(format!("{shown}: item {i}: {e}")))?;
            r.items += 1;
            let mut clear = true;
            for (k, &d) in rep.min_body.iter().enumerate() {
                r.sequences += 1;
                if d < margin {
                    r.collide += 1;
                    clear = false;
                }
                if d < margin + body_buffer - 1e-6 {
                    r.within_buffer += 1;
                }
                near.push(d);
                let ratio = rep.goal_after[k] / rep.goal_before.max(1e-9);
                towards += usize::from(ratio < 1.0);
                ratios.push(ratio);
                r.top_speed = r.top_speed.max(rep.top_speed[k]);
            }
            r.items_clear += usize::from(clear);
            let straight = rep
                .straight_min_body
                .iter()
                .fold(f64::INFINITY, |a, &b| a.min(b));
            if straight < margin + body_buffer - 1e-6 {
                r.person_decides += 1;
                let name = file
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let id = ids.get(i).copied().ok_or_else(|| {
                    bad(format!("{shown}: {} item numbers for {n} items", ids.len()))
                })?;
                r.person_decides_items.entry(name).or_default().push(id);
            }
        }
        stage.inc(1);
    }
    drop(stage);
    if r.items == 0 {
        return Err(bad(format!(
            "--replay {}: no item in {} shard(s)",
            folder.display(),
            names.len()
        )));
    }
    let pct = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    };
    r.min_body_p5_p50_p95 = [
        pct(&mut near, 0.05),
        pct(&mut near, 0.5),
        pct(&mut near, 0.95),
    ];
    r.goal_ratio_p50 = pct(&mut ratios, 0.5);
    r.towards_goal = towards as f64 / r.sequences as f64;
    Ok(r)
}
