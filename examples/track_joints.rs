//! Tracking a person from your own joint array with the shipped default weights, in a few
//! lines: a `.npy`/`.npz` of `[T, 22, 3]` metres, z up (NaN = unobserved, or a `mask` array).
//!
//! `cargo run --release --example track_joints [FILE.npz]` (default: the bundled clip as joints,
//! written by `humanflow convert`).

use humanflow::motion::{input::load_motion, skeleton::JointMap};
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::tracking::{track, TrackSettings};
use humanflow::HumanFlow;
use humanflow::{weights::Weights, Gpu};

fn main() -> humanflow::Result<()> {
    let file = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "examples/data/dataset-2_walk-turn-left_normal_022.npz".into());
    let gpu = Gpu::new()?;
    let weights = Weights::load("weights/humanflow-default.safetensors.gz")?;
    let model = HumanFlow::load(&gpu, &weights)?;
    let motion = model.motion()?;
    let input = load_motion(file.as_ref(), &JointMap::bandai(), 30.0)?;
    let plan = TrackForecastPlan::new(&gpu, motion, 10)?;
    let settings = TrackSettings {
        forecast: 10,
        ..TrackSettings::default()
    };
    let t = track(
        &gpu,
        motion,
        &plan,
        &input.frames,
        &input.visible,
        None,
        &settings,
    )?;
    let last = t.mean.len() - 1;
    println!(
        "{file}: {} frames tracked + 10 forecast ({} windows); pelvis at the last forecast frame {:.2?} m, spread {:.0} mm",
        input.frames.len(),
        t.windows.len(),
        t.mean[last][0],
        1e3 * t.spread[last][0]
    );
    Ok(())
}
