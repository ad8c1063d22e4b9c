//! `humanflow make-policy-data`: scenario-MPC expert controls on HumanFlow forecasts, for training the policy.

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
    #[arg(long)]
    pub(crate) weights: std::path::PathBuf,
    /// Items in all shards together.
    #[arg(long, default_value_t = 1000)]
    pub(crate) items: usize,
    /// This machine's shard, `i/n`: items with index ≡ i (mod n).
    #[arg(long, default_value = "0/1")]
    pub(crate) shard: String,
    /// Human futures per item (scenarios).
    #[arg(long, default_value_t = 10)]
    pub(crate) samples: usize,
    /// Items per output file.
    #[arg(long, default_value_t = 64)]
    pub(crate) chunk: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Output folder.
    #[arg(short, long, default_value = "out/policy-data")]
    pub(crate) output: std::path::PathBuf,
}

/// Run it.
pub(crate) fn run(a: Args) -> Result<(), String> {
    make_policy_data(
        &a.data, &a.split, &a.weights, a.items, &a.shard, a.samples, a.chunk, a.seed, &a.output,
    )
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn make_policy_data(
    data: &std::path::Path,
    split_file: &std::path::Path,
    weights: &std::path::Path,
    items: usize,
    shard: &str,
    samples: usize,
    chunk: usize,
    seed: u64,
    output: &std::path::Path,
) -> Result<(), String> {
    use humanflow::control::policy_data::{write_shard, PolicyDataGenerator};
    use humanflow::motion::window::WINDOW;
    let (si, sn) = shard
        .split_once('/')
        .and_then(|(a, b)| Some((a.parse::<usize>().ok()?, b.parse::<usize>().ok()?)))
        .filter(|(a, b)| *b > 0 && a < b)
        .ok_or_else(|| format!("--shard {shard:?} must be i/n with 0 ≤ i < n"))?;
    if chunk == 0 || samples == 0 {
        return Err("--chunk and --samples must be ≥ 1".into());
    }
    if items == 0 {
        return Err("--items 0: a run that writes no item is an error (≥ 1)".into());
    }
    let (split, mean) = humanflow::motion::eval::Split::load(split_file)?;
    let (clips, left) = load_clips(data, &split.train);
    for l in &left {
        eprintln!("left out: {}: {}", l.clip, l.reason);
    }
    let clips: Vec<_> = clips.into_iter().filter(|c| c.frames() >= WINDOW).collect();
    if clips.is_empty() {
        return Err("no training clip of 48 frames or more".into());
    }
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let wf = load_weights(weights)?;
    let model = humanflow::HumanFlow::load(&gpu, &wf).map_err(|e| e.to_string())?;
    let m = model.motion().map_err(|e| e.to_string())?;
    let c = m.config().clone();
    let grid = vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()];
    let z_scene = model.encode_scene(&gpu, &grid).map_err(|e| e.to_string())?;
    let generator = PolicyDataGenerator::new(&gpu, m, z_scene, &clips, mean, samples, seed)
        .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let mine: Vec<usize> = (0..items).filter(|k| k % sn == si).collect();
    let bar = progress::Progress::new(mine.len() as u64, &format!("shard {si}/{sn}: items"));
    let (mut written, mut resumed, mut failed) = (0usize, 0usize, 0usize);
    for (ci, group) in mine.chunks(chunk).enumerate() {
        let file = output.join(format!("policy-data-{si}of{sn}-{ci:05}.safetensors"));
        if file.exists() {
            resumed += group.len();
            bar.inc(group.len() as u64);
            continue;
        }
        let (mut done, mut failures) = (Vec::new(), Vec::new());
        for &item in group {
            match generator.item(item).map_err(|e| e.to_string())? {
                Ok(it) => done.push(it),
                Err(reason) => failures.push((item, reason)),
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
            samples,
        )?;
        for (item, reason) in &failures {
            bar.suspend(|| eprintln!("item {item}: {reason}"));
        }
    }
    bar.finish();
    println!("shard {si}/{sn}: {written} items written, {failed} failed (listed in each file's metadata), {resumed} already done");
    Ok(())
}
