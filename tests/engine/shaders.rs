//! Every WGSL file in `shaders/` is registered with the engine, and naga parses and validates it.

use std::collections::BTreeSet;

use crate::common;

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

/// Every dispatch of the planned calls binds what its kernel's entry point declares, as naga
/// reads the WGSL: for the models of every fixture (tracking and forecasting, with its
/// scene encoder and sampler) and the shipped policy's act(), on this adapter's path (the
/// fused path has the same check in tests/fused_budget). A dispatch bound wrongly is named.
#[test]
fn every_planned_dispatch_binds_what_its_kernel_declares() {
    use humanflow::gpu::{Binding, PipelineKey, Program};
    use humanflow::sampling::ddpm::TrackForecastPlan;
    let g = common::gpu();
    let mut checked = 0;
    for f in [
        "tests/fixtures/small/model.safetensors",
        "tests/fixtures/paper/model.safetensors.gz",
        "tests/fixtures/path/model.safetensors",
        "tests/fixtures/tokens/model.safetensors",
    ] {
        let model = common::shipped(g, f);
        let plan = TrackForecastPlan::new(g, model.motion().unwrap(), 3).unwrap();
        let problems = plan.program().layout_problems();
        assert!(problems.is_empty(), "{f}:\n{}", problems.join("\n"));
        checked += plan.program().len();
    }
    let policy = common::shipped(g, "weights/humanflow-policy.safetensors.gz");
    let act =
        humanflow::sampling::flow::ActPlan::new(g, policy.policy().unwrap(), 16, true).unwrap();
    let problems = act.program().layout_problems();
    assert!(problems.is_empty(), "act():\n{}", problems.join("\n"));
    checked += act.program().len();
    assert!(checked > 100, "{checked} dispatches");
    // The check can fail: the normal sampler with a tensor where its uniform block goes, and a
    // tensor bound where the entry point binds nothing.
    let slots = humanflow::gpu::reflect::entry_slots("random", "fill_normal").unwrap();
    assert!(
        matches!(slots[0], (0, humanflow::gpu::reflect::Slot::Uniform { .. })),
        "{slots:?}"
    );
    let t = humanflow::gpu::Tensor::from_f32(g, "x", &[8], &[0.0; 8]).unwrap();
    let mut b: Vec<Binding> = vec![Binding::Tensor(&t); slots.len()];
    b.push(Binding::Tensor(&t));
    let mut wrong = Program::new();
    wrong
        .dispatch(
            g,
            "wrong",
            PipelineKey::new("random", "fill_normal"),
            &b,
            [1, 1, 1],
        )
        .unwrap();
    let p = wrong.layout_problems();
    assert!(
        p.iter()
            .any(|l| l.contains("binding 0 wants a uniform block") && l.contains("got tensor x")),
        "{p:?}"
    );
    assert!(
        p.iter().any(|l| l.contains(&format!(
            "binding {} is given but the entry point does not use it",
            slots.len()
        ))),
        "{p:?}"
    );
}
