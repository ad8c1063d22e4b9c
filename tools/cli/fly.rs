//! `humanflow fly`: closed-loop MAV episodes among replayed humans (Table III).

use super::*;

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// dc-static, dc-cv, reachable, dc-forecast or scenario (the last two with --weights).
    #[arg(long, default_value = "dc-static")]
    pub(crate) planner: String,
    /// Episodes.
    #[arg(long, default_value_t = 50)]
    pub(crate) episodes: usize,
    /// Seed of clips, start frames, starts and goals.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Folder of clips.
    #[arg(long, default_value = "../shared/data")]
    pub(crate) data: std::path::PathBuf,
    /// Split file: its validation clips are replayed.
    #[arg(long, default_value = "weights/splits/bandai.json")]
    pub(crate) split: std::path::PathBuf,
    /// Steps (0.1 s) before an episode times out.
    #[arg(long, default_value_t = 150)]
    pub(crate) max_steps: usize,
    /// Observation noise level of the human as the planner sees it (e.g. 5), 0 for none.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) noise: f64,
    /// The human's body hides joints from the MAV (hidden joints keep their last seen place).
    #[arg(long)]
    pub(crate) occlusion: bool,
    /// Motion-model weights, for dc-forecast (one sample) and scenario (--samples samples).
    #[arg(long)]
    pub(crate) weights: Option<std::path::PathBuf>,
    /// Human futures of the scenario planner.
    #[arg(long, default_value_t = 10)]
    pub(crate) samples: usize,
    /// Output folder.
    #[arg(short, long, default_value = "out")]
    pub(crate) output: std::path::PathBuf,
}

