//! Adapter selection: a name that matches nothing is a typed error listing what was found; the
//! default choice gives a device whose report names it.

use humanflow::gpu::{Gpu, GpuOptions};
use humanflow::Error;

#[test]
fn unknown_adapter_name_lists_what_was_found() {
    let opts = GpuOptions {
        adapter_name: Some("no-such-adapter-xyz".into()),
        ..GpuOptions::from_env()
    };
    let e = Gpu::with_options(&opts)
        .err()
        .expect("a nonsense adapter name must not match");
    match &e {
        Error::NoAdapter { wanted, found } => {
            assert!(wanted.contains("no-such-adapter-xyz"), "{wanted}");
            assert!(!found.is_empty(), "the error lists the adapters found");
        }
        other => panic!("expected NoAdapter, got {other}"),
    }
    let text = e.to_string();
    assert!(text.contains("adapters found:"), "{text}");
}

#[test]
fn default_adapter_reports_itself() {
    let gpu = Gpu::new().expect("an adapter (lavapipe in CI)");
    let report = gpu.report().to_string();
    assert!(report.contains(gpu.adapter_name()));
    assert!(report.contains("max storage buffer binding"));
    // The name filter finds the adapter it was given.
    let name = gpu.adapter_name().to_lowercase();
    let again = Gpu::with_options(&GpuOptions {
        adapter_name: Some(name.clone()),
        ..GpuOptions::from_env()
    })
    .unwrap();
    assert_eq!(again.adapter_name().to_lowercase(), name);
}
