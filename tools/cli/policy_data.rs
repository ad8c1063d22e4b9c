//! `humanflow make-policy-data`: scenario-MPC expert controls on HumanFlow forecasts in scenes,
//! for training the policy (`tools/train/train_policy.py`).

use super::*;

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of clips the split's names are relative to (for example the Bandai Namco
    /// clips).
    #[arg(long)]
    pub(crate) data: std::path::PathBuf,
    /// Split file: its training clips are used.
    #[arg(long, default_value = "weights/splits/bandai.json")]
    pub(crate) split: std::path::PathBuf,
    /// Engine weights of the motion model.
    #[arg(long, default_value = DEFAULT_WEIGHTS)]
    pub(crate) weights: std::path::PathBuf,
    /// Items in all shards together (MAV states; `--states` of them share a window).
    #[arg(long, default_value_t = 10000, conflicts_with = "dagger")]
    pub(crate) items: usize,
    /// MAV states per window (each with its own goal and expert controls).
    #[arg(long, default_value_t = 4, conflicts_with = "dagger")]
    pub(crate) states: usize,
    /// Label the policy's own flights instead of random MAV states (DAgger): this policy file
    /// flies episodes of the training clips in scenes (noise 0 or up to 5 and self-occlusion
    /// from the MAV, drawn per file), and the expert labels the states it reaches.
    #[arg(long)]
    pub(crate) dagger: Option<std::path::PathBuf>,
    /// With --dagger: episodes in all shards together (`--chunk` of them per file).
    #[arg(long, default_value_t = 96, requires = "dagger")]
    pub(crate) episodes: usize,
    /// With --dagger: label every N-th step of each flight.
    #[arg(long, default_value_t = 2, requires = "dagger")]
    pub(crate) every: usize,
    /// This machine's shard, `i/n`: windows with index ≡ i (mod n).
    #[arg(long, default_value = "0/1")]
    pub(crate) shard: String,
    /// Human futures per window (the expert's scenarios).
    #[arg(long, default_value_t = 10)]
    pub(crate) samples: usize,
    /// Windows per output file (with --dagger: episodes per output file).
    #[arg(long, default_value_t = 16)]
    pub(crate) chunk: usize,
    /// Room scans placed around the windows (else walls and boxes); repeatable.
    #[arg(long = "room")]
    pub(crate) rooms: Vec<std::path::PathBuf>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Metres the expert keeps beyond the 0.5 m collision distance from the human's body.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) body_buffer: f64,
    /// Label with one control sequence that avoids all the futures (the paper's "full
    /// avoidance" ablation) instead of one per future with the first control shared.
    #[arg(long, conflicts_with = "dagger")]
    pub(crate) full_avoidance: bool,
    /// Share (0–1) of the MAV states drawn with the human in the way, as the closed-loop
    /// episodes meet it: the MAV on one side of the human's way and its goal on the other, the
    /// straight flight passing the body (the rest are drawn at any bearing around the human).
    #[arg(long, default_value_t = 0.0, conflicts_with = "dagger")]
    pub(crate) in_the_way: f64,
    /// Output folder.
    #[arg(short, long, default_value = "out/policy-data")]
    pub(crate) output: std::path::PathBuf,
}

