//! Mutation fuzzing of every parser of user files (no GPU): weights and golden safetensors, BVH,
//! `.npy` / `.npz`, PCD (ascii, binary, binary_compressed), PLY (ascii, binary) and OBJ. Each
//! target starts from real files of the repository (and small generated ones), mutates them
//! with a fixed seed (byte flips, truncations, insertions, chunk copies, numbers swapped for
//! hostile ones: 0, -1, 2^32-1, 10^18, NaN…) and requires every input to parse or to fail with
//! an error — never a panic, never a hang.
//!
//! CI runs each target for `HUMANFLOW_FUZZ_SECONDS` (default 2) seconds; by hand, e.g.
//! `HUMANFLOW_FUZZ_SECONDS=600 cargo test --release --test engine fuzz -- --nocapture`, or a fixed count
//! with `HUMANFLOW_FUZZ_ITERS`. A failing input is written to `target/fuzz-failures/`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::{Duration, Instant};

use humanflow::motion::bvh::Bvh;
use humanflow::motion::joints_file::JointsFile;
use humanflow::scene::mesh::Mesh;
use humanflow::scene::pcd;
use humanflow::verify::Golden;
use humanflow::weights::Weights;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const HOSTILE_TEXT: &[&str] = &[
    "0",
    "-1",
    "1",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "1000000000000000000",
    "99999999999999999999999",
    "1e18",
    "1e308",
    "-1e308",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "0.0",
    "-0",
    "1e-300",
    "",
];

const HOSTILE_INT: &[u64] = &[
    0,
    1,
    0x7f,
    0xff,
    0xffff,
    0x7fff_ffff,
    0xffff_ffff,
    0x1_0000_0000,
    u64::MAX,
    u64::MAX / 2,
];

/// One mutation of `seed`.
fn mutate(rng: &mut Rng, seed: &[u8], text: bool) -> Vec<u8> {
    let mut b = seed.to_vec();
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        if b.is_empty() {
            b.push(rng.next() as u8);
        }
        // Headers are where sizes live: half the mutations land in the first 512 bytes.
        let hot = if rng.below(2) == 0 {
            b.len().min(512)
        } else {
            b.len()
        };
        let at = rng.below(hot);
        match rng.below(if text { 7 } else { 6 }) {
            0 => b[at] ^= 1 << rng.below(8),
            1 => b[at] = rng.next() as u8,
            2 => b.truncate(at),
            3 => {
                let n = 1 + rng.below(16);
                let ins: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                b.splice(at..at, ins);
            }
            4 => {
                let len = 1 + rng.below(64.min(b.len() - at));
                let chunk = b[at..at + len].to_vec();
                let to = rng.below(b.len());
                b.splice(to..to, chunk);
            }
            5 => {
                // A hostile little-endian integer over 4 or 8 bytes.
                let v = HOSTILE_INT[rng.below(HOSTILE_INT.len())].to_le_bytes();
                let w = if rng.below(2) == 0 { 4 } else { 8 };
                for k in 0..w {
                    if at + k < b.len() {
                        b[at + k] = v[k];
                    }
                }
            }
            _ => {
                // Swap a number token (a run of digits, signs, dots, e) for a hostile one.
                let is_num = |c: u8| c.is_ascii_digit() || c == b'.' || c == b'-' || c == b'e';
                let mut s = at;
                while s < b.len() && !b[s].is_ascii_digit() {
                    s += 1;
                }
                if s >= b.len() {
                    continue;
                }
                let mut e = s;
                while e < b.len() && is_num(b[e]) {
                    e += 1;
                }
                let mut s0 = s;
                while s0 > 0 && is_num(b[s0 - 1]) {
                    s0 -= 1;
                }
                let rep = HOSTILE_TEXT[rng.below(HOSTILE_TEXT.len())]
                    .as_bytes()
                    .to_vec();
                b.splice(s0..e, rep);
            }
        }
    }
    b
}

