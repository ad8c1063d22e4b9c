//! CI builds wgpu, naga and the engine once for `pip install ./python`, `cargo test -p
//! humanflow` and the workspace's tests: that holds while every crate the three builds share
//! has the same features in each (the engine's Cargo.toml turns on, in its own build, those the
//! other crates turn on). A dependency that turns on another feature of a shared crate makes CI
//! build them again (about two minutes on 2 cores); this test names the crate and the features.

use std::collections::BTreeMap;

/// crate (`name vX.Y.Z`, with `(proc-macro)` where it is one) → its features, in one build.
fn features(args: &[&str]) -> BTreeMap<String, String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(&cargo)
        .args([
            "tree",
            "--locked",
            "--offline",
            "--prefix",
            "none",
            "-f",
            "{p}|{f}",
        ])
        .args(args)
        .current_dir(root)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cargo}: {e}"));
    assert!(
        out.status.success(),
        "cargo tree {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut map = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some((pkg, feats)) = line.split_once('|') else {
            continue;
        };
        // A workspace member's own line carries its path; its features are its own business.
        if pkg.contains('/') {
            continue;
        }
        let feats = feats.trim_end_matches("(*)").trim().to_string();
        map.insert(pkg.trim().to_string(), feats);
    }
    map
}

#[test]
fn the_engine_alone_the_workspace_and_the_python_package_share_their_builds() {
    let builds = [
        (
            "cargo test -p humanflow",
            features(&["-p", "humanflow", "-e", "normal,build,dev"]),
        ),
        (
            "cargo test (the workspace)",
            features(&["-e", "normal,build,dev"]),
        ),
        (
            "pip install ./python",
            features(&["-p", "humanflow-python", "-e", "normal,build"]),
        ),
    ];
    assert!(
        builds[0].1.keys().any(|k| k.starts_with("wgpu-core ")),
        "{:?}",
        builds[0].1.keys().collect::<Vec<_>>()
    );
    let mut differ = Vec::new();
    for (name, feats) in &builds[0].1 {
        for (other, theirs) in &builds[1..] {
            if let Some(f) = theirs.get(name) {
                if f != feats {
                    differ.push(format!("{name}: [{feats}] alone, [{f}] in {other}"));
                }
            }
        }
    }
    assert!(
        differ.is_empty(),
        "shared crates built with other features (turn them on in engine/Cargo.toml's \
         block for shared builds):\n{}",
        differ.join("\n")
    );
}
