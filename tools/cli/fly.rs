//! `humanflow fly`: closed-loop MAV episodes among replayed humans, every planner on the same
//! episodes (Tables III and IV), with pictures.

use super::*;

/// Every planner, in table order.
const PLANNERS: [&str; 7] = [
    "dc-static",
    "dc-cv",
    "reachable",
    "dc-forecast",
    "scenario",
    "policy",
    "no-human",
];

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Planners, comma-separated (dc-static, dc-cv, reachable, dc-forecast, scenario, policy,
    /// no-human), or `all`; each flies the same episodes. `no-human` is a reference, not a
    /// planner among people: DC-static on the same episodes with the person lifted out of
    /// reach (the scene stays), the time-to-goal with nobody in the way.
    #[arg(long, default_value = "dc-static")]
    pub(crate) planner: String,
    /// Episodes.
    #[arg(long, default_value_t = 50)]
    pub(crate) episodes: usize,
    /// Seed of clips, start frames, scenes, starts, goals and noise.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Folder (or file) of BVH clips (by default the bundled clip; the card's episodes use
    /// `--data ../shared/data --split weights/splits/bandai.json`).
    #[arg(long, default_value = "examples/data")]
    pub(crate) data: std::path::PathBuf,
    /// Split file: its validation clips under --data are replayed (without it, every BVH clip
    /// under --data).
    #[arg(long)]
    pub(crate) split: Option<std::path::PathBuf>,
    /// Metres the planners (the MPCs and the policy's safety layer) keep beyond the 0.5 m
    /// collision distance from the human's body (0: plan to exactly the collision distance,
    /// where a moving hand grazes the MAV).
    #[arg(long, default_value_t = humanflow_navigation::sim::SimSettings::default().body_buffer)]
    pub(crate) body_buffer: f64,
    /// Steps (0.1 s) before an episode times out.
    #[arg(long, default_value_t = 150)]
    pub(crate) max_steps: usize,
    /// Observation noise level of the human as the planner sees it (e.g. 5), 0 for none.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) noise: f64,
    /// The human's body hides joints from the MAV (hidden joints keep their last seen place).
    #[arg(long)]
    pub(crate) occlusion: bool,
    /// Scenes: `around` (a room scan from --room placed around the motion, or walls and
    /// boxes; ESDF constraints active) or `none` (open space).
    #[arg(long, default_value = "around")]
    pub(crate) scenes: String,
    /// Room scans (PCD/PLY/OBJ) to place around the motion; repeatable.
    #[arg(long = "room", default_value = "examples/data/room_scan1.pcd")]
    pub(crate) rooms: Vec<std::path::PathBuf>,
    /// Probability that an episode's scene is a placed room scan (else walls and boxes).
    #[arg(long, default_value_t = 0.5)]
    pub(crate) p_room: f64,
    /// Motion-model weights (dc-forecast, scenario, and the policy's encoders, whose latents
    /// the policy must have been trained on; by default the shipped policy's motion model).
    #[arg(long, default_value = DEFAULT_POLICY_MOTION)]
    pub(crate) weights: std::path::PathBuf,
    /// Policy weights (the policy planner); repeat the flag to fly several policies, each its
    /// own row (`policy`, `policy2`, … in file names), on the same episodes.
    #[arg(long, default_value = DEFAULT_POLICY)]
    pub(crate) policy: Vec<std::path::PathBuf>,
    /// Human futures of the scenario planner.
    #[arg(long, default_value_t = 10)]
    pub(crate) samples: usize,
    /// Control sequences the policy draws per step, comma-separated, one row each: 1 is SPEC
    /// §4's policy; K > 1 draws K in one act() batch and flies the one whose rollout passes
    /// --policy-check (clear of the person and the scene), nearest the goal; where no draw
    /// passes, the --policy-fallback candidates (`best of K`; the table counts the steps flown
    /// on fallbacks, and those flown unverified).
    #[arg(long, default_value = "16")]
    pub(crate) policy_samples: String,
    /// The fallbacks of the best-of-K rows, comma-separated, one row each: `mpc` (the DC MPC
    /// on the human the check uses, the reachable set or the constant-velocity person, then a
    /// brake to hover or an escape manoeuvre), `escape` (the brake and escapes alone),
    /// `compete` (the default: as `mpc`, the MPC planning at every step and its plan competing
    /// with the draws on cost; faster to the goal on the card's episodes, as safe).
    #[arg(long, default_value = "compete")]
    pub(crate) policy_fallback: String,
    /// What the best-of-K rows check candidates against, comma-separated, one row each:
    /// `reachable` (sound: every place the person's body can reach at --human-speed over the
    /// horizon; where nothing passes, the layer flies on its last verified plan), `cv` (the
    /// person's last pose moving on at constant velocity, one guess of the future).
    #[arg(long, default_value = "reachable")]
    pub(crate) policy_check: String,
    /// The speed bound of the person's body points, m/s: the reachable-set check's and the
    /// `reachable` MPC's.
    #[arg(long, default_value_t = humanflow_navigation::sim::SimSettings::default().human_speed)]
    pub(crate) human_speed: f64,
    /// Seconds over which the `reachable` check verifies a candidate (a multiple of 0.1 s, at
    /// most the 2 s horizon): a plan is flown only where it keeps clear of every place the
    /// person can reach within that time, and where nothing new passes, the layer flies on the
    /// verified part of its last plan.
    #[arg(long, default_value_t = 2.0)]
    pub(crate) verify_horizon: f64,
    /// The `reachable` check also bounds each joint through its bones: within the lengths of
    /// the bones (the longest seen) between it and a joint seen more recently, of that joint's
    /// reach. Tighter around the joints the body hides; sound for rigid bones (`false`: each
    /// joint only within its own reach, grown by its age).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub(crate) reach_through_bones: bool,
    /// The `reachable` check's speed bound is at least this many times the fastest a joint
    /// was seen to move over the last 0.5 s (a person running faster than --human-speed is
    /// bounded at their own pace); 0 (the default): --human-speed alone. At 1.2 the card's
    /// episodes fare worse (docs/experiments/2026-12-22-safety-layer.md).
    #[arg(long, default_value_t = humanflow_navigation::sim::SimSettings::default().observed_speed_margin)]
    pub(crate) observed_speed_margin: f64,
    /// Keep only episodes in which the person is in the way: drawn as usual (index 0, 1, …),
    /// each kept where the flight that ignores the person (DC-static with the scene only)
    /// would pass within the planners' clearance (0.5 m + --body-buffer) of them, until
    /// --episodes are kept. Without it most episodes ask no planner to go round anybody.
    #[arg(long)]
    pub(crate) in_the_way: bool,
    /// Episodes to draw: indices, `first` (the first flown), `failed`, `all` or `none`,
    /// comma-separated.
    #[arg(long, default_value = "0,failed")]
    pub(crate) draw: String,
    /// Output folder.
    #[arg(short, long, default_value = "out")]
    pub(crate) output: std::path::PathBuf,
}

