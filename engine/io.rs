//! Bounded reading of user files: every loader of the crate reads through here, so that a file
//! (or a gzip / zip member inside it) can never make the process allocate more than a stated
//! limit, whatever sizes its headers declare.
//!
//! The limit is [`DEFAULT_MAX_INPUT_BYTES`] (1 GiB) of file or decompressed bytes per file,
//! changed process-wide with [`set_max_input_bytes`] (the CLI's `--max-input-mb`). Parsers
//! then bound every count they read by the bytes actually present before they allocate.

use std::io::Read;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// The default limit on the bytes of one input file, after decompression: 1 GiB.
pub const DEFAULT_MAX_INPUT_BYTES: u64 = 1 << 30;

static MAX_INPUT_BYTES: AtomicU64 = AtomicU64::new(DEFAULT_MAX_INPUT_BYTES);

/// The current limit on the bytes of one input file (after decompression).
pub fn max_input_bytes() -> u64 {
    MAX_INPUT_BYTES.load(Ordering::Relaxed)
}

/// Change the limit on the bytes of one input file (after decompression), process-wide.
pub fn set_max_input_bytes(bytes: u64) {
    MAX_INPUT_BYTES.store(bytes.max(1), Ordering::Relaxed);
}

/// Read at most `limit` bytes from `reader`; more is an error naming `what` and the limit.
pub fn read_limited(reader: impl Read, limit: u64, what: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    reader
        .take(limit.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| format!("{what}: {e}"))?;
    if out.len() as u64 > limit {
        return Err(format!(
            "{what} is larger than the input limit of {} (raise it with --max-input-mb)",
            human_bytes(limit)
        ));
    }
    Ok(out)
}

/// Decompress gzip bytes, at most [`max_input_bytes`] of output.
pub fn gunzip(bytes: &[u8]) -> Result<Vec<u8>, String> {
    read_limited(
        flate2::read::GzDecoder::new(bytes),
        max_input_bytes(),
        "the gzip stream",
    )
}

/// Whether bytes start with the gzip magic.
pub fn is_gzip(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0x1f, 0x8b])
}

/// A file's bytes (at most [`max_input_bytes`]), gzip-decompressed when they are gzip (also
/// bounded). Errors are plain messages without the file name (the caller's error type adds it).
pub fn read_file(path: &Path) -> Result<Vec<u8>, String> {
    let limit = max_input_bytes();
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    if let Ok(meta) = file.metadata() {
        if meta.is_dir() {
            return Err("is a folder, not a file".into());
        }
        if meta.len() > limit {
            return Err(format!(
                "{} is larger than the input limit of {} (raise it with --max-input-mb)",
                human_bytes(meta.len()),
                human_bytes(limit)
            ));
        }
    }
    let bytes = read_limited(file, limit, "the file")?;
    if is_gzip(&bytes) {
        gunzip(&bytes)
    } else {
        Ok(bytes)
    }
}

/// `n` bytes for people: `12.3 MB`.
pub fn human_bytes(n: u64) -> String {
    if n >= 1 << 30 {
        format!("{:.1} GiB", n as f64 / (1u64 << 30) as f64)
    } else if n >= 1 << 20 {
        format!("{:.1} MiB", n as f64 / (1u64 << 20) as f64)
    } else {
        format!("{n} bytes")
    }
}

/// `a × b × …` with overflow checking: `None` when the product does not fit a `usize`.
pub fn checked_product(dims: &[usize]) -> Option<usize> {
    dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limited_read_refuses_more_than_the_limit() {
        assert_eq!(
            read_limited(&[1u8, 2, 3][..], 3, "x").unwrap(),
            vec![1, 2, 3]
        );
        let e = read_limited(&[1u8, 2, 3, 4][..], 3, "x").unwrap_err();
        assert!(e.contains("input limit"), "{e}");
    }

    #[test]
    fn checked_product_overflows_to_none() {
        assert_eq!(checked_product(&[2, 3, 4]), Some(24));
        assert_eq!(checked_product(&[usize::MAX, 2]), None);
        assert_eq!(checked_product(&[]), Some(1));
    }
}
