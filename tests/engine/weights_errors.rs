//! A malformed weights file yields one typed error that lists every problem, by tensor name,
//! shape and dtype, or by metadata key.

use std::collections::HashMap;

use humanflow::weights::Weights;
use humanflow::Error;
use safetensors::{Dtype, SafeTensors};

fn fixture() -> Vec<u8> {
    std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/small/model.safetensors"),
    )
    .unwrap()
}

struct Entry {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl safetensors::View for &Entry {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

fn parts(bytes: &[u8]) -> (Vec<(String, Entry)>, HashMap<String, String>) {
    let (_, meta) = SafeTensors::read_metadata(bytes).unwrap();
    let st = SafeTensors::deserialize(bytes).unwrap();
    let tensors = st
        .tensors()
        .into_iter()
        .map(|(n, v)| {
            (
                n,
                Entry {
                    dtype: v.dtype(),
                    shape: v.shape().to_vec(),
                    data: v.data().to_vec(),
                },
            )
        })
        .collect();
    (tensors, meta.metadata().clone().unwrap())
}

fn write(tensors: &[(String, Entry)], meta: HashMap<String, String>) -> Vec<u8> {
    let views: Vec<(&str, &Entry)> = tensors.iter().map(|(n, e)| (n.as_str(), e)).collect();
    safetensors::serialize(views, Some(meta)).unwrap()
}

fn problems(bytes: &[u8]) -> Vec<String> {
    match Weights::from_bytes("bad.safetensors", bytes) {
        Err(Error::Weights { file, problems }) => {
            assert_eq!(file, "bad.safetensors");
            problems
        }
        Err(e) => panic!("expected a weights error, got {e}"),
        Ok(_) => panic!("a malformed file loaded"),
    }
}

#[test]
fn the_fixture_itself_loads() {
    let w = Weights::from_bytes("small", &fixture()).unwrap();
    assert_eq!(w.len(), w.config().expected_tensors().len());
}

#[test]
fn every_tensor_problem_is_reported_at_once() {
    let (mut t, meta) = parts(&fixture());
    t.retain(|(n, _)| n != "denoiser.out.bias");
    for (n, e) in t.iter_mut() {
        match n.as_str() {
            "encoder.down.0.c1.weight" => e.shape = vec![e.shape.iter().product()],
            "decoder.proj.bias" => {
                e.dtype = Dtype::F64;
                e.data = e
                    .data
                    .chunks_exact(4)
                    .flat_map(|c| (f32::from_le_bytes(c.try_into().unwrap()) as f64).to_le_bytes())
                    .collect();
            }
            "policy.cm.0.bias" => e.data[4..8].copy_from_slice(&f32::NAN.to_le_bytes()),
            _ => {}
        }
    }
    t.push((
        "encoder.extra.weight".into(),
        Entry {
            dtype: Dtype::F32,
            shape: vec![2],
            data: vec![0; 8],
        },
    ));
    let p = problems(&write(&t, meta));
    let all = p.join("\n");
    assert_eq!(p.len(), 5, "{all}");
    assert!(
        all.contains("missing tensor denoiser.out.bias [64]"),
        "{all}"
    );
    assert!(
        all.contains(
            "shape mismatch for encoder.down.0.c1.weight: expected [64, 66, 3], got [12672]"
        ),
        "{all}"
    );
    assert!(
        all.contains("decoder.proj.bias has dtype F64, expected F32 (or F16 storage)"),
        "{all}"
    );
    assert!(
        all.contains("policy.cm.0.bias holds a non-finite value (NaN) at flat index 1"),
        "{all}"
    );
    assert!(
        all.contains("unexpected tensor encoder.extra.weight"),
        "{all}"
    );
    // The error's text lists them all too.
    let e = Weights::from_bytes("bad.safetensors", &write(&t, parts(&fixture()).1))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("bad.safetensors: 5 problem(s):"), "{e}");
}

#[test]
fn metadata_problems_are_named() {
    let (t, mut meta) = parts(&fixture());
    meta.remove("format");
    meta.insert("format_version".into(), "2".into());
    let p = problems(&write(&t, meta)).join("\n");
    assert!(p.contains("no `format` metadata"), "{p}");
    assert!(p.contains("format_version 2, this engine reads 1"), "{p}");

    let (t, mut meta) = parts(&fixture());
    meta.remove("config");
    let p = problems(&write(&t, meta)).join("\n");
    assert!(p.contains("no `config` metadata"), "{p}");
}

#[test]
fn a_changed_decision_in_the_config_fails_loudly() {
    let (t, mut meta) = parts(&fixture());
    let mut cfg: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    cfg["motion"]["diffusion"]["schedule_shift"] = serde_json::json!(1.0);
    meta.insert("config".into(), cfg.to_string());
    let p = problems(&write(&t, meta)).join("\n");
    assert!(p.contains("unknown field `schedule_shift`"), "{p}");

    let (t, mut meta) = parts(&fixture());
    let mut cfg: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    cfg["motion"]["denoiser"]["transformer"]["heads"] = serde_json::json!(7);
    cfg["motion"]["diffusion"]["prediction"] = serde_json::json!("epsilon");
    cfg["motion"]["diffusion"]["inference_timesteps"] = serde_json::json!([45, 45, 60]);
    meta.insert("config".into(), cfg.to_string());
    let p = problems(&write(&t, meta)).join("\n");
    assert!(
        p.contains("motion.denoiser.transformer: d_model 96 does not divide into 7 heads"),
        "{p}"
    );
    assert!(p.contains("prediction \"epsilon\""), "{p}");
    assert!(p.contains("are not decreasing"), "{p}");
    assert!(p.contains("holds 60 ≥ train_steps 50"), "{p}");
}

#[test]
fn not_a_safetensors_file() {
    let p = problems(b"definitely not safetensors");
    assert!(p[0].contains("not a safetensors file"), "{p:?}");
    let e = Weights::load("/nonexistent/model.safetensors").unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.to_string().contains("/nonexistent/model.safetensors"),
        "{e}"
    );
}

#[test]
fn f16_storage_loads_as_the_same_values_rounded() {
    let bytes = fixture();
    let reference = Weights::from_bytes("f32", &bytes).unwrap();
    let (mut tensors, meta) = parts(&bytes);
    let name = "decoder.proj.weight";
    let entry = &mut tensors.iter_mut().find(|(n, _)| n == name).unwrap().1;
    let values: Vec<f32> = entry
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    entry.dtype = Dtype::F16;
    entry.data = values
        .iter()
        .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
        .collect();
    let w = Weights::from_bytes("f16", &write(&tensors, meta)).unwrap();
    let got = w.get(name).unwrap();
    let want = reference.get(name).unwrap();
    assert_eq!(got.len(), want.len());
    for (g, r) in got.iter().zip(want) {
        assert_eq!(*g, half::f16::from_f32(*r).to_f32());
        assert!((g - r).abs() <= 1e-3 * r.abs().max(6e-5));
    }
    // The other tensors are untouched.
    assert_eq!(
        w.get("decoder.proj.bias").unwrap(),
        reference.get("decoder.proj.bias").unwrap()
    );
}
