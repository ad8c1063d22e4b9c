//! What produced a result: recorded in every JSON a command writes.

use std::path::Path;

use sha2::{Digest, Sha256};

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a file's bytes, hex.
pub fn sha256_file(path: &Path) -> Option<String> {
    std::fs::read(path).ok().map(|b| hex(&Sha256::digest(&b)))
}

/// SHA-256 of a file's content, hex: of the decompressed bytes for a `.gz` file, so that a
/// weights file and its gzipped copy have the same digest.
pub fn sha256_content(path: &Path) -> Option<String> {
    humanflow::io::read_file(path)
        .ok()
        .map(|b| hex(&Sha256::digest(&b)))
}

/// A motion-weights file's digests (of the file and of its content), read once per command, to
/// check policies against with [`check_policy_motion_record`].
pub struct MotionDigests<'a> {
    path: &'a Path,
    file: Option<String>,
    content: Option<String>,
}

impl<'a> MotionDigests<'a> {
    /// Read `path` and digest it.
    pub fn of(path: &'a Path) -> Self {
        MotionDigests {
            path,
            file: sha256_file(path),
            content: sha256_content(path),
        }
    }
}

/// The motion model a policy file says it was trained on: the digests its training record
/// gives under `data.motion_weights` (written by `tools/train/train_policy.py` from the
/// manifests of `make-policy-data`), content first. `None` where the record has none (no
/// record, another trainer, or data from before the manifests named it).
fn policy_motion_digests(
    policy: &humanflow::weights::Weights,
) -> Option<(Option<String>, Option<String>)> {
    let training: serde_json::Value = serde_json::from_str(policy.training()?).ok()?;
    let m = training.get("data")?.get("motion_weights")?;
    let get = |k: &str| m.get(k).and_then(|v| v.as_str()).map(str::to_string);
    let (content, file) = (get("content_sha256"), get("sha256"));
    (content.is_some() || file.is_some()).then_some((content, file))
}

/// Refuse to fly `policy` (read from `policy_path`) on the motion model `motion` when the
/// policy's training record names another one: the latents of two motion models of the same
/// shapes differ, and the shape check (`PolicyConfig::motion_problems`) cannot see it. Where the
/// record names none, say so on stderr and go on.
pub fn check_policy_motion_record(
    policy: &humanflow::weights::Weights,
    policy_path: &Path,
    motion: &MotionDigests,
) -> Result<(), String> {
    let Some((content, file)) = policy_motion_digests(policy) else {
        eprintln!(
            "note: {} does not say which motion weights its training data came from, so it is not \
             checked against {} beyond the latents' shapes",
            policy_path.display(),
            motion.path.display()
        );
        return Ok(());
    };
    if file.is_some() && file == motion.file {
        return Ok(());
    }
    match (&content, &motion.content) {
        (Some(a), Some(b)) if a == b => return Ok(()),
        (Some(_), Some(_)) => {}
        _ => {
            // Only the file digest is recorded: another file may hold the same weights (say,
            // decompressed), so say so and go on.
            eprintln!(
                "warning: {} was trained on data of the motion weights file with SHA-256 {}, and {} \
                 is another file; its content cannot be compared (the record has no content digest)",
                policy_path.display(),
                file.as_deref().unwrap_or("?"),
                motion.path.display()
            );
            return Ok(());
        }
    }
    let short = |d: &Option<String>| {
        d.as_deref()
            .map_or("?".to_string(), |d| d[..d.len().min(12)].to_string())
    };
    Err(format!(
        "{} was trained on the latents of the motion weights with SHA-256 {} (content) / {} (file), \
         but {} is {} / {}: pass the motion weights it was trained with (--weights), or train a \
         policy on these with make-policy-data",
        policy_path.display(),
        short(&content),
        short(&file),
        motion.path.display(),
        short(&motion.content),
        short(&motion.file),
    ))
}

/// Path, SHA-256, config digest and training record of a weights file.
pub fn weights(path: &Path) -> serde_json::Value {
    let (config_digest, training) = match humanflow::weights::Weights::load(path) {
        Ok(w) => (
            w.metadata("config")
                .map(|c| hex(&Sha256::digest(c.as_bytes()))[..16].to_string()),
            w.training()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(t).ok()),
        ),
        Err(_) => (None, None),
    };
    serde_json::json!({
        "path": path.display().to_string(),
        "sha256": sha256_file(path),
        "content_sha256": sha256_content(path),
        "config_digest": config_digest,
        "training": training,
    })
}

/// Crate version and adapter.
pub fn engine(gpu: &humanflow::Gpu) -> serde_json::Value {
    serde_json::json!({
        "version": env!("CARGO_PKG_VERSION"),
        "adapter": gpu.adapter_name(),
    })
}

/// The command line.
pub fn command() -> Vec<String> {
    std::env::args().collect()
}
