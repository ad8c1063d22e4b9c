//! `humanflow make-policy-data` end to end on the small fixture model: chunked safetensors with
//! the documented tensors, and a second run resumes instead of redoing the work.

use crate::common;

use std::process::Command;

/// The values of the f32 tensor `name` of a shard.
fn f32s(st: &safetensors::SafeTensors, name: &str) -> Vec<f32> {
    st.tensor(name)
        .unwrap()
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn policy_data_is_written_in_chunks_and_resumes() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("humanflow-policy-data-{}", std::process::id()));
    let run_into = |seed: &str, out: &std::path::Path, extra: &[&str]| {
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
            ])
            .args(extra)
            .arg("-o")
            .arg(out)
            .output()
            .unwrap()
    };
    let run = |seed: &str| run_into(seed, &out, &[]);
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
        assert_eq!(st.tensor("past_joints").unwrap().shape(), [n, 12, 88]);
        assert_eq!(st.tensor("z_scene").unwrap().shape(), [n, 64]);
        assert_eq!(st.tensor("state").unwrap().shape(), [n, 8]);
        assert_eq!(st.tensor("controls").unwrap().shape(), [n, 2, 20, 3]);
        // What the ladder's probes and --replay read: the person's true future joints and
        // pelvis in the policy frame, and that frame's yaw as a unit (cos, sin).
        assert_eq!(st.tensor("future").unwrap().shape(), [n, 20, 22, 3]);
        assert_eq!(st.tensor("pelvis").unwrap().shape(), [n, 6]);
        assert_eq!(st.tensor("frame_yaw").unwrap().shape(), [n, 2]);
        for cs in f32s(&st, "frame_yaw").chunks_exact(2) {
            assert!((cs[0].hypot(cs[1]) - 1.0).abs() < 1e-5, "{cs:?}");
        }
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
    // The manifest names the motion weights by file and by content (the same here: the
    // fixture is not compressed); a manifest from before the content digest still resumes.
    let manifest_path = out.join("run-0of1.json");
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    let content = manifest["weights_content_sha256"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(content.len(), 64);
    assert_eq!(Some(content.as_str()), manifest["weights_sha256"].as_str());
    manifest
        .as_object_mut()
        .unwrap()
        .remove("weights_content_sha256");
    std::fs::write(&manifest_path, manifest.to_string()).unwrap();
    let older = run("0");
    let text = String::from_utf8_lossy(&older.stdout);
    assert!(
        older.status.success() && text.contains("0 items written"),
        "{text}\n{}",
        String::from_utf8_lossy(&older.stderr)
    );
    // Another run's parameters into the same folder are refused, not mixed in.
    let other = run("9");
    assert!(!other.status.success());
    assert!(
        String::from_utf8_lossy(&other.stderr).contains("other parameters"),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    // So is the full-avoidance expert, a parameter the earlier run's manifest does not name.
    let full = run_into("0", &out, &["--full-avoidance"]);
    assert!(!full.status.success());
    assert!(String::from_utf8_lossy(&full.stderr).contains("other parameters"));
    // Into its own folder, it labels every future of an item with the one same sequence.
    let out_full = out.with_extension("full");
    let full = run_into("0", &out_full, &["--full-avoidance"]);
    assert!(
        full.status.success(),
        "{}",
        String::from_utf8_lossy(&full.stderr)
    );
    let mut labelled = 0;
    for c in 0..2 {
        let bytes =
            std::fs::read(out_full.join(format!("policy-data-0of1-{c:05}.safetensors"))).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let controls = f32s(&st, "controls");
        for item in controls.chunks_exact(2 * 20 * 3) {
            assert_eq!(item[..60], item[60..], "one sequence for both futures");
            labelled += 1;
        }
    }
    assert!(labelled > 0, "the full-avoidance expert labelled no item");
    // States drawn in the human's way: another parameter (refused into the first run's folder,
    // a share outside 0–1 refused naming the flag), recorded in its run's manifest, and in its
    // items the straight flight from the MAV (the policy frame's origin) to the goal passes the
    // human (`to_human`: the window's canonical origin, the reference pelvis on the floor).
    let way = run_into("0", &out, &["--in-the-way", "1"]);
    assert!(String::from_utf8_lossy(&way.stderr).contains("other parameters"));
    let bad = run_into("0", &out.with_extension("bad"), &["--in-the-way", "1.5"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--in-the-way 1.5"));
    let out_way = out.with_extension("way");
    let way = run_into("0", &out_way, &["--in-the-way", "1"]);
    assert!(
        way.status.success(),
        "{}",
        String::from_utf8_lossy(&way.stderr)
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_way.join("run-0of1.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["in_the_way"], serde_json::json!(1.0));
    let mut misses = Vec::new();
    for c in 0..2 {
        let bytes =
            std::fs::read(out_way.join(format!("policy-data-0of1-{c:05}.safetensors"))).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let floats =
            |name: &str| -> Vec<f64> { f32s(&st, name).into_iter().map(f64::from).collect() };
        let (state, human) = (floats("state"), floats("to_human"));
        for (s, h) in state.chunks_exact(8).zip(human.chunks_exact(3)) {
            let (g, d2) = ([s[0], s[1]], s[0] * s[0] + s[1] * s[1]);
            let t = ((h[0] * g[0] + h[1] * g[1]) / d2).clamp(0.0, 1.0);
            misses.push(((t * g[0] - h[0]).powi(2) + (t * g[1] - h[1]).powi(2)).sqrt());
        }
    }
    assert!(misses.len() >= 2, "only {} items labelled", misses.len());
    misses.sort_by(f64::total_cmp);
    let median = misses[misses.len() / 2];
    assert!(median < 0.6, "the flights miss the human by {misses:?} m");
    // The planners' limits are named in the manifest (issue 36: the disc).
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run-0of1.json")).unwrap()).unwrap();
    assert_eq!(manifest["planner_limits"], serde_json::json!("disc"));
    // --replay flies every stored item's sequences open loop against the true future: all of
    // them, within the disc's speed, and written beside the shards.
    let replay_of = |folder: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_humanflow"))
            .current_dir(root)
            .args(["make-policy-data", "--replay"])
            .arg(folder)
            .output()
            .unwrap()
    };
    let replay = replay_of(&out);
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("replay.json")).unwrap()).unwrap();
    assert_eq!(report["items"], serde_json::json!(items), "{report}");
    assert_eq!(
        report["sequences"],
        serde_json::json!(2 * items),
        "{report}"
    );
    assert!(
        report["top_speed"].as_f64().unwrap() <= 3.0 + 1e-3,
        "{report}"
    );
    // The items whose label the person decides, counted and listed by shard.
    let listed: usize = report["person_decides_items"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_array().unwrap().len())
        .sum();
    assert_eq!(
        report["person_decides"],
        serde_json::json!(listed),
        "{report}"
    );
    assert!(listed <= items);
    // A folder without shards is an error that names it.
    let empty = out.with_extension("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let none = replay_of(&empty);
    assert!(!none.status.success());
    assert!(
        String::from_utf8_lossy(&none.stderr).contains(&*empty.to_string_lossy()),
        "{}",
        String::from_utf8_lossy(&none.stderr)
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&out_full);
    let _ = std::fs::remove_dir_all(&out_way);
    let _ = std::fs::remove_dir_all(&empty);
}

#[test]
fn dagger_labels_the_policys_own_flights_in_chunks_and_resumes() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("humanflow-dagger-{}", std::process::id()));
    let run = || {
        Command::new(env!("CARGO_BIN_EXE_humanflow"))
            .current_dir(root)
            .args(["make-policy-data", "--data"])
            .arg(&data)
            .args([
                "--weights",
                "tests/fixtures/small/model.safetensors",
                "--dagger",
                "tests/fixtures/small/model.safetensors",
                "--episodes",
                "2",
                "--chunk",
                "1",
                "--every",
                "3",
                "--samples",
                "2",
                "--room",
                "examples/data/room_scan1.pcd",
                "-o",
            ])
            .arg(&out)
            .output()
            .unwrap()
    };
    let first = run();
    let text = String::from_utf8_lossy(&first.stdout);
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{text}\n{err}");
    // One file per episode; its items and unlabelled situations are the labelled steps (every
    // third of the flight), numbered from episode · ⌈150 / 3⌉.
    let mut labelled = 0;
    for e in 0..2usize {
        let f = out.join(format!("policy-data-dagger-0of1-{e:05}.safetensors"));
        let bytes = std::fs::read(&f).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let n = st.tensor("item").unwrap().shape()[0];
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap();
        assert_eq!(meta.get("states").map(String::as_str), Some("50"));
        let failures: Vec<serde_json::Value> =
            serde_json::from_str(meta.get("failures").unwrap()).unwrap();
        assert!(n + failures.len() >= 1, "episode {e}: nothing labelled");
        labelled += n;
        if n > 0 {
            let items: Vec<i64> = st
                .tensor("item")
                .unwrap()
                .data()
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
                .collect();
            assert!(
                items.iter().all(|&i| (i as usize) / 50 == e),
                "episode {e}: items {items:?}"
            );
            assert_eq!(st.tensor("controls").unwrap().shape(), [n, 2, 20, 3]);
        }
    }
    assert!(labelled > 0, "no situation labelled: {err}");
    assert!(
        text.contains(&format!("{labelled} items written")),
        "{text}"
    );
    let again = run();
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(text.contains("episodes already done: 2"), "{text}");
    let _ = std::fs::remove_dir_all(&out);
}
