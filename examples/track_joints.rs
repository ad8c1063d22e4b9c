//! Tracking a person from your own joint array with the shipped default weights: a `.npy`/`.npz`
//! of `[T, 22, 3]` metres, z up (NaN = unobserved, or a `mask` array), here at 30 fps.
//!
//! `cargo run --release --example track_joints [FILE.npz]` (default: the bundled clip as joints,
//! written by `humanflow convert`).

const CLIP: &str = "examples/data/dataset-2_walk-turn-left_normal_022.npz";

fn main() -> humanflow::Result<()> {
    let file = std::env::args().nth(1).unwrap_or(CLIP.into());
    let clip = humanflow::motion::input::load_joints(&file, 30.0)?;
    let hf = humanflow::Model::open_default()?;
    let call = hf.track(&clip.frames).visible(&clip.visible);
    let out = call.forecast(10).run()?;
    let end = out.mean.len() - 1;
    let (pelvis, spread) = (out.mean[end][0], 1e3 * out.spread[end][0]);
    println!("{file}: pelvis at the end {pelvis:.2?} m, spread {spread:.0} mm");
    Ok(())
}