/// What `--draw` asks for.
struct DrawSet {
    all: bool,
    failed: bool,
    first: bool,
    indices: Vec<usize>,
}

/// `--draw`'s words and numbers; the numbers are checked against the episodes flown once they
/// are drawn ([`DrawSet::check`]).
fn parse_draw(s: &str) -> CliResult<DrawSet> {
    let mut d = DrawSet {
        all: false,
        failed: false,
        first: false,
        indices: Vec::new(),
    };
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        match part {
            "all" => d.all = true,
            "failed" => d.failed = true,
            "first" => d.first = true,
            "none" => {}
            n => d.indices.push(n.parse().map_err(|_| {
                format!("--draw {s:?}: {n:?} is not an episode index, first, failed, all or none")
            })?),
        }
    }
    Ok(d)
}

impl DrawSet {
    /// Every index asked for is an episode flown (`episodes`: their indices, in order).
    fn check(&self, flag: &str, episodes: &[usize]) -> CliResult {
        match self.indices.iter().find(|i| !episodes.contains(i)) {
            Some(i) => Err(format!(
                "--draw {flag:?}: episode {i} is not among the {} episodes flown ({})",
                episodes.len(),
                list_indices(episodes)
            )
            .into()),
            None => Ok(()),
        }
    }

    /// Whether episode `index` (failed or not) is to be drawn; `first` is the first flown.
    fn wants(&self, index: usize, first: usize, failed: bool) -> bool {
        self.all
            || self.indices.contains(&index)
            || (self.first && index == first)
            || (self.failed && failed)
    }
}

/// A policy file's name without its extensions, for its row.
fn file_label(f: &std::path::Path) -> String {
    let name = f
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    name.split('.').next().unwrap_or(&name).to_string()
}

