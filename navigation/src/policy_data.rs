//! Training data for the flow-matching policy (SPEC §4), made by the engine itself so that the
//! policy is trained on exactly what it reads in flight.
//!
//! Window w: a 48-frame window of a training clip drawn by seed, seen through pose noise of a
//! random level (0–5) and, half the time, the body's self-occlusion from a sensor near the
//! human; a scene around it (a placed room scan or walls and boxes, as the motion model's
//! training scenes) with its ESDF; the first 28 frames observed and HumanFlow's S futures of the
//! last 20 (one planned call, replayed for every window). Then `states` MAV states around the
//! human (0.9–3.5 m from the pelvis; half flying towards the goal at up to the top speed on
//! each horizontal axis, half drifting at up to 1.5 m/s; tilted up to ±0.2 rad), each with
//! a goal across the human's path (or, one time in four, anywhere 1–5 m away); with
//! [`PolicyDataGenerator::set_in_the_way`], a share of them drawn with the human in the way
//! instead, as the closed-loop episodes meet it; and the scenario MPC's certified controls for
//! every scenario (the expert). Everything the policy reads is in
//! its [`crate::policy_frame::PolicyFrame`]: z_noisy of the window seen from the MAV, z_S of the window's grid, the
//! state, and the controls.

use std::path::Path;

pub use crate::expert::{forecast_window, ExpertContext, WindowForecast};

use super::episodes::esdf_around;
use super::mav::{MavModel, MavParams, NX};
use super::mpc::body_distance;
use super::policy_frame::{PolicyEncoders, PolicyFrame};
use super::sim::{visible_joints, SimSettings};
use crate::Result;
use humanflow::gpu::Gpu;
use humanflow::models::motion::MotionModel;
use humanflow::motion::clip::{MotionError, SkeletalClip};
use humanflow::motion::skeleton::J;
use humanflow::motion::window::{build_observation, Frame, WINDOW};
use humanflow::rng::hashed_uniform as uniform;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::weights::config::PAST_JOINT_FEATURES;
use humanflow_lab::protocol::GaussianPoseNoise;
use humanflow_lab::synth::{scene_around, RoomScan, SceneSettings};

/// Control steps of the expert's plans (and of the policy).
pub const HORIZON: usize = 20;

/// One training item: what the policy reads and the expert's controls, in the policy's frame.
#[derive(Debug, Clone)]
pub struct PolicyItem {
    /// The item's index (window · states + state).
    pub item: usize,
    /// E_B of the window in the policy's frame `[T', d]`.
    pub z_noisy: Vec<f32>,
    /// E_B of the window in its own canonical frame `[T', d]` (for a policy told where the
    /// human is by `to_human`).
    pub z_canonical: Vec<f32>,
    /// [`crate::policy_frame::PolicyFrame::to_human`]: from the MAV to the window's canonical origin on the floor.
    pub to_human: [f32; 3],
    /// The window's observed joints in the policy's frame `[T', 88]`
    /// ([`crate::policy_frame::PolicyFrame::past_joint_tokens`], unpadded: [`PAST_JOINT_FEATURES`] values per
    /// token), for the paper's "past joints" ablation.
    pub past_joints: Vec<f32>,
    /// E_S of the window's grid `[d_S]`.
    pub z_scene: Vec<f32>,
    /// `[goal − position (3), velocity (3), pitch, roll]`.
    pub state: [f32; 8],
    /// The scenario MPC's controls `[S, horizon, 3]`.
    pub controls: Vec<f32>,
    /// The person's true joints over the horizon's frames `[horizon, 22, 3]`, from the MAV, in
    /// the policy's frame (the frame of control k is the future's frame k, as the expert's
    /// scenarios are); empty where the future is not known (the policy's own flights). For
    /// replaying the expert's controls against what the person did
    /// ([`replay_item`]).
    pub future: Vec<f32>,
    /// The policy frame's yaw in the world, (cos ψ, sin ψ)
    /// ([`crate::policy_frame::PolicyFrame::world_yaw`]): the vehicle's limits are per world
    /// axis, so in the policy frame they turn with it.
    pub frame_yaw: [f32; 2],
    /// The person's true pelvis at the last observed frame, from the MAV, and its velocity
    /// (m/s, from the frame before), both in the policy's frame `[6]`: what a privileged policy
    /// is told; empty where not known.
    pub pelvis: Vec<f32>,
}

