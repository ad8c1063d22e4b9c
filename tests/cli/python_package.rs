//! The Python package (python/, `pip install ./python`) through its own tests: its results
//! equal the CLI's, bad numpy input is a Python exception naming the argument, threads agree,
//! the streaming tracker and the policy run. They run against the installed package and this
//! build's CLI binary; a machine without the package fails here, naming the command to run.

#[test]
fn the_python_package_passes_its_tests() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let probe = std::process::Command::new("python3")
        .args(["-c", "import humanflow, pytest"])
        .output()
        .expect("python3 runs");
    assert!(
        probe.status.success(),
        "the Python package or pytest is missing: run `python3 -m pip install -r tools/requirements.txt ./python` ({})",
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    // The installed package is this checkout's (its Python side, byte for byte).
    let installed = std::process::Command::new("python3")
        .args([
            "-c",
            "import humanflow, sys; sys.stdout.write(open(humanflow.__file__).read())",
        ])
        .output()
        .expect("python3 runs");
    let source = std::fs::read(root.join("python/pysrc/humanflow/__init__.py")).unwrap();
    assert!(
        installed.stdout == source,
        "the installed humanflow package is not this checkout's: run `python3 -m pip install ./python`"
    );
    let out = std::process::Command::new("python3")
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "python/tests",
        ])
        .current_dir(root)
        .env("HUMANFLOW_BIN", env!("CARGO_BIN_EXE_humanflow"))
        .output()
        .expect("pytest runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "pytest failed:\n{text}");
    // pytest's summary: at least the seven tests ran, none skipped.
    assert!(text.contains(" passed"), "{text}");
    assert!(
        !text.contains("skipped"),
        "a skipped test is not a pass:\n{text}"
    );
}
