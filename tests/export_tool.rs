//! The export tool for real: `tools/test_export.py` runs `tools/export.py` on the committed
//! checkpoints (plain and Lightning layouts, a malformed one, the paper-size one regenerated from
//! its seed) and writes a fresh golden file with the installed PyTorch, which the engine must
//! then match. Needs python3 with torch and safetensors (`pip install -r tools/requirements.txt`;
//! `.ci/run` installs them); without them this test fails, it does not skip.

mod common;

use humanflow::models::humanflow::HumanFlow;
use humanflow::verify::{verify, Golden};
use humanflow::weights::Weights;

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

/// The exporter's config checks (tools/humanflow_ref/validate.py) and the engine's
/// (`Config::problems`) give the same messages on the same hostile configs, so the exporter
/// never writes a file the engine refuses.
#[test]
fn exporter_and_engine_refuse_the_same_configs_with_the_same_words() {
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
        |c| c["motion"]["diffusion"]["start"] = "zeros".into(),
        |c| c["motion"]["diffusion"]["inference_timesteps"] = serde_json::json!([90, 90, 1000]),
        |c| c["motion"]["diffusion"]["beta_end"] = 1.5.into(),
        |c| c["motion"]["window"] = 50.into(),
        |c| c["joint_order"] = serde_json::json!(["pelvis"]),
        |c| c["policy"]["latent_dim"] = 32.into(),
        |c| c["policy"]["hidden"] = serde_json::json!([]),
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
            serde_json::from_value::<humanflow::weights::config::Config>(c.clone())
                .unwrap()
                .problems()
        })
        .collect();
    let file = std::env::temp_dir().join(format!("humanflow-configs-{}.json", std::process::id()));
    std::fs::write(&file, serde_json::to_string(&configs).unwrap()).unwrap();
    let out = common::run_python("tools/humanflow_ref/validate.py", &[file.as_os_str()]);
    std::fs::remove_file(&file).ok();
    let python: Vec<Vec<String>> = serde_json::from_str(out.trim()).unwrap();
    assert!(
        engine[0].is_empty(),
        "the fixture's config: {:?}",
        engine[0]
    );
    for (i, (e, p)) in engine.iter().zip(&python).enumerate() {
        assert_eq!(e, p, "config {i}: engine vs exporter");
        if i > 0 {
            assert!(!e.is_empty(), "config {i} was accepted");
        }
    }
}