/// Makes [`PolicyItem`]s from training clips with one planned HumanFlow call and planned
/// encoders.
pub struct PolicyDataGenerator<'a> {
    gpu: &'a Gpu,
    plan: TrackForecastPlan,
    encoders: PolicyEncoders,
    clips: &'a [SkeletalClip],
    rooms: &'a [RoomScan],
    mean: Frame,
    mav: MavModel,
    sim: SimSettings,
    states: usize,
    seed: u64,
    full_avoidance: bool,
    in_the_way: f64,
}

impl<'a> PolicyDataGenerator<'a> {
    /// Plan for `samples` futures per window and `states` MAV states per window; `clips` must
    /// hold ≥ 48 frames each; `rooms` are the scans placed around windows (may be empty);
    /// `mean` is the mean pose of the weights.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gpu: &'a Gpu,
        model: &MotionModel,
        clips: &'a [SkeletalClip],
        rooms: &'a [RoomScan],
        mean: Frame,
        samples: usize,
        states: usize,
        seed: u64,
    ) -> Result<Self> {
        Ok(PolicyDataGenerator {
            gpu,
            plan: TrackForecastPlan::new(gpu, model, samples)?,
            encoders: PolicyEncoders::new(gpu, model)?,
            clips,
            rooms,
            mean,
            mav: MavModel::new(MavParams::default()),
            sim: SimSettings::default(),
            states,
            seed,
            full_avoidance: false,
            in_the_way: 0.0,
        })
    }

    /// Make the expert keep `buffer` metres beyond the collision distance from the human's body
    /// ([`SimSettings::body_buffer`]; 0 by default).
    pub fn set_body_buffer(&mut self, buffer: f64) {
        self.sim.body_buffer = buffer;
    }

    /// Label with one control sequence that avoids every future (the paper's "full
    /// avoidance" ablation, [`crate::mpc::MpcSettings::full_avoidance`]) instead of the scenario MPC's one
    /// per future with u₀ shared; off by default.
    pub fn set_full_avoidance(&mut self, on: bool) {
        self.full_avoidance = on;
    }

    /// Draw a fraction `p` (0–1) of the MAV states in the human's way, as the closed-loop
    /// episodes meet it (`control::episodes`): the MAV on one side of the line the human walks
    /// along, its goal on the other, both within 0.5 m (along that line) of the line's normal
    /// through the pelvis, so that the straight flight passes the body and the expert has to go
    /// round it. The others are drawn as before (any bearing around the human, a goal across
    /// its path); 0 by default, which draws exactly what runs without it drew. An error for `p`
    /// outside 0–1 (or not a number).
    pub fn set_in_the_way(&mut self, p: f64) -> Result<()> {
        if !(0.0..=1.0).contains(&p) {
            return Err(crate::Error::Input {
                call: "PolicyDataGenerator::set_in_the_way".into(),
                problem: format!(
                    "share {p}: the states drawn in the human's way are a share, 0 to 1"
                ),
            });
        }
        self.in_the_way = p;
        Ok(())
    }

    /// Make the expert fly at most `speed` m/s on each axis ([`MavParams::max_speed`]; 3 by
    /// default), and draw the flying states at up to it. An error for a speed that is not a
    /// positive number.
    pub fn set_max_speed(&mut self, speed: f64) -> Result<()> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(crate::Error::Input {
                call: "PolicyDataGenerator::set_max_speed".into(),
                problem: format!("speed {speed}: the expert's speed bound is m/s > 0"),
            });
        }
        self.mav = MavModel::new(MavParams {
            max_speed: speed,
            ..MavParams::default()
        });
        Ok(())
    }

    /// MAV states per window.
    pub fn states(&self) -> usize {
        self.states
    }

    /// Samples (scenarios) per item.
    pub fn samples(&self) -> usize {
        self.plan.samples()
    }

    /// The items of window `w`: `Ok(item)` with certified controls, `Err(reason)` where the
    /// expert found none (listed, not written); the outer `Err` is a failure of the engine or
    /// the data.
    pub fn window(
        &self,
        w: usize,
    ) -> Result<Vec<std::result::Result<PolicyItem, (usize, String)>>> {
        let seed = self.seed;
        let u = |k: u64| uniform(seed, w as u64, k, 3);
        let t_obs = WINDOW - HORIZON;
        let clip =
            &self.clips[((u(0) * self.clips.len() as f64) as usize).min(self.clips.len() - 1)];
        let clean = clip.joints(None)?;
        if clean.len() < WINDOW {
            return Err(MotionError::TooShort {
                file: clip.file.clone(),
                frames: clean.len(),
                needed: WINDOW,
            }
            .into());
        }
        let start = ((u(1) * (clean.len() - WINDOW + 1) as f64) as usize).min(clean.len() - WINDOW);
        let truth = &clean[start..start + WINDOW];
        let level = if u(2) < 0.5 { 0.0 } else { 5.0 * u(3) };
        let noisy = if level > 0.0 {
            let mut n = GaussianPoseNoise {
                level,
                seed: seed ^ (w as u64).wrapping_mul(0x2545_F491_4F6C_DD1D),
                units_per_metre: 1.0 / clip.map().units,
            };
            clip.joints(Some(&mut n))?[start..start + WINDOW].to_vec()
        } else {
            truth.to_vec()
        };
        let now = truth[t_obs - 1];
        let pelvis = now[0];
        // Self-occlusion as seen from a sensor near the human, half the time (another sensor
        // where one sees no canonical frame, and none after four tries).
        let mut built = None;
        let occlude = u(4) < 0.5;
        for attempt in 0..5u64 {
            let visible: Vec<[bool; J]> = if occlude && attempt < 4 {
                let a = std::f64::consts::TAU * u(5 + attempt);
                let eye = [pelvis[0] + 2.5 * a.cos(), pelvis[1] + 2.5 * a.sin(), 1.5];
                noisy.iter().map(|f| visible_joints(eye, f)).collect()
            } else {
                vec![[true; J]; WINDOW]
            };
            match build_observation(&noisy, &visible, t_obs, &self.mean) {
                Ok(o) => {
                    built = Some(o);
                    break;
                }
                Err(e) if attempt == 4 => {
                    return Err(MotionError::File {
                        file: clip.file.clone(),
                        message: format!("window at frame {start}: {e}"),
                    }
                    .into())
                }
                Err(_) => {}
            }
        }
        let obs = built.expect("the last attempt returns or breaks");
        let sc = scene_around(
            truth,
            self.rooms,
            &SceneSettings::default(),
            u(10).to_bits(),
        );
        let seen = if sc.kind.starts_with("room") {
            sc.points.clone()
        } else {
            sc.visible_points(1.0)
        };
        let esdf = esdf_around(&sc.points, truth, 5.0);
        let WindowForecast {
            z_scene,
            z_canonical,
            futures,
        } = forecast_window(
            self.gpu,
            &self.plan,
            &self.encoders,
            &obs,
            Some((sc.sensor, &seen)),
            seed ^ (w as u64).wrapping_mul(0x9E37_79B9),
        )?;
        let way = [
            truth[WINDOW - 1][0][0] - pelvis[0],
            truth[WINDOW - 1][0][1] - pelvis[1],
        ];
        let len = (way[0] * way[0] + way[1] * way[1]).sqrt();
        let mut out = Vec::with_capacity(self.states);
        for i in 0..self.states {
            let item = w * self.states + i;
            let v = |k: u64| uniform(seed, item as u64, k, 4);
            let s = &self.sim;
            let clear = |p: [f64; 3], extra: f64| {
                futures
                    .iter()
                    .flatten()
                    .chain(std::iter::once(&now))
                    .all(|f| body_distance(p, f) > s.margin + s.body_buffer + extra)
                    && esdf.distance_at(p) > s.scene_margin + s.scene_buffer + extra
            };
            // Along the human's way (any line when it stands, redrawn per attempt).
            let along_of = |a: f64| {
                if len > 0.3 {
                    [way[0] / len, way[1] / len]
                } else {
                    [a.cos(), a.sin()]
                }
            };
            let in_the_way = self.in_the_way > 0.0 && v(903) < self.in_the_way;
            let mut found = None;
            for attempt in 0..30u64 {
                let r = |k: u64| v(10 * attempt + k);
                if in_the_way {
                    let along = along_of(std::f64::consts::TAU * r(0));
                    let (p, goal) = state_in_the_way(pelvis, along, r);
                    if clear(p, 0.05) && clear(goal, 0.1) {
                        found = Some((p, goal, r(7), r(9), v(904)));
                        break;
                    }
                    continue;
                }
                let a = std::f64::consts::TAU * r(0);
                let dist = 0.9 + 2.6 * r(1);
                let p = [
                    pelvis[0] + dist * a.cos(),
                    pelvis[1] + dist * a.sin(),
                    0.8 + 1.2 * r(2),
                ];
                if !clear(p, 0.05) {
                    continue;
                }
                // Across the path: the far side of the line through the pelvis along the way
                // the human goes (any line when it stands), or anywhere 1–5 m away.
                let goal = if r(3) < 0.75 {
                    let along = along_of(a);
                    let n = [-along[1], along[0]];
                    let side = (p[0] - pelvis[0]) * n[0] + (p[1] - pelvis[1]) * n[1];
                    let sign = if side >= 0.0 { -1.0 } else { 1.0 };
                    let rr = 1.5 + 2.5 * r(4);
                    let aa = 3.0 * r(5) - 1.5;
                    [
                        pelvis[0] + sign * rr * n[0] + aa * along[0],
                        pelvis[1] + sign * rr * n[1] + aa * along[1],
                        1.0 + 0.8 * r(6),
                    ]
                } else {
                    let b = std::f64::consts::TAU * r(4);
                    let rr = 1.0 + 4.0 * r(5);
                    [p[0] + rr * b.cos(), p[1] + rr * b.sin(), 1.0 + 0.8 * r(6)]
                };
                if clear(goal, 0.1) {
                    found = Some((p, goal, r(7), r(8), r(9)));
                    break;
                }
            }
            let Some((p, goal, rv, rd, rt)) = found else {
                out.push(Err((item, "no free MAV state and goal in 30 tries".into())));
                continue;
            };
            let mut x0 = [0.0; NX];
            x0[..3].copy_from_slice(&p);
            let top = self.mav.params.max_speed;
            x0[3..6].copy_from_slice(&start_velocity(top, p, goal, v(902) < 0.5, [rv, rd, rt]));
            x0[6] = 0.4 * (v(900) - 0.5);
            x0[7] = 0.4 * (v(901) - 0.5);
            let ctx = ExpertContext {
                gpu: self.gpu,
                encoders: &self.encoders,
                mav: &self.mav,
                sim: &self.sim,
                obs: &obs,
                futures: &futures,
                esdf: Some(&esdf),
                z_canonical: &z_canonical,
                z_scene: &z_scene,
                recover: false,
                full_avoidance: self.full_avoidance,
            };
            let mut answer = ctx.label(item, x0, goal)?;
            if let Ok(it) = &mut answer {
                let frame = PolicyFrame::new(&obs, p);
                let from_mav = |q: [f64; 3]| frame.vector([q[0] - p[0], q[1] - p[1], q[2] - p[2]]);
                it.future = truth[t_obs..]
                    .iter()
                    .flat_map(|f| f.iter().flat_map(|&q| from_mav(q)))
                    .map(|v| v as f32)
                    .collect();
                let before = truth[t_obs - 2][0];
                let dt = self.mav.params.dt;
                let vel = frame.vector([
                    (pelvis[0] - before[0]) / dt,
                    (pelvis[1] - before[1]) / dt,
                    (pelvis[2] - before[2]) / dt,
                ]);
                it.pelvis = from_mav(pelvis)
                    .into_iter()
                    .chain(vel)
                    .map(|v| v as f32)
                    .collect();
            }
            out.push(answer);
        }
        Ok(out)
    }
}

