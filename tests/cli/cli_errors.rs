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
        (
            vec![
                "make-train-data",
                "--data",
                "examples/data",
                "--p-body",
                "2",
            ],
            "--p-body 2: must be within 0–1",
        ),
        (
            vec![
                "make-train-data",
                "--data",
                "examples/data",
                "--augment",
                "--speed-range",
                "1.4:0.7",
            ],
            "--speed-range \"1.4:0.7\": speed range [1.4, 0.7]: needs finite 0 < low ≤ high",
        ),
        (
            vec![
                "make-train-data",
                "--data",
                "examples/data",
                "--speed-range",
                "fast",
            ],
            "--speed-range \"fast\": expected LOW:HIGH",
        ),
        (
            vec![
                "eval",
                "--data",
                "examples/data/dataset-2_walk-turn-left_normal_022.npz",
                "--bodies",
                "1",
                "--noise",
                "0",
            ],
            "is a joint array; other bodies are made through forward kinematics",
        ),
        (
            vec![
                "track",
                "examples/data/dataset-2_walk-turn-left_normal_022.npz",
                "--follow-prior=-1",
            ],
            "follow prior -1: must be finite and ≥ 0",
        ),
        (
            vec![
                "split",
                "--data",
                "examples/data",
                "--hold-out-style",
                "nosuch",
                "-o",
                out,
            ],
            "--hold-out-style nosuch: no clip under examples/data has that style",
        ),
        (vec!["fly", "--episodes", "0"], "--episodes 0"),
        // No default points outside the repository: the training material's clips are named.
        (vec!["make-train-data", "-o", out], "--data <DATA>"),
        (vec!["make-policy-data", "-o", out], "--data <DATA>"),
        (
            vec!["fly", "--data", "tests/fixtures"],
            "--data tests/fixtures: no BVH clip (.bvh, .bvh.gz) found",
        ),
        (
            vec!["fly", "--draw", "first,x"],
            "--draw \"first,x\": \"x\" is not an episode index, first, failed, all or none",
        ),
        (
            vec!["fly", "--policy-samples", "1,0"],
            "--policy-samples 0: a count in 1..=256",
        ),
        (
            vec!["fly", "--policy-samples", "16,16"],
            "--policy-samples: 16 is given twice (each once)",
        ),
        (
            vec!["fly", "--policy-samples", "1", "--policy-fallback", "escape"],
            "--policy-fallback \"escape\": only the best-of-K rows have fallbacks",
        ),
        (
            vec!["fly", "--policy-samples", "1", "--policy-check", "cv"],
            "--policy-check \"cv\": only the best-of-K rows check candidates",
        ),
        (
            vec!["fly", "--policy-check", "reachable,sometimes"],
            "invalid value 'sometimes' for '--policy-check <POLICY_CHECK>'",
        ),
        (
            vec!["fly", "--policy-fallback", "mpc,mpc"],
            "--policy-fallback: mpc is given twice (each once)",
        ),
        (
            vec!["fly", "--planner", "dc-static,bogus"],
            "invalid value 'bogus' for '--planner <PLANNER>'",
        ),
        (
            vec!["fly", "--human-speed", "0"],
            "--human-speed 0: m/s > 0",
        ),
        (
            vec!["fly", "--verify-horizon", "0.05"],
            "--verify-horizon 0.05: seconds, a multiple of the 0.1 s step from 0.1 to the 2 s horizon",
        ),
        (
            vec!["fly", "--verify-horizon", "2.5"],
            "--verify-horizon 2.5: seconds, a multiple of the 0.1 s step from 0.1 to the 2 s horizon",
        ),
        (
            vec![
                "fly",
                "--policy-samples",
                "16",
                "--policy-fallback",
                "escape,brake",
            ],
            "invalid value 'brake' for '--policy-fallback <POLICY_FALLBACK>'",
        ),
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

/// Every file of the malformed corpus through the CLI (as motion input, or as the scene of the
/// bundled clip), under a 4 GiB address-space cap: a non-zero exit with an error naming the
/// file — never a panic, an abort, a signal or a hang.
#[test]
fn the_malformed_corpus_through_the_cli_under_a_memory_cap() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = env!("CARGO_BIN_EXE_humanflow");
    let clip = "examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz";
    let mut files: Vec<_> = std::fs::read_dir(root.join("tests/corpus"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| !n.ends_with(".py"))
        .collect();
    files.sort();
    assert!(files.len() >= 25, "corpus has {} files", files.len());
    let out = std::env::temp_dir().join(format!("humanflow-corpus-{}", std::process::id()));
    let mut tried = 0;
    for f in &files {
        let path = format!("tests/corpus/{f}");
        let motion = [".bvh", ".bvh.gz", ".npy", ".npz"]
            .iter()
            .any(|e| f.ends_with(e));
        if f == "pcd_nan_points.pcd" {
            continue; // a valid scan with NaN points left out: tests/engine/corpus.rs
        }
        let cmd = if motion {
            format!("{bin} --max-input-mb 64 track {path} -o {}", out.display())
        } else {
            format!(
                "{bin} --max-input-mb 64 track {clip} --scene {path} -o {}",
                out.display()
            )
        };
        let o = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("ulimit -v 4194304; exec {cmd}"))
            .current_dir(root)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{f}: {:?}: {err}", o.status);
        assert!(
            err.contains(&path),
            "{f}: the error does not name the file: {err}"
        );
        assert!(!err.contains("panicked"), "{f}: {err}");
        tried += 1;
    }
    assert!(tried >= 25);
    std::fs::remove_dir_all(&out).ok();
}

/// A split whose training clips (every fifth, as `eval` tunes on) are all shorter than a
/// window leaves nothing to choose the smoothing width on: an error saying so and naming the
/// flag that gives the width, not a width chosen on no data.
#[test]
fn a_smoothing_width_chosen_on_no_window_is_refused() {
    let Some(data) = crate::common::data_dir() else {
        return;
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("weights/splits/bandai.json")).unwrap(),
    )
    .unwrap();
    let (train, val) = (
        shipped["train"].as_array().unwrap(),
        shipped["val"].as_array().unwrap(),
    );
    // The training clips eval tunes on are every fifth: keep only short ones there.
    let short: Vec<serde_json::Value> = train
        .iter()
        .filter(|n| {
            let clip = humanflow::motion::clip::SkeletalClip::load(
                data.join(n.as_str().unwrap()),
                &humanflow::motion::skeleton::JointMap::bandai(),
            );
            clip.is_ok_and(|c| c.frames() < humanflow::motion::window::WINDOW)
        })
        .take(2)
        .cloned()
        .collect();
    assert_eq!(
        short.len(),
        2,
        "the shipped split has no two short training clips"
    );
    let dir = std::env::temp_dir().join(format!("humanflow-short-split-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let split = dir.join("split.json");
    let mut s = shipped.clone();
    s["train"] = serde_json::json!(short);
    s["val"] = serde_json::json!(val[..1]);
    std::fs::write(&split, s.to_string()).unwrap();
    let (ok, err) = run(&[
        "eval",
        "--data",
        data.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!ok, "eval chose a smoothing width on no window");
    assert!(
        err.contains("to choose the smoothing width on") && err.contains("--smooth-sigma"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
