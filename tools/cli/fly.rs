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
    use humanflow::control::episodes::{run_episodes, EpisodeSettings, Summary};
    use humanflow::control::mav::{MavModel, MavParams};
    use humanflow::control::planners::{ForecastPlanner, PolicyPlanner};
    use humanflow::control::sim::{DcBaseline, DcPlanner, Planner, SimSettings};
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
    let runs = run_episodes(
        p.as_mut(),
        &model,
        &long,
        &EpisodeSettings {
            episodes,
            seed,
            noise,
            sim: settings,
        },
        |e, run| {
            if let Some(f) = &run.episode.failure {
                bar.suspend(|| eprintln!("episode {e} ({}): {f}", run.clip));
            }
            bar.inc(1);
        },
    )
    .map_err(|e| e.to_string())?;
    bar.finish();
    let summary = Summary::of(&p.name(), &runs);
    let md = summary.markdown();
    println!("{md}");
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    // Every parameter that tells runs apart is in the name, so no run overwrites another's.
    let weights_tag = weights
        .and_then(provenance::sha256_file)
        .map_or(String::new(), |h| format!("-w{}", &h[..8]));
    let stem = format!(
        "fly-{planner}-noise{noise}{}-seed{seed}-n{episodes}-s{samples}{weights_tag}",
        if occlusion { "-occlusion" } else { "" }
    );
    let json = serde_json::json!({
        "command": provenance::command(),
        "planner": p.name(),
        "summary": summary,
        "seed": seed,
        "noise": noise,
        "occlusion": occlusion,
        "max_steps": max_steps,
        "samples": samples,
        "weights": weights.map(provenance::weights),
        "data": data.display().to_string(),
        "split": {"path": split_file.display().to_string(), "sha256": provenance::sha256_file(split_file)},
        "engine": {"version": env!("CARGO_PKG_VERSION")},
        "episodes": runs.iter().map(|r| &r.episode).collect::<Vec<_>>(),
    });
    std::fs::write(
        output.join(format!("{stem}.json")),
        serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    std::fs::write(output.join(format!("{stem}.md")), &md).map_err(|e| e.to_string())?;
    if let Some(first) = runs.first() {
        let img = humanflow::control::picture::episode_views(&first.episode, &first.human);
        let png = output.join(format!("{stem}-episode0.png"));
        img.save(&png)
            .map_err(|e| format!("{}: {e}", png.display()))?;
        println!(
            "wrote {} (top-down and side view of episode 0)",
            png.display()
        );
    }
    Ok(())
}