/// One item's expert controls flown open-loop ([`replay_item`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Per scenario, the closest the flight comes to the person's true body (m).
    pub min_body: Vec<f64>,
    /// Per scenario, the distance to the goal after the horizon (m).
    pub goal_after: Vec<f64>,
    /// The distance to the goal at the start (m).
    pub goal_before: f64,
    /// Per scenario, the fastest speed on one axis along the flight (m/s).
    pub top_speed: Vec<f64>,
    /// Per scenario, the closest the same pace flown along the straight line to the goal
    /// comes to the true body (m): position k put on the line at its distance along it. Where
    /// this keeps the clearance, the person did not decide the item's label.
    pub straight_min_body: Vec<f64>,
}

/// Fly one stored item's expert controls open-loop, from its stored state, against the
/// person's stored true future: `state` `[8]` (goal − position, velocity, pitch, roll, in the
/// policy frame), `controls` `[S, horizon, 3]` and `future` `[horizon, 22, 3]` as
/// [`write_shard`] stores them. The MAV starts at the frame's origin with its attitude rates at
/// zero (as the generator draws it), each control is flown as given (the expert's are within
/// the limits it was solved with), and position k + 1 is checked against future frame k, as the
/// expert's scenarios are. The dynamics are the same in every yaw (the drag and the attitude
/// loops are alike on both horizontal axes), so the flight in the policy frame is the flight in
/// the world rotated. An error for lengths that do not fit those shapes.
pub fn replay_item(
    mav: &MavModel,
    state: &[f32],
    controls: &[f32],
    future: &[f32],
) -> Result<Replay> {
    let per = HORIZON * 3;
    let frames = future.len() / (J * 3);
    if state.len() != 8
        || controls.is_empty()
        || !controls.len().is_multiple_of(per)
        || future.len() != frames * J * 3
        || frames < HORIZON
    {
        return Err(crate::Error::Input {
            call: "replay_item".into(),
            problem: format!(
                "state of {} values (8), controls of {} ({} per scenario), future of {} ({} per frame, {HORIZON} frames)",
                state.len(),
                controls.len(),
                per,
                future.len(),
                J * 3
            ),
        });
    }
    let goal = [state[0] as f64, state[1] as f64, state[2] as f64];
    let frame = |k: usize| -> super::mpc::Joints {
        let mut j = [[0.0; 3]; J];
        for (i, q) in j.iter_mut().enumerate() {
            for c in 0..3 {
                q[c] = future[(k * J + i) * 3 + c] as f64;
            }
        }
        j
    };
    let norm = |a: [f64; 3], b: &[f64]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let mut out = Replay {
        min_body: Vec::new(),
        goal_after: Vec::new(),
        goal_before: norm(goal, &[0.0, 0.0, 0.0]),
        top_speed: Vec::new(),
        straight_min_body: Vec::new(),
    };
    let g_len = out.goal_before.max(1e-9);
    let dir = goal.map(|v| v / g_len);
    for seq in controls.chunks_exact(per) {
        let mut x = vec![0.0; NX];
        for c in 0..5 {
            x[3 + c] = state[3 + c] as f64;
        }
        let (mut near, mut fast, mut straight) = (f64::INFINITY, 0.0f64, f64::INFINITY);
        for (k, u) in seq.chunks_exact(3).enumerate() {
            let u: Vec<f64> = u.iter().map(|&v| v as f64).collect();
            x = mav.step(&x, &u);
            let f = frame(k);
            near = near.min(body_distance([x[0], x[1], x[2]], &f));
            fast = fast.max(x[3].abs()).max(x[4].abs()).max(x[5].abs());
            let along = x[0] * dir[0] + x[1] * dir[1] + x[2] * dir[2];
            straight = straight.min(body_distance(dir.map(|d| d * along), &f));
        }
        out.min_body.push(near);
        out.straight_min_body.push(straight);
        out.goal_after.push(norm(goal, &x[..3]));
        out.top_speed.push(fast);
    }
    Ok(out)
}

