//! Parity against a golden file (SPEC §8): inputs and the reference framework's outputs for
//! each group (`encoder`, `noisy_encoder`, `decoder`, `scene_encoder`, `denoiser`, `sample`,
//! `policy`); any group may be absent. `humanflow verify WEIGHTS GOLDEN` runs this.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::model::HumanFlow;

/// A golden tensor: f32 values, or int64 for timesteps.
#[derive(Debug, Clone)]
pub enum GoldenData {
    /// Float values.
    F32(Vec<f32>),
    /// Integer values (timesteps).
    I64(Vec<i64>),
}

/// A golden file in memory.
#[derive(Debug, Clone)]
pub struct Golden {
    file: String,
    tensors: BTreeMap<String, (Vec<usize>, GoldenData)>,
}

/// One output compared.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// The golden name of the output, e.g. `sample.motion`.
    pub output: String,
    /// max |engine − reference|.
    pub max_abs: f64,
    /// max |engine − reference| / max |reference|.
    pub relative: f64,
    /// Values compared.
    pub values: usize,
}

const GROUPS: &[(&str, &[&str], &[&str])] = &[
    ("encoder", &["encoder.input"], &["encoder.output"]),
    (
        "noisy_encoder",
        &["noisy_encoder.input"],
        &["noisy_encoder.output"],
    ),
    ("decoder", &["decoder.input"], &["decoder.output"]),
    (
        "scene_encoder",
        &["scene_encoder.input"],
        &["scene_encoder.output"],
    ),
    (
        "denoiser",
        &[
            "denoiser.x_t",
            "denoiser.z_noisy",
            "denoiser.t",
            "denoiser.z_scene",
        ],
        &["denoiser.output"],
    ),
    (
        "sample",
        &["sample.z_noisy", "sample.z_scene", "sample.noise"],
        &["sample.latent", "sample.motion"],
    ),
    (
        "policy",
        &[
            "policy.z_noisy",
            "policy.z_scene",
            "policy.goal",
            "policy.velocity",
            "policy.pitch",
            "policy.roll",
            "policy.y0",
        ],
        &["policy.output"],
    ),
];

/// Inputs a group has only for some configs: the vector to the human of a policy with
/// `human_position` (an extension of SPEC §4; [`crate::weights::PolicyConfig`]).
const OPTIONAL_INPUTS: &[&str] = &["policy.to_human"];

impl Golden {
    /// Read a golden file (plain or gzip-compressed, as weights files).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (file, bytes) = crate::weights::read_file(path.as_ref())?;
        Self::from_bytes(&file, &bytes)
    }

    /// Validate the bytes of a golden file; `file` names it in errors.
    pub fn from_bytes(file: &str, bytes: &[u8]) -> Result<Self> {
        let file = file.to_string();
        let fail = |p: Vec<String>| Error::Weights {
            file: file.clone(),
            problems: p,
        };
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| fail(vec![format!("not a safetensors file: {e}")]))?;
        let mut problems = Vec::new();
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let data = match view.dtype() {
                Dtype::F32 => GoldenData::F32(crate::weights::f32_values(view.data())),
                Dtype::I64 => GoldenData::I64(
                    view.data()
                        .chunks_exact(8)
                        .map(|c| {
                            i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])
                        })
                        .collect(),
                ),
                other => {
                    problems.push(format!(
                        "{name} has dtype {other:?}; golden tensors are F32 (timesteps I64)"
                    ));
                    continue;
                }
            };
            tensors.insert(name, (shape, data));
        }
        let known: Vec<&str> = GROUPS
            .iter()
            .flat_map(|(_, i, o)| i.iter().chain(o.iter()).copied())
            .chain(OPTIONAL_INPUTS.iter().copied())
            .collect();
        for name in tensors.keys() {
            if !known.contains(&name.as_str()) {
                problems.push(format!("unknown golden tensor {name}"));
            }
        }
        for (group, ins, outs) in GROUPS {
            let present: Vec<&&str> = ins
                .iter()
                .chain(outs.iter())
                .filter(|n| tensors.contains_key(**n))
                .collect();
            if !present.is_empty() && present.len() != ins.len() + outs.len() {
                let missing: Vec<&str> = ins
                    .iter()
                    .chain(outs.iter())
                    .filter(|n| !tensors.contains_key(**n))
                    .copied()
                    .collect();
                problems.push(format!(
                    "group {group} is incomplete: missing {}",
                    missing.join(", ")
                ));
            }
        }
        if !problems.is_empty() {
            return Err(fail(problems));
        }
        Ok(Golden { file, tensors })
    }

    /// Groups the file holds, in SPEC order.
    pub fn groups(&self) -> Vec<&'static str> {
        GROUPS
            .iter()
            .filter(|(_, ins, _)| self.tensors.contains_key(ins[0]))
            .map(|(g, _, _)| *g)
            .collect()
    }

    fn f32(&self, name: &str) -> Result<(&[usize], &[f32])> {
        match self.tensors.get(name) {
            Some((s, GoldenData::F32(v))) => Ok((s, v)),
            _ => Err(Error::Weights {
                file: self.file.clone(),
                problems: vec![format!("{name} must be an F32 tensor")],
            }),
        }
    }

    fn i64(&self, name: &str) -> Result<&[i64]> {
        match self.tensors.get(name) {
            Some((_, GoldenData::I64(v))) => Ok(v),
            _ => Err(Error::Weights {
                file: self.file.clone(),
                problems: vec![format!("{name} must be an I64 tensor")],
            }),
        }
    }
}

