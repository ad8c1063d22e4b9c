//! Soak: many planned calls in one process, with the resident memory (and wgpu's allocator
//! report where the backend gives one) sampled, to show that a long-running robot process does
//! not grow. Prints one line per sample and the growth between the first and last tenth.
//!
//!     cargo bench --bench soak                       # 10,000 calls, small fixture, track+forecast
//!     cargo bench --bench soak -- --calls 2000 --weights tests/fixtures/paper/model.safetensors.gz
//!     cargo bench --bench soak -- --act              # the policy's act() instead

use std::time::Instant;

use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::sampling::flow::ActPlan;
use humanflow::weights::Weights;
use humanflow::Gpu;
use humanflow::HumanFlow;

/// Resident set size in MiB (Linux /proc), or None elsewhere.
fn rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: f64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096.0 / (1 << 20) as f64)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let calls: usize = value("--calls")
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let samples: usize = value("--samples").and_then(|v| v.parse().ok()).unwrap_or(2);
    let act = args.iter().any(|a| a == "--act");
    let weights = value("--weights").unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/small/model.safetensors"
        )
        .into()
    });
    let gpu = Gpu::new().expect("adapter");
    let r = gpu.report();
    let w = Weights::load(&weights).expect("weights");
    let model = HumanFlow::load(&gpu, &w).expect("model");
    let every = (calls / 20).max(1);
    println!(
        "soak: {calls} planned {} calls on {} ({:?}), weights {weights}",
        if act { "act()" } else { "track+forecast" },
        r.info.name,
        r.info.backend
    );
    println!(
        "{:>8} {:>10} {:>12} {:>14}",
        "calls", "RSS MiB", "ms/call", "GPU alloc MiB"
    );
    let mut rss = Vec::new();
    let t_all = Instant::now();
    let mut t0 = Instant::now();
    let mut run: Box<dyn FnMut(u64)> = if act {
        let p = model.policy().expect("the weights hold no policy");
        let pc = p.config().clone();
        let plan = ActPlan::new(&gpu, p, 1, true).expect("plan");
        let (zn, zs) = (
            vec![0.1f32; pc.latent_tokens * pc.latent_dim],
            vec![0.0f32; pc.latent_dim],
        );
        let state = [0.5f32, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let g = &gpu;
        Box::new(move |i| {
            plan.write_inputs(g, &zn, &zs, &state, None, i).unwrap();
            std::hint::black_box(plan.run(g).unwrap());
        })
    } else {
        let m = model.motion().expect("the weights hold no motion model");
        let c = m.config().clone();
        let plan = TrackForecastPlan::new(&gpu, m, samples).expect("plan");
        let obs = vec![0.05f32; c.window * c.noisy_encoder.in_features];
        let grid = vec![0.0f32; c.scene_encoder.grid.iter().product()];
        let g = &gpu;
        Box::new(move |i| {
            std::hint::black_box(plan.run(g, &obs, &grid, i).unwrap());
        })
    };
    for i in 0..calls {
        run(i as u64);
        if (i + 1) % every == 0 {
            let ms = t0.elapsed().as_secs_f64() * 1e3 / every as f64;
            t0 = Instant::now();
            let now = rss_mib().unwrap_or(f64::NAN);
            rss.push(now);
            let alloc = gpu
                .device
                .generate_allocator_report()
                .map(|a| format!("{:.1}", a.total_allocated_bytes as f64 / (1 << 20) as f64))
                .unwrap_or_else(|| "n/a".into());
            println!("{:>8} {:>10.1} {:>12.2} {:>14}", i + 1, now, ms, alloc);
        }
    }
    let tenth = (rss.len() / 10).max(1);
    let first: f64 = rss[..tenth].iter().sum::<f64>() / tenth as f64;
    let last: f64 = rss[rss.len() - tenth..].iter().sum::<f64>() / tenth as f64;
    println!(
        "RSS first tenth {first:.1} MiB, last tenth {last:.1} MiB: growth {:+.1} MiB over {calls} calls ({:.1} s); GPU allocator report: {}",
        last - first,
        t_all.elapsed().as_secs_f64(),
        if gpu.device.generate_allocator_report().is_some() {
            "above"
        } else {
            "not given by this backend (on a software adapter GPU memory is in the RSS)"
        }
    );
}
