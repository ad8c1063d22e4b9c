//! The tensor manifest (engine/weights/manifest/mod.rs) is the one place a tensor name is written:
//! no other source file of the workspace spells one as a string literal, the manifest lists what
//! validation expects, and its JSON (what the exporter reads) says the same.

use std::path::{Path, PathBuf};

use humanflow::weights::config::Config;
use humanflow::weights::manifest::ROOTS;
use humanflow::weights::Weights;

const MANIFEST_FILE: &str = "engine/weights/manifest/mod.rs";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The configs of every committed engine file, and the policy's extensions.
fn configs() -> Vec<Config> {
    let mut out = Vec::new();
    for f in crate::common::ENGINE_FILES {
        out.push(Weights::load(root().join(f)).unwrap().config().clone());
    }
    let mut film = out[0].clone();
    let m = film.motion.as_mut().unwrap();
    m.denoiser.film = !m.denoiser.film;
    out.push(film);
    out
}

/// Every tensor name of those configs, with its numbers as `#`: `encoder.down.#.c1.weight`.
fn name_patterns() -> Vec<String> {
    let mut names: Vec<String> = configs()
        .iter()
        .flat_map(|c| c.expected_tensors())
        .map(|(n, _)| {
            n.split('.')
                .map(|p| {
                    if p.chars().all(|c| c.is_ascii_digit()) {
                        "#"
                    } else {
                        p
                    }
                })
                .collect::<Vec<_>>()
                .join(".")
        })
        .collect();
    names.sort();
    names.dedup();
    names
}

/// Whether `pattern` (with `*` for any text, from a `format!` hole) matches `text` whole; a `#`
/// in `text` stands for a number, which a `*` or digits match.
fn glob(pattern: &[u8], text: &[u8]) -> bool {
    match (pattern.first(), text.first()) {
        (None, None) => true,
        (Some(b'*'), _) => {
            glob(&pattern[1..], text) || (!text.is_empty() && glob(pattern, &text[1..]))
        }
        (Some(p), Some(b'#')) if p.is_ascii_digit() => {
            let digits = pattern.iter().take_while(|c| c.is_ascii_digit()).count();
            glob(&pattern[digits..], &text[1..])
        }
        (Some(p), Some(t)) if p == t => glob(&pattern[1..], &text[1..]),
        _ => false,
    }
}

/// The string literals of a Rust source, by line, outside comments; `format!` holes (`{…}`)
/// become `*`.
fn literals(source: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, line) in source.lines().enumerate() {
        if line.trim_start().starts_with("//") {
            continue;
        }
        let b = line.as_bytes();
        let mut i = 0;
        while i < b.len() {
            if b[i] == b'\'' && i + 2 < b.len() && b[i + 2] == b'\'' {
                i += 3; // a char literal such as '"'
                continue;
            }
            if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
                break;
            }
            if b[i] != b'"' {
                i += 1;
                continue;
            }
            let mut j = i + 1;
            let mut s = String::new();
            let mut hole = false;
            while j < b.len() && b[j] != b'"' {
                match b[j] {
                    b'\\' => j += 1,
                    b'{' if b.get(j + 1) == Some(&b'{') => {
                        s.push('{');
                        j += 1
                    }
                    b'{' => hole = true,
                    b'}' if hole => {
                        hole = false;
                        s.push('*')
                    }
                    c if !hole => s.push(c as char),
                    _ => {}
                }
                j += 1;
            }
            out.push((n + 1, s));
            i = j + 1;
        }
    }
    out
}

