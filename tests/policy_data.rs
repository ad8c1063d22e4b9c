//! `humanflow make-policy-data` end to end on the small fixture model: chunked safetensors with
//! the documented tensors, and a second run resumes instead of redoing the work.
#![cfg(feature = "cli")] // runs the binary

mod common;

use std::process::Command;

#[test]
fn policy_data_is_written_in_chunks_and_resumes() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("humanflow-policy-data-{}", std::process::id()));
    let run = |seed: &str| {
        Command::new(env!("CARGO_BIN_EXE_humanflow"))
            .current_dir(root)
            .args(["make-policy-data", "--data"])
            .arg(&data)
            .args([
                "--weights",
                "tests/fixtures/small/model.safetensors",
                "--items",
                "6",
                "--states",
                "2",
                "--samples",
                "2",
                "--chunk",
                "2",
                "--seed",
                seed,
                "--room",
                "examples/data/room_scan1.pcd",
                "-o",
            ])
            .arg(&out)
            .output()
            .unwrap()
    };
    let first = run("0");
    let text = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let files: Vec<_> = (0..2)
        .map(|c| out.join(format!("policy-data-0of1-{c:05}.safetensors")))
        .collect();
    let mut items = 0;
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let n = st.tensor("item").unwrap().shape()[0];
        items += n;
        assert_eq!(st.tensor("z_noisy").unwrap().shape(), [n, 12, 64]);
        assert_eq!(st.tensor("z_scene").unwrap().shape(), [n, 64]);
        assert_eq!(st.tensor("state").unwrap().shape(), [n, 8]);
        assert_eq!(st.tensor("controls").unwrap().shape(), [n, 2, 20, 3]);
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap();
        assert_eq!(meta.get("states").map(String::as_str), Some("2"));
        assert_eq!(meta.get("samples").map(String::as_str), Some("2"));
        // Written items and listed failures together account for every state of the file's
        // windows (2 + 1).
        let failures: Vec<serde_json::Value> =
            serde_json::from_str(meta.get("failures").unwrap()).unwrap();
        assert_eq!(n + failures.len(), if f == &files[0] { 4 } else { 2 });
    }
    assert!(text.contains(&format!("{items} items written")), "{text}");
    let again = run("0");
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(
        text.contains("0 items written") && text.contains("windows already done: 3"),
        "{text}"
    );
    // Another run's parameters into the same folder are refused, not mixed in.
    let other = run("9");
    assert!(!other.status.success());
    assert!(
        String::from_utf8_lossy(&other.stderr).contains("other parameters"),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    let _ = std::fs::remove_dir_all(&out);
}