/// Write `items` (latents `[T', d]` each) as one shard at `file`, atomically (a `.partial` file
/// renamed); `failures` (item, reason), the scenarios and the MAV states per window go into its
/// metadata.
pub fn write_shard(
    file: &Path,
    items: &[PolicyItem],
    failures: &[(usize, String)],
    tokens: usize,
    latent_dim: usize,
    samples: usize,
    states: usize,
) -> crate::Result<()> {
    use humanflow_lab::training::shards::{write_atomic, OutTensor};
    let n = items.len();
    let cat = |f: &dyn Fn(&PolicyItem) -> &[f32]| -> Vec<f32> {
        items.iter().flat_map(|i| f(i).iter().copied()).collect()
    };
    let zs_len = items.first().map_or(0, |i| i.z_scene.len());
    let ids: Vec<i64> = items.iter().map(|i| i.item as i64).collect();
    let mut tensors = vec![
        OutTensor::f32(
            "z_noisy",
            vec![n, tokens, latent_dim],
            &cat(&|i| &i.z_noisy),
        ),
        OutTensor::f32(
            "z_canonical",
            vec![n, tokens, latent_dim],
            &cat(&|i| &i.z_canonical),
        ),
        OutTensor::f32("to_human", vec![n, 3], &cat(&|i| &i.to_human)),
        OutTensor::f32(
            "past_joints",
            vec![n, tokens, PAST_JOINT_FEATURES],
            &cat(&|i| &i.past_joints),
        ),
        OutTensor::f32("z_scene", vec![n, zs_len], &cat(&|i| &i.z_scene)),
        OutTensor::f32("state", vec![n, 8], &cat(&|i| &i.state)),
        OutTensor::f32(
            "controls",
            vec![n, samples, HORIZON, 3],
            &cat(&|i| &i.controls),
        ),
        OutTensor::f32("frame_yaw", vec![n, 2], &cat(&|i| &i.frame_yaw)),
        OutTensor::i64("item", vec![n], &ids),
    ];
    // The true future and pelvis where every item knows them (not the policy's own flights).
    let known = n > 0
        && items
            .iter()
            .all(|i| !i.future.is_empty() && i.pelvis.len() == 6);
    if known {
        tensors.push(OutTensor::f32(
            "future",
            vec![n, HORIZON, J, 3],
            &cat(&|i| &i.future),
        ));
        tensors.push(OutTensor::f32("pelvis", vec![n, 6], &cat(&|i| &i.pelvis)));
    }
    let failures: Vec<serde_json::Value> = failures
        .iter()
        .map(|(i, r)| serde_json::json!({"item": i, "reason": r}))
        .collect();
    let meta = std::collections::HashMap::from([
        ("format".to_string(), "humanflow-policy-data".to_string()),
        (
            "state".to_string(),
            "goal − position (3), velocity (3), pitch, roll; all in the policy frame (canonical yaw of the window, origin at the MAV)".to_string(),
        ),
        (
            "to_human".to_string(),
            "from the MAV to the window's canonical origin on the floor (reference pelvis, z = 0), in the policy frame; z_canonical is E_B of the window in its canonical frame".to_string(),
        ),
        (
            "past_joints".to_string(),
            "observed frames at a stride of 2 ending at the last observed one, each the 22 joints' coordinates in the policy frame then their mask (1 seen); the past-joints ablation's tokens before zero-padding to the latent width".to_string(),
        ),
        (
            "future".to_string(),
            "the person's true joints over the horizon's frames, from the MAV, in the policy frame (frame k is where control k lands); pelvis: the true pelvis at the last observed frame from the MAV, then its velocity in m/s, in the policy frame; both absent from the policy's own flights".to_string(),
        ),
        (
            "frame_yaw".to_string(),
            "(cos, sin) of the policy frame's yaw in the world: the vehicle's tilt and speed limits are per world axis".to_string(),
        ),
        ("samples".to_string(), samples.to_string()),
        ("states".to_string(), states.to_string()),
        (
            "failures".to_string(),
            serde_json::Value::Array(failures).to_string(),
        ),
    ]);
    Ok(write_atomic(file, &tensors, meta)?)
}