fn budget() -> (Option<u64>, Duration) {
    let iters = std::env::var("HUMANFLOW_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok());
    let secs: f64 = std::env::var("HUMANFLOW_FUZZ_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2.0);
    (iters, Duration::from_secs_f64(secs))
}

/// Fuzz one parser: `parse` returns Ok(_) or Err(message); a panic or a single input taking
/// over 10 s fails the test (the input is saved).
fn fuzz(name: &str, seeds: &[Vec<u8>], text: bool, parse: impl Fn(&[u8]) -> Result<(), String>) {
    assert!(!seeds.is_empty(), "{name}: no seed inputs");
    let (iters, time) = budget();
    let mut rng = Rng(name
        .bytes()
        .fold(0x5eed, |h, b| h.wrapping_mul(31) ^ b as u64));
    let start = Instant::now();
    let (mut n, mut errors) = (0u64, 0u64);
    // The seeds themselves must parse: a fuzz target whose seeds are refused tests nothing.
    for (i, s) in seeds.iter().enumerate() {
        if let Err(e) = parse(s) {
            panic!("{name}: seed {i} does not parse: {e}");
        }
    }
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut failure = None;
    loop {
        let done = match iters {
            Some(k) => n >= k,
            None => start.elapsed() >= time,
        };
        if done {
            break;
        }
        let seed = &seeds[rng.below(seeds.len())];
        let input = mutate(&mut rng, seed, text);
        let t0 = Instant::now();
        let r = catch_unwind(AssertUnwindSafe(|| parse(&input)));
        let slow = t0.elapsed() > Duration::from_secs(10);
        match r {
            Ok(Ok(())) => {}
            Ok(Err(_)) => errors += 1,
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                failure = Some((input, format!("panicked: {msg}")));
                break;
            }
        }
        if slow {
            failure = Some((input, format!("took {:?}", t0.elapsed())));
            break;
        }
        n += 1;
    }
    std::panic::set_hook(prev);
    if let Some((input, why)) = failure {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-failures");
        std::fs::create_dir_all(&dir).ok();
        let path = dir.join(format!("{name}-{n}.bin"));
        std::fs::write(&path, &input).ok();
        panic!(
            "{name}: input {n} {why}; saved to {} ({} bytes)",
            path.display(),
            input.len()
        );
    }
    eprintln!(
        "fuzz {name}: {n} inputs in {:.1} s ({errors} refused with an error, {} parsed), no panic",
        start.elapsed().as_secs_f64(),
        n - errors
    );
    assert!(n > 0, "{name}: no input was tried");
}

fn repo(p: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
    humanflow::io::read_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A short BVH (the first frames of the bundled clip), so that one parse is fast.
fn short_bvh() -> Vec<u8> {
    let text = String::from_utf8(repo(
        "examples/data/dataset-2_walk-turn-left_normal_022.bvh.gz",
    ))
    .unwrap();
    let motion = text.find("MOTION").unwrap();
    let (head, rest) = text.split_at(motion);
    let lines: Vec<&str> = rest.lines().collect();
    let frames = 12;
    let mut out = format!("{head}MOTION\nFrames: {frames}\n{}\n", lines[2]);
    for l in &lines[3..3 + frames] {
        out.push_str(l);
        out.push('\n');
    }
    out.into_bytes()
}

#[test]
fn fuzz_bvh() {
    let seeds = vec![short_bvh()];
    fuzz("bvh", &seeds, true, |b| {
        let text = String::from_utf8_lossy(b);
        Bvh::parse("fuzz.bvh", &text)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}

fn npy(shape: &[usize], values: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({},), }}",
        dims.join(", ")
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    for v in values {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

#[test]
fn fuzz_npy_npz() {
    let values: Vec<f32> = (0..4 * 22 * 3).map(|i| i as f32 * 0.01).collect();
    let seeds = vec![
        npy(&[4, 22, 3], &values),
        repo("tests/fixtures/joints/ramp_f32.npy"),
        repo("tests/fixtures/joints/ramp_30fps.npz"),
    ];
    fuzz("npy", &seeds, false, |b| {
        JointsFile::from_bytes("fuzz.npy", b.to_vec())
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}

fn pcd_header(points: usize, data: &str) -> String {
    format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    )
}

#[test]
fn fuzz_pcd() {
    let pts: Vec<[f32; 3]> = (0..40)
        .map(|i| [i as f32 * 0.1, (i % 7) as f32, 1.5])
        .collect();
    let mut ascii = pcd_header(pts.len(), "ascii");
    for p in &pts {
        ascii.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    let mut binary = pcd_header(pts.len(), "binary").into_bytes();
    for p in &pts {
        for c in p {
            binary.extend_from_slice(&c.to_le_bytes());
        }
    }
    // binary_compressed: field-major data as LZF literals (≤ 32 bytes each).
    let mut raw = Vec::new();
    for c in 0..3 {
        for p in &pts {
            raw.extend_from_slice(&p[c].to_le_bytes());
        }
    }
    let mut lzf = Vec::new();
    for chunk in raw.chunks(32) {
        lzf.push((chunk.len() - 1) as u8);
        lzf.extend_from_slice(chunk);
    }
    let mut compressed = pcd_header(pts.len(), "binary_compressed").into_bytes();
    compressed.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
    compressed.extend_from_slice(&(raw.len() as u32).to_le_bytes());
    compressed.extend_from_slice(&lzf);
    let seeds = vec![ascii.into_bytes(), binary, compressed];
    fuzz("pcd", &seeds, true, |b| pcd::parse(b).map(|_| ()));
}

fn ply_ascii() -> Vec<u8> {
    "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0.5\n3 0 1 2\n3 0 2 3\n"
        .as_bytes()
        .to_vec()
}

fn ply_binary() -> Vec<u8> {
    let mut b = "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
        .as_bytes()
        .to_vec();
    for v in [[0f32, 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.5]] {
        for c in v {
            b.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in [[0i32, 1, 2], [0, 2, 3]] {
        b.push(3);
        for i in f {
            b.extend_from_slice(&i.to_le_bytes());
        }
    }
    b
}

/// Parse a mesh as `Mesh::load` does, and sample its surface (the bounded step a huge extent
/// reaches).
fn mesh_check(m: Mesh) -> Result<(), String> {
    if let Some(t) = m
        .triangles
        .iter()
        .find(|t| t.iter().any(|&i| i as usize >= m.vertices.len()))
    {
        return Err(format!("triangle {t:?} indexes past the vertices"));
    }
    if m.vertices.iter().flatten().any(|c| !c.is_finite()) {
        return Err("non-finite vertex".into());
    }
    m.sample_surface(0.05).map(|_| ())
}

#[test]
fn fuzz_ply() {
    let seeds = vec![ply_ascii(), ply_binary()];
    fuzz("ply", &seeds, true, |b| mesh_check(Mesh::parse_ply(b)?));
}

#[test]
fn fuzz_obj() {
    let seeds = vec![
        b"# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0.5\nf 1 2 3\nf 1/1 3/3 4/4\nf -4 -2 -1\n"
            .to_vec(),
    ];
    fuzz("obj", &seeds, true, |b| {
        mesh_check(Mesh::parse_obj(&String::from_utf8_lossy(b))?)
    });
}

/// The small fixture's policy alone (its config without `motion`): a seed small enough that a
/// parse takes microseconds, so the header and config get most of the mutations.
fn policy_only_weights() -> Vec<u8> {
    let full = repo("tests/fixtures/small/model.safetensors");
    let st = safetensors::SafeTensors::deserialize(&full).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&full).unwrap();
    let mut meta = meta.metadata().clone().unwrap();
    let mut cfg: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    cfg.as_object_mut().unwrap().remove("motion");
    meta.insert("config".into(), cfg.to_string());
    let views: Vec<(String, safetensors::tensor::TensorView)> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| n.starts_with("policy"))
        .collect();
    safetensors::serialize(views, Some(meta)).unwrap()
}

#[test]
fn fuzz_weights() {
    let policy = policy_only_weights();
    // Mostly the small policy-only file; sometimes the whole small model.
    let mut seeds = vec![policy; 9];
    seeds.push(repo("tests/fixtures/small/model.safetensors"));
    fuzz("weights", &seeds, true, |b| {
        Weights::from_bytes("fuzz.safetensors", b)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}

#[test]
fn fuzz_golden() {
    let seeds = vec![repo("tests/fixtures/small/golden.safetensors")];
    fuzz("golden", &seeds, true, |b| {
        Golden::from_bytes("fuzz.safetensors", b)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}
