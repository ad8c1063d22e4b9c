//! Shared by the integration tests: one GPU per test binary, fresh seeds, comparisons.
#![allow(dead_code)]

use std::sync::{Arc, OnceLock};

use humanflow::reference;
use humanflow::rng::Rng;
use humanflow::{Gpu, Tensor};

/// The test binary's GPU (the adapter the environment picks; lavapipe in CI). A machine without
/// any adapter fails the tests: a skipped test is not a pass.
pub fn gpu() -> &'static Gpu {
    shared_gpu()
}

/// The same GPU as [`gpu`], as the `Arc` that `humanflow::Model::open_on` shares.
pub fn shared_gpu() -> &'static Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| {
        let g = Gpu::new()
            .unwrap_or_else(|e| panic!("tests need a GPU adapter (lavapipe will do): {e}"));
        eprintln!("adapter: {}", g.adapter_name());
        Arc::new(g)
    })
}

/// A fresh seed per run (printed, so a failure can be replayed with HUMANFLOW_TEST_SEED).
pub fn rng(test: &str) -> Rng {
    let seed = std::env::var("HUMANFLOW_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("{test}: seed {seed} (HUMANFLOW_TEST_SEED={seed} replays it)");
    Rng::new(seed ^ fxhash(test))
}

fn fxhash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// Upload host data.
pub fn upload(name: &str, shape: &[usize], data: &[f32]) -> Tensor {
    Tensor::from_f32(gpu(), name, shape, data).unwrap()
}

/// A NaN-poisoned output tensor, so an element the kernel forgets to write fails the check.
pub fn output(name: &str, shape: &[usize]) -> Tensor {
    let t = Tensor::zeros(gpu(), name, shape);
    t.poison(gpu());
    t
}

/// Run, read back, and check every element: |got − want| ≤ tol · (|want| + rms(want)).
pub fn check(what: &str, program: &humanflow::Program, out: &Tensor, want: &[f64], tol: f64) {
    program.run(gpu()).unwrap();
    let got = out.read_f32(gpu()).unwrap();
    check_values(what, &got, want, tol);
}

/// Check host values as [`check`] does.
pub fn check_values(what: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let (abs, rel, i) = reference::compare(got, want);
    eprintln!("{what}: error {rel:.2e} (max abs {abs:.2e}), tolerance {tol:.0e}");
    assert!(
        rel <= tol,
        "{what}: error {rel:.3e} > tolerance {tol:.0e} (max abs {abs:.3e}); worst at {i}: got {} want {}",
        got[i],
        want[i]
    );
}

/// The shared motion and scene data (`../shared/data`, or `HUMANFLOW_DATA`). Without it the data
/// tests fail, unless `HUMANFLOW_SKIP_DATA_TESTS=1` says to leave them out (then None).
pub fn data_dir() -> Option<std::path::PathBuf> {
    if std::env::var("HUMANFLOW_SKIP_DATA_TESTS").as_deref() == Ok("1") {
        eprintln!("HUMANFLOW_SKIP_DATA_TESTS=1: data tests left out");
        return None;
    }
    let dir = std::env::var("HUMANFLOW_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
        });
    assert!(
        dir.is_dir(),
        "no motion data at {} (set HUMANFLOW_DATA, or HUMANFLOW_SKIP_DATA_TESTS=1)",
        dir.display()
    );
    Some(dir)
}

/// Run `python3` (or `HUMANFLOW_PYTHON`) on a script of the repository with arguments; panics
/// with its output unless it exits 0. Returns its stdout.
pub fn run_python(script: &str, args: &[&std::ffi::OsStr]) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = std::env::var("HUMANFLOW_PYTHON").unwrap_or_else(|_| "python3".into());
    let run = std::process::Command::new(&python)
        .arg(root.join(script))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e} (install python3, then pip install -r tools/requirements.txt)"));
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&run.stderr);
    eprintln!("{stdout}");
    assert!(
        run.status.success(),
        "{script} failed ({}):\n{stdout}\n{stderr}\n(needs torch and safetensors: pip install -r tools/requirements.txt)",
        run.status
    );
    stdout
}

/// Every engine file the repository commits: the test fixtures and the shipped weights.
pub const ENGINE_FILES: [&str; 5] = [
    "tests/fixtures/small/model.safetensors",
    "tests/fixtures/paper/model.safetensors.gz",
    "tests/fixtures/path/model.safetensors",
    "weights/humanflow-default.safetensors.gz",
    "weights/humanflow-policy.safetensors.gz",
];

/// A weights file of the repository (shipped or a fixture) loaded on `gpu`.
pub fn shipped(gpu: &Gpu, file: &str) -> humanflow::HumanFlow {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    humanflow::HumanFlow::load(
        gpu,
        &humanflow::weights::Weights::load(root.join(file)).unwrap(),
    )
    .unwrap()
}
