//! Every `humanflow …` and `cargo run --release -- …` line of README.md and the guides runs, on
//! a budget: from a work folder whose `examples`, `weights`, `tests` and `tools` are the
//! repository's and whose `../shared` is the data's, in the order the guides give them (a line
//! may read what an earlier one wrote).
//!
//! The budget replaces values that set how much work a line does, never what it does:
//! `--episodes` 1 (and `--max-steps` 5 added to `fly`, 30 with `--in-the-way`), `--items` 2 and `--states` 1, `--samples`
//! 1 (2 for `track`, whose spread needs two), `--variants` 1, and the whole split
//! `weights/splits/bandai*.json` for a split of two clips a part (a walk, and a person waving
//! for the validation part). A
//! placeholder the guides use for the reader's own files is one of the bundled files
//! ([`PLACEHOLDERS`]). The Python and shell lines are checked by
//! `readme::every_documented_command_exists_with_its_flags` (they exist, with their flags).

use std::path::{Path, PathBuf};

use crate::readme::{documented_commands, words};

/// (placeholder, what stands for it in the work folder).
const PLACEHOLDERS: [(&str, &str); 7] = [
    // export.md's checkpoint: the small one the export tests use.
    (
        "runs/default/model.pt",
        "tests/fixtures/small/checkpoint.pt",
    ),
    ("my-clips", "my-clips"),
    (
        "my-joints.npz",
        "examples/data/dataset-2_walk-turn-left_normal_022.npz",
    ),
    ("DATA", "../shared/data"),
    ("SPLIT", "tiny-split.json"),
    ("MODEL", "weights/humanflow-default.safetensors.gz"),
    // What training.md's fine-tune writes (hours of training): the shipped file it becomes.
    (
        "out/humanflow-any.safetensors",
        "weights/humanflow-default.safetensors.gz",
    ),
];

/// Flags whose value sets how much work a line does, and the value it runs with.
const BUDGET: [(&str, &str); 5] = [
    ("--episodes", "1"),
    ("--items", "2"),
    ("--states", "1"),
    ("--samples", "1"),
    ("--variants", "1"),
];

fn link(from: &Path, to: &Path) {
    std::os::unix::fs::symlink(from, to)
        .unwrap_or_else(|e| panic!("{} -> {}: {e}", to.display(), from.display()));
}

/// The work folder: `base/work` with the repository's folders, `base/shared` the data's, the
/// tiny split, and `my-clips/` with the bundled clip.
fn work_folder(root: &Path, data: &Path) -> PathBuf {
    let base = std::env::temp_dir().join(format!("humanflow-doc-commands-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let work = base.join("work");
    std::fs::create_dir_all(work.join("my-clips")).unwrap();
    std::fs::create_dir_all(base.join("shared")).unwrap();
    link(data, &base.join("shared/data"));
    for d in ["examples", "weights", "tests", "tools", "python", "docs"] {
        link(&root.join(d), &work.join(d));
    }
    std::fs::copy(
        root.join("examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz"),
        work.join("my-clips/dataset-2_walk-turn-left_normal_022.bvh.gz"),
    )
    .unwrap();
    let split: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("weights/splits/bandai.json")).unwrap(),
    )
    .unwrap();
    // Two clips a part: a walk, and (for the validation part, whose episodes `fly
    // --in-the-way` draws) a person standing and waving.
    let mut tiny = split.clone();
    for (part, kinds) in [
        ("train", ["walk", "walk"]),
        ("val", ["walk", "wave-both-hands"]),
    ] {
        let all = split[part].as_array().unwrap();
        let mut clips: Vec<serde_json::Value> = Vec::new();
        for kind in kinds {
            let c = all
                .iter()
                .find(|c| c.as_str().is_some_and(|c| c.contains(kind)) && !clips.contains(c))
                .unwrap_or_else(|| panic!("no {kind} clip in the split's {part} part"));
            clips.push(c.clone());
        }
        tiny[part] = clips.into();
    }
    std::fs::write(work.join("tiny-split.json"), tiny.to_string()).unwrap();
    work
}

/// A documented line's arguments, on the budget.
fn budgeted(args: &[&str]) -> Vec<String> {
    let sub = args.first().copied().unwrap_or("");
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let a = args[i];
        let mut a = PLACEHOLDERS
            .iter()
            .find(|(p, _)| *p == a)
            .map_or(a.to_string(), |(_, f)| f.to_string());
        if a.starts_with("weights/splits/bandai") && a.ends_with(".json") {
            a = "tiny-split.json".into();
        }
        out.push(a.clone());
        if let Some((_, v)) = BUDGET.iter().find(|(f, _)| *f == a) {
            let v = if sub == "track" && a == "--samples" {
                "2"
            } else {
                v
            };
            out.push(v.to_string());
            i += 2;
            continue;
        }
        i += 1;
    }
    // Five steps a flight; thirty where the person must be in the way, which is judged on the
    // flight without them (it must get as far as the person).
    if sub == "fly" && !out.iter().any(|a| a == "--max-steps") {
        let steps = if out.iter().any(|a| a == "--in-the-way") {
            "30"
        } else {
            "5"
        };
        out.extend(["--max-steps".to_string(), steps.to_string()]);
    }
    out
}

#[test]
fn every_documented_humanflow_command_runs_on_a_budget() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let Some(data) = crate::common::data_dir() else {
        panic!("the guides' commands read ../shared/data (set HUMANFLOW_DATA)");
    };
    let work = work_folder(root, &data);
    let mut ran = 0;
    let mut failures = Vec::new();
    for (file, line) in documented_commands() {
        let w = words(&line);
        let w: Vec<&str> = w.iter().map(String::as_str).collect();
        let (program, args): (&str, Vec<String>) = match w.as_slice() {
            ["humanflow", args @ ..] | ["cargo", "run", "--release", "--", args @ ..] => {
                (env!("CARGO_BIN_EXE_humanflow"), budgeted(args))
            }
            // The export, whose file the next line verifies.
            ["python3", "tools/export.py", args @ ..] => (
                "python3",
                std::iter::once("tools/export.py".to_string())
                    .chain(budgeted(args))
                    .collect(),
            ),
            _ => continue,
        };
        let started = std::time::Instant::now();
        let out = std::process::Command::new(program)
            .args(&args)
            .current_dir(&work)
            .output()
            .unwrap();
        eprintln!(
            "{file}: {program} {} ({:.1} s, {})",
            args.join(" "),
            started.elapsed().as_secs_f64(),
            out.status
        );
        ran += 1;
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let tail: String = err.lines().rev().take(4).collect::<Vec<_>>().join(" / ");
            failures.push(format!(
                "{file}: `{line}` (as `{}`): {tail}",
                args.join(" ")
            ));
        }
    }
    let _ = std::fs::remove_dir_all(work.parent().unwrap());
    assert!(ran >= 15, "only {ran} humanflow commands in the guides");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
