//! The planned calls of the paper-size fixture stay inside issue 12's launch and memory budget:
//! track+forecast with 10 samples in at most 150 dispatches with each denoising step one
//! dispatch, and the plan's scratch at most a quarter of the weights (act() in one dispatch:
//! tests/engine/policy_act.rs).

use crate::common;

use common::gpu;
use humanflow::sampling::ddpm::TrackForecastPlan;

/// On the fused path (what `HUMANFLOW_FUSED=auto` takes on hardware adapters), forced here so
/// that the software adapter of CI plans it too.
#[test]
fn paper_size_track_forecast_fits_the_dispatch_and_scratch_budget() {
    // This binary's only test: the variable is set before any model loads.
    std::env::set_var("HUMANFLOW_FUSED", "always");
    let g = gpu();
    let path = format!(
        "{}/tests/fixtures/paper/model.safetensors.gz",
        env!("CARGO_MANIFEST_DIR")
    );
    let w = humanflow::weights::Weights::load(&path).unwrap();
    let model = humanflow::HumanFlow::load(g, &w).unwrap();
    let m = model.motion().unwrap();
    let plan = TrackForecastPlan::new(g, m, 10).unwrap();
    let p = plan.program();
    let steps = m.config().diffusion.inference_timesteps.len();
    let fused_steps = p
        .labels()
        .filter(|l| l.starts_with("denoiser.step"))
        .count();
    eprintln!("track+forecast, 10 samples: {} dispatches", p.len());
    assert_eq!(fused_steps, steps, "one dispatch per denoising step");
    assert!(p.len() <= 150, "{} dispatches", p.len());
    // The fused kernels bind what their WGSL declares (naga's reflection).
    let problems = p.layout_problems();
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    let weight_bytes: u64 = w
        .config()
        .expected_tensors()
        .iter()
        .map(|(_, shape)| 4 * shape.iter().product::<usize>() as u64)
        .sum();
    let scratch = p.scratch().unwrap();
    eprintln!(
        "scratch {} B, {:.1} % of the {weight_bytes} B of weights",
        scratch.bytes,
        100.0 * scratch.bytes as f64 / weight_bytes as f64
    );
    assert!(4 * scratch.bytes <= weight_bytes);
}
