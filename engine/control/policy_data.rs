//! Training data for the flow-matching policy (SPEC §4): for an item k, a window of a training
//! clip drawn by seed, its HumanFlow futures (S samples of tracking + forecasting, planned once
//! and replayed), a start and goal around the human, and the scenario MPC's certified controls
//! for every scenario. Items are written as safetensors shards.

use std::path::Path;

use super::mav::{MavModel, MavParams, NX};
use super::mpc::{solve, Joints, MpcSettings, ScenarioProblem};
use super::sim::sample_start_goal;
use crate::gpu::Gpu;
use crate::models::humanflow::MotionModel;
use crate::motion::clip::{MotionError, SkeletalClip};
use crate::motion::protocol::uniform;
use crate::motion::skeleton::J;
use crate::motion::window::{build_observation, Frame, WINDOW};
use crate::sampling::ddpm::TrackForecastPlan;
use crate::Result;

/// Control steps of the expert's plans (and of the policy).
pub const HORIZON: usize = 20;
/// Safety distance of the expert's MPC, metres.
pub const MARGIN: f64 = 0.5;

/// One training item: what the policy reads and the expert's controls.
#[derive(Debug, Clone)]
pub struct PolicyItem {
    /// The item's index.
    pub item: usize,
    /// E_B(observation) `[T', d]`.
    pub z_noisy: Vec<f32>,
    /// E_S of the (unknown) scene `[d_S]`.
    pub z_scene: Vec<f32>,
    /// `[goal − position (3), velocity (3), pitch, roll]`.
    pub state: [f32; 8],
    /// The scenario MPC's controls `[S, horizon, 3]`.
    pub controls: Vec<f32>,
}

/// Makes [`PolicyItem`]s from training clips with one planned HumanFlow call.
pub struct PolicyDataGenerator<'a> {
    gpu: &'a Gpu,
    plan: TrackForecastPlan,
    clips: &'a [SkeletalClip],
    mean: Frame,
    grid: Vec<f32>,
    z_scene: Vec<f32>,
    mav: MavModel,
    seed: u64,
}

impl<'a> PolicyDataGenerator<'a> {
    /// Plan for `samples` futures per item; `clips` must hold ≥ 48 frames each; `mean` is the
    /// mean pose of the observations; `z_scene` the encoding of the unknown scene.
    pub fn new(
        gpu: &'a Gpu,
        model: &MotionModel,
        z_scene: Vec<f32>,
        clips: &'a [SkeletalClip],
        mean: Frame,
        samples: usize,
        seed: u64,
    ) -> Result<Self> {
        let c = model.config();
        Ok(PolicyDataGenerator {
            gpu,
            plan: TrackForecastPlan::new(gpu, model, samples)?,
            clips,
            mean,
            grid: vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()],
            z_scene,
            mav: MavModel::new(MavParams::default()),
            seed,
        })
    }

    /// Item `item`: `Ok(Ok(_))` with certified controls, `Ok(Err(reason))` when the expert
    /// found none (listed, not written), `Err` for a failure of the engine or the data.
    pub fn item(&self, item: usize) -> Result<std::result::Result<PolicyItem, String>> {
        let seed = self.seed;
        let u = |k: u64| uniform(seed, item as u64, k, 3);
        let t_obs = WINDOW - HORIZON;
        let clip = &self.clips[(u(0) * self.clips.len() as f64) as usize];
        let joints = clip.joints(None)?;
        if joints.len() < WINDOW {
            return Err(MotionError::TooShort {
                file: clip.file.clone(),
                frames: joints.len(),
                needed: WINDOW,
            }
            .into());
        }
        let start = (u(1) * (joints.len() - WINDOW + 1) as f64) as usize;
        let window = &joints[start..start + WINDOW];
        let visible = vec![[true; J]; WINDOW];
        let obs = build_observation(window, &visible, t_obs, &self.mean).map_err(|e| {
            MotionError::File {
                file: clip.file.clone(),
                message: e.to_string(),
            }
        })?;
        let motion = self.plan.run(
            self.gpu,
            &obs.encoder_input(),
            &self.grid,
            seed ^ (item as u64).wrapping_mul(0x9E37_79B9),
        )?;
        let z = self.plan.last_z_noisy(self.gpu)?;
        let futures: Vec<Vec<Joints>> = obs
            .transform
            .motions_to_world(&motion, self.plan.samples())
            .into_iter()
            .map(|f| f[t_obs..].to_vec())
            .collect();
        let (p0, goal) = sample_start_goal(&window[t_obs - 1], seed ^ item as u64, MARGIN);
        let mut x0 = [0.0; NX];
        x0[..3].copy_from_slice(&p0);
        // A small initial horizontal velocity.
        x0[3] = 0.5 * (u(3) - 0.5);
        x0[4] = 0.5 * (u(4) - 0.5);
        let problem = ScenarioProblem {
            model: &self.mav,
            x0,
            goal,
            horizon: HORIZON,
            humans: &futures,
            esdf: None,
            margin: MARGIN,
            growth: &[],
        };
        Ok(match solve(&problem, &MpcSettings::default()) {
            Ok(sol) if sol.certified => Ok(PolicyItem {
                item,
                z_noisy: z,
                z_scene: self.z_scene.clone(),
                state: [
                    goal[0] - p0[0],
                    goal[1] - p0[1],
                    goal[2] - p0[2],
                    x0[3],
                    x0[4],
                    x0[5],
                    x0[6],
                    x0[7],
                ]
                .map(|v| v as f32),
                controls: sol.controls.iter().flatten().map(|&v| v as f32).collect(),
            }),
            Ok(sol) => Err(format!(
                "not certified: min joint distance {:.3} m",
                sol.min_joint_distance
            )),
            Err(e) => Err(e.to_string()),
        })
    }

    /// Samples (scenarios) per item.
    pub fn samples(&self) -> usize {
        self.plan.samples()
    }
}

