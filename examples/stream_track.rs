//! A robot's loop: frames arrive one at a time (here from the bundled clip at 10 fps), and
//! every frame gets the tracked pose and a 2.4 s forecast from one planned call on the shipped
//! default weights. (`cargo bench --bench end_to_end` times `Tracker::push`.)
//!
//! `cargo run --release --example stream_track [FILE]`

const CLIP: &str = "examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz";

fn main() -> humanflow::Result<()> {
    let file = std::env::args().nth(1).unwrap_or(CLIP.into());
    let clip = humanflow::motion::input::load_joints(&file, 30.0)?;
    let hf = humanflow::Model::open_default()?;
    let mut tracker = hf.tracker(humanflow::streaming::TrackerSettings::default())?;
    for (t, (joints, seen)) in clip.frames.iter().zip(&clip.visible).enumerate() {
        let e = tracker.push(joints, seen)?;
        let (now, ahead) = (e.current[0], e.forecast[9][0]);
        if t % 10 == 0 {
            println!("frame {t}: pelvis {now:.2?} m, in 1 s {ahead:.2?} m");
        }
    }
    Ok(())
}
