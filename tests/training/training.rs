//! The training code on a tiny config for a few steps: `tools/train/test_train.py` writes
//! training material with this crate's `make-train-data`, trains both stages, resumes, exports
//! and verifies. Needs python3 with torch (`.ci/run` installs it) and the mocap of
//! `../shared/data` (or `HUMANFLOW_DATA`); without them it fails, it does not skip.

use crate::common;

#[test]
fn tiny_training_run_trains_resumes_exports_and_verifies() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = std::env::var("HUMANFLOW_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| root.join("../shared/data"));
    assert!(
        data.is_dir(),
        "{}: mocap data missing (set HUMANFLOW_DATA)",
        data.display()
    );
    let out = std::env::temp_dir().join(format!("humanflow-train-{}", std::process::id()));
    let stdout = common::run_python(
        "tools/train/test_train.py",
        &[
            std::ffi::OsStr::new(env!("CARGO_BIN_EXE_humanflow")),
            data.as_os_str(),
            out.as_os_str(),
        ],
    );
    assert!(stdout.contains(" 0 failed"), "{stdout}");
    let _ = std::fs::remove_dir_all(&out);
}
