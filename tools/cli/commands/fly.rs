//! `humanflow fly`: closed-loop MAV episodes among replayed humans, every planner on the same
//! episodes (Tables III and IV), with pictures.

use std::path::PathBuf;

use humanflow_lab::report::Report;
use humanflow_navigation::jobs::{Check, DrawSet, Fallback, FlyJob, PlannerKind, Replan};
use humanflow_navigation::sim::SimSettings;

use crate::CliResult;

/// A planner row (`all`: every one, in table order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerArg {
    /// The DC MPC, the person standing where last seen.
    DcStatic,
    /// The DC MPC, the person moving on at constant velocity.
    DcCv,
    /// The DC MPC avoiding the person's reachable set.
    Reachable,
    /// The DC MPC on HumanFlow's forecast.
    DcForecast,
    /// The scenario MPC on HumanFlow's samples.
    Scenario,
    /// The flow-matching policy.
    Policy,
    /// DC-static with nobody in the way (a reference).
    NoHuman,
    /// Every planner.
    All,
}

/// A best-of-K row's fallback.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FallbackArg {
    /// Brake and escapes.
    Escape,
    /// The DC MPC, then brake and escapes.
    Mpc,
    /// The DC MPC planning every step, competing with the draws.
    Compete,
}

/// What a best-of-K row checks candidates against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CheckArg {
    /// The person's reachable set.
    Reachable,
    /// The person moving on at constant velocity.
    Cv,
}

/// Where the episodes' scenes come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScenesArg {
    /// Placed room scans or walls and boxes around the motion.
    Around,
    /// Open space.
    None,
}

