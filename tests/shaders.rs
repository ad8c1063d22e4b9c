//! Every WGSL file in `shaders/` is registered with the engine, and naga parses and validates it.

use std::collections::BTreeSet;

#[test]
fn every_shader_file_is_registered() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let on_disk: BTreeSet<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "wgsl")
                .then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    let registered: BTreeSet<String> = humanflow::shaders::ALL
        .iter()
        .map(|(n, _)| n.to_string())
        .collect();
    assert_eq!(
        on_disk, registered,
        "shaders/ and engine/shaders.rs disagree"
    );
    assert!(on_disk.len() >= 12);
}

#[test]
fn naga_parses_and_validates_every_shader() {
    let mut failures = Vec::new();
    for (name, source) in humanflow::shaders::ALL {
        let module = match naga::front::wgsl::parse_str(source) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!("{name}.wgsl: parse: {}", e.emit_to_string(source)));
                continue;
            }
        };
        let mut validator = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        );
        if let Err(e) = validator.validate(&module) {
            failures.push(format!(
                "{name}.wgsl: validate: {}",
                e.emit_to_string(source)
            ));
            continue;
        }
        assert!(
            !module.entry_points.is_empty(),
            "{name}.wgsl has no entry point"
        );
        for ep in &module.entry_points {
            assert_eq!(ep.stage, naga::ShaderStage::Compute, "{name}::{}", ep.name);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn naga_rejects_a_broken_shader() {
    // The check above can fail: an undeclared identifier is caught.
    let broken = "@compute @workgroup_size(64) fn main() { let a = nope + 1.0; }";
    assert!(naga::front::wgsl::parse_str(broken).is_err());
}
