//! The export tool for real: `tools/test_export.py` runs `tools/export.py` on the committed
//! checkpoints (plain and Lightning layouts, a malformed one, the paper-size one regenerated from
//! its seed) and writes a fresh golden file with the installed PyTorch, which the engine must
//! then match. Needs python3 with torch and safetensors (`pip install -r tools/requirements.txt`;
//! `.ci/run` installs them); without them this test fails, it does not skip.

use crate::common;

use humanflow::verify::{verify, Golden};
use humanflow::weights::Weights;
use humanflow::HumanFlow;

#[test]
fn export_tool_round_trips_the_fixtures_and_parity_holds_on_a_fresh_golden() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("humanflow-export-{}", std::process::id()));
    let stdout = common::run_python("tools/test_export.py", &[out.as_os_str()]);
    assert!(stdout.contains("0 failed"), "{stdout}");

    let w = Weights::load(root.join("tests/fixtures/small/model.safetensors")).unwrap();
    let g = Golden::load(out.join("small_golden.safetensors")).unwrap();
    let model = HumanFlow::load(common::gpu(), &w).unwrap();
    for r in verify(common::gpu(), &model, &g).unwrap() {
        assert!(
            r.relative <= 1e-4,
            "{}: relative error {:.3e} against the installed PyTorch",
            r.output,
            r.relative
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The exporter refuses the configs the engine refuses, with the engine's words: it asks the
/// engine (`Config::from_json_checked`, through the Python package) and keeps no checks of its
/// own, so it never writes a file the engine refuses. Each hostile config is saved with the
/// small fixture's tensors as a checkpoint and read by tools/export.py.
#[test]
fn the_exporter_refuses_what_the_engine_refuses_in_its_words() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let w = Weights::load(root.join("tests/fixtures/small/model.safetensors")).unwrap();
    let base: serde_json::Value = serde_json::from_str(w.metadata("config").unwrap()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let edits: Vec<Edit> = vec![
        |_| {},
        |c| c["motion"]["encoder"]["transformer"]["layers"] = 1_000_000_000.into(),
        |c| c["motion"]["decoder"]["transformer"]["layer_norm_eps"] = 0.0.into(),
        |c| c["motion"]["decoder"]["transformer"]["layer_norm_eps"] = (-2.5e-7).into(),
        |c| c["motion"]["scene_encoder"]["voxel_size"] = (-0.1).into(),
        |c| c["motion"]["denoiser"]["transformer"]["heads"] = 7.into(),
        |c| c["motion"]["denoiser"]["transformer"]["activation"] = "swish".into(),
        |c| c["motion"]["scene_encoder"]["grid"] = serde_json::json!([4096, 4096, 4096]),
        |c| c["motion"]["encoder"]["down_blocks"] = 5.into(),
        |c| c["motion"]["diffusion"]["prediction"] = "eps".into(),
        |c| c["motion"]["diffusion"]["beta_schedule"] = "cosine".into(),
        |c| c["motion"]["diffusion"]["start"] = "zeros".into(),
        |c| c["motion"]["diffusion"]["inference_timesteps"] = serde_json::json!([90, 90, 1000]),
        |c| c["motion"]["diffusion"]["beta_end"] = 1.5.into(),
        |c| c["motion"]["window"] = 50.into(),
        |c| c["joint_order"] = serde_json::json!(["pelvis"]),
        |c| c["policy"]["latent_dim"] = 32.into(),
        |c| c["policy"]["hidden"] = serde_json::json!([]),
        |c| c["policy"]["conditioning"] = "past_joints".into(),
        // The policy against its motion model: z_noisy's tokens, z_S's width, and a past-joints
        // policy (its tokens are joints, so only z_S is compared).
        |c| c["policy"]["latent_tokens"] = 5.into(),
        |c| c["motion"]["scene_encoder"]["out_features"] = 48.into(),
        |c| {
            c["policy"]["conditioning"] = "past_joints".into();
            c["policy"]["latent_dim"] = 96.into();
            c["policy"]["latent_tokens"] = 5.into();
        },
        |c| {
            c["policy"]["conditioning"] = "past_joints".into();
            c["policy"]["human_position"] = true.into();
        },
        // The trajectory path: a width that leaves the pose none, one the transformers'
        // d_model does not match, one out of bounds.
        |c| c["motion"]["path"] = serde_json::json!({"latent_dim": 64}),
        |c| {
            c["motion"]["path"] = serde_json::json!({"latent_dim": 24});
            c["motion"]["latent_dim"] = 80.into();
        },
        |c| c["motion"]["path"] = serde_json::json!({"latent_dim": 1_000_000}),
        // The model's own following: a prior beyond a metre, a negative or too-wide smoothing.
        |c| c["motion"]["follow"] = serde_json::json!({"prior": 2.0, "sigma": 1.5}),
        |c| c["motion"]["follow"] = serde_json::json!({"prior": 0.04, "sigma": -1.0}),
        |c| c["motion"]["follow"] = serde_json::json!({"prior": 0.04, "sigma": 100.0}),
        // Keys the engine does not read, and a value of the wrong type: refused by its parser,
        // the key named by its path.
        |c| c["motion"]["decoder"]["shiny"] = true.into(),
        |c| c["motion"]["window"] = "long".into(),
    ];
    let configs: Vec<serde_json::Value> = edits
        .iter()
        .map(|e| {
            let mut c = base.clone();
            e(&mut c);
            c
        })
        .collect();
    let engine: Vec<Vec<String>> = configs
        .iter()
        .map(|c| {
            humanflow::weights::Config::from_json_checked(&c.to_string())
                .err()
                .unwrap_or_default()
        })
        .collect();
    let file = std::env::temp_dir().join(format!("humanflow-configs-{}.json", std::process::id()));
    std::fs::write(&file, serde_json::to_string(&configs).unwrap()).unwrap();
    let fixture = root.join("tests/fixtures/small/model.safetensors");
    let out = common::run_python(
        "tests/cli/exporter_checks.py",
        &["problems".as_ref(), fixture.as_os_str(), file.as_os_str()],
    );
    std::fs::remove_file(&file).ok();
    let python: Vec<Vec<String>> = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(python.len(), configs.len());
    assert!(
        engine[0].is_empty() && python[0].is_empty(),
        "the fixture's config: {:?} / {:?}",
        engine[0],
        python[0]
    );
    for (i, (e, p)) in engine.iter().zip(&python).enumerate() {
        assert_eq!(e, p, "config {i}: engine vs exporter");
        if i > 0 {
            assert!(!e.is_empty(), "config {i} was accepted");
        }
    }
    let shiny = &engine[engine.len() - 2];
    assert!(
        shiny.len() == 1
            && shiny[0].starts_with("config key 'motion.decoder.shiny': unknown field"),
        "{shiny:?}"
    );
}

/// Key paths of a config (objects walked, arrays and scalars are leaves).
fn key_paths(v: &serde_json::Value, at: &str, out: &mut Vec<String>) {
    if let Some(o) = v.as_object() {
        for (k, x) in o {
            let p = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            out.push(p.clone());
            key_paths(x, &p, out);
        }
    }
}

/// Key paths of a JSON Schema's `properties`, with every object's path.
fn schema_paths(s: &serde_json::Value, at: &str, out: &mut Vec<String>, objects: &mut Vec<String>) {
    if let Some(props) = s.get("properties").and_then(|p| p.as_object()) {
        objects.push(at.to_string());
        assert_eq!(
            s.get("additionalProperties"),
            Some(&serde_json::Value::Bool(false)),
            "schema object {at:?} must refuse other keys, as the engine does"
        );
        for (k, x) in props {
            let p = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            // The optional keys (this project's extensions) are absent from SPEC configs.
            if ![
                "policy.human_position",
                "policy.conditioning",
                "motion.path",
                "motion.follow",
            ]
            .iter()
            .any(|o| p == *o || p.starts_with(&format!("{o}.")))
            {
                out.push(p.clone());
            }
            schema_paths(x, &p, out, objects);
        }
    }
}

fn pointer_mut<'a>(v: &'a mut serde_json::Value, path: &str) -> &'a mut serde_json::Value {
    if path.is_empty() {
        return v;
    }
    path.split('.').fold(v, |v, k| &mut v[k])
}

