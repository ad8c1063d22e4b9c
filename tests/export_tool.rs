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