fn compare(output: &str, got: &[f32], want: &[f32]) -> Result<Comparison> {
    if got.len() != want.len() {
        return Err(Error::Input {
            call: "verify".into(),
            problem: format!(
                "{output}: engine gave {} values, golden has {}",
                got.len(),
                want.len()
            ),
        });
    }
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
    let max_abs = got.iter().zip(want).fold(0.0f64, |m, (g, w)| {
        let e = (*g as f64 - *w as f64).abs();
        if e.is_nan() {
            f64::INFINITY
        } else {
            m.max(e)
        }
    });
    Ok(Comparison {
        output: output.into(),
        max_abs,
        relative: if scale > 0.0 {
            max_abs / scale
        } else {
            max_abs
        },
        values: want.len(),
    })
}

/// Run every group of `golden` on `model` and compare each output.
/// A golden file with no complete group compares nothing: that is an error, not a pass.
pub fn verify(gpu: &Gpu, model: &HumanFlow, golden: &Golden) -> Result<Vec<Comparison>> {
    let mut out = Vec::new();
    if golden.groups().is_empty() {
        return Err(Error::Weights {
            file: golden.file.clone(),
            problems: vec![format!(
                "the golden file holds no group to compare (expected one of {})",
                GROUPS.iter().map(|g| g.0).collect::<Vec<_>>().join(", ")
            )],
        });
    }
    for group in golden.groups() {
        match group {
            "encoder" | "noisy_encoder" | "decoder" | "scene_encoder" => {
                let (_, x) = golden.f32(&format!("{group}.input"))?;
                let got = match group {
                    "encoder" => model.encode(gpu, x)?,
                    "noisy_encoder" => model.encode_noisy(gpu, x)?,
                    "decoder" => model.decode(gpu, x)?,
                    _ => model.encode_scene(gpu, x)?,
                };
                out.push(compare(
                    &format!("{group}.output"),
                    &got,
                    golden.f32(&format!("{group}.output"))?.1,
                )?);
            }
            "denoiser" => {
                let t: Vec<u32> = golden
                    .i64("denoiser.t")?
                    .iter()
                    .map(|&v| {
                        u32::try_from(v).map_err(|_| Error::Input {
                            call: "verify".into(),
                            problem: format!("denoiser.t holds {v}"),
                        })
                    })
                    .collect::<Result<_>>()?;
                let got = model.denoise_step(
                    gpu,
                    golden.f32("denoiser.x_t")?.1,
                    golden.f32("denoiser.z_noisy")?.1,
                    &t,
                    golden.f32("denoiser.z_scene")?.1,
                )?;
                out.push(compare(
                    "denoiser.output",
                    &got,
                    golden.f32("denoiser.output")?.1,
                )?);
            }
            "sample" => {
                let (latent, motion) = model.sample(
                    gpu,
                    golden.f32("sample.z_noisy")?.1,
                    golden.f32("sample.z_scene")?.1,
                    Some(golden.f32("sample.noise")?.1),
                    0,
                )?;
                out.push(compare(
                    "sample.latent",
                    &latent,
                    golden.f32("sample.latent")?.1,
                )?);
                out.push(compare(
                    "sample.motion",
                    &motion,
                    golden.f32("sample.motion")?.1,
                )?);
            }
            "policy" => {
                let (gs, goal) = golden.f32("policy.goal")?;
                let b = gs.first().copied().unwrap_or(0);
                let vel = golden.f32("policy.velocity")?.1;
                let pitch = golden.f32("policy.pitch")?.1;
                let roll = golden.f32("policy.roll")?.1;
                // The vector to the human, for a policy with `human_position` (SPEC §4's state
                // has the 8 values above only).
                let per_human = model.policy()?.config().state_features() - 8;
                let to_human: &[f32] = if per_human > 0 {
                    golden.f32("policy.to_human")?.1
                } else {
                    &[]
                };
                for (name, len, per) in [
                    ("policy.goal", goal.len(), 3),
                    ("policy.velocity", vel.len(), 3),
                    ("policy.pitch", pitch.len(), 1),
                    ("policy.roll", roll.len(), 1),
                    ("policy.to_human", to_human.len(), per_human),
                ] {
                    if b == 0 || len != b * per {
                        return Err(Error::Weights {
                            file: golden.file.clone(),
                            problems: vec![format!(
                                "{name} holds {len} values; a batch of {b} (policy.goal's first dimension, ≥ 1) needs {}",
                                b * per
                            )],
                        });
                    }
                }
                let mut state = Vec::with_capacity((8 + per_human) * b);
                for i in 0..b {
                    state.extend_from_slice(&goal[3 * i..3 * i + 3]);
                    state.extend_from_slice(&vel[3 * i..3 * i + 3]);
                    state.push(pitch[i]);
                    state.push(roll[i]);
                    state.extend_from_slice(&to_human[per_human * i..per_human * (i + 1)]);
                }
                let got = model.act(
                    gpu,
                    golden.f32("policy.z_noisy")?.1,
                    golden.f32("policy.z_scene")?.1,
                    &state,
                    Some(golden.f32("policy.y0")?.1),
                    0,
                )?;
                out.push(compare(
                    "policy.output",
                    &got,
                    golden.f32("policy.output")?.1,
                )?);
            }
            _ => unreachable!("groups() only returns known groups"),
        }
    }
    Ok(out)
}
