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
    use humanflow::control::mav::{MavModel, MavParams, NX};
    use humanflow::control::mpc::{solve, MpcSettings, ScenarioProblem};
    use humanflow::control::sim::sample_start_goal;
    use humanflow::motion::protocol::uniform;
    use humanflow::motion::window::{build_observation, WINDOW};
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
    let horizon = 20usize.min(WINDOW - 1);
    let t_obs = WINDOW - horizon;
    let grid = vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()];
    let z_scene = model.encode_scene(&gpu, &grid).map_err(|e| e.to_string())?;
    let mav = MavModel::new(MavParams::default());
    std::fs::create_dir_all(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let mine: Vec<usize> = (0..items).filter(|k| k % sn == si).collect();
    let bar = progress::Progress::new(mine.len() as u64, &format!("shard {si}/{sn}: items"));
    let (mut written, mut resumed, mut failed) = (0usize, 0usize, 0usize);
    for (ci, group) in mine.chunks(chunk).enumerate() {
        let stem = output.join(format!("policy-data-{si}of{sn}-{ci:05}"));
        let file = stem.with_extension("safetensors");
        if file.exists() {
            resumed += group.len();
            bar.inc(group.len() as u64);
            continue;
        }
        let (mut zn, mut zs, mut st, mut ctrl, mut ids) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut failures = Vec::new();
        for &item in group {
            let u = |k: u64| uniform(seed, item as u64, k, 3);
            let clip = &clips[(u(0) * clips.len() as f64) as usize];
            let joints = clip.joints(None).map_err(|e| e.to_string())?;
            let start = (u(1) * (joints.len() - WINDOW + 1) as f64) as usize;
            let window = &joints[start..start + WINDOW];
            let visible = vec![[true; 22]; WINDOW];
            let obs = build_observation(window, &visible, t_obs, &mean)
                .map_err(|e| format!("{}: {e}", clip.file))?;
            let z = model
                .encode_noisy(&gpu, &obs.encoder_input())
                .map_err(|e| e.to_string())?;
            let zrep: Vec<f32> = z.iter().copied().cycle().take(samples * z.len()).collect();
            let (_, motion) = model
                .sample(
                    &gpu,
                    &zrep,
                    &z_scene,
                    None,
                    seed ^ (item as u64).wrapping_mul(0x9E37_79B9),
                )
                .map_err(|e| e.to_string())?;
            let futures: Vec<Vec<[[f64; 3]; 22]>> = (0..samples)
                .map(|s| {
                    (t_obs..WINDOW)
                        .map(|k| {
                            let mut f = [[0.0; 3]; 22];
                            for (j, p) in f.iter_mut().enumerate() {
                                let o = ((s * WINDOW + k) * 22 + j) * 3;
                                *p = obs.transform.to_world([
                                    motion[o] as f64,
                                    motion[o + 1] as f64,
                                    motion[o + 2] as f64,
                                ]);
                            }
                            f
                        })
                        .collect()
                })
                .collect();
            let (p0, goal) = sample_start_goal(&window[t_obs - 1], seed ^ item as u64, 0.5);
            let mut x0 = [0.0; NX];
            x0[..3].copy_from_slice(&p0);
            // A small initial horizontal velocity.
            x0[3] = 0.5 * (u(3) - 0.5);
            x0[4] = 0.5 * (u(4) - 0.5);
            let problem = ScenarioProblem {
                model: &mav,
                x0,
                goal,
                horizon,
                humans: &futures,
                esdf: None,
                margin: 0.5,
                growth: &[],
            };
            match solve(&problem, &MpcSettings::default()) {
                Ok(sol) if sol.certified => {
                    zn.extend_from_slice(&z);
                    zs.extend_from_slice(&z_scene);
                    st.extend([goal[0] - p0[0], goal[1] - p0[1], goal[2] - p0[2], x0[3], x0[4], x0[5], x0[6], x0[7]].map(|v| v as f32));
                    ctrl.extend(sol.controls.iter().flatten().map(|&v| v as f32));
                    ids.push(item as i64);
                }
                Ok(sol) => failures.push(serde_json::json!({"item": item, "reason": format!("not certified: min joint distance {:.3} m", sol.min_joint_distance)})),
                Err(e) => failures.push(serde_json::json!({"item": item, "reason": e.to_string()})),
            }
            bar.inc(1);
        }
        let n = ids.len();
        failed += failures.len();
        written += n;
        let (tok, d) = (c.latent_tokens, c.latent_dim);
        let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let (b_zn, b_zs, b_st, b_ct) = (bytes(&zn), bytes(&zs), bytes(&st), bytes(&ctrl));
        let b_id: Vec<u8> = ids.iter().flat_map(|x| x.to_le_bytes()).collect();
        let views = vec![
            (
                "z_noisy",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![n, tok, d],
                    &b_zn,
                )
                .map_err(|e| e.to_string())?,
            ),
            (
                "z_scene",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![n, z_scene.len()],
                    &b_zs,
                )
                .map_err(|e| e.to_string())?,
            ),
            (
                "state",
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![n, 8], &b_st)
                    .map_err(|e| e.to_string())?,
            ),
            (
                "controls",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![n, samples, horizon, 3],
                    &b_ct,
                )
                .map_err(|e| e.to_string())?,
            ),
            (
                "item",
                safetensors::tensor::TensorView::new(safetensors::Dtype::I64, vec![n], &b_id)
                    .map_err(|e| e.to_string())?,
            ),
        ];
        let meta = std::collections::HashMap::from([
            ("format".to_string(), "humanflow-policy-data".to_string()),
            (
                "state".to_string(),
                "goal − position (3, body frame, yaw 0), velocity (3), pitch, roll".to_string(),
            ),
            (
                "failures".to_string(),
                serde_json::to_string(&failures).unwrap(),
            ),
        ]);
        let tmp = stem.with_extension("partial");
        safetensors::serialize_to_file(views, Some(meta), &tmp).map_err(|e| e.to_string())?;
        std::fs::rename(&tmp, &file).map_err(|e| e.to_string())?;
        for f in &failures {
            bar.suspend(|| eprintln!("item {}: {}", f["item"], f["reason"].as_str().unwrap_or("")));
        }
    }
    bar.finish();
    println!("shard {si}/{sn}: {written} items written, {failed} failed (listed in each file's metadata), {resumed} already done");
    Ok(())
}
