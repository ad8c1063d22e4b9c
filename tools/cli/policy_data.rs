//! `humanflow make-policy-data`: scenario-MPC expert controls on HumanFlow forecasts in scenes,
//! for training the policy (`tools/train/train_policy.py`).

use super::*;

/// Arguments of the subcommand.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of clips.
    #[arg(long, default_value = "../shared/data")]
    pub(crate) data: std::path::PathBuf,
    /// Split file: its training clips are used.
    #[arg(long, default_value = "weights/splits/bandai.json")]
    pub(crate) split: std::path::PathBuf,
    /// Engine weights of the motion model.
    #[arg(long, default_value = DEFAULT_WEIGHTS)]
    pub(crate) weights: std::path::PathBuf,
    /// Items in all shards together (MAV states; `--states` of them share a window).
    #[arg(long, default_value_t = 10000)]
    pub(crate) items: usize,
    /// MAV states per window (each with its own goal and expert controls).
    #[arg(long, default_value_t = 4)]
    pub(crate) states: usize,
    /// This machine's shard, `i/n`: windows with index ≡ i (mod n).
    #[arg(long, default_value = "0/1")]
    pub(crate) shard: String,
    /// Human futures per window (the expert's scenarios).
    #[arg(long, default_value_t = 10)]
    pub(crate) samples: usize,
    /// Windows per output file.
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
    /// Output folder.
    #[arg(short, long, default_value = "out/policy-data")]
    pub(crate) output: std::path::PathBuf,
}

/// Run it.
pub(crate) fn run(a: Args) -> CliResult {
    use humanflow::control::policy_data::{write_shard, PolicyDataGenerator};
    use humanflow::motion::window::WINDOW;
    let (si, sn) = a
        .shard
        .split_once('/')
        .and_then(|(x, y)| Some((x.parse::<usize>().ok()?, y.parse::<usize>().ok()?)))
        .filter(|(x, y)| *y > 0 && x < y)
        .ok_or_else(|| format!("--shard {:?} must be i/n with 0 ≤ i < n", a.shard))?;
    if a.chunk == 0 || a.samples == 0 || a.states == 0 {
        return Err("--chunk, --samples and --states must be ≥ 1".into());
    }
    if !(a.body_buffer.is_finite() && a.body_buffer >= 0.0) {
        return Err(format!("--body-buffer {}: metres ≥ 0", a.body_buffer).into());
    }
    if a.items == 0 {
        return Err("--items 0: a run that writes no item is an error (≥ 1)".into());
    }
    let (split, mean) = humanflow::motion::split::Split::load(&a.split)?;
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
    let manifest = serde_json::json!({
        "format": "humanflow-policy-data-run",
        "weights_sha256": provenance::sha256_file(&a.weights),
        "split_sha256": provenance::sha256_file(&a.split),
        "items": a.items,
        "states": a.states,
        "samples": a.samples,
        "chunk": a.chunk,
        "shard": a.shard,
        "seed": a.seed,
        "body_buffer": a.body_buffer,
        "rooms": a.rooms.iter().map(|r| provenance::sha256_file(r)).collect::<Vec<_>>(),
        "clips": clips.len(),
    });
    let manifest_path = a.output.join(format!("run-{si}of{sn}.json"));
    if manifest_path.exists() {
        let old: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&manifest_path)
                .map_err(|e| format!("{}: {e}", manifest_path.display()))?,
        )
        .map_err(|e| format!("{}: {e}", manifest_path.display()))?;
        if old.get("format") != manifest.get("format")
            || old.as_object().map(|o| {
                o.iter()
                    .filter(|(k, _)| *k != "command")
                    .any(|(k, v)| manifest.get(k) != Some(v))
            }) != Some(false)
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
    let wf = load_weights(&a.weights)?;
    let model = humanflow::HumanFlow::load(&gpu, &wf)?;
    let m = model.motion()?;
    let c = m.config().clone();
    let mut generator =
        PolicyDataGenerator::new(&gpu, m, &clips, &rooms, mean, a.samples, a.states, a.seed)?;
    generator.set_body_buffer(a.body_buffer);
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