/// Manifest entries that runs of earlier versions did not write.
const NEWER_DIGESTS: [&str; 2] = ["weights_content_sha256", "weights_latent_inputs_sha256"];

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    use humanflow::motion::window::WINDOW;
    use humanflow_navigation::policy_data::{write_shard, PolicyDataGenerator};
    let (si, sn) = a
        .shard
        .split_once('/')
        .and_then(|(x, y)| Some((x.parse::<usize>().ok()?, y.parse::<usize>().ok()?)))
        .filter(|(x, y)| *y > 0 && x < y)
        .ok_or_else(|| format!("--shard {:?} must be i/n with 0 ≤ i < n", a.shard))?;
    if a.chunk == 0 || a.samples == 0 || a.states == 0 || a.every == 0 || a.episodes == 0 {
        return Err("--chunk, --samples, --states, --episodes and --every must be ≥ 1".into());
    }
    if !(a.body_buffer.is_finite() && a.body_buffer >= 0.0) {
        return Err(format!("--body-buffer {}: metres ≥ 0", a.body_buffer).into());
    }
    if !(0.0..=1.0).contains(&a.in_the_way) {
        return Err(format!(
            "--in-the-way {}: a share of the states, 0 to 1",
            a.in_the_way
        )
        .into());
    }
    if a.items == 0 {
        return Err("--items 0: a run that writes no item is an error (≥ 1)".into());
    }
    let (split, mean) = humanflow_lab::split::Split::load(&a.split)?;
    let (clips, left) = load_clips(&a.data, &split.train);
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    let clips: Vec<_> = clips.into_iter().filter(|c| c.frames() >= WINDOW).collect();
    if clips.is_empty() {
        return Err("no training clip of 48 frames or more".into());
    }
    let rooms = load_rooms(&a.rooms)?;
    std::fs::create_dir_all(&a.output).map_err(|e| format!("{}: {e}", a.output.display()))?;
    // The run's parameters: a rerun with the same ones resumes (finished files are kept), a
    // run with others into the same folder is refused, so no file mixes two runs.
    let wf = load_weights(&a.weights)?;
    // Read once: the manifest records them, and --dagger checks its policy against them.
    let digests = provenance::MotionDigests::of(&a.weights, &wf);
    let manifest = serde_json::json!({
        "format": "humanflow-policy-data-run",
        "weights_sha256": digests.file(),
        "weights_content_sha256": digests.content(),
        "weights_latent_inputs_sha256": digests.latent_inputs(),
        "split_sha256": provenance::sha256_file(&a.split),
        "items": a.items,
        "states": a.states,
        "samples": a.samples,
        "chunk": a.chunk,
        "shard": a.shard,
        "seed": a.seed,
        "body_buffer": a.body_buffer,
        "dagger": a.dagger.as_ref().map(|p| provenance::sha256_file(p)),
        "episodes": a.dagger.as_ref().map(|_| a.episodes),
        "every": a.dagger.as_ref().map(|_| a.every),
        "rooms": a.rooms.iter().map(|r| provenance::sha256_file(r)).collect::<Vec<_>>(),
        "clips": clips.len(),
    });
    let mut manifest = manifest;
    if a.full_avoidance {
        // Only where on, so that the manifests of earlier runs still match their reruns.
        manifest["full_avoidance"] = serde_json::json!(true);
    }
    if a.in_the_way > 0.0 {
        // Likewise only where drawn.
        manifest["in_the_way"] = serde_json::json!(a.in_the_way);
    }
    let manifest_path = a.output.join(format!("run-{si}of{sn}.json"));
    if manifest_path.exists() {
        let old: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&manifest_path)
                .map_err(|e| format!("{}: {e}", manifest_path.display()))?,
        )
        .map_err(|e| format!("{}: {e}", manifest_path.display()))?;
        if old.get("format") != manifest.get("format")
            || [(&old, &manifest), (&manifest, &old)].iter().any(|(x, y)| {
                x.as_object().is_none_or(|o| {
                    o.iter()
                        // The content and latent-input digests are newer than some runs:
                        // compared where both manifests have them.
                        .filter(|(k, _)| {
                            *k != "command"
                                && !(NEWER_DIGESTS.contains(&k.as_str())
                                    && old.get(k.as_str()).is_none())
                        })
                        .any(|(k, v)| y.get(k) != Some(v))
                })
            })
        {
            return Err(format!(
                "{} holds a run with other parameters ({}); choose another --output",
                a.output.display(),
                manifest_path.display()
            )
            .into());
        }
    } else {
        let mut m = manifest.clone();
        m["command"] = serde_json::json!(provenance::command());
        std::fs::write(&manifest_path, serde_json::to_string_pretty(&m)?)
            .map_err(|e| format!("{}: {e}", manifest_path.display()))?;
    }
    let gpu = Gpu::new()?;
    let model = humanflow::HumanFlow::load(&gpu, &wf)?;
    let m = model.motion()?;
    let c = m.config().clone();
    if let Some(policy_file) = &a.dagger {
        return dagger(
            &a,
            policy_file,
            (si, sn),
            &clips,
            &rooms,
            &gpu,
            (&wf, &digests),
            &model,
        );
    }
    let mut generator =
        PolicyDataGenerator::new(&gpu, m, &clips, &rooms, mean, a.samples, a.states, a.seed)?;
    generator.set_body_buffer(a.body_buffer);
    generator.set_full_avoidance(a.full_avoidance);
    generator.set_in_the_way(a.in_the_way)?;
    let windows = a.items.div_ceil(a.states);
    let mine: Vec<usize> = (0..windows).filter(|w| w % sn == si).collect();
    let bar = progress::Progress::new(mine.len() as u64, &format!("shard {si}/{sn}: windows"));
    let (mut written, mut resumed, mut failed) = (0usize, 0usize, 0usize);
    for (ci, group) in mine.chunks(a.chunk).enumerate() {
        let file = a
            .output
            .join(format!("policy-data-{si}of{sn}-{ci:05}.safetensors"));
        if file.exists() {
            resumed += group.len();
            bar.inc(group.len() as u64);
            continue;
        }
        let (mut done, mut failures) = (Vec::new(), Vec::new());
        for &w in group {
            for r in generator
                .window(w)
                .map_err(|e| format!("window {w}: {e}"))?
            {
                match r {
                    Ok(it) => done.push(it),
                    Err(f) => failures.push(f),
                }
            }
            bar.inc(1);
        }
        failed += failures.len();
        written += done.len();
        write_shard(
            &file,
            &done,
            &failures,
            c.latent_tokens,
            c.latent_dim,
            a.samples,
            a.states,
        )?;
        for (item, reason) in &failures {
            bar.suspend(|| eprintln!("item {item}: {reason}"));
        }
    }
    bar.finish();
    if written + resumed == 0 {
        return Err(
            format!("shard {si}/{sn}: no item written ({failed} failed, listed above)").into(),
        );
    }
    println!("shard {si}/{sn}: {written} items written, {failed} failed (listed in each file's metadata), windows already done: {resumed}");
    Ok(())
}

