//! Training material for the motion model, written by the engine's own code so that training
//! sees observations built exactly as inference builds them (SPEC §1: canonical frame, mean-pose
//! fill, zero-order hold, mask channels).
//!
//! For every window of a training clip, `variants` corrupted copies are made. Variant v of a
//! clip has a strength u ∈ [v/V, (v+1)/V) (drawn once per clip and variant), which scales every
//! corruption, so that a trainer can follow the paper's cosine schedule of augmentation strength
//! by drawing variants with u below the schedule's current value:
//! - pose noise of level 5·u (u·5° on every local rotation and the root orientation, u·5 cm on
//!   the root translation), applied before forward kinematics as the noise protocol does;
//! - with probability `p_frames`: frame dropout, one contiguous gap of 1 to 4 + 16·u frames and
//!   each other frame dropped with probability 0.3·u;
//! - with probability `p_part`: body-part dropout of a contiguous body region (lower body, one
//!   leg, one or both arms, head, upper body), in every frame or over a contiguous segment;
//! - with probability `p_forecast`: forecast masking, the observation ending after T_obs frames,
//!   T_obs uniform in [48 − 8 − 36·u, 47].
//!
//! With `augment` ([`crate::body::Augment`]), each variant of a clip first draws its
//! own copy of the motion: a random body through forward kinematics (per-bone scales, hip
//! and shoulder width, stature), the mirror image, another speed (resampled before the
//! 10 fps windows). Targets, observations and scenes are then made from that copy, in the
//! same way. Its draws have their own stream, so without it the material is the same as
//! before.
//!
//! The target is the clean window in the observation's own canonical frame. With scenes, each
//! window gets a scene built around it ([`crate::synth`]), seen from a sensor near the
//! human and ray cast into the human-centric grid of each variant's canonical frame; a variant
//! may then lose a random box of the grid (incomplete scenes, paper §IV) or the whole scene.

pub mod shards;

use std::collections::HashMap;

use crate::body::Augment;
use crate::protocol::GaussianPoseNoise;
use crate::synth::{scene_around, RoomScan, SceneSettings, SALT};
use humanflow::motion::clip::{MotionError, SkeletalClip};
use humanflow::motion::skeleton::{J, LOWER_BODY};
use humanflow::motion::window::{build_observation, Frame, Observation, WINDOW};
use humanflow::rng::Rng;
use humanflow::scene::occupancy::{human_centric_grid, Occupancy};
use humanflow::weights::config::SceneConfig;

/// Contiguous body regions for body-part dropout (SMPL indices).
pub const BODY_PARTS: [&[usize]; 8] = [
    &LOWER_BODY,
    &[1, 4, 7, 10],
    &[2, 5, 8, 11],
    &[13, 16, 18, 20],
    &[14, 17, 19, 21],
    &[13, 14, 16, 17, 18, 19, 20, 21],
    &[12, 15],
    &[3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21],
];

/// How training material is made.
#[derive(Debug, Clone)]
pub struct TrainDataSettings {
    /// Frames between window starts.
    pub stride: usize,
    /// Corrupted copies per window.
    pub variants: usize,
    /// Pose-noise level at strength 1 (degrees and centimetres).
    pub max_noise: f64,
    /// Probability of frame dropout.
    pub p_frames: f64,
    /// Probability of body-part dropout.
    pub p_part: f64,
    /// Probability of forecast masking.
    pub p_forecast: f64,
    /// Build scenes (else every grid is unknown).
    pub scenes: bool,
    /// Probability that a variant's grid loses a random box (set to unknown).
    pub p_scene_crop: f64,
    /// Probability that a variant has no scene at all (all unknown).
    pub p_no_scene: f64,
    /// Scene construction.
    pub scene: SceneSettings,
    /// Bodies, mirror images and speeds, drawn per clip and variant.
    pub augment: Augment,
    /// Seed of everything.
    pub seed: u64,
}

impl Default for TrainDataSettings {
    fn default() -> Self {
        TrainDataSettings {
            stride: 6,
            variants: 4,
            max_noise: 5.0,
            p_frames: 0.3,
            p_part: 0.2,
            p_forecast: 0.8,
            scenes: true,
            p_scene_crop: 0.3,
            p_no_scene: 0.15,
            scene: SceneSettings::default(),
            augment: Augment::NONE,
            seed: 0,
        }
    }
}