/// Episode indices for a message: all of them, or the first and last few.
fn list_indices(indices: &[usize]) -> String {
    let show = |v: &[usize]| {
        v.iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if indices.len() <= 12 {
        show(indices)
    } else {
        format!(
            "{}, …, {}",
            show(&indices[..6]),
            show(&indices[indices.len() - 3..])
        )
    }
}

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    use humanflow_navigation::episodes::{
        draw_episodes, draw_episodes_in_the_way, fly, EpisodeSettings, EpisodeSetup, PairedTime,
        Scenes, Summary,
    };
    use humanflow_navigation::mav::{MavModel, MavParams};
    use humanflow_navigation::planners::{DcBaseline, DcPlanner};
    use humanflow_navigation::planners::{ForecastPlanner, HumanCheck, PolicyPlanner};
    use humanflow_navigation::sim::{Planner, SimSettings};
    if a.episodes == 0 {
        return Err("--episodes 0: a run of no episode measures nothing (≥ 1)".into());
    }
    if a.max_steps == 0 {
        return Err("--max-steps 0: an episode needs ≥ 1 step".into());
    }
    if !(0.0..=10.0).contains(&a.noise) {
        return Err(format!("--noise {}: the noise level must be in 0..=10", a.noise).into());
    }
    if !(a.body_buffer.is_finite() && a.body_buffer >= 0.0) {
        return Err(format!("--body-buffer {}: metres ≥ 0", a.body_buffer).into());
    }
    if a.samples == 0 {
        return Err("--samples must be ≥ 1".into());
    }
    let mut policy_samples = Vec::new();
    for part in a.policy_samples.split(',').map(str::trim) {
        match part.parse::<usize>() {
            Ok(k) if (1..=256).contains(&k) && !policy_samples.contains(&k) => {
                policy_samples.push(k)
            }
            _ => {
                return Err(format!(
                    "--policy-samples {:?}: {part:?} is not a count in 1..=256 (each once)",
                    a.policy_samples
                )
                .into())
            }
        }
    }
    let best_of = policy_samples.iter().any(|&k| k > 1);
    let policy_fallback = choices(
        "--policy-fallback",
        &a.policy_fallback,
        &["escape", "mpc", "compete"],
    )?;
    if policy_fallback != ["compete"] && !best_of {
        return Err(no_best_of(
            "--policy-fallback",
            &a.policy_fallback,
            "have fallbacks",
            &a.policy_samples,
        ));
    }
    let policy_check = choices("--policy-check", &a.policy_check, &["reachable", "cv"])?;
    if policy_check != ["reachable"] && !best_of {
        return Err(no_best_of(
            "--policy-check",
            &a.policy_check,
            "check candidates",
            &a.policy_samples,
        ));
    }
    if !(a.human_speed.is_finite() && a.human_speed > 0.0) {
        return Err(format!("--human-speed {}: m/s > 0", a.human_speed).into());
    }
    if !(a.observed_speed_margin.is_finite() && a.observed_speed_margin >= 0.0) {
        return Err(format!(
            "--observed-speed-margin {}: must be finite and ≥ 0",
            a.observed_speed_margin
        )
        .into());
    }
    let (horizon, dt) = (
        SimSettings::default().horizon,
        humanflow_navigation::mav::MavParams::default().dt,
    );
    let verify_steps = (a.verify_horizon / dt).round();
    if !(a.verify_horizon.is_finite()
        && verify_steps >= 1.0
        && verify_steps <= horizon as f64
        && (verify_steps * dt - a.verify_horizon).abs() < 1e-9)
    {
        return Err(format!(
            "--verify-horizon {}: seconds, a multiple of the {dt} s step from {dt} to the {} s horizon",
            a.verify_horizon,
            horizon as f64 * dt
        )
        .into());
    }
    if !(0.0..=1.0).contains(&a.p_room) {
        return Err(format!("--p-room {}: a probability is in 0..=1", a.p_room).into());
    }
    let planners: Vec<&str> = if a.planner == "all" {
        PLANNERS.to_vec()
    } else {
        a.planner.split(',').map(str::trim).collect()
    };
    for p in &planners {
        if !PLANNERS.contains(p) {
            return Err(format!(
                "--planner: unknown planner {p:?} ({}, or all)",
                PLANNERS.join(", ")
            )
            .into());
        }
    }
    let draw = parse_draw(&a.draw)?;
    let (base, names) = match &a.split {
        Some(path) => (
            a.data.clone(),
            humanflow_lab::split::Split::load(path)?.0.val,
        ),
        None => bvh_clips_under(&a.data)?,
    };
    let (clips, left) = load_clips(&base, &names);
    // The clips flown, by name (relative to --data), in the result's name and JSON.
    let clips_used: Vec<&String> = names
        .iter()
        .filter(|n| !left.iter().any(|l| &l.clip == *n))
        .collect();
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    if clips.is_empty() {
        return Err(match &a.split {
            Some(path) => format!(
                "no validation clip of {} loaded from {}",
                path.display(),
                a.data.display()
            ),
            None => format!("no BVH clip loaded from {}", a.data.display()),
        }
        .into());
    }
    let rooms = match a.scenes.as_str() {
        "around" => load_rooms(&a.rooms)?,
        "none" => Vec::new(),
        other => return Err(format!("--scenes {other:?}: around or none").into()),
    };
    let scenes = match a.scenes.as_str() {
        "around" => Scenes::Around {
            rooms: &rooms,
            settings: humanflow_lab::synth::SceneSettings {
                p_room: a.p_room,
                ..Default::default()
            },
        },
        _ => Scenes::None,
    };
    let sim = SimSettings {
        max_steps: a.max_steps,
        body_buffer: a.body_buffer,
        occlusion: a.occlusion,
        human_speed: a.human_speed,
        verify_horizon: verify_steps as usize,
        reach_through_bones: a.reach_through_bones,
        observed_speed_margin: a.observed_speed_margin,
        ..SimSettings::default()
    };
    let settings = EpisodeSettings {
        episodes: a.episodes,
        seed: a.seed,
        noise: a.noise,
        scenes,
        sim,
    };
    let clip_refs: Vec<_> = clips.iter().collect();
    let model = MavModel::new(MavParams::default());
    let (setups, drawn) = if a.in_the_way {
        let bar = progress::Progress::new(
            a.episodes as u64,
            "episodes with the person in the way (kept of the drawn)",
        );
        let found = draw_episodes_in_the_way(&clip_refs, &settings, &model, |_, kept| {
            bar.set(kept as u64)
        })?;
        bar.finish();
        eprintln!(
            "{} episodes with the person in the way, of {} drawn",
            found.setups.len(),
            found.drawn
        );
        (found.setups, found.drawn)
    } else {
        (draw_episodes(&clip_refs, &settings)?, a.episodes)
    };
    let indices: Vec<usize> = setups.iter().map(|s| s.index).collect();
    draw.check(&a.draw, &indices)?;
    let needs_motion = planners
        .iter()
        .any(|p| matches!(*p, "dc-forecast" | "scenario" | "policy"));
    // The motion weights, read once for the mean pose and every model-based row.
    let motion_weights = if needs_motion {
        Some(load_weights(&a.weights)?)
    } else {
        None
    };
    let mean = motion_weights
        .as_ref()
        .map(|wf| weights_mean_pose(wf, &a.weights))
        .transpose()?;
    // Its digests, read once, for checking every policy row against.
    let motion_digests = planners
        .contains(&"policy")
        .then_some(motion_weights.as_ref())
        .flatten()
        .map(|w| provenance::MotionDigests::of(&a.weights, w));
    // One row per planner, and per policy file and draw count for `policy`.
    // (label, planner, policy file, draws, fallback: "escape", "mpc" or "compete", check)
    type Run<'a> = (
        String,
        &'a str,
        Option<&'a std::path::PathBuf>,
        usize,
        &'a str,
        HumanCheck,
    );
    let mut runs: Vec<Run> = Vec::new();
    for kind in &planners {
        if *kind == "policy" {
            for (i, f) in a.policy.iter().enumerate() {
                for &k in &policy_samples {
                    let mut label = if i == 0 {
                        "policy".to_string()
                    } else {
                        format!("policy{}", i + 1)
                    };
                    if k == 1 {
                        runs.push((label, kind, Some(f), k, "escape", HumanCheck::Reachable));
                        continue;
                    }
                    label += &format!("-best{k}");
                    for &fb in &policy_fallback {
                        let label = match fb {
                            "mpc" => format!("{label}-mpc"),
                            "compete" => format!("{label}-compete"),
                            _ => label.clone(),
                        };
                        for chk in &policy_check {
                            let (label, check) = if *chk == "cv" {
                                (format!("{label}-cv"), HumanCheck::ConstantVelocity)
                            } else {
                                (label.clone(), HumanCheck::Reachable)
                            };
                            runs.push((label, kind, Some(f), k, fb, check));
                        }
                    }
                }
            }
        } else {
            runs.push((
                kind.to_string(),
                kind,
                None,
                1,
                "escape",
                HumanCheck::Reachable,
            ));
        }
    }
    let mut rows = Vec::new();
    let mut flown = Vec::new();
    for (name, kind, policy_file, draws, fallback, check) in &runs {
        let mut p: Box<dyn Planner> = match *kind {
            "dc-static" => Box::new(DcPlanner::new(DcBaseline::Static)),
            "dc-cv" => Box::new(DcPlanner::new(DcBaseline::ConstantVelocity)),
            "reachable" => Box::new(DcPlanner::new(DcBaseline::Reachable)),
            "no-human" => Box::new(DcPlanner::new(DcBaseline::Static)),
            "dc-forecast" => Box::new(ForecastPlanner::new(
                model_method(
                    motion_weights.as_ref().expect("read for model rows"),
                    1,
                    a.seed,
                )?,
                mean.expect("loaded for model planners"),
            )),
            "scenario" => Box::new(ForecastPlanner::new(
                model_method(
                    motion_weights.as_ref().expect("read for model rows"),
                    a.samples,
                    a.seed,
                )?,
                mean.expect("loaded for model planners"),
            )),
            _ => {
                let file = policy_file.expect("a policy row has its file");
                let gpu = Gpu::new()?;
                let motion = humanflow::HumanFlow::load(
                    &gpu,
                    motion_weights.as_ref().expect("read for policy rows"),
                )?;
                let policy_weights = load_weights(file)?;
                provenance::check_policy_motion_record(
                    &policy_weights,
                    file,
                    motion_digests.as_ref().expect("digested for policy rows"),
                )?;
                let policy = humanflow::HumanFlow::load(&gpu, &policy_weights)
                    .map_err(|e| format!("--policy {}: {e}", file.display()))?;
                let planner = PolicyPlanner::best_of(
                    gpu,
                    &motion,
                    &policy,
                    mean.expect("loaded"),
                    a.seed,
                    *draws,
                )?
                .with_check(*check);
                Box::new(match *fallback {
                    "mpc" => planner.with_mpc_fallback(),
                    "compete" => planner.with_competing_mpc(),
                    _ => planner,
                })
            }
        };
        let bar = progress::Progress::new(setups.len() as u64, &format!("{name}: episodes"));
        // The reference row flies the same episodes with nobody in the way.
        let empty: Vec<EpisodeSetup>;
        let flies = if *kind == "no-human" {
            empty = setups.iter().map(EpisodeSetup::without_human).collect();
            &empty
        } else {
            &setups
        };
        let episodes = fly(p.as_mut(), &model, flies, &sim, |setup, ep| {
            if let Some(c) = &ep.collision {
                bar.suspend(|| eprintln!("{name}: episode {} ({}): {c}", setup.index, setup.clip));
            }
            bar.inc(1);
        })?;
        bar.finish();
        let full = match policy_file {
            Some(f) if a.policy.len() > 1 => format!("{} — {}", p.name(), file_label(f)),
            _ if *kind == "no-human" => format!("{}, nobody in the way (reference)", p.name()),
            _ => p.name(),
        };
        rows.push(Summary::of(&full, &episodes));
        flown.push((name.as_str(), full, episodes));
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
    println!("{md}");
    std::fs::create_dir_all(&a.output).map_err(|e| format!("{}: {e}", a.output.display()))?;
    // Every parameter that tells runs apart is in the name, so no run overwrites another's.
    let tag = |p: &std::path::Path, pre: &str| {
        provenance::sha256_file(p).map_or(String::new(), |h| format!("-{pre}{}", &h[..8]))
    };
    let mut stem = format!(
        "fly-{}-noise{}{}-scenes-{}-seed{}-n{}-steps{}",
        planners.join("+"),
        a.noise,
        if a.occlusion { "-occlusion" } else { "" },
        a.scenes,
        a.seed,
        a.episodes,
        a.max_steps
    );
    stem += &format!("-buffer{}", a.body_buffer);
    // The clips flown: the split's, or those found under --data.
    stem += &format!(
        "-clips{}",
        &provenance::sha256_bytes(
            clips_used
                .iter()
                .map(|n| n.as_str())
                .collect::<Vec<_>>()
                .join("\n")
                .as_bytes(),
        )[..8]
    );
    if a.in_the_way {
        stem += "-in-the-way";
    }
    if planners.contains(&"scenario") {
        stem += &format!("-s{}", a.samples);
    }
    if needs_motion {
        stem += &tag(&a.weights, "w");
    }
    if planners.contains(&"policy") {
        for f in &a.policy {
            stem += &tag(f, "p");
        }
        if policy_samples != [1] {
            let k: Vec<String> = policy_samples.iter().map(|k| k.to_string()).collect();
            stem += &format!("-k{}", k.join("+"));
        }
        // (Checked above: a fallback other than the default comes with a best-of-K row.)
        if policy_fallback != ["compete"] {
            stem += &format!("-fb{}", policy_fallback.join("+"));
        }
        if policy_check != ["reachable"] {
            stem += &format!("-chk{}", policy_check.join("+"));
        }
    }
    if a.human_speed != SimSettings::default().human_speed {
        stem += &format!("-v{}", a.human_speed);
    }
    if sim.verify_horizon != SimSettings::default().verify_horizon {
        stem += &format!("-vh{}", a.verify_horizon);
    }
    if sim.observed_speed_margin != SimSettings::default().observed_speed_margin {
        stem += &format!("-osm{}", sim.observed_speed_margin);
    }
    if sim.reach_through_bones != SimSettings::default().reach_through_bones {
        stem += if sim.reach_through_bones {
            "-bones"
        } else {
            "-nobones"
        };
    }
    let json = serde_json::json!({
        "command": provenance::command(),
        "planners": flown.iter().map(|(n, full, _)| serde_json::json!({"planner": n, "name": full})).collect::<Vec<_>>(),
        "summary": rows,
        "paired_time_to_goal": paired,
        "seed": a.seed,
        "episodes": a.episodes,
        "in_the_way": a.in_the_way,
        "episodes_drawn": drawn,
        "noise": a.noise,
        "occlusion": a.occlusion,
        "max_steps": a.max_steps,
        "sim": sim,
        "scenes": a.scenes,
        "rooms": a.rooms.iter().map(|r| r.display().to_string()).collect::<Vec<_>>(),
        "p_room": a.p_room,
        "samples": a.samples,
        "policy_samples": planners.contains(&"policy").then_some(&policy_samples),
        "policy_fallback": planners.contains(&"policy").then_some(&policy_fallback),
        "policy_check": planners.contains(&"policy").then_some(&policy_check),
        "weights": needs_motion.then(|| provenance::weights(&a.weights)),
        "policy": planners.contains(&"policy").then(|| a.policy.iter().map(|f| provenance::weights(f)).collect::<Vec<_>>()),
        "data": a.data.display().to_string(),
        "split": a.split.as_ref().map(|p| serde_json::json!({"path": p.display().to_string(), "sha256": provenance::sha256_file(p)})),
        "clips": clips_used,
        "engine": {"version": env!("CARGO_PKG_VERSION")},
        "setups": setups.iter().map(|s| serde_json::json!({
            "episode": s.index, "clip": s.clip, "human_start": s.human_start,
            "start": s.start, "goal": s.goal, "draws": s.draws,
            "scene": s.scene.as_ref().map(|sc| sc.kind.clone()),
        })).collect::<Vec<_>>(),
        "flights": flown.iter().map(|(n, _, eps)| serde_json::json!({"planner": n, "episodes": eps})).collect::<Vec<_>>(),
    });
    let json_path = a.output.join(format!("{stem}.json"));
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)?)
        .map_err(|e| format!("{}: {e}", json_path.display()))?;
    let md_path = a.output.join(format!("{stem}.md"));
    let header = format!(
        "<!-- {} -->\n{} episodes of validation motion, seed {}, noise {}, occlusion {}, scenes {}; every row on the same episodes.\n\n",
        provenance::command().join(" "),
        a.episodes,
        a.seed,
        a.noise,
        a.occlusion,
        a.scenes
    );
    std::fs::write(&md_path, header + &md).map_err(|e| format!("{}: {e}", md_path.display()))?;
    println!("wrote {} and {}", json_path.display(), md_path.display());
    let mut drawn = 0;
    for (name, full, episodes) in &flown {
        // The reference flew with nobody there: a picture of it among the person would lie.
        if *name == "no-human" {
            continue;
        }
        for (setup, ep) in setups.iter().zip(episodes) {
            let failed = ep.outcome != humanflow_navigation::sim::Outcome::GoalReached;
            if !draw.wants(setup.index, indices[0], failed) {
                continue;
            }
            let img =
                humanflow_navigation::picture::episode_picture(setup, ep, full, model.params.dt)?;
            let png = a
                .output
                .join(format!("{stem}-{name}-episode{}.png", setup.index));
            img.save(&png)
                .map_err(|e| format!("{}: {e}", png.display()))?;
            write_episode_npz(
                &a.output
                    .join(format!("{stem}-{name}-episode{}.npz", setup.index)),
                setup,
                ep,
                model.params.dt,
            )?;
            drawn += 1;
        }
    }
    if drawn > 0 {
        println!(
            "drew {drawn} episode picture(s) as {}-PLANNER-episodeN.png, each with its .npz (for a recording: python -m humanflow.recording FILE.npz)",
            a.output.join(&stem).display()
        );
    }
    Ok(())
}