/// Run it.
pub(crate) fn run(a: Args) -> Result<(), String> {
    fly(
        &a.planner,
        a.episodes,
        a.seed,
        &a.data,
        &a.split,
        a.max_steps,
        a.noise,
        a.occlusion,
        a.weights.as_deref(),
        a.samples,
        &a.output,
    )
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn fly(
    planner: &str,
    episodes: usize,
    seed: u64,
    data: &std::path::Path,
    split_file: &std::path::Path,
    max_steps: usize,
    noise: f64,
    occlusion: bool,
    weights: Option<&std::path::Path>,
    samples: usize,
    output: &std::path::Path,
) -> Result<(), String> {
    use humanflow::control::mav::{MavModel, MavParams};
    use humanflow::control::planners::{ForecastPlanner, PolicyPlanner};
    use humanflow::control::sim::{
        percentile, run_episode, sample_start_goal, DcBaseline, DcPlanner, Planner, SimSettings,
    };
    use humanflow::motion::protocol::uniform;
    if episodes == 0 {
        return Err("--episodes 0: a run of no episode measures nothing (≥ 1)".into());
    }
    if max_steps == 0 {
        return Err("--max-steps 0: an episode needs ≥ 1 step".into());
    }
    if !(0.0..=10.0).contains(&noise) {
        return Err(format!(
            "--noise {noise}: the noise level must be in 0..=10"
        ));
    }
    if samples == 0 {
        return Err("--samples must be ≥ 1".into());
    }
    let (split, mean) = humanflow::motion::eval::Split::load(split_file)?;
    let needs =
        || weights.ok_or_else(|| format!("planner {planner} needs --weights (a motion model)"));
    let mut p: Box<dyn Planner> = match planner {
        "dc-static" => Box::new(DcPlanner { kind: DcBaseline::Static, esdf: None }),
        "dc-cv" => Box::new(DcPlanner { kind: DcBaseline::ConstantVelocity, esdf: None }),
        "reachable" => Box::new(DcPlanner { kind: DcBaseline::Reachable, esdf: None }),
        "dc-forecast" => Box::new(ForecastPlanner::new(model_method(needs()?, 1, 0)?, mean)),
        "scenario" => Box::new(ForecastPlanner::new(model_method(needs()?, samples, 0)?, mean)),
        "policy" => {
            let gpu = Gpu::new().map_err(|e| e.to_string())?;
            let model = humanflow::HumanFlow::load(&gpu, &load_weights(needs()?)?)
                .map_err(|e| e.to_string())?;
            Box::new(PolicyPlanner::new(gpu, &model, mean).map_err(|e| e.to_string())?)
        }
        other => return Err(format!("unknown planner {other:?} (dc-static, dc-cv, reachable, dc-forecast, scenario, policy)")),
    };
    let settings = SimSettings {
        max_steps,
        occlusion,
        ..SimSettings::default()
    };
    let (clips, left) = load_clips(data, &split.val);
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    let long: Vec<_> = clips.iter().filter(|c| c.frames() > 40).collect();
    if long.is_empty() {
        return Err("no clip of more than 4 s to replay".into());
    }
    let model = MavModel::new(MavParams::default());
    let bar = progress::Progress::new(episodes as u64, &format!("{planner}: episodes"));
    let mut results = Vec::new();
    let mut first: Option<(
        humanflow::control::sim::Episode,
        Vec<humanflow::control::mpc::Joints>,
    )> = None;
    for e in 0..episodes {
        let clip = long[(uniform(seed, e as u64, 1, 0) * long.len() as f64) as usize];
        let joints = clip.joints(None).map_err(|e| e.to_string())?;
        let room = joints.len().saturating_sub(max_steps + 1);
        let start_frame = (uniform(seed, e as u64, 2, 0) * (room + 1) as f64) as usize;
        let human: Vec<_> = joints[start_frame..].to_vec();
        // Observation noise of level k through forward kinematics, as in the tracking protocols.
        let noisy = if noise > 0.0 {
            let mut n = humanflow::motion::protocol::GaussianPoseNoise {
                level: noise,
                seed: seed ^ e as u64,
                units_per_metre: 1.0 / clip.map().units,
            };
            Some(clip.joints(Some(&mut n)).map_err(|e| e.to_string())?[start_frame..].to_vec())
        } else {
            None
        };
        let (start, goal) = sample_start_goal(&human[0], seed ^ (e as u64) << 20, settings.margin);
        let mut ep = run_episode(
            p.as_mut(),
            &model,
            &human,
            noisy.as_deref(),
            start,
            goal,
            &settings,
        );
        ep.human_start = start_frame;
        if let Some(f) = &ep.failure {
            bar.suspend(|| eprintln!("episode {e} ({}): {f}", clip.file));
        }
        if first.is_none() {
            first = Some((ep.clone(), human.clone()));
        }
        results.push(ep);
        bar.inc(1);
    }
    bar.finish();
    let safe = results.iter().filter(|r| r.safe).count();
    let mut ttg: Vec<f64> = results.iter().filter_map(|r| r.time_to_goal).collect();
    ttg.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let solver_ms =
        1e3 * results.iter().map(|r| r.solver_time).sum::<f64>() / results.len().max(1) as f64;
    let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.1}"));
    let md = format!(
        "| Planner | episodes | collision-free | reached goal | time-to-goal p25 / p50 / p75 (s) | planning ms/step |\n|---|---|---|---|---|---|\n| {} | {} | {:.0} % | {} | {} / {} / {} | {:.1} |\n",
        p.name(),
        results.len(),
        100.0 * safe as f64 / results.len().max(1) as f64,
        ttg.len(),
        f(percentile(&ttg, 25.0)),
        f(percentile(&ttg, 50.0)),
        f(percentile(&ttg, 75.0)),
        solver_ms
    );
    println!("{md}");
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let json = serde_json::json!({"planner": p.name(), "seed": seed, "episodes": results});
    std::fs::write(
        output.join(format!("fly-{planner}.json")),
        serde_json::to_string_pretty(&json).unwrap(),
    )
    .map_err(|e| e.to_string())?;
    std::fs::write(output.join(format!("fly-{planner}.md")), &md).map_err(|e| e.to_string())?;
    if let Some((ep, human)) = first {
        let img = humanflow::control::picture::episode_views(&ep, &human);
        let png = output.join(format!("fly-{planner}-episode0.png"));
        img.save(&png)
            .map_err(|e| format!("{}: {e}", png.display()))?;
        println!(
            "wrote {} (top-down and side view of episode 0)",
            png.display()
        );
    }
    Ok(())
}