/// One training sample.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Clean joints in the observation's canonical frame, `[T][J·3]`.
    pub target: Vec<f32>,
    /// E_B's input, `[T][J·3 + J]`.
    pub observation: Vec<f32>,
    /// Occupancy states of the grid (+1 occupied, 0 unknown, −1 free), x-major.
    pub grid: Vec<i8>,
    /// Observed frames.
    pub t_obs: usize,
    /// Augmentation strength u.
    pub strength: f32,
    /// Pose-noise level used.
    pub noise: f32,
    /// Distance from the window's joints to the nearest obstacle (infinity without one).
    pub clearance: f32,
    /// Index of the clip in the list given.
    pub clip: usize,
    /// First frame of the window.
    pub start: usize,
    /// Variant index.
    pub variant: usize,
}

/// Visibility `[T][J]` and T_obs of one corrupted copy at strength `u`.
pub fn sample_visibility(
    settings: &TrainDataSettings,
    u: f64,
    rng: &mut Rng,
) -> (Vec<[bool; J]>, usize) {
    let t = WINDOW;
    let mut vis = vec![[true; J]; t];
    if rng.chance(settings.p_frames) {
        let len = 1 + rng.below((4.0 + 16.0 * u).round() as usize);
        let start = rng.below(t - len + 1);
        for f in vis.iter_mut().skip(start).take(len) {
            *f = [false; J];
        }
        for f in vis.iter_mut() {
            if rng.chance(0.3 * u) {
                *f = [false; J];
            }
        }
    }
    if rng.chance(settings.p_part) {
        let part = BODY_PARTS[rng.below(BODY_PARTS.len())];
        let (a, b) = if rng.chance(0.5) {
            (0, t)
        } else {
            let len = (t as f64 * rng.range(0.2, 1.0)).round() as usize;
            let s = rng.below(t - len + 1);
            (s, s + len)
        };
        for f in &mut vis[a..b] {
            for &j in part {
                f[j] = false;
            }
        }
    }
    let t_obs = if rng.chance(settings.p_forecast) {
        let lo = (t as f64 - 8.0 - 36.0 * u).round().max(1.0) as usize;
        lo + rng.below(t - lo)
    } else {
        t
    };
    (vis, t_obs)
}

fn flat(frames: &[Frame]) -> Vec<f32> {
    frames
        .iter()
        .flat_map(|f| f.iter().flat_map(|p| p.map(|c| c as f32)))
        .collect()
}

/// The scene of each window of `clean` (one entry per start): the scene, the points the
/// sensor sees, and the motion's clearance.
type WindowScenes = Vec<Option<(crate::synth::Scene, Vec<[f64; 3]>, f64)>>;

fn window_scenes(
    clean: &[Frame],
    starts: &[usize],
    settings: &TrainDataSettings,
    rooms: &[RoomScan],
    seed: u64,
) -> WindowScenes {
    starts
        .iter()
        .map(|&s| {
            settings.scenes.then(|| {
                let scene = scene_around(
                    &clean[s..s + WINDOW],
                    rooms,
                    &settings.scene,
                    seed ^ (s as u64) << 20 ^ 0xA5,
                );
                let seen = if scene.kind.starts_with("room") {
                    scene.points.clone()
                } else {
                    scene.visible_points(1.0)
                };
                let clearance = scene.clearance(&clean[s..s + WINDOW]);
                (scene, seen, clearance)
            })
        })
        .collect()
}