/// `--dagger`: the policy flies chunks of episodes of the training clips, the expert labels
/// every `--every`-th step; one file per chunk, resumable like the generator's.
#[allow(clippy::too_many_arguments)]
fn dagger(
    a: &Args,
    policy_file: &std::path::Path,
    (si, sn): (usize, usize),
    clips: &[humanflow::motion::clip::SkeletalClip],
    rooms: &[humanflow_lab::synth::RoomScan],
    gpu: &Gpu,
    (motion_weights, motion_digests): (&humanflow::weights::Weights, &provenance::MotionDigests),
    model: &humanflow::HumanFlow,
) -> CliResult {
    use humanflow::rng::hashed_uniform as uniform;
    use humanflow_navigation::dagger::Dagger;
    use humanflow_navigation::episodes::{draw_episodes, fly, EpisodeSettings, Scenes};
    use humanflow_navigation::mav::{MavModel, MavParams};
    use humanflow_navigation::planners::PolicyPlanner;
    use humanflow_navigation::policy_data::write_shard;
    use humanflow_navigation::sim::SimSettings;
    let m = model.motion()?;
    let c = m.config().clone();
    let mean = m.mean_frame();
    let flight_gpu = Gpu::new()?;
    let motion = humanflow::HumanFlow::load(&flight_gpu, motion_weights)?;
    let policy_weights = load_weights(policy_file)?;
    provenance::check_policy_motion_record(&policy_weights, policy_file, motion_digests)
        .map_err(|e| format!("--dagger: {e}"))?;
    let policy = humanflow::HumanFlow::load(&flight_gpu, &policy_weights)
        .map_err(|e| format!("--dagger {}: {e}", policy_file.display()))?;
    let mut planner = PolicyPlanner::new(flight_gpu, &motion, &policy, mean, a.seed)?;
    let flight = SimSettings::default();
    let per_episode = flight.max_steps.div_ceil(a.every);
    let expert = SimSettings {
        body_buffer: a.body_buffer,
        ..SimSettings::default()
    };
    let mut labeller = Dagger::new(
        &mut planner,
        gpu,
        m,
        mean,
        a.samples,
        expert,
        a.every,
        per_episode,
        a.seed,
    )?;
    let mav = MavModel::new(MavParams::default());
    let clip_refs: Vec<_> = clips.iter().collect();
    let chunks = a.episodes.div_ceil(a.chunk);
    let mine: Vec<usize> = (0..chunks).filter(|ci| ci % sn == si).collect();
    let bar = progress::Progress::new(
        mine.iter()
            .map(|ci| a.chunk.min(a.episodes - ci * a.chunk) as u64)
            .sum(),
        &format!("shard {si}/{sn}: episodes"),
    );
    let (mut written, mut resumed, mut failed) = (0usize, 0usize, 0usize);
    for &ci in &mine {
        let n = a.chunk.min(a.episodes - ci * a.chunk);
        let file = a
            .output
            .join(format!("policy-data-dagger-{si}of{sn}-{ci:05}.safetensors"));
        if file.exists() {
            resumed += n;
            bar.inc(n as u64);
            continue;
        }
        // Each file its own noise level (0 half the time) and self-occlusion (half the time).
        let u = |k: u64| uniform(a.seed, ci as u64, k, 7);
        let noise = if u(0) < 0.5 { 0.0 } else { 5.0 * u(1) };
        let sim = SimSettings {
            occlusion: u(2) < 0.5,
            ..flight
        };
        let settings = EpisodeSettings {
            episodes: n,
            seed: a.seed ^ (ci as u64 + 1).wrapping_mul(0x2545_F491_4F6C_DD1D),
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
        labeller.number_from(ci * a.chunk);
        let episodes = fly(&mut labeller, &mav, &setups, &sim, |_, _| {})?;
        bar.inc(n as u64);
        let collisions = episodes.iter().filter(|e| e.outcome.is_collision()).count();
        bar.suspend(|| {
            eprintln!(
                "file {ci}: noise {noise:.1}, occlusion {}: {} items, {} unlabelled, {collisions}/{n} flights collided",
                sim.occlusion,
                labeller.items.len(),
                labeller.failures.len()
            )
        });
        written += labeller.items.len();
        failed += labeller.failures.len();
        write_shard(
            &file,
            &labeller.items,
            &labeller.failures,
            c.latent_tokens,
            c.latent_dim,
            a.samples,
            per_episode,
        )?;
    }
    bar.finish();
    if written + resumed == 0 {
        return Err(format!(
            "shard {si}/{sn}: no item written ({failed} situations unlabelled, listed in the files)"
        )
        .into());
    }
    println!("shard {si}/{sn}: {written} items written, {failed} unlabelled (listed in each file's metadata), episodes already done: {resumed}");
    Ok(())
}
