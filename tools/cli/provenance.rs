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