/// Every sample of one clip (clip `ci` of the list, for seeds and records).
pub fn clip_samples(
    clip: &SkeletalClip,
    ci: usize,
    settings: &TrainDataSettings,
    mean_pose: &Frame,
    scene_cfg: &SceneConfig,
    rooms: &[RoomScan],
) -> Result<Vec<Sample>, MotionError> {
    let cseed = settings.seed ^ (ci as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let augmented = !settings.augment.is_none();
    // Without augmentation every variant shares the clip's windows and scenes.
    let mut shared: Option<(Vec<Frame>, Vec<usize>, WindowScenes)> = None;
    let mut out = Vec::new();
    for v in 0..settings.variants {
        let mut rng = Rng::salted(cseed ^ (v as u64) << 48, SALT);
        // Scene draws have their own stream, so that the observations and targets are the same
        // with and without scenes; augmentation draws too.
        let mut srng = Rng::salted(cseed ^ (v as u64) << 48 ^ 0x5CE0_5CE0, SALT);
        let copy;
        let clip = if augmented {
            let mut arng = Rng::salted(cseed ^ (v as u64) << 48 ^ 0xA06_3E47, SALT);
            copy = settings.augment.draw(clip, &mut arng)?.0;
            &copy
        } else {
            clip
        };
        let frames = clip.frames();
        let u = (v as f64 + rng.unit()) / settings.variants as f64;
        if frames < WINDOW {
            continue;
        }
        if augmented || shared.is_none() {
            let clean = clip.joints(None)?;
            let starts: Vec<usize> = (0..=frames - WINDOW)
                .step_by(settings.stride.max(1))
                .collect();
            let scene_seed = if augmented {
                cseed ^ (v as u64) << 40
            } else {
                cseed
            };
            let scenes = window_scenes(&clean, &starts, settings, rooms, scene_seed);
            shared = Some((clean, starts, scenes));
        }
        let (clean, starts, scenes) = shared.as_ref().expect("set above");
        let level = settings.max_noise * u;
        let mut noise = GaussianPoseNoise {
            level,
            seed: rng.next_u64(),
            units_per_metre: 1.0 / clip.map().units,
        };
        let noisy = if level > 0.0 {
            clip.joints(Some(&mut noise))?
        } else {
            clean.clone()
        };
        for (wi, &s) in starts.iter().enumerate() {
            let gt = &clean[s..s + WINDOW];
            let observed = &noisy[s..s + WINDOW];
            let mut obs: Option<(Observation, usize)> = None;
            for _ in 0..8 {
                let (vis, t_obs) = sample_visibility(settings, u, &mut rng);
                if let Ok(o) = build_observation(observed, &vis, t_obs, mean_pose) {
                    obs = Some((o, t_obs));
                    break;
                }
            }
            let (obs, t_obs) = match obs {
                Some(x) => x,
                None => {
                    let vis = vec![[true; J]; WINDOW];
                    match build_observation(observed, &vis, WINDOW, mean_pose) {
                        Ok(o) => (o, WINDOW),
                        Err(_) => continue,
                    }
                }
            };
            let target: Vec<Frame> = gt
                .iter()
                .map(|f| obs.transform.frame_to_canonical(f))
                .collect();
            let n_vox: usize = scene_cfg.grid.iter().product();
            let (grid, clearance) = match &scenes[wi] {
                Some((scene, seen, clearance)) if !srng.chance(settings.p_no_scene) => {
                    let g = human_centric_grid(
                        scene_cfg,
                        &obs.transform,
                        &[(scene.sensor, seen.as_slice())],
                    );
                    let mut cells: Vec<i8> = g
                        .cells
                        .iter()
                        .map(|c| match c {
                            Occupancy::Occupied => 1,
                            Occupancy::Unknown => 0,
                            Occupancy::Free => -1,
                        })
                        .collect();
                    if srng.chance(settings.p_scene_crop) {
                        crop(&mut cells, scene_cfg.grid, &mut srng);
                    }
                    (cells, *clearance)
                }
                Some((_, _, clearance)) => (vec![0; n_vox], *clearance),
                None => (vec![0; n_vox], f64::INFINITY),
            };
            out.push(Sample {
                target: flat(&target),
                observation: obs.encoder_input(),
                grid,
                t_obs,
                strength: u as f32,
                noise: level as f32,
                clearance: clearance as f32,
                clip: ci,
                start: s,
                variant: v,
            });
        }
    }
    Ok(out)
}

/// Set a random box of the grid (25–60 % of each axis) to unknown.
fn crop(cells: &mut [i8], dims: [usize; 3], rng: &mut Rng) {
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    for a in 0..3 {
        let len = ((dims[a] as f64) * rng.range(0.25, 0.6)).round().max(1.0) as usize;
        lo[a] = rng.below(dims[a] - len.min(dims[a]) + 1);
        hi[a] = (lo[a] + len).min(dims[a]);
    }
    for i in lo[0]..hi[0] {
        for j in lo[1]..hi[1] {
            for k in lo[2]..hi[2] {
                cells[(i * dims[1] + j) * dims[2] + k] = 0;
            }
        }
    }
}

/// What [`write_dataset`] did.
#[derive(Debug, Clone, Default)]
pub struct DatasetSummary {
    /// Shard files written by this run.
    pub written: usize,
    /// Shard files already present (skipped).
    pub resumed: usize,
    /// Samples in the shards written by this run.
    pub samples: usize,
    /// Clips shorter than a window (listed by name).
    pub short: Vec<String>,
}

/// Write the samples of `clips` as shards of `clips_per_shard` clips into `out`
/// (`train-data-00000.safetensors`, …), skipping shards already written; `threads` workers;
/// `progress(done_clips)` after each shard. Each file's metadata records the settings, the
/// clip names and the mean pose.
#[allow(clippy::too_many_arguments)]
pub fn write_dataset(
    clips: &[SkeletalClip],
    settings: &TrainDataSettings,
    mean_pose: &Frame,
    scene_cfg: &SceneConfig,
    rooms: &[RoomScan],
    out: &std::path::Path,
    clips_per_shard: usize,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> crate::Result<DatasetSummary> {
    std::fs::create_dir_all(out).map_err(|source| crate::Error::Io {
        file: out.display().to_string(),
        source,
    })?;
    let groups: Vec<(usize, &[SkeletalClip])> =
        clips.chunks(clips_per_shard.max(1)).enumerate().collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let summary = std::sync::Mutex::new(DatasetSummary::default());
    let first_error = std::sync::Mutex::new(None::<crate::Error>);
    let meta_settings = format!("{settings:?}");
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| loop {
                let g = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(&(gi, group)) = groups.get(g) else {
                    break;
                };
                if first_error.lock().unwrap().is_some() {
                    break;
                }
                let file = out.join(format!("train-data-{gi:05}.safetensors"));
                let result = (|| -> crate::Result<()> {
                    if file.exists() {
                        summary.lock().unwrap().resumed += 1;
                        return Ok(());
                    }
                    let mut samples = Vec::new();
                    let base = gi * clips_per_shard.max(1);
                    for (k, clip) in group.iter().enumerate() {
                        if clip.frames() < WINDOW {
                            summary.lock().unwrap().short.push(clip.file.clone());
                            continue;
                        }
                        samples.extend(clip_samples(
                            clip,
                            base + k,
                            settings,
                            mean_pose,
                            scene_cfg,
                            rooms,
                        )?);
                    }
                    let names: Vec<&str> = group.iter().map(|c| c.file.as_str()).collect();
                    let meta = HashMap::from([
                        ("format".to_string(), "humanflow-train-data".to_string()),
                        ("settings".to_string(), meta_settings.clone()),
                        ("first_clip_index".to_string(), base.to_string()),
                        ("clips".to_string(), serde_json::to_string(&names).unwrap()),
                        (
                            "mean_pose".to_string(),
                            serde_json::to_string(&mean_pose.to_vec()).unwrap(),
                        ),
                        (
                            "engine_version".to_string(),
                            env!("CARGO_PKG_VERSION").to_string(),
                        ),
                    ]);
                    let n = samples.len();
                    shards::write_atomic(
                        &file,
                        &shards::sample_tensors(&samples, scene_cfg.grid),
                        meta,
                    )?;
                    let mut s = summary.lock().unwrap();
                    s.written += 1;
                    s.samples += n;
                    Ok(())
                })();
                if let Err(e) = result {
                    first_error.lock().unwrap().get_or_insert(e);
                    break;
                }
                let d =
                    done.fetch_add(group.len(), std::sync::atomic::Ordering::SeqCst) + group.len();
                progress(d);
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    Ok(summary.into_inner().unwrap())
}
