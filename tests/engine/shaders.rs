//! Every WGSL file in `shaders/` is registered with the engine, and naga parses and validates it.

use std::collections::BTreeSet;

#[test]
fn every_shader_file_is_registered() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut on_disk = BTreeSet::new();
    for sub in ["", "prelude"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "wgsl") {
                let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
                on_disk.insert(if sub.is_empty() {
                    stem
                } else {
                    format!("{sub}/{stem}")
                });
            }
        }
    }
    let used: BTreeSet<String> = humanflow::shaders::PARTS
        .iter()
        .flat_map(|(_, parts)| parts.iter().map(|p| p.to_string()))
        .collect();
    assert_eq!(
        on_disk, used,
        "shaders/ and the parts of engine/shaders.rs disagree"
    );
    // Every kernel file is a shader of its own name.
    for f in on_disk.iter().filter(|f| !f.starts_with("prelude/")) {
        assert!(
            humanflow::shaders::source(f).is_some(),
            "{f}.wgsl is not registered under its name"
        );
    }
    assert_eq!(
        humanflow::shaders::ALL.len(),
        humanflow::shaders::PARTS.len()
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
