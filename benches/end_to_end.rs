//! End-to-end latency of the planned calls on the paper-size fixture weights:
//! tracking + forecasting with 1 and 10 samples, and the policy's act(), each one submission
//! and one readback, with per-stage times (E_B, E_S, denoiser steps, sampler updates and noise,
//! D) from timestamp queries and the FMA-probe figure of the same run.
//!
//! `cargo bench --bench end_to_end [-- --runs N] [-- WEIGHTS.safetensors[.gz]]`
//!
//! Last, the first result from a fresh process: the bench runs itself again as a child that
//! opens the adapter, reads the file, plans and runs track+forecast with 10 samples once, first
//! with the adapter's shader cache pointed at an empty folder (every pipeline compiled), then
//! with that folder as it left it (what every later process on the machine sees).
//!
//! The reference timings (PyTorch and ONNX Runtime on the same machine) come from
//! `python tools/bench_reference.py` (`--engine` runs both and prints the ratios); `tools/device_check.sh`
//! runs parity and every bench on whatever adapter is present in one go.

use std::time::Instant;

use humanflow::gpu::{F16Weights, GpuOptions};
use humanflow::ops::probe;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::sampling::flow::{ActPath, ActPlan};
use humanflow::streaming::{Tracker, TrackerSettings};
use humanflow::weights::config::{MotionConfig, TransformerConfig};
use humanflow::weights::Weights;
use humanflow::HumanFlow;
use humanflow::{Gpu, Program, Tensor};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// The 99th percentile (nearest rank).
fn p99(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[((v.len() as f64 * 0.99).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Multiply-adds ×2 of one track+forecast call, its dominant terms (every linear, convolution
/// and attention product; norms, activations and the sampler are left out): for the fraction of
/// the FMA probe that the whole loop reaches.
fn track_forecast_flops(c: &MotionConfig, samples: usize) -> f64 {
    let layer = |t: &TransformerConfig, batch: usize, seq: usize| -> f64 {
        let (d, ff, rows) = (t.d_model as f64, t.ff as f64, (batch * seq) as f64);
        t.layers as f64
            * (2.0 * rows * (4.0 * d * d + 2.0 * d * ff) + 4.0 * (batch * seq * seq) as f64 * d)
    };
    let (w, tok, d) = (c.window, c.latent_tokens, c.latent_dim as f64);
    let s = samples as f64;
    // E_B: stride-2 k3 and k1 convolutions, then the transformer on the tokens.
    let mut e_b = 0.0;
    let mut cin = c.noisy_encoder.in_features as f64;
    for b in 0..c.noisy_encoder.down_blocks {
        let len = (w >> (b + 1)) as f64;
        e_b += 2.0 * len * (3.0 * cin * d + d * d);
        cin = d;
    }
    e_b += layer(&c.noisy_encoder.transformer, 1, tok);
    // E_S: k3 convolutions over the grid (the resolution of each layer as recorded), the head.
    let sc = &c.scene_encoder;
    let voxels = sc.grid.iter().product::<usize>() as f64;
    let mut e_s = 0.0;
    let mut ch = 1.0;
    for &o in &sc.channels {
        e_s += 2.0 * voxels * 27.0 * ch * o as f64;
        ch = o as f64;
    }
    // The denoiser: conditioning once, then every step.
    let den = &c.denoiser.transformer;
    let dm = den.d_model as f64;
    let rows = s * tok as f64;
    let film = if c.denoiser.film {
        den.layers as f64 * 2.0 * s * sc.out_features as f64 * 2.0 * dm
    } else {
        0.0
    };
    let steps = c.diffusion.inference_timesteps.len() as f64;
    let denoiser = 2.0 * rows * d * dm
        + film
        + steps * (2.0 * rows * d * dm + layer(den, samples, tok) + 2.0 * rows * dm * d);
    // D: the transformer on the tokens, up blocks (k3 and k1), the output projection.
    let mut dec = layer(&c.decoder.transformer, samples, tok);
    let mut len = tok;
    for _ in 0..c.decoder.up_blocks {
        len *= 2;
        dec += 2.0 * s * len as f64 * (3.0 * d * d + d * d);
    }
    dec += 2.0 * s * w as f64 * d * c.decoder.out_features as f64;
    e_b + e_s + denoiser + dec
}

fn stages(gpu: &Gpu, program: &Program, steps: usize) {
    let t = program.run_timed(gpu).unwrap();
    let total: f64 = t.dispatches.iter().map(|d| d.micros).sum();
    let groups = [
        ("E_B", "noisy_encoder"),
        ("E_S", "scene_encoder"),
        ("denoiser (all steps)", "denoiser"),
        ("sampler updates", "sample."),
        ("noise", "noise"),
        ("D", "decoder"),
        ("repeat", "z_noisy.repeat"),
        ("policy", "policy"),
    ];
    for (name, prefix) in groups {
        let us = t.total_with_prefix(prefix);
        if us > 0.0 {
            println!(
                "    {name:<22} {:>10.1} µs  {:>5.1}%",
                us,
                100.0 * us / total
            );
        }
    }
    let den = t.total_with_prefix("denoiser");
    if den > 0.0 && steps > 0 {
        println!(
            "    {:<22} {:>10.1} µs",
            "one denoiser step",
            den / steps as f64
        );
        // Each step: its denoiser dispatches up to and including its sampler update (one
        // dispatch where the step is fused).
        let mut per_step = Vec::new();
        let mut acc = 0.0;
        for d in &t.dispatches {
            if d.label.starts_with("denoiser.step") {
                per_step.push(acc + d.micros);
                acc = 0.0;
            } else if d.label.starts_with("denoiser") {
                acc += d.micros;
            } else if d.label.starts_with("sample.step") {
                per_step.push(acc + d.micros);
                acc = 0.0;
            }
        }
        if acc > 0.0 {
            per_step.push(acc);
        }
        let list: Vec<String> = per_step
            .iter()
            .enumerate()
            .map(|(i, us)| format!("{}: {:.1} ms", i + 1, us / 1e3))
            .collect();
        println!("    steps: {}", list.join(", "));
    }
    println!(
        "    {:<22} {:>10.1} µs  ({} dispatches, {})",
        "sum of dispatches",
        total,
        t.dispatches.len(),
        t.source
    );
}

/// The environment variable that makes the bench a first-result child, holding the weights.
const CHILD: &str = "HUMANFLOW_BENCH_FIRST_RESULT";

/// The child: open the adapter, read `path`, plan and run track+forecast with 10 samples once,
/// print the stages' times, exit.
fn first_result_child(path: &str) {
    let start = Instant::now();
    let lap = |from: &mut f64| {
        let now = start.elapsed().as_secs_f64();
        let d = now - *from;
        *from = now;
        d
    };
    let mut at = 0.0;
    let gpu = Gpu::new().expect("no adapter");
    let adapter = lap(&mut at);
    let w = Weights::load(path).unwrap();
    let read = lap(&mut at);
    let model = HumanFlow::load(&gpu, &w).unwrap();
    let m = model.motion().unwrap();
    let upload = lap(&mut at);
    let c = m.config();
    let plan = TrackForecastPlan::new(&gpu, m, 10).unwrap();
    let planning = lap(&mut at);
    let obs = vec![0.0f32; c.window * c.noisy_encoder.in_features];
    let grid = vec![c.scene_encoder.values.free; c.scene_encoder.grid.iter().product()];
    plan.run(&gpu, &obs, &grid, 0).unwrap();
    let run = lap(&mut at);
    println!(
        "adapter {adapter:.1} s, reading the file {read:.1} s, uploading {upload:.1} s, planning {planning:.1} s, first run {run:.1} s"
    );
}

/// Run the bench as a first-result child twice on one new shader-cache folder (Mesa's and
/// NVIDIA's cache variables): empty, then as the first child left it. Prints the wall-clock
/// time from spawning each child to its exit, and the child's stages.
fn first_result(path: &str) {
    let dir = std::env::temp_dir().join(format!("humanflow-first-result-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let exe = std::env::current_exe().unwrap();
    println!("\nfirst result from a fresh process (track+forecast, 10 samples; wall-clock from spawn to exit):");
    for cache in ["empty shader cache", "warm shader cache"] {
        let t0 = Instant::now();
        let out = std::process::Command::new(&exe)
            .env(CHILD, path)
            .env("MESA_SHADER_CACHE_DIR", &dir)
            .env("__GL_SHADER_DISK_CACHE_PATH", &dir)
            .output()
            .unwrap();
        let wall = t0.elapsed().as_secs_f64();
        let said = String::from_utf8_lossy(&out.stdout);
        if !out.status.success() {
            println!(
                "  {cache}: the child failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
            break;
        }
        println!("  {cache}: {wall:.1} s ({})", said.trim());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn main() {
    if let Ok(path) = std::env::var(CHILD) {
        first_result_child(&path);
        return;
    }
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let runs: usize = args
        .iter()
        .position(|a| a == "--runs")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let path = args
        .iter()
        .find(|a| a.ends_with(".safetensors") || a.ends_with(".safetensors.gz"))
        .cloned()
        .unwrap_or_else(|| {
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/fixtures/paper/model.safetensors.gz"
            )
            .into()
        });
    let gpu = Gpu::new().expect("no adapter");
    let r = gpu.report();
    println!(
        "adapter: {} ({:?}, {} {})",
        r.info.name, r.info.backend, r.info.driver, r.info.driver_info
    );
    let w = Weights::load(&path).unwrap();
    let model = HumanFlow::load(&gpu, &w).unwrap();
    let m = model.motion().unwrap();
    let c = m.config().clone();
    println!("weights: {path}; {runs} timed runs after one warm-up, median wall-clock\n");

    // Same-run FMA probe, for the fraction of the adapter's peak.
    let sink = Tensor::zeros(&gpu, "sink", &[4096]);
    let mut p = Program::new();
    let inv = if gpu.is_software() {
        64 * 64
    } else {
        64 * 4096
    };
    let flops = probe::record_fma(&gpu, &mut p, &sink, inv, 2048, 8).unwrap();
    p.run(&gpu).unwrap();
    let probe_us = median(
        (0..3)
            .map(|_| p.run_timed(&gpu).unwrap().dispatches[0].micros)
            .collect(),
    );
    let peak = flops / probe_us / 1e3;
    println!("FMA probe: {peak:.1} GFLOP/s\n");

    let mut rng = humanflow::rng::Rng::new(3);
    let obs = rng.vec(c.window * c.noisy_encoder.in_features, -1.0, 1.0);
    let grid: Vec<f32> = (0..c.scene_encoder.grid.iter().product::<usize>())
        .map(|_| rng.uniform(0.0, 3.0).floor() - 1.0)
        .collect();
    let steps = c.diffusion.inference_timesteps.len();
    let weight_bytes: u64 = w
        .config()
        .expected_tensors()
        .iter()
        .map(|(_, shape)| 4 * shape.iter().product::<usize>() as u64)
        .sum();
    println!(
        "weights: {:.1} MB as f32; scratch = the shared buffers of a plan's intermediates (planned by lifetime)\n",
        weight_bytes as f64 / 1e6
    );
    println!(
        "{:<40} {:>10} {:>12} {:>10} {:>10} {:>10}",
        "call", "dispatches", "scratch MB", "median ms", "p99 ms", "min ms"
    );
    let row = |name: String, program: &Program, times: Vec<f64>| {
        let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
        let s = program.scratch().unwrap_or_default();
        println!(
            "{name:<40} {:>10} {:>12} {:>10.3} {:>10.3} {min:>10.3}",
            program.len(),
            format!(
                "{:.2} ({:.0}%)",
                s.bytes as f64 / 1e6,
                100.0 * s.bytes as f64 / weight_bytes as f64
            ),
            median(times.clone()),
            p99(times)
        );
        println!(
            "    {} intermediates in {} buffers; {:.1} MB with a buffer each",
            s.tensors,
            s.buffers,
            s.unshared_bytes as f64 / 1e6
        );
    };
    for samples in [1usize, 10] {
        let plan = TrackForecastPlan::new(&gpu, m, samples).unwrap();
        plan.run(&gpu, &obs, &grid, 0).unwrap();
        let times: Vec<f64> = (0..runs)
            .map(|i| {
                let t0 = Instant::now();
                plan.run(&gpu, &obs, &grid, i as u64).unwrap();
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let flops = track_forecast_flops(&c, samples);
        let rate = flops / (median(times.clone()) * 1e6);
        row(
            format!("track+forecast, {samples} sample(s)"),
            plan.program(),
            times,
        );
        println!(
            "    {:.2} GFLOP (dominant terms): {rate:.1} GFLOP/s, {:.0}% of the FMA probe",
            flops / 1e9,
            100.0 * rate / peak
        );
        stages(&gpu, plan.program(), steps);
    }
    // The fused path (what HUMANFLOW_FUSED=auto takes on hardware adapters) against the
    // adapter's own choice, both in this process: the same weights loaded a second time with
    // the variable forced.
    let before = std::env::var("HUMANFLOW_FUSED").ok();
    std::env::set_var("HUMANFLOW_FUSED", "always");
    let fused_model = HumanFlow::load(&gpu, &w).unwrap();
    match before {
        Some(v) => std::env::set_var("HUMANFLOW_FUSED", v),
        None => std::env::remove_var("HUMANFLOW_FUSED"),
    }
    let mut medians = Vec::new();
    for (name, mm) in [("as loaded", m), ("fused", fused_model.motion().unwrap())] {
        let plan = TrackForecastPlan::new(&gpu, mm, 10).unwrap();
        let t0 = Instant::now();
        plan.run(&gpu, &obs, &grid, 0).unwrap();
        let first = t0.elapsed().as_secs_f64();
        let times: Vec<f64> = (0..runs)
            .map(|i| {
                let t0 = Instant::now();
                plan.run(&gpu, &obs, &grid, i as u64).unwrap();
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        medians.push(median(times.clone()));
        row(
            format!("track+forecast, 10 samples, {name}"),
            plan.program(),
            times,
        );
        println!("    first run (pipeline compiles included): {first:.1} s");
    }
    if let [loaded, fused] = medians[..] {
        println!(
            "track+forecast, 10 samples: fused/as-loaded median wall-clock {:.2} (same process; fused on this adapter: {})",
            fused / loaded,
            m.denoiser().is_fused()
        );
    }
    if let Ok(policy) = model.policy() {
        let pc = policy.config().clone();
        let zn = rng.vec(pc.latent_tokens * pc.latent_dim, -1.0, 1.0);
        let zs = rng.vec(pc.latent_dim, -1.0, 1.0);
        let state = rng.vec(8, -1.0, 1.0);
        // The per-layer path first: the baseline of the fused kernel, in the same process.
        let mut medians = Vec::new();
        for path in [ActPath::Layers, ActPath::Fused] {
            let Ok(plan) = ActPlan::with_path(&gpu, policy, 1, true, path) else {
                println!("act(): the policy does not fit the fused kernel");
                continue;
            };
            plan.write_inputs(&gpu, &zn, &zs, &state, None, 0).unwrap();
            plan.run(&gpu).unwrap();
            let times: Vec<f64> = (0..runs.max(50))
                .map(|_| {
                    let t0 = Instant::now();
                    plan.run(&gpu).unwrap();
                    t0.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            medians.push(median(times.clone()));
            row(
                format!("act() (10 Euler steps), batch 1, {path:?}"),
                plan.program(),
                times,
            );
            stages(&gpu, plan.program(), 0);
        }
        if let [layers, fused] = medians[..] {
            println!(
                "act(): fused {:.2}× faster than per-layer (median wall-clock, same process)",
                layers / fused
            );
        }
    }

    // f16 weight storage (adapters with shader-f16): the same file on a device that keeps
    // f32 and on one that stores every linear layer's weights as f16, in this process.
    let devices: Vec<(&str, Gpu)> = [("f32", F16Weights::Never), ("f16", F16Weights::Always)]
        .into_iter()
        .map(|(name, mode)| {
            let g = Gpu::with_options(&GpuOptions {
                f16_weights: mode,
                ..GpuOptions::from_env()
            })
            .unwrap();
            (name, g)
        })
        .collect();
    if devices[1].1.report().shader_f16 {
        let mut result = Vec::new();
        for (name, g) in &devices {
            let model = HumanFlow::load(g, &w).unwrap();
            let mm = model.motion().unwrap();
            let plan = TrackForecastPlan::new(g, mm, 10).unwrap();
            result.push(plan.run(g, &obs, &grid, 7).unwrap());
            let times: Vec<f64> = (0..runs)
                .map(|i| {
                    let t0 = Instant::now();
                    plan.run(g, &obs, &grid, i as u64).unwrap();
                    t0.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            row(
                format!("track+forecast, 10 samples, {name} weights"),
                plan.program(),
                times,
            );
        }
        let worst = result[0]
            .iter()
            .zip(&result[1])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        println!("f16 vs f32 weight storage: max |Δ| {worst:.2e} (same seed; 0 where the file's weights are f16 values)");
    } else {
        println!("f16 weights: the adapter has no shader-f16");
    }

    // The streaming tracker: one push per frame (window building, the planned call, world
    // transform and sample statistics), 10 samples, a walking person with joints hidden.
    let settings = TrackerSettings {
        history: 24,
        samples: 10,
        seed: 0,
        ..TrackerSettings::default()
    };
    let mut tracker = Tracker::new(&gpu, m, settings).unwrap();
    let mut times = Vec::new();
    for t in 0..runs.max(30) {
        let f: humanflow::motion::window::Frame =
            std::array::from_fn(|j| [0.1 * t as f64 + 0.02 * j as f64, 0.05 * j as f64, 0.9]);
        let v: [bool; 22] = std::array::from_fn(|j| j < 3 || (j + t) % 4 != 0);
        let t0 = Instant::now();
        tracker.push(&f, &v).unwrap();
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    row(
        "Tracker::push per frame, 10 samples".into(),
        tracker.plan().program(),
        times,
    );
    first_result(&path);
}
