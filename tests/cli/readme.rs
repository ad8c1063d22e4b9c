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

/// The shell lines of every ```sh block in README.md and the guides under docs/ (not the
/// experiment notes, which record what was run then), with the file they come from.
pub(crate) fn documented_commands() -> Vec<(String, String)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![root.join("README.md")];
    let mut guides: Vec<_> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    guides.sort();
    files.extend(guides);
    let mut out = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let mut in_sh = false;
        for line in text.lines() {
            let t = line.trim();
            if t.starts_with("```") {
                in_sh = !in_sh && t == "```sh";
                continue;
            }
            // A comment line, or the comment after a command.
            let cmd = t.split("  #").next().unwrap().trim();
            if in_sh && !cmd.is_empty() && !cmd.starts_with('#') {
                out.push((f.display().to_string(), cmd.to_string()));
            }
        }
    }
    out
}

/// Words of a shell line: whitespace-separated, with "double" and 'single' quotes.
pub(crate) fn words(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quote, mut any) = (Vec::new(), String::new(), None, false);
    for c in line.chars() {
        match (quote, c) {
            (None, '"' | '\'') => (quote, any) = (Some(c), true),
            (Some(q), c) if c == q => quote = None,
            (None, c) if c.is_whitespace() => {
                if any {
                    out.push(std::mem::take(&mut cur));
                }
                any = false;
            }
            (_, c) => (cur, any) = (cur + &c.to_string(), true),
        }
    }
    if any {
        out.push(cur);
    }
    out
}

/// Every documented command is one that exists, with flags it takes:
/// - `humanflow …` and `cargo run --release -- …` parse with the binary's own argument parser
///   (`HUMANFLOW_CHECK_ARGS`: parsed, not run);
/// - `python3 tools/….py …` scripts exist and list every flag the line gives in `--help`;
/// - shell scripts exist and are executable; `cargo bench --bench B` and `--example E` name a
///   bench or example; `cargo test` is the CI command (checked above).
///
/// A line of any other kind fails the test, so that the guides hold only commands it checks.
#[test]
fn every_documented_command_exists_with_its_flags() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let commands = documented_commands();
    assert!(
        commands.len() >= 20,
        "only {} commands found",
        commands.len()
    );
    let mut failures = Vec::new();
    for (file, line) in &commands {
        let w = words(line);
        // Leading `NAME=value` words set the environment of the command that follows.
        let w: Vec<&str> = w
            .iter()
            .map(String::as_str)
            .skip_while(|x| {
                x.split_once('=').is_some_and(|(k, _)| {
                    !k.is_empty() && k.chars().all(|c| c.is_ascii_uppercase() || c == '_')
                })
            })
            .collect();
        let problem: Option<String> = match w.as_slice() {
            ["humanflow", args @ ..] | ["cargo", "run", "--release", "--", args @ ..] => {
                let out = std::process::Command::new(env!("CARGO_BIN_EXE_humanflow"))
                    .args(args)
                    .env("HUMANFLOW_CHECK_ARGS", "1")
                    .current_dir(root)
                    .output()
                    .unwrap();
                (!out.status.success()).then(|| String::from_utf8_lossy(&out.stderr).into_owned())
            }
            ["python3" | "python", script, args @ ..] if script.ends_with(".py") => {
                match std::process::Command::new("python3")
                    .args([script, "--help"])
                    .current_dir(root)
                    .output()
                {
                    Err(e) => Some(format!("python3: {e}")),
                    Ok(out) if !out.status.success() => {
                        Some(String::from_utf8_lossy(&out.stderr).into_owned())
                    }
                    Ok(out) => {
                        let help = String::from_utf8_lossy(&out.stdout).into_owned();
                        let missing: Vec<&str> = args
                            .iter()
                            .filter(|a| a.starts_with("--"))
                            .map(|a| a.split('=').next().unwrap())
                            .filter(|flag| {
                                !help
                                    .split(|c: char| c.is_whitespace() || c == ',' || c == '[')
                                    .any(|h| h == *flag)
                            })
                            .collect();
                        (!missing.is_empty()).then(|| format!("{script} has no {missing:?}"))
                    }
                }
            }
            // pip installs and pytest runs of files in the tree: every path named exists.
            ["python3", "-m", "pip", "install", args @ ..]
            | ["python3", "-m", "pytest", args @ ..] => {
                let missing: Vec<&str> = args
                    .iter()
                    .filter(|a| !a.starts_with('-') && (a.contains('/') || a.ends_with(".txt")))
                    .filter(|a| !root.join(a).exists())
                    .copied()
                    .collect();
                (!missing.is_empty()).then(|| format!("no such path: {missing:?}"))
            }
            [script, ..] if script.ends_with(".sh") => {
                use std::os::unix::fs::PermissionsExt;
                match std::fs::metadata(root.join(script)) {
                    Ok(m) if m.permissions().mode() & 0o111 != 0 => None,
                    Ok(_) => Some(format!("{script} is not executable")),
                    Err(e) => Some(format!("{script}: {e}")),
                }
            }
            ["cargo", "bench", "--bench", b, ..] => {
                (!root.join("benches").join(format!("{b}.rs")).exists())
                    .then(|| format!("no bench {b}"))
            }
            ["cargo", "run", "--release", "--example", e, ..] => {
                (!root.join("examples").join(format!("{e}.rs")).exists())
                    .then(|| format!("no example {e}"))
            }
            ["cargo", "test", ..] | ["cargo", "build", ..] | ["cargo", "install", ..] => None,
            _ => Some("not a command kind this test checks".into()),
        };
        if let Some(p) = problem {
            failures.push(format!("{file}: `{line}`: {}", p.trim()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
