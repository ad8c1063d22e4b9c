//! Embedding humanflow: load a weights file, plan tracking + forecasting for 10 samples once,
//! run it on an observation and a scene grid.
//!
//! `cargo run --release --example track_forecast [WEIGHTS]` (default: the paper-size fixture).

use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::weights::Weights;
use humanflow::Gpu;
use humanflow::HumanFlow;

fn main() -> humanflow::Result<()> {
    let start = std::time::Instant::now();
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "tests/fixtures/paper/model.safetensors.gz".into());
    let gpu = Gpu::new()?;
    let t_adapter = start.elapsed();
    let weights = Weights::load(&path)?;
    let t_read = start.elapsed();
    let model = HumanFlow::load(&gpu, &weights)?;
    let t_load = start.elapsed();
    let motion = model.motion()?;
    let c = motion.config();
    let plan = TrackForecastPlan::new(&gpu, motion, 10)?;
    let t_plan = start.elapsed();

    // An observation window: filled joints (canonical frame) ++ per-joint visibility mask.
    // Here: the mean pose standing still, every joint visible.
    let j = c.joints;
    let mut observation = Vec::with_capacity(c.window * (4 * j));
    for _ in 0..c.window {
        observation.extend_from_slice(motion.mean_pose());
        observation.extend(std::iter::repeat_n(1.0, j));
    }
    // An empty room: every voxel free.
    let grid = vec![c.scene_encoder.values.free; c.scene_encoder.grid.iter().product()];

    // The first run pays the adapter's shader compiles (lavapipe compiles at first dispatch).
    let t0 = std::time::Instant::now();
    plan.run(&gpu, &observation, &grid, 41)?;
    let first = t0.elapsed();
    let t_first = start.elapsed();
    let t1 = std::time::Instant::now();
    let samples = plan.run(&gpu, &observation, &grid, 42)?;
    println!(
        "{}: {} samples of {} frames × {} joints in {:.1} ms on {} (first run {:.1} s)",
        path,
        plan.samples(),
        c.window,
        j,
        t1.elapsed().as_secs_f64() * 1e3,
        gpu.adapter_name(),
        first.as_secs_f64()
    );
    let mut stages: Vec<(String, usize)> = Vec::new();
    for l in plan.program().labels() {
        let stage = l.split('.').next().unwrap_or(l).to_string();
        match stages.iter_mut().find(|(s, _)| *s == stage) {
            Some((_, n)) => *n += 1,
            None => stages.push((stage, 1)),
        }
    }
    println!(
        "{} dispatches by stage: {}",
        plan.program().len(),
        stages
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let pipelines = gpu.pipeline_counts();
    println!(
        "{} specialised pipelines: {}",
        pipelines.iter().map(|(_, n)| n).sum::<usize>(),
        pipelines
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "first result {:.1} s after the process started: adapter {:.1} s, reading the file {:.1} s, uploading {:.1} s, planning {:.1} s, first run {:.1} s",
        t_first.as_secs_f64(),
        t_adapter.as_secs_f64(),
        (t_read - t_adapter).as_secs_f64(),
        (t_load - t_read).as_secs_f64(),
        (t_plan - t_load).as_secs_f64(),
        (t_first - t_plan).as_secs_f64()
    );
    let pelvis_last = &samples[(c.window - 1) * 3 * j..(c.window - 1) * 3 * j + 3];
    println!("sample 0, last frame, pelvis: {pelvis_last:?}");
    Ok(())
}