/// weights/config.schema.json documents exactly the keys the engine (Rust) and the exporter
/// (Python reference) read: the same key paths; an unknown key at any level is refused by both;
/// every enumerated value is accepted and an unlisted one refused; every maximum + 1 refused.
#[test]
fn the_published_config_schema_matches_the_engine_and_the_exporter() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("weights/config.schema.json")).unwrap(),
    )
    .unwrap();
    let (mut paths, mut objects) = (Vec::new(), Vec::new());
    schema_paths(&schema, "", &mut paths, &mut objects);
    paths.sort();
    let w = Weights::load(root.join("tests/fixtures/small/model.safetensors")).unwrap();
    let rust_cfg: serde_json::Value = serde_json::from_str(w.metadata("config").unwrap()).unwrap();
    let py_cfg: serde_json::Value = serde_json::from_str(
        common::run_python("tests/cli/exporter_checks.py", &["default".as_ref()]).trim(),
    )
    .unwrap();
    for (side, cfg) in [("engine fixture", &rust_cfg), ("Python reference", &py_cfg)] {
        let mut p = Vec::new();
        key_paths(cfg, "", &mut p);
        p.sort();
        assert_eq!(p, paths, "{side}'s config keys vs the schema's");
    }
    let parse = |v: &serde_json::Value| {
        serde_json::from_value::<humanflow::weights::config::Config>(v.clone())
    };
    // The optional policy key parses where the schema has it.
    let mut c = rust_cfg.clone();
    c["policy"]["human_position"] = true.into();
    assert!(parse(&c).unwrap().policy.unwrap().human_position);
    let mut c = rust_cfg.clone();
    c["motion"]["path"] = serde_json::json!({"latent_dim": 8});
    assert_eq!(parse(&c).unwrap().motion.unwrap().path_dim(), 8);
    let mut c = rust_cfg.clone();
    assert_eq!(
        parse(&c).unwrap().motion.unwrap().follow_default(),
        humanflow::motion::follow::Follow::default()
    );
    c["motion"]["follow"] = serde_json::json!({"prior": 0.04, "sigma": 1.5});
    let m = parse(&c).unwrap().motion.unwrap();
    assert_eq!(
        (m.follow_default().prior, m.follow_default().sigma),
        (0.04, 1.5)
    );
    c["motion"]["follow"] = serde_json::json!({"prior": 0.04});
    let e = parse(&c).unwrap_err().to_string();
    assert!(e.contains("missing field `sigma`"), "{e}");
    let mut c = rust_cfg.clone();
    c["motion"]["path"] = serde_json::json!({"latent_dim": 8, "width": 8});
    let e = parse(&c).unwrap_err().to_string();
    assert!(e.contains("unknown field `width`"), "{e}");
    let mut c = rust_cfg.clone();
    c["policy"]["conditioning"] = "past_joints".into();
    assert_eq!(
        parse(&c).unwrap().policy.unwrap().conditioning,
        humanflow::weights::config::PolicyConditioning::PastJoints
    );
    for obj in &objects {
        let mut c = rust_cfg.clone();
        pointer_mut(&mut c, obj)["not_a_key"] = 1.into();
        let e = parse(&c).unwrap_err().to_string();
        assert!(e.contains("unknown field `not_a_key`"), "{obj}: {e}");
    }
    // Enumerations and maxima, wherever the schema has them.
    for path in &paths {
        let node = path.split('.').fold(&schema, |s, k| &s["properties"][k]);
        if let Some(values) = node.get("enum").and_then(|e| e.as_array()) {
            for v in values {
                let mut c = rust_cfg.clone();
                *pointer_mut(&mut c, path) = v.clone();
                // Accepted as a value; a value may still ask more of other keys (past_joints
                // of a policy.latent_dim ≥ 88, which this fixture's 64 is not).
                let p = parse(&c).unwrap().problems();
                assert!(
                    p.iter().all(|m| !m.starts_with(path.as_str())),
                    "{path} = {v}: refused: {p:?}"
                );
            }
            let mut c = rust_cfg.clone();
            *pointer_mut(&mut c, path) = "not_listed".into();
            // Refused: by the parser (an enumeration of the engine's) or by the checks.
            assert!(
                parse(&c).map_or(true, |c| !c.problems().is_empty()),
                "{path} = not_listed: accepted"
            );
        }
        if let Some(max) = node.get("maximum").and_then(|m| m.as_u64()) {
            let mut c = rust_cfg.clone();
            *pointer_mut(&mut c, path) = (max + 1).into();
            let p = parse(&c).unwrap().problems();
            assert!(
                p.iter()
                    .any(|m| m.contains(&format!("{path} = {}", max + 1))),
                "{path} = {}: {p:?}",
                max + 1
            );
        }
    }
}