/// Arguments of `fly`.
#[derive(clap::Args)]
pub struct Args {
    /// Planners, comma-separated (dc-static, dc-cv, reachable, dc-forecast, scenario, policy,
    /// no-human), or `all`; each flies the same episodes. `no-human` is a reference, not a
    /// planner among people: DC-static on the same episodes with the person lifted out of
    /// reach (the scene stays), the time-to-goal with nobody in the way.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "dc-static")]
    planner: Vec<PlannerArg>,
    /// Episodes.
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Seed of clips, start frames, scenes, starts, goals and noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder (or file) of BVH clips (by default the bundled clip; the card's episodes use
    /// `--data ../shared/data --split weights/splits/bandai.json`).
    #[arg(long, default_value = "examples/data")]
    data: PathBuf,
    /// Split file: its validation clips under --data are replayed (without it, every BVH clip
    /// under --data).
    #[arg(long)]
    split: Option<PathBuf>,
    /// Metres the planners (the MPCs and the policy's safety layer) keep beyond the 0.5 m
    /// collision distance from the human's body (0: plan to exactly the collision distance,
    /// where a moving hand grazes the MAV).
    #[arg(long, default_value_t = SimSettings::default().body_buffer)]
    body_buffer: f64,
    /// Steps (0.1 s) before an episode times out.
    #[arg(long, default_value_t = 150)]
    max_steps: usize,
    /// Observation noise level of the human as the planner sees it (e.g. 5), 0 for none.
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// The human's body hides joints from the MAV (hidden joints keep their last seen place).
    #[arg(long)]
    occlusion: bool,
    /// Scenes: `around` (a room scan from --room placed around the motion, or walls and
    /// boxes; ESDF constraints active) or `none` (open space).
    #[arg(long, value_enum, default_value = "around")]
    scenes: ScenesArg,
    /// Room scans (PCD/PLY/OBJ) to place around the motion; repeatable.
    #[arg(long = "room", default_value = "examples/data/room_scan1.pcd")]
    rooms: Vec<PathBuf>,
    /// Probability that an episode's scene is a placed room scan (else walls and boxes).
    #[arg(long, default_value_t = 0.5)]
    p_room: f64,
    /// Motion-model weights (dc-forecast, scenario, and the policy's encoders, whose latents
    /// the policy must have been trained on; by default the shipped policy's motion model).
    #[arg(long, default_value = crate::DEFAULT_WEIGHTS)]
    weights: PathBuf,
    /// Policy weights (the policy planner); repeat the flag to fly several policies, each its
    /// own row (`policy`, `policy2`, … in file names), on the same episodes.
    #[arg(long, default_value = crate::DEFAULT_POLICY)]
    policy: Vec<PathBuf>,
    /// Human futures of the scenario planner.
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Control sequences the policy draws per step, comma-separated, one row each: 1 is SPEC
    /// §4's policy; K > 1 draws K in one act() batch and flies the one whose rollout passes
    /// --policy-check (clear of the person and the scene), nearest the goal; where no draw
    /// passes, the --policy-fallback candidates (`best of K`; the table counts the steps flown
    /// on fallbacks, and those flown unverified).
    #[arg(long, value_delimiter = ',', default_value = "16")]
    policy_samples: Vec<usize>,
    /// How the one-draw rows (the policy alone, `--policy-samples 1`) replan,
    /// comma-separated, one row each: `every` (SPEC §4: afresh at every step from fresh
    /// noise), `commit<k>` (fly k controls of each plan, 2 ≤ k ≤ 20, then plan again), `warm`
    /// (plan at every step from y(0) = the previous plan shifted by one step).
    #[arg(long, value_delimiter = ',', default_value = "every", value_parser = parse_replan)]
    policy_replan: Vec<Replan>,
    /// The fallbacks of the best-of-K rows, comma-separated, one row each: `mpc` (the DC MPC
    /// on the human the check uses, the reachable set or the constant-velocity person, then a
    /// brake to hover or an escape manoeuvre), `escape` (the brake and escapes alone),
    /// `compete` (the default: as `mpc`, the MPC planning at every step and its plan competing
    /// with the draws on cost; faster to the goal on the card's episodes, as safe).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "compete")]
    policy_fallback: Vec<FallbackArg>,
    /// What the best-of-K rows check candidates against, comma-separated, one row each:
    /// `reachable` (sound: every place the person's body can reach at --human-speed over the
    /// horizon; where nothing passes, the layer flies on its last verified plan), `cv` (the
    /// person's last pose moving on at constant velocity, one guess of the future).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "reachable")]
    policy_check: Vec<CheckArg>,
    /// The speed bound of the person's body points, m/s: the reachable-set check's and the
    /// `reachable` MPC's.
    #[arg(long, default_value_t = SimSettings::default().human_speed)]
    human_speed: f64,
    /// Seconds over which the `reachable` check verifies a candidate (a multiple of 0.1 s, at
    /// most the 2 s horizon): a plan is flown only where it keeps clear of every place the
    /// person can reach within that time, and where nothing new passes, the layer flies on the
    /// verified part of its last plan.
    #[arg(long, default_value_t = 2.0)]
    verify_horizon: f64,
    /// The `reachable` check also bounds each joint through its bones: within the lengths of
    /// the bones (the longest seen) between it and a joint seen more recently, of that joint's
    /// reach. Tighter around the joints the body hides; sound for rigid bones (`false`: each
    /// joint only within its own reach, grown by its age).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    reach_through_bones: bool,
    /// The `reachable` check's speed bound is at least this many times the fastest a joint
    /// was seen to move over the last 0.5 s (a person running faster than --human-speed is
    /// bounded at their own pace); 0 (the default): --human-speed alone. At 1.2 the card's
    /// episodes fare worse (docs/experiments/2026-12-22-safety-layer.md).
    #[arg(long, default_value_t = SimSettings::default().observed_speed_margin)]
    observed_speed_margin: f64,
    /// Keep only episodes in which the person is in the way: drawn as usual (index 0, 1, …),
    /// each kept where the flight that ignores the person (DC-static with the scene only)
    /// would pass within the planners' clearance (0.5 m + --body-buffer) of them, until
    /// --episodes are kept. Without it most episodes ask no planner to go round anybody.
    #[arg(long)]
    in_the_way: bool,
    /// Episodes to draw: indices, `first` (the first flown: episode 0, or with --in-the-way the
    /// first kept), `failed`, `all` or `none`, comma-separated.
    #[arg(long, default_value = "first,failed")]
    draw: String,
    /// Output folder.
    #[arg(short, long, default_value = "out")]
    output: PathBuf,
}

/// The planners named, `all` as every one.
fn planners(given: &[PlannerArg]) -> Vec<PlannerKind> {
    use PlannerArg as P;
    if given.contains(&P::All) {
        return PlannerKind::ALL.to_vec();
    }
    let kind = |p: &P| match p {
        P::DcStatic => PlannerKind::DcStatic,
        P::DcCv => PlannerKind::DcCv,
        P::Reachable => PlannerKind::Reachable,
        P::DcForecast => PlannerKind::DcForecast,
        P::Scenario => PlannerKind::Scenario,
        P::Policy => PlannerKind::Policy,
        P::NoHuman | P::All => PlannerKind::NoHuman,
    };
    given.iter().map(kind).collect()
}

/// Run it.
pub fn run(a: Args, report: &dyn Report) -> CliResult {
    let fallback = |f: &FallbackArg| match f {
        FallbackArg::Escape => Fallback::Escape,
        FallbackArg::Mpc => Fallback::Mpc,
        FallbackArg::Compete => Fallback::Compete,
    };
    let check = |c: &CheckArg| match c {
        CheckArg::Reachable => Check::Reachable,
        CheckArg::Cv => Check::Cv,
    };
    let job = FlyJob {
        planners: planners(&a.planner),
        episodes: a.episodes,
        seed: a.seed,
        data: a.data,
        split: a.split,
        body_buffer: a.body_buffer,
        max_steps: a.max_steps,
        noise: a.noise,
        occlusion: a.occlusion,
        scenes: a.scenes == ScenesArg::Around,
        rooms: a.rooms,
        p_room: a.p_room,
        weights: a.weights,
        policy: a.policy,
        samples: a.samples,
        policy_samples: a.policy_samples,
        policy_replan: a.policy_replan,
        policy_fallback: a.policy_fallback.iter().map(fallback).collect(),
        policy_check: a.policy_check.iter().map(check).collect(),
        human_speed: a.human_speed,
        verify_horizon: a.verify_horizon,
        reach_through_bones: a.reach_through_bones,
        observed_speed_margin: a.observed_speed_margin,
        in_the_way: a.in_the_way,
        draw: DrawSet::parse(&a.draw)?,
        output: a.output,
    };
    let run = job.run(report)?;
    println!("{}", run.markdown);
    let [json, md] = &run.written;
    println!("wrote {} and {}", json.display(), md.display());
    if run.pictures > 0 {
        println!(
            "drew {} episode picture(s) as {}-PLANNER-episodeN.png, each with its .npz (for a recording: python -m humanflow.recording FILE.npz)",
            run.pictures,
            run.stem.display()
        );
    }
    Ok(())
}

fn parse_replan(text: &str) -> Result<Replan, String> {
    Replan::parse(text).map_err(|e| e.to_string())
}