/// Write `items` (latents `[T', d]` each) as one shard at `file`, atomically (a `.partial` file
/// renamed); `failures` (item, reason) go into its metadata.
pub fn write_shard(
    file: &Path,
    items: &[PolicyItem],
    failures: &[(usize, String)],
    tokens: usize,
    latent_dim: usize,
    samples: usize,
) -> std::result::Result<(), String> {
    let n = items.len();
    let bytes =
        |v: &mut dyn Iterator<Item = f32>| -> Vec<u8> { v.flat_map(f32::to_le_bytes).collect() };
    let b_zn = bytes(&mut items.iter().flat_map(|i| i.z_noisy.iter().copied()));
    let b_zs = bytes(&mut items.iter().flat_map(|i| i.z_scene.iter().copied()));
    let b_st = bytes(&mut items.iter().flat_map(|i| i.state));
    let b_ct = bytes(&mut items.iter().flat_map(|i| i.controls.iter().copied()));
    let b_id: Vec<u8> = items
        .iter()
        .flat_map(|i| (i.item as i64).to_le_bytes())
        .collect();
    let zs_len = items.first().map_or(0, |i| i.z_scene.len());
    fn view(
        dtype: safetensors::Dtype,
        shape: Vec<usize>,
        data: &[u8],
    ) -> std::result::Result<safetensors::tensor::TensorView<'_>, String> {
        safetensors::tensor::TensorView::new(dtype, shape, data).map_err(|e| e.to_string())
    }
    use safetensors::Dtype::{F32, I64};
    let views = vec![
        ("z_noisy", view(F32, vec![n, tokens, latent_dim], &b_zn)?),
        ("z_scene", view(F32, vec![n, zs_len], &b_zs)?),
        ("state", view(F32, vec![n, 8], &b_st)?),
        ("controls", view(F32, vec![n, samples, HORIZON, 3], &b_ct)?),
        ("item", view(I64, vec![n], &b_id)?),
    ];
    let failures: Vec<serde_json::Value> = failures
        .iter()
        .map(|(i, r)| serde_json::json!({"item": i, "reason": r}))
        .collect();
    let meta = std::collections::HashMap::from([
        ("format".to_string(), "humanflow-policy-data".to_string()),
        (
            "state".to_string(),
            "goal − position (3, body frame, yaw 0), velocity (3), pitch, roll".to_string(),
        ),
        (
            "failures".to_string(),
            serde_json::to_string(&failures).map_err(|e| e.to_string())?,
        ),
    ]);
    let tmp = file.with_extension("partial");
    safetensors::serialize_to_file(views, Some(meta), &tmp).map_err(|e| e.to_string())?;
    std::fs::rename(&tmp, file).map_err(|e| e.to_string())
}