/// The comma-separated words of `flag`'s value `given`, each one of `allowed` and each once.
fn choices<'a>(flag: &str, given: &'a str, allowed: &[&str]) -> CliResult<Vec<&'a str>> {
    let mut out: Vec<&str> = Vec::new();
    for part in given.split(',').map(str::trim) {
        if !allowed.contains(&part) || out.contains(&part) {
            let names = match allowed {
                [a, b] => format!("{a} or {b}"),
                _ => allowed.join(", "),
            };
            return Err(format!("{flag} {given:?}: {part:?} is not {names} (each once)").into());
        }
        out.push(part);
    }
    Ok(out)
}

/// The refusal of a `flag` that only best-of-K rows use, given without one.
fn no_best_of(flag: &str, given: &str, what: &str, samples: &str) -> CliError {
    format!(
        "{flag} {given:?}: only the best-of-K rows {what}; add a count above 1 to \
         --policy-samples (now {samples:?})"
    )
    .into()
}

/// One flown episode's arrays, for a recording (`python -m humanflow.recording`): the human
/// at every step of the flight `[S + 1, 22, 3]`, the MAV's path `[S + 1, 3]`, start, goal, the
/// step of the closest approach, the scene's points within 2 m of the path (at most 20,000,
/// evenly taken) and the step length.
fn write_episode_npz(
    path: &std::path::Path,
    setup: &humanflow_navigation::episodes::EpisodeSetup,
    ep: &humanflow_navigation::sim::Episode,
    dt: f64,
) -> CliResult {
    let steps = ep.path.len();
    let human: Vec<f32> = (0..steps)
        .flat_map(|k| setup.human_at(k).iter().flat_map(|p| p.map(|c| c as f32)))
        .collect();
    let mav: Vec<f32> = ep.path.iter().flat_map(|p| p.map(|c| c as f32)).collect();
    let flown: Vec<[f64; 2]> = ep.path.iter().step_by(3).map(|p| [p[0], p[1]]).collect();
    let near = setup.scene.as_ref().map_or_else(Vec::new, |sc| {
        super::points_near(&sc.points, &flown, 2.0, 20_000)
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

/// The BVH clips (`.bvh`, `.bvh.gz`) under `data` (a folder, searched recursively, or one
/// file): the folder [`load_clips`] reads them from and their names relative to it. None is an
/// error.
fn bvh_clips_under(data: &std::path::Path) -> CliResult<(std::path::PathBuf, Vec<String>)> {
    let files = humanflow::motion::input::find_motion_files(data)?;
    let base = if data.is_file() {
        data.parent()
            .unwrap_or(std::path::Path::new(""))
            .to_path_buf()
    } else {
        data.to_path_buf()
    };
    let bvh = |p: &std::path::Path| {
        let n = p.to_string_lossy().to_ascii_lowercase();
        n.ends_with(".bvh") || n.ends_with(".bvh.gz")
    };
    let names: Vec<String> = files
        .iter()
        .filter(|f| bvh(f))
        .filter_map(|f| f.strip_prefix(&base).ok())
        .map(|rel| rel.display().to_string())
        .collect();
    if names.is_empty() {
        return Err(format!(
            "--data {}: no BVH clip (.bvh, .bvh.gz) found; fly replays skeletal clips",
            data.display()
        )
        .into());
    }
    Ok((base, names))
}
