//! What the CLI does on a user's own folder with nothing else given: `eval` takes the default
//! weights' mean pose and the shipped split's smoothing width, and says so; a joint array that
//! stores no frame rate is read at `--fps`, said on stderr and recorded in the result.

use std::process::Command;

fn humanflow(args: &[&str]) -> (bool, String) {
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

/// A folder with the bundled clip as a `.npy` (no rate stored) and its `.npz` (rate stored).
fn user_folder(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("humanflow-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let npz = root.join("examples/data/dataset-2_walk-turn-left_normal_022.npz");
    std::fs::copy(&npz, dir.join("clip.npz")).unwrap();
    let jf = humanflow::motion::joints_file::JointsFile::load(&npz).unwrap();
    let flat: Vec<f32> = jf
        .frames
        .iter()
        .flat_map(|f| f.iter().flat_map(|p| p.map(|c| c as f32)))
        .collect();
    // A .npy of [T, 22, 3] float32, little-endian, C order.
    let header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, 22, 3), }}",
        jf.frames.len()
    );
    let pad = 64 - (10 + header.len() + 1) % 64;
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&((header.len() + pad + 1) as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend(std::iter::repeat_n(b' ', pad));
    bytes.push(b'\n');
    bytes.extend(flat.iter().flat_map(|v| v.to_le_bytes()));
    std::fs::write(dir.join("clip.npy"), bytes).unwrap();
    dir
}

#[test]
fn eval_on_a_folder_alone_takes_the_shipped_defaults_and_says_so() {
    let dir = user_folder("eval-defaults");
    let out = dir.join("out");
    let (ok, err) = humanflow(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--protocol",
        "occ-10",
        "--noise",
        "0",
        "--fps",
        "30",
        "--stride",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("mean pose of weights/humanflow-default.safetensors.gz"),
        "{err}"
    );
    assert!(
        err.contains("σ = 0 frames, the width chosen on the shipped split"),
        "{err}"
    );
    assert!(
        err.contains("1 of the joint arrays store no frame rate and were read at 30 fps"),
        "{err}"
    );
    assert!(err.contains("clip.npy"), "{err}");
    let json = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .expect("a JSON result");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(
        v["mean_pose_from"],
        "weights/humanflow-default.safetensors.gz"
    );
    assert_eq!(v["smoothing_sigma_frames"], 0.0);
    assert_eq!(v["fps_of_joint_arrays_without_a_rate"], 30.0);
    let text = v.to_string();
    assert!(
        text.contains("smoothed + linear"),
        "no smoothed row: {text}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn track_says_which_rate_it_assumed_and_records_it() {
    let dir = user_folder("track-rate");
    let out = dir.join("out");
    let npy = dir.join("clip.npy");
    let (ok, err) = humanflow(&[
        "track",
        npy.to_str().unwrap(),
        "--weights",
        "tests/fixtures/small/model.safetensors",
        "--samples",
        "1",
        "--fps",
        "30",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("clip.npy stores no frame rate; read at 30 fps"),
        "{err}"
    );
    let json = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .expect("a JSON result");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(v["fps_in"]["assumed"], 30.0);
    // The .npz stores its rate: no note.
    let (ok, err) = humanflow(&[
        "track",
        dir.join("clip.npz").to_str().unwrap(),
        "--weights",
        "tests/fixtures/small/model.safetensors",
        "--samples",
        "1",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(!err.contains("stores no frame rate"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A copy of the small fixture whose config carries `motion.follow` (the header rewritten; the
/// tensors' offsets are relative to the data, so they stay).
fn fixture_with_follow(dir: &std::path::Path, prior: f64, sigma: f64) -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(root.join("tests/fixtures/small/model.safetensors")).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let mut config: serde_json::Value =
        serde_json::from_str(header["__metadata__"]["config"].as_str().unwrap()).unwrap();
    config["motion"]["follow"] = serde_json::json!({"prior": prior, "sigma": sigma});
    header["__metadata__"]["config"] = config.to_string().into();
    let mut text = header.to_string().into_bytes();
    text.resize(text.len().next_multiple_of(8), b' ');
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend(text);
    out.extend_from_slice(&bytes[8 + n..]);
    let path = dir.join("follow.safetensors");
    std::fs::write(&path, out).unwrap();
    path
}

fn json_in(dir: &std::path::Path, stem_has: &str) -> serde_json::Value {
    let json = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.extension().is_some_and(|x| x == "json")
                && p.file_name().unwrap().to_str().unwrap().contains(stem_has)
        })
        .unwrap_or_else(|| panic!("no JSON result with {stem_has:?} in {}", dir.display()));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

/// A weights file's own following (`motion.follow`) is what `track` and `eval` use unless a flag
/// says otherwise; the result records it and where it came from, and a flag's setting gets its
/// own file name; `eval --follow-prior A,B` gives a row per value.
#[test]
fn the_weights_files_following_is_the_default_and_is_recorded() {
    let dir = user_folder("follow-default");
    let weights = fixture_with_follow(&dir, 0.07, 2.0);
    let clip = dir.join("clip.npz");
    let out = dir.join("track");
    let track = |extra: &[&str]| {
        let mut args = vec![
            "track",
            clip.to_str().unwrap(),
            "--weights",
            weights.to_str().unwrap(),
            "--samples",
            "1",
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let (ok, err) = humanflow(&args);
        assert!(ok, "{err}");
    };
    track(&[]);
    let v = json_in(&out, "seed0_");
    assert_eq!(
        v["follow"],
        serde_json::json!({"prior": 0.07, "sigma": 2.0})
    );
    assert_eq!(v["follow_from"], "the weights file (motion.follow)");
    track(&["--follow-prior", "0.01"]);
    let v = json_in(&out, "_follow0.01x2_");
    assert_eq!(
        v["follow"],
        serde_json::json!({"prior": 0.01, "sigma": 2.0})
    );
    assert_eq!(v["follow_from"], "--follow-prior / --follow-sigma");
    // A file without motion.follow: the engine's default, said so.
    let (ok, err) = humanflow(&[
        "track",
        clip.to_str().unwrap(),
        "--weights",
        "tests/fixtures/small/model.safetensors",
        "--samples",
        "1",
        "-o",
        dir.join("plain").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let v = json_in(&dir.join("plain"), "seed0_");
    assert_eq!(
        v["follow"],
        serde_json::json!({"prior": 0.02, "sigma": 1.5})
    );
    assert!(
        v["follow_from"]
            .as_str()
            .unwrap()
            .contains("no motion.follow"),
        "{v}"
    );
    // The sweep: one row per value, the file's smoothing width kept.
    let eval_out = dir.join("eval");
    let (ok, err) = humanflow(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--protocol",
        "occ-10",
        "--noise",
        "0",
        "--samples",
        "1",
        "--stride",
        "24",
        "--follow-prior",
        "0,0.03",
        "--out",
        eval_out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let v = json_in(&eval_out, "-follow0+0.03x2-");
    assert_eq!(
        v["follow"],
        serde_json::json!([{"prior": 0.0, "sigma": 2.0}, {"prior": 0.03, "sigma": 2.0}])
    );
    let rows: Vec<String> = v["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["method"].as_str().unwrap().to_string())
        .collect();
    assert!(
        rows.iter()
            .any(|r| r.contains("not following the observation"))
            && rows
                .iter()
                .any(|r| r.contains("following σm 0.03 m, σ 2 frames")),
        "{rows:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
