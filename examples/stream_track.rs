//! A robot's loop: frames arrive one at a time (here from the bundled clip at 10 fps, a third of
//! the joints hidden at random), and every frame gets the tracked pose and a 2.4 s forecast from
//! one planned call on the shipped default weights.
//!
//! `cargo run --release --example stream_track [FILE] [--samples S] [--history H]`
//!
//! Prints, per 10 frames, the error of the current estimate and of the 1 s forecast against the
//! clip, and at the end the per-frame latency (median and p99, wall clock, one push each).

use std::time::Instant;

use humanflow::motion::{input::load_motion, skeleton::JointMap, skeleton::J};
use humanflow::reference::Rng;
use humanflow::streaming::{Tracker, TrackerSettings};
use humanflow::HumanFlow;
use humanflow::{weights::Weights, Gpu};

fn arg(args: &[String], flag: &str, default: usize) -> usize {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn mpjpe(a: &[[f64; 3]; J], b: &[[f64; 3]; J]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt())
        .sum::<f64>()
        / J as f64
}

fn main() -> humanflow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let file = args
        .iter()
        .find(|a| !a.starts_with("--") && a.contains('.'))
        .cloned()
        .unwrap_or_else(|| "examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz".into());
    let settings = TrackerSettings {
        samples: arg(&args, "--samples", 5),
        history: arg(&args, "--history", 24),
        seed: 0,
        ..TrackerSettings::default()
    };
    let gpu = Gpu::new()?;
    let weights = Weights::load("weights/humanflow-default.safetensors.gz")?;
    let model = HumanFlow::load(&gpu, &weights)?;
    let input = load_motion(file.as_ref(), &JointMap::bandai(), 30.0)?;
    let t0 = Instant::now();
    let mut tracker = Tracker::new(&gpu, model.motion()?, settings)?;
    let ready = t0.elapsed().as_secs_f64();
    let mut rng = Rng::new(7);
    let mut latency = Vec::new();
    println!(
        "{file}: {} frames at 10 fps, {} samples, {} frames of history, adapter {}; tracker planned and warmed up in {ready:.1} s",
        input.frames.len(),
        settings.samples,
        settings.history,
        gpu.adapter_name()
    );
    for (t, (f, v)) in input.frames.iter().zip(&input.visible).enumerate() {
        let seen: [bool; J] = std::array::from_fn(|j| v[j] && rng.uniform(0.0, 1.0) > 0.33);
        let t0 = Instant::now();
        // A frame the window cannot be anchored on yet (no pelvis and hips seen) is an error
        // the loop can live with: the frame is kept, and the next one tries again.
        let e = match tracker.push(f, &seen) {
            Ok(e) => e,
            Err(err) => {
                println!("frame {t:>3}: no estimate ({err})");
                continue;
            }
        };
        latency.push(t0.elapsed().as_secs_f64() * 1e3);
        if t % 10 == 9 {
            let ahead = 10;
            let future = input
                .frames
                .get(t + ahead)
                .zip(e.forecast.get(ahead - 1))
                .map(|(truth, guess)| format!("{:.0} mm", 1e3 * mpjpe(guess, truth)))
                .unwrap_or_else(|| "past the clip".into());
            println!(
                "frame {t:>3}: current {:.0} mm, 1 s ahead {future}",
                1e3 * mpjpe(&e.current, f)
            );
        }
    }
    let first = latency[0];
    latency.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let p =
        |q: f64| latency[((latency.len() as f64 * q).ceil() as usize).clamp(1, latency.len()) - 1];
    println!(
        "per-frame latency: median {:.1} ms, p99 {:.1} ms over {} frames (the first {:.1} ms)",
        p(0.5),
        p(0.99),
        latency.len(),
        first
    );
    Ok(())
}
