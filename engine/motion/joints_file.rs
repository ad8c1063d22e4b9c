//! Plain joint files: `.npy` of `[T, 22, 3]` (float32 or float64, C order), or `.npz` holding
//! such an array under `joints` (or as its only array), for users who compute SMPL joints from
//! AMASS with their own body model. Positions are metres, z up, in SMPL joint order; the rate
//! is given by the caller (or an `fps` / `mocap_framerate` scalar in the `.npz`).

use std::path::Path;

use super::skeleton::J;
use super::window::Frame;

/// A problem with a joints file.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct JointsFileError {
    /// File.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

/// Joints read from a file. A joint with a NaN coordinate is unobserved (its entries are NaN
/// in `frames` and false in `visible`); infinities are errors. An `.npz` may also hold a
/// `mask` array `[T, 22]` (nonzero = observed), which is combined with the NaNs.
#[derive(Debug, Clone)]
pub struct JointsFile {
    /// `[T][22][3]`.
    pub frames: Vec<Frame>,
    /// Which joints are observed, `[T][22]`.
    pub visible: Vec<[bool; J]>,
    /// Frames per second, when the file says.
    pub fps: Option<f64>,
}

fn parse_npy(file: &str, bytes: &[u8]) -> Result<(Vec<usize>, Vec<f64>), JointsFileError> {
    let err = |m: String| JointsFileError {
        file: file.into(),
        message: m,
    };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(err("not a .npy array (no \\x93NUMPY magic)".into()));
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(err(format!("unsupported .npy version {v}"))),
    };
    let header = std::str::from_utf8(
        bytes
            .get(start..start.saturating_add(hlen))
            .ok_or_else(|| err("truncated header".into()))?,
    )
    .map_err(|_| err("header is not text".into()))?;
    let field = |key: &str| -> Option<&str> {
        let i = header.find(&format!("'{key}'"))? + key.len() + 2;
        let rest = header[i..].trim_start().strip_prefix(':')?.trim_start();
        Some(rest)
    };
    let descr = field("descr")
        .and_then(|r| r.split('\'').nth(1))
        .ok_or_else(|| err("header has no descr".into()))?;
    if field("fortran_order").is_some_and(|r| r.starts_with("True")) {
        return Err(err(
            "Fortran-ordered arrays are not supported; save with C order".into(),
        ));
    }
    let shape_text = field("shape")
        .and_then(|r| r.strip_prefix('('))
        .and_then(|r| r.split(')').next())
        .ok_or_else(|| err("header has no shape".into()))?;
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse()
                .map_err(|_| err(format!("shape entry {s:?} is not a number")))
        })
        .collect::<Result<_, _>>()?;
    let data = &bytes[start + hlen..];
    let width = match descr {
        "<f4" => 4,
        "<f8" => 8,
        other => {
            return Err(err(format!(
                "dtype {other:?}: expected little-endian float32 (<f4) or float64 (<f8)"
            )))
        }
    };
    // The declared shape is checked against the bytes present before anything is allocated.
    let n = crate::io::checked_product(&shape)
        .filter(|n| n.checked_mul(width).is_some())
        .ok_or_else(|| err(format!("shape {shape:?} overflows")))?;
    if data.len() != n * width {
        return Err(err(format!(
            "shape {shape:?} needs {} bytes of {descr} data, the file has {}",
            n * width,
            data.len()
        )));
    }
    let values: Vec<f64> = match width {
        4 => data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
            .collect(),
        _ => data
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect(),
    };
    Ok((shape, values))
}

fn frames_of(file: &str, shape: &[usize], v: &[f64]) -> Result<Vec<Frame>, JointsFileError> {
    if shape.len() != 3 || shape[1] != J || shape[2] != 3 {
        return Err(JointsFileError {
            file: file.into(),
            message: format!("shape {shape:?}, expected [T, {J}, 3]"),
        });
    }
    let mut out = Vec::with_capacity(shape[0]);
    for t in 0..shape[0] {
        let mut f = [[0.0; 3]; J];
        for (j, p) in f.iter_mut().enumerate() {
            for c in 0..3 {
                let x = v[(t * J + j) * 3 + c];
                if x.is_infinite() {
                    return Err(JointsFileError {
                        file: file.into(),
                        message: format!("frame {t}, joint {j}: non-finite value {x}"),
                    });
                }
                p[c] = x;
            }
        }
        out.push(f);
    }
    Ok(out)
}

fn visibility(frames: &[Frame]) -> Vec<[bool; J]> {
    frames
        .iter()
        .map(|f| std::array::from_fn(|j| f[j].iter().all(|c| c.is_finite())))
        .collect()
}

/// The slowest frame rate read (frames per second): slower is not motion capture, and
/// resampling it to 10 fps would multiply the frames without bound.
pub const MIN_FPS: f64 = 1.0;
/// The fastest frame rate read.
pub const MAX_FPS: f64 = 10_000.0;

/// One array of an `.npz` to write: name (without `.npy`), shape, values.
pub type NpzArray<'a> = (&'a str, Vec<usize>, &'a [f32]);

