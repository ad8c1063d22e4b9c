//! One control step of the MAV among people: the shipped policy with its safety layer (16
//! draws, the one whose rollout keeps clear of the person flown, else the MPC, a brake or an
//! escape) sees the person's last frames and the MAV's state, and answers with controls.
//!
//! `cargo run --release --example policy_step`

const CLIP: &str = "examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz";

use humanflow_navigation::PolicyInput;

fn main() -> humanflow_navigation::Result<()> {
    let clip = humanflow::motion::input::load_joints(CLIP, 30.0)?;
    let mut policy = humanflow_navigation::Policy::open_default()?;
    // The MAV 3 m before the pelvis at 1.5 m, at rest (position, velocity, pitch, roll, rates).
    let [x, y, _] = clip.frames[0][0];
    let state = [x - 3.0, y, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let goal = [x + 3.0, y, 1.5];
    let (seen, visible) = (&clip.frames[..10], &clip.visible[..10]);
    let plan = policy.act(&PolicyInput::new(state, goal, seen, visible))?;
    let (now, fallback) = (plan.controls[0], plan.fallback);
    println!("controls now {now:.3?}; safety fallback: {fallback}");
    Ok(())
}