/// A MAV position and goal with the human in the way ([`PolicyDataGenerator::set_in_the_way`]):
/// the MAV 0.9–3.5 m from `pelvis` along the normal of `along` (the human's way, unit, in the
/// horizontal plane), 0.8–2 m high, the goal 1.5–4 m on the other side, 1–1.8 m high, each
/// within ±0.5 m along the way; `r` draws the uniforms (keys 1–6 and 8).
fn state_in_the_way(
    pelvis: [f64; 3],
    along: [f64; 2],
    r: impl Fn(u64) -> f64,
) -> ([f64; 3], [f64; 3]) {
    let n = [-along[1], along[0]];
    let side = if r(3) < 0.5 { 1.0 } else { -1.0 };
    let at = |d: f64, a: f64, h: f64| {
        [
            pelvis[0] + d * n[0] + a * along[0],
            pelvis[1] + d * n[1] + a * along[1],
            h,
        ]
    };
    let p = at(side * (0.9 + 2.6 * r(1)), r(8) - 0.5, 0.8 + 1.2 * r(2));
    let goal = at(-side * (1.5 + 2.5 * r(4)), r(5) - 0.5, 1.0 + 0.8 * r(6));
    (p, goal)
}

/// A MAV state's velocity. Flying (half the states): towards the goal (±30° in heading) at
/// up to the speed the MPCs plan within horizontally (the disc of the speed bound,
/// [`crate::mpc::MpcSettings::round_limits`]), as in flight; climbing or
/// sinking towards the goal's height at 0.5–1.5 times the vertical speed that reaches it along
/// the way. Drifting: any heading at up to 1.5 m/s, ±0.15 m/s vertically. `r` holds three
/// uniform numbers in [0, 1) (speed, heading, vertical); `top` is the speed bound.
fn start_velocity(top: f64, p: [f64; 3], goal: [f64; 3], flying: bool, r: [f64; 3]) -> [f64; 3] {
    let [rv, rd, rt] = r;
    if !flying {
        let dir = std::f64::consts::TAU * rd;
        return [1.5 * rv * dir.cos(), 1.5 * rv * dir.sin(), 0.3 * (rt - 0.5)];
    }
    let to_goal = (goal[1] - p[1]).atan2(goal[0] - p[0]);
    let dir = to_goal + (rd - 0.5) * std::f64::consts::FRAC_PI_3;
    // Within the disc the planners keep to, in every heading.
    let speed = top * rv;
    let mut v = [speed * dir.cos(), speed * dir.sin(), 0.0];
    let horizontal = ((goal[0] - p[0]).powi(2) + (goal[1] - p[1]).powi(2)).sqrt();
    let rate = (goal[2] - p[2]) / horizontal.max(0.1);
    let h = (v[0] * v[0] + v[1] * v[1]).sqrt();
    v[2] = (rate * h).clamp(-top, top) * (0.5 + rt);
    v[2] = v[2].clamp(-top, top);
    v
}