/// Write float32 arrays as an `.npz` (a zip of `.npy` files, as `numpy.savez` writes).
pub fn write_npz(path: &Path, arrays: &[NpzArray]) -> Result<(), JointsFileError> {
    use std::io::Write;
    let err = |m: String| JointsFileError {
        file: path.display().to_string(),
        message: m,
    };
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, shape, values) in arrays {
        let n: usize = shape.iter().product();
        if n != values.len() {
            return Err(err(format!(
                "array {name}: shape {shape:?} needs {n} values, got {}",
                values.len()
            )));
        }
        let dims = match shape.len() {
            1 => format!("({},)", shape[0]),
            _ => format!(
                "({})",
                shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {dims}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut bytes = Vec::with_capacity(10 + header.len() + 4 * n);
        bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        for v in values.iter() {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        zip.start_file(format!("{name}.npy"), opts)
            .map_err(|e| err(e.to_string()))?;
        zip.write_all(&bytes).map_err(|e| err(e.to_string()))?;
    }
    zip.finish().map_err(|e| err(e.to_string()))?;
    Ok(())
}

impl JointsFile {
    /// Read a `.npy` or `.npz` file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, JointsFileError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let err = |m: String| JointsFileError {
            file: file.clone(),
            message: m,
        };
        let bytes = crate::io::read_file(path).map_err(&err)?;
        Self::from_bytes(&file, bytes)
    }

    /// Parse the bytes of a `.npy` or `.npz` file; `file` names it in errors.
    pub fn from_bytes(file: &str, bytes: Vec<u8>) -> Result<Self, JointsFileError> {
        let file = file.to_string();
        let err = |m: String| JointsFileError {
            file: file.clone(),
            message: m,
        };
        if bytes.starts_with(b"PK") {
            let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
                .map_err(|e| err(format!("not a readable .npz: {e}")))?;
            let names: Vec<String> = zip.file_names().map(String::from).collect();
            let pick = if names.iter().any(|n| n == "joints.npy") {
                "joints.npy".to_string()
            } else if names.len() == 1 {
                names[0].clone()
            } else {
                return Err(err(format!("no `joints` array among {names:?}")));
            };
            let mut read = |name: &str| -> Result<Vec<u8>, JointsFileError> {
                let entry = zip.by_name(name).map_err(|e| err(e.to_string()))?;
                crate::io::read_limited(entry, crate::io::max_input_bytes(), name).map_err(err)
            };
            let (shape, v) = parse_npy(&format!("{file}:{pick}"), &read(&pick)?)?;
            let frames = frames_of(&format!("{file}:{pick}"), &shape, &v)?;
            let mut visible = visibility(&frames);
            if names.iter().any(|n| n == "mask.npy") {
                let (mshape, m) = parse_npy(&format!("{file}:mask.npy"), &read("mask.npy")?)?;
                if mshape != [frames.len(), J] {
                    return Err(err(format!(
                        "mask.npy has shape {mshape:?}, expected [{}, {J}] like the joints",
                        frames.len()
                    )));
                }
                for (t, row) in visible.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        let x = m[t * J + j];
                        if !x.is_finite() {
                            return Err(err(format!("mask.npy: frame {t}, joint {j}: {x}")));
                        }
                        *v &= x != 0.0;
                    }
                }
            }
            let mut fps = None;
            for key in ["fps.npy", "mocap_framerate.npy"] {
                if names.iter().any(|n| n == key) {
                    let (_, f) = parse_npy(&format!("{file}:{key}"), &read(key)?)?;
                    fps = f.first().copied();
                }
            }
            if let Some(f) = fps {
                if !(MIN_FPS..=MAX_FPS).contains(&f) {
                    return Err(err(format!("fps {f} must be in [{MIN_FPS}, {MAX_FPS}]")));
                }
            }
            Ok(JointsFile {
                frames,
                visible,
                fps,
            })
        } else {
            let (shape, v) = parse_npy(&file, &bytes)?;
            let frames = frames_of(&file, &shape, &v)?;
            Ok(JointsFile {
                visible: visibility(&frames),
                frames,
                fps: None,
            })
        }
    }

    /// Resample to 10 fps by linear interpolation from `fps`; a resampled joint is observed
    /// when both source frames it interpolates observe it (else NaN and unobserved).
    pub fn resampled_with_visibility(&self, fps: f64) -> (Vec<Frame>, Vec<[bool; J]>) {
        let masked = JointsFile {
            frames: self
                .frames
                .iter()
                .zip(&self.visible)
                .map(|(f, v)| std::array::from_fn(|j| if v[j] { f[j] } else { [f64::NAN; 3] }))
                .collect(),
            visible: self.visible.clone(),
            fps: self.fps,
        };
        let frames = masked.resampled(fps);
        let visible = visibility(&frames);
        (frames, visible)
    }

    /// Resample to 10 fps by linear interpolation from `fps` (an `fps` outside
    /// [`MIN_FPS`]..=[`MAX_FPS`], or no frames, gives no frames: callers check the rate).
    pub fn resampled(&self, fps: f64) -> Vec<Frame> {
        if self.frames.is_empty() || !(MIN_FPS..=MAX_FPS).contains(&fps) {
            return Vec::new();
        }
        let duration = (self.frames.len() - 1) as f64 / fps;
        let n = (duration * super::window::FPS + 1e-6).floor() as usize + 1;
        (0..n)
            .map(|k| {
                let s = k as f64 / super::window::FPS * fps;
                let i0 = (s + 1e-9).floor() as usize;
                let a = s - i0 as f64;
                let (f0, f1) = (
                    &self.frames[i0.min(self.frames.len() - 1)],
                    &self.frames[(i0 + 1).min(self.frames.len() - 1)],
                );
                let mut f = *f0;
                if a > 1e-6 {
                    for j in 0..J {
                        for c in 0..3 {
                            f[j][c] += (f1[j][c] - f0[j][c]) * a;
                        }
                    }
                }
                f
            })
            .collect()
    }
}
