//! Bad arguments and hostile files through the CLI: each is a non-zero exit with an error that
//! names the flag (and its range) or the file, and nothing is written over an existing result.

use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_humanflow"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run humanflow");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_are_named_errors() {
    let tmp = std::env::temp_dir().join(format!("humanflow-cli-errors-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let out = tmp.join("split.json");
    let out = out.to_str().unwrap();
    for (args, wanted) in [
        (vec!["fly", "--episodes", "0"], "--episodes 0"),
        (
            vec![
                "split",
                "--data",
                "tests/corpus",
                "--val-percent",
                "150",
                "-o",
                out,
            ],
            "--val-percent 150: must be in 1..=99",
        ),
        (
            vec![
                "eval",
                "--data",
                "tests/corpus",
                "--protocol",
                "forecast",
                "--observed",
                "60",
            ],
            "--observed 60: the forecast protocol observes 1..=47",
        ),
        (
            vec!["eval", "--data", "tests/corpus", "--noise=-3"],
            "--noise -3",
        ),
        (
            vec!["track", "tests/corpus/pcd_nan_points.pcd"],
            "not a motion file",
        ),
        (
            vec!["track", "tests/corpus/bvh_frames_zero.bvh"],
            "declares 0 frames",
        ),
        (
            vec![
                "--max-input-mb",
                "1",
                "track",
                "tests/corpus/bvh_bomb.bvh.gz",
            ],
            "input limit of 1.0 MiB",
        ),
        (
            vec![
                "verify",
                "tests/corpus/ply_no_z.ply",
                "tests/fixtures/small/golden.safetensors",
            ],
            "tests/corpus/ply_no_z.ply",
        ),
    ] {
        let (ok, err) = run(&args);
        assert!(!ok, "{args:?} exited 0");
        assert!(err.contains(wanted), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(
        !std::path::Path::new(out).exists(),
        "a refused split wrote {out}"
    );
    std::fs::remove_dir_all(&tmp).ok();
}