#[cfg(test)]
mod tests {
    use super::{replay_item, start_velocity, state_in_the_way, HORIZON};
    use crate::mav::{MavModel, MavParams};
    use humanflow::motion::skeleton::J;

    /// A body whose 22 joints all sit at `p` for every frame of the horizon.
    fn point_body(p: [f32; 3]) -> Vec<f32> {
        (0..HORIZON * J).flat_map(|_| p).collect()
    }

    #[test]
    fn a_replayed_hover_keeps_its_distance_and_a_flight_into_the_body_meets_it() {
        let mav = MavModel::new(MavParams::default());
        let hover = vec![0.0f32; 2 * HORIZON * 3];
        let state = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let r = replay_item(&mav, &state, &hover, &point_body([0.0, 1.0, 0.0])).unwrap();
        assert_eq!(r.min_body.len(), 2, "one result per scenario");
        for d in &r.min_body {
            assert!((d - 1.0).abs() < 1e-9, "{d}");
        }
        assert!((r.goal_after[0] - 3.0).abs() < 1e-9 && (r.goal_before - 3.0).abs() < 1e-9);
        // At 2 m/s along x with no command, drag slows it but it covers 3 m in the 2 s.
        let moving = [3.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let r = replay_item(&mav, &moving, &hover, &point_body([1.0, 0.0, 0.0])).unwrap();
        assert!(r.min_body[0] < 0.2, "{:?}", r.min_body);
        assert!(r.goal_after[0] < 3.0 && r.top_speed[0] > 1.9);
        // Flown along the line to the goal, the straight flight is the flight itself.
        assert!((r.straight_min_body[0] - r.min_body[0]).abs() < 1e-9);
        // Drifting sideways at 2 m/s past a body 1 m ahead on the line to the goal: the
        // flight misses it, the straight flight at its pace (its distance along the line)
        // meets it.
        let sideways = [3.0, 0.0, 0.0, 0.6, 2.0, 0.0, 0.0, 0.0];
        let r = replay_item(&mav, &sideways, &hover, &point_body([1.0, 0.0, 0.0])).unwrap();
        assert!(r.min_body[0] > 0.9, "{:?}", r.min_body);
        assert!(r.straight_min_body[0] < 0.15, "{:?}", r.straight_min_body);
    }

    #[test]
    fn a_replay_is_the_same_in_every_yaw() {
        // Random controls and a body, and the same rotated about z by 0.7 rad: positions and
        // velocities rotate as vectors, the tilt (θ, −φ) as the horizontal acceleration it asks.
        let mav = MavModel::new(MavParams::default());
        let u = |k: u64| humanflow::rng::hashed_uniform(3, k, 0, 0) as f32 - 0.5;
        let controls: Vec<f32> = (0..HORIZON as u64 * 3).map(|k| 0.6 * u(k)).collect();
        let body: Vec<f32> = (0..(HORIZON * J * 3) as u64)
            .map(|k| 2.0 * u(1000 + k) + 1.0)
            .collect();
        let state = [2.0, -1.0, 0.3, 1.0, 0.5, 0.1, 0.05, -0.08];
        let (s, c) = 0.7f32.sin_cos();
        let rot = |x: f32, y: f32| [c * x - s * y, s * x + c * y];
        let tilt = |p: f32, r: f32| {
            let v = rot(p, -r);
            [v[0], -v[1]]
        };
        let mut state2 = state;
        [state2[0], state2[1]] = rot(state[0], state[1]);
        [state2[3], state2[4]] = rot(state[3], state[4]);
        [state2[6], state2[7]] = tilt(state[6], state[7]);
        let mut controls2 = controls.clone();
        for k in controls2.chunks_exact_mut(3) {
            [k[1], k[2]] = tilt(k[1], k[2]);
        }
        let mut body2 = body.clone();
        for q in body2.chunks_exact_mut(3) {
            [q[0], q[1]] = rot(q[0], q[1]);
        }
        let a = replay_item(&mav, &state, &controls, &body).unwrap();
        let b = replay_item(&mav, &state2, &controls2, &body2).unwrap();
        assert!((a.min_body[0] - b.min_body[0]).abs() < 1e-5, "{a:?} {b:?}");
        assert!(
            (a.goal_after[0] - b.goal_after[0]).abs() < 1e-5,
            "{a:?} {b:?}"
        );
    }

    #[test]
    fn a_replay_of_the_wrong_shapes_is_refused_by_length() {
        let mav = MavModel::new(MavParams::default());
        let hover = vec![0.0f32; HORIZON * 3];
        let body = point_body([1.0, 0.0, 0.0]);
        for (state, controls, future) in [
            (&[0.0f32; 7][..], &hover[..], &body[..]),
            (&[0.0; 8][..], &hover[..HORIZON * 3 - 1], &body[..]),
            (&[0.0; 8][..], &[][..], &body[..]),
            (&[0.0; 8][..], &hover[..], &body[..J * 3 * 5]),
        ] {
            let e = replay_item(&mav, state, controls, future)
                .unwrap_err()
                .to_string();
            assert!(e.contains("state of") && e.contains("future of"), "{e}");
        }
    }

    #[test]
    fn states_in_the_way_put_the_body_on_the_straight_flight() {
        // Fresh draws of every key, for a walking and a standing human's line.
        for (i, along) in [[1.0, 0.0], [0.6, -0.8]].into_iter().enumerate() {
            for k in 0..500u64 {
                let r = |key: u64| humanflow::rng::hashed_uniform(17, k, key, i as u64);
                let pelvis = [0.3, -1.2, 0.9];
                let (p, goal) = state_in_the_way(pelvis, along, r);
                let n = [-along[1], along[0]];
                let side = |q: [f64; 3]| (q[0] - pelvis[0]) * n[0] + (q[1] - pelvis[1]) * n[1];
                assert!(
                    side(p).abs() >= 0.9 - 1e-9 && side(p).abs() <= 3.5 + 1e-9,
                    "{p:?}"
                );
                assert!(side(goal).abs() >= 1.5 - 1e-9 && side(goal).abs() <= 4.0 + 1e-9);
                assert!(side(p) * side(goal) < 0.0, "opposite sides: {p:?} {goal:?}");
                assert!((0.8..=2.0).contains(&p[2]) && (1.0..=1.8).contains(&goal[2]));
                // The horizontal segment from the MAV to the goal passes within 0.5 m of the
                // pelvis (both ends within ±0.5 m along the way).
                let d = [goal[0] - p[0], goal[1] - p[1]];
                let t = (((pelvis[0] - p[0]) * d[0] + (pelvis[1] - p[1]) * d[1])
                    / (d[0] * d[0] + d[1] * d[1]))
                    .clamp(0.0, 1.0);
                let miss = ((p[0] + t * d[0] - pelvis[0]).powi(2)
                    + (p[1] + t * d[1] - pelvis[1]).powi(2))
                .sqrt();
                assert!(
                    miss <= 0.5 + 1e-9,
                    "draw {k}: the flight misses the body by {miss} m"
                );
            }
        }
    }

    #[test]
    fn flying_states_reach_the_planners_top_speed_in_any_heading() {
        let (p, goal) = ([0.0, 0.0, 1.0], [3.0, 3.0, 1.8]);
        let mut fastest: f64 = 0.0;
        for i in 0..200 {
            let r = [(i % 20) as f64 / 20.0, (i / 20) as f64 / 10.0, 0.37];
            let v = start_velocity(3.0, p, goal, true, r);
            assert!(v.iter().all(|c| c.abs() <= 3.0 + 1e-12), "{v:?}");
            let heading = v[1].atan2(v[0]);
            if v[0].hypot(v[1]) > 1e-9 {
                let off = (heading - std::f64::consts::FRAC_PI_4).abs();
                assert!(
                    off <= std::f64::consts::FRAC_PI_6 + 1e-9,
                    "heading {heading}"
                );
                assert!(v[2] > 0.0, "climbs towards the higher goal: {v:?}");
            }
            fastest = fastest.max(v[0].hypot(v[1]));
        }
        // Up to the edge of the disc the planners keep within, in any heading.
        let cap = 3.0;
        assert!(
            fastest <= cap + 1e-9 && fastest > 0.9 * cap,
            "fastest {fastest}"
        );
        let drift = start_velocity(3.0, p, goal, false, [0.99, 0.3, 0.9]);
        assert!(drift[0].hypot(drift[1]) <= 1.5 && drift[2].abs() <= 0.15);
    }
}
