//! Tracking a person from your own joint array with the shipped default weights: a `.npy`/`.npz`
//! of `[T, 22, 3]` metres, z up (NaN = unobserved, or a `mask` array), here at 30 fps.
//!
//! `cargo run --release --example track_joints [FILE.npz]` (default: the bundled clip as joints,
//! written by `humanflow convert`).

fn main() -> humanflow::Result<()> {
    let file = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "examples/data/dataset-2_walk-turn-left_normal_022.npz".into());
    let clip = humanflow::motion::input::load_joints(&file, 30.0)?;
    let hf = humanflow::Model::open_default()?;
    let out = hf
        .track(&clip.frames)
        .visible(&clip.visible)
        .forecast(10)
        .run()?;
    let last = out.mean.len() - 1;
    println!(
        "{file}: {} frames tracked + 10 forecast; pelvis at the end {:.2?} m, spread {:.0} mm",
        clip.frames.len(),
        out.mean[last][0],
        1e3 * out.spread[last][0]
    );
    Ok(())
}