/// One tensor list, and the Python side reads it: the engine's manifest (`Config::manifest`,
/// what validation and the loaders use), as the exporter reads it through the Python package,
/// equals the engine's own, and the Python reference's modules hold exactly those tensors
/// (their state dict), for the paper, small and shipped configs and the policy's extensions.
#[test]
fn the_reference_modules_hold_the_manifest_the_exporter_reads() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut configs: Vec<serde_json::Value> = Vec::new();
    for f in crate::common::ENGINE_FILES {
        let w = Weights::load(root.join(f)).unwrap();
        configs.push(serde_json::from_str(w.metadata("config").unwrap()).unwrap());
    }
    // The shipped policy's config with this project's extensions: told where the human is, and
    // reading past joints instead of latents; and the small fixture with FiLM switched.
    for (key, value) in [
        ("human_position", serde_json::json!(true)),
        ("conditioning", serde_json::json!("past_joints")),
    ] {
        let mut c = configs[4].clone();
        c["policy"][key] = value;
        if key == "conditioning" {
            c["policy"]["latent_dim"] = 96.into();
        }
        configs.push(c);
    }
    let mut c = configs[0].clone();
    let film = c["motion"]["denoiser"]["film"].as_bool().unwrap();
    c["motion"]["denoiser"]["film"] = (!film).into();
    configs.push(c);
    let file = std::env::temp_dir().join(format!("humanflow-tensors-{}.json", std::process::id()));
    std::fs::write(&file, serde_json::to_string(&configs).unwrap()).unwrap();
    let out = common::run_python(
        "tests/cli/exporter_checks.py",
        &["tensors".as_ref(), file.as_os_str()],
    );
    std::fs::remove_file(&file).ok();
    type Lists = std::collections::BTreeMap<String, std::collections::BTreeMap<String, Vec<usize>>>;
    let python: Vec<Lists> = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(python.len(), configs.len());
    for (c, py) in configs.iter().zip(&python) {
        let cfg: humanflow::weights::config::Config = serde_json::from_value(c.clone()).unwrap();
        let rust: std::collections::BTreeMap<String, Vec<usize>> =
            cfg.expected_tensors().into_iter().collect();
        assert!(rust.len() > 20, "{} tensors", rust.len());
        assert_eq!(
            &rust, &py["manifest"],
            "the engine's manifest vs what the exporter reads"
        );
        assert_eq!(
            &rust, &py["reference"],
            "the manifest vs the reference's modules"
        );
    }
}
