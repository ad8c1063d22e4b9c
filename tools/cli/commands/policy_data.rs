//! `humanflow make-policy-data`: scenario-MPC expert controls on HumanFlow forecasts in scenes,
//! for training the policy (`tools/train/train_policy.py`).

use std::path::PathBuf;

use humanflow_lab::report::Report;
use humanflow_navigation::jobs::{parse_shard, replay, PolicyDataJob};

use crate::CliResult;

/// Arguments of `make-policy-data`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of clips the split's names are relative to (for example the Bandai Namco
    /// clips).
    #[arg(long, required_unless_present = "replay")]
    data: Option<PathBuf>,
    /// Split file: its training clips are used.
    #[arg(long, default_value = "weights/splits/bandai.json")]
    split: PathBuf,
    /// Engine weights of the motion model.
    #[arg(long, default_value = crate::DEFAULT_WEIGHTS)]
    weights: PathBuf,
    /// Items in all shards together (MAV states; `--states` of them share a window).
    #[arg(long, default_value_t = 10000, conflicts_with = "dagger")]
    items: usize,
    /// MAV states per window (each with its own goal and expert controls).
    #[arg(long, default_value_t = 4, conflicts_with = "dagger")]
    states: usize,
    /// Label the policy's own flights instead of random MAV states (DAgger): this policy file
    /// flies episodes of the training clips in scenes (noise 0 or up to 5 and self-occlusion
    /// from the MAV, drawn per file), and the expert labels the states it reaches.
    #[arg(long)]
    dagger: Option<PathBuf>,
    /// With --dagger: episodes in all shards together (`--chunk` of them per file).
    #[arg(long, default_value_t = 96, requires = "dagger")]
    episodes: usize,
    /// With --dagger: label every N-th step of each flight.
    #[arg(long, default_value_t = 2, requires = "dagger")]
    every: usize,
    /// This machine's shard, `i/n`: windows with index ≡ i (mod n).
    #[arg(long, default_value = "0/1")]
    shard: String,
    /// Human futures per window (the expert's scenarios).
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Windows per output file (with --dagger: episodes per output file).
    #[arg(long, default_value_t = 16)]
    chunk: usize,
    /// Room scans placed around the windows (else walls and boxes); repeatable.
    #[arg(long = "room")]
    rooms: Vec<PathBuf>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Metres the expert keeps beyond the 0.5 m collision distance from the human's body.
    #[arg(long, default_value_t = 0.0)]
    body_buffer: f64,
    /// Label with one control sequence that avoids all the futures (the paper's "full
    /// avoidance" ablation) instead of one per future with the first control shared.
    #[arg(long, conflicts_with = "dagger")]
    full_avoidance: bool,
    /// Share (0–1) of the MAV states drawn with the human in the way, as the closed-loop
    /// episodes meet it: the MAV on one side of the human's way and its goal on the other, the
    /// straight flight passing the body (the rest are drawn at any bearing around the human).
    #[arg(long, default_value_t = 0.0, conflicts_with = "dagger")]
    in_the_way: f64,
    /// The expert's speed bound on each axis, m/s (the vehicle's by default); the flying
    /// states are drawn at up to it too.
    #[arg(long, default_value_t = 3.0, conflicts_with = "dagger")]
    max_speed: f64,
    /// Write nothing: fly every item of this folder's shards open-loop, each scenario's
    /// stored expert controls from the stored state against the person's stored true motion,
    /// and print what they meet (JSON, also written to FOLDER/replay.json).
    #[arg(long, value_name = "FOLDER", conflicts_with_all = ["dagger", "data"])]
    replay: Option<PathBuf>,
    /// Output folder.
    #[arg(short, long, default_value = "out/policy-data")]
    output: PathBuf,
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    if let Some(folder) = &a.replay {
        let r = replay(folder, report)?;
        let text = serde_json::to_string_pretty(&r)?;
        let out = folder.join("replay.json");
        std::fs::write(&out, &text).map_err(|e| format!("{}: {e}", out.display()))?;
        println!("{text}");
        return Ok(());
    }
    let Some(data) = a.data else {
        return Err("--data is needed unless --replay is given".into());
    };
    let job = PolicyDataJob {
        data,
        split: a.split,
        weights: a.weights,
        items: a.items,
        states: a.states,
        dagger: a.dagger,
        episodes: a.episodes,
        every: a.every,
        shard: parse_shard(&a.shard)?,
        shard_text: a.shard,
        samples: a.samples,
        chunk: a.chunk,
        rooms: a.rooms,
        seed: a.seed,
        body_buffer: a.body_buffer,
        full_avoidance: a.full_avoidance,
        in_the_way: a.in_the_way,
        max_speed: a.max_speed,
        output: a.output,
    };
    let (si, sn) = job.shard;
    let r = job.run(report)?;
    if job.dagger.is_some() {
        println!("shard {si}/{sn}: {} items written, {} unlabelled (listed in each file's metadata), episodes already done: {}", r.written, r.failed, r.resumed);
    } else {
        println!("shard {si}/{sn}: {} items written, {} failed (listed in each file's metadata), windows already done: {}", r.written, r.failed, r.resumed);
    }
    Ok(())
}
