//! README.md and .ci/run agree on the test command, and the README names the main command the
//! binary really has.

fn read(path: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap()
}

#[test]
fn ci_runs_exactly_the_readme_test_command() {
    let ci = read(".ci/run");
    let command = ci
        .lines()
        .map(str::trim)
        .rfind(|l| l.starts_with("cargo "))
        .expect(".ci/run has no cargo command");
    let readme = read("README.md");
    assert!(
        readme.lines().any(|l| l.trim() == command),
        "README.md does not state the CI test command `{command}`"
    );
}

#[test]
fn readme_main_command_uses_an_existing_subcommand() {
    let readme = read("README.md");
    let main = readme
        .lines()
        .find(|l| l.trim_start().starts_with("cargo run --release --"))
        .expect("README.md has no main command");
    let sub = main
        .split("--")
        .nth(2)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap();
    let cli = read("tools/cli/main.rs");
    let variant = {
        let mut c = sub.chars();
        c.next().unwrap().to_uppercase().collect::<String>() + c.as_str()
    };
    assert!(
        cli.contains(&format!("    {variant} {{"))
            || cli.contains(&format!("    {variant},"))
            || cli.contains(&format!("    {variant}(")),
        "no subcommand {sub}"
    );
}