/// The literals of `source` that spell a tensor name, or the end of one from a dot on
/// (`c1.weight`, `*.in_proj_weight`), or a leaf name of its own (`y_mean`).
fn tensor_literals(source: &str, names: &[String]) -> Vec<(usize, String)> {
    let leaves: Vec<&str> = names
        .iter()
        .map(|n| n.rsplit('.').next().unwrap())
        .filter(|l| !["weight", "bias"].contains(l))
        .collect();
    literals(source)
        .into_iter()
        .filter(|(_, lit)| {
            // A literal that ends in a hole names a layer (a label such as `policy.net.{k}`),
            // not a tensor; `{name}.weight` is every op's label of its own buffers.
            if !lit.chars().any(|c| c.is_ascii_alphabetic())
                || lit.ends_with('*')
                || lit == "*.weight"
                || lit == "*.bias"
            {
                return false;
            }
            let p = lit.as_bytes();
            names.iter().any(|name| {
                glob(p, name.as_bytes())
                    || (lit.contains('.')
                        && name
                            .match_indices('.')
                            .any(|(i, _)| glob(p, &name.as_bytes()[i + 1..])))
            }) || leaves.contains(&lit.as_str())
        })
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Literals that spell a tensor name but are not one: (file, literal, why).
const NOT_TENSORS: [(&str, &str, &str); 1] = [(
    "lab/src/training/mod.rs",
    "mean_pose",
    "a key of the training shards' metadata",
)];

/// No source file but the manifest writes a tensor name (the tests, which build hostile files
/// by name, aside). The scan is checked on the manifest itself, where it must find every kind.
#[test]
fn every_tensor_name_is_written_in_the_manifest_alone() {
    let names = name_patterns();
    assert!(names.len() > 60, "{} name patterns", names.len());
    let own = tensor_literals(
        &std::fs::read_to_string(root().join(MANIFEST_FILE)).unwrap(),
        &names,
    );
    for expected in [
        "*.in_proj_weight",
        "*.in_proj_bias",
        "mean_pose",
        "schedule.alphas_cumprod",
        "policy_norm.y_std",
        "denoiser.t_emb.weight",
    ] {
        assert!(
            own.iter().any(|(_, l)| l == expected),
            "the scan does not see {expected:?} in the manifest: {own:?}"
        );
    }
    let mut files = Vec::new();
    for dir in [
        "engine",
        "lab",
        "navigation",
        "tools/cli",
        "python/src",
        "benches",
        "examples",
    ] {
        rust_files(&root().join(dir), &mut files);
    }
    assert!(files.len() > 100, "{} files", files.len());
    let mut found = Vec::new();
    for f in &files {
        if f.ends_with(MANIFEST_FILE) {
            continue;
        }
        let rel = f.strip_prefix(root()).unwrap();
        for (line, lit) in tensor_literals(&std::fs::read_to_string(f).unwrap(), &names) {
            if NOT_TENSORS
                .iter()
                .any(|(file, l, _)| rel == Path::new(file) && *l == lit)
            {
                continue;
            }
            found.push(format!("{}:{line}: {lit:?}", rel.display()));
        }
    }
    assert!(
        found.is_empty(),
        "tensor names outside the manifest:\n{}",
        found.join("\n")
    );
}

/// The scan itself: a literal name, a `format!` of a name's end, and a leaf are caught; a label
/// that only shares a module's name is not.
#[test]
fn the_name_scan_catches_what_it_should() {
    let names = name_patterns();
    let src = r#"
        let a = w.get("decoder.proj.bias");
        let b = format!("{name}.self_attn.out_proj.weight");
        let c = norm.get("y_mean");
        // w.get("mean_pose") in a comment is not code
        let d = Tensor::scratch(gpu, "denoiser.h", &[1]);
        let e = format!("{}latent", self.name);
        let f = expect_len(name, "weight", n, &[o]);
        let g = format!("policy.net.{}", 2 * k);
        let h = format!("{prefix}.c1.weight");
    "#;
    let hits: Vec<String> = tensor_literals(src, &names)
        .into_iter()
        .map(|(_, l)| l)
        .collect();
    assert_eq!(
        hits,
        [
            "decoder.proj.bias",
            "*.self_attn.out_proj.weight",
            "y_mean",
            "*.c1.weight"
        ],
        "{hits:?}"
    );
}

/// The manifest's JSON (what the exporter reads) lists the same tensors as validation, each
/// under one of the roots; the small tensors kept in f32 and the latent inputs are marked.
#[test]
fn the_manifest_json_is_the_tensor_list() {
    for cfg in configs() {
        let m = cfg.manifest();
        let json = m.to_json();
        let tensors = json["tensors"].as_array().unwrap();
        let listed: Vec<(String, Vec<usize>)> = tensors
            .iter()
            .map(|t| {
                (
                    t["name"].as_str().unwrap().to_string(),
                    serde_json::from_value(t["shape"].clone()).unwrap(),
                )
            })
            .collect();
        assert_eq!(listed, cfg.expected_tensors());
        let roots: Vec<&str> = json["roots"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap())
            .collect();
        assert_eq!(roots, ROOTS);
        for t in tensors {
            let name = t["name"].as_str().unwrap();
            let first = name.split('.').next().unwrap();
            assert!(ROOTS.contains(&first), "{name} is under no root");
            let small = ["schedule", "mean_pose", "policy_norm"].contains(&first);
            assert_eq!(t["keep_f32"].as_bool(), Some(small), "{name}");
            let latent = [
                "noisy_encoder",
                "noisy_path_encoder",
                "scene_encoder",
                "mean_pose",
            ]
            .contains(&first);
            assert_eq!(t["latent_input"].as_bool(), Some(latent), "{name}");
        }
        if let Some(motion) = &m.motion {
            let n = motion.latent_inputs().len();
            assert!(n > 4, "{n} latent inputs");
        }
    }
}
