//! Plain joint files: `.npy` of `[T, 22, 3]` (float32 or float64, C order), or `.npz` holding
//! such an array under `joints` (or as its only array), for users who compute SMPL joints from
//! AMASS with their own body model. Positions are metres, z up, in SMPL joint order; the rate
//! is given by the caller (or an `fps` / `mocap_framerate` scalar in the `.npz`).

use std::io::Read;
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

/// Joints read from a file.
#[derive(Debug, Clone)]
pub struct JointsFile {
    /// `[T][22][3]`.
    pub frames: Vec<Frame>,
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
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(err(format!("unsupported .npy version {v}"))),
    };
    let header = std::str::from_utf8(
        bytes
            .get(start..start + hlen)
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
    let n: usize = shape.iter().product();
    let data = &bytes[start + hlen..];
    let values: Vec<f64> = match descr {
        "<f4" => {
            if data.len() < 4 * n {
                return Err(err(format!(
                    "{} bytes of data for {n} float32 values",
                    data.len()
                )));
            }
            data.chunks_exact(4)
                .take(n)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
                .collect()
        }
        "<f8" => {
            if data.len() < 8 * n {
                return Err(err(format!(
                    "{} bytes of data for {n} float64 values",
                    data.len()
                )));
            }
            data.chunks_exact(8)
                .take(n)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect()
        }
        other => {
            return Err(err(format!(
                "dtype {other:?}: expected little-endian float32 (<f4) or float64 (<f8)"
            )))
        }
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
                if !x.is_finite() {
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

impl JointsFile {
    /// Read a `.npy` or `.npz` file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, JointsFileError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let err = |m: String| JointsFileError {
            file: file.clone(),
            message: m,
        };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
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
                let mut b = Vec::new();
                zip.by_name(name)
                    .map_err(|e| err(e.to_string()))?
                    .read_to_end(&mut b)
                    .map_err(|e| err(e.to_string()))?;
                Ok(b)
            };
            let (shape, v) = parse_npy(&format!("{file}:{pick}"), &read(&pick)?)?;
            let mut fps = None;
            for key in ["fps.npy", "mocap_framerate.npy"] {
                if names.iter().any(|n| n == key) {
                    let (_, f) = parse_npy(&format!("{file}:{key}"), &read(key)?)?;
                    fps = f.first().copied();
                }
            }
            Ok(JointsFile {
                frames: frames_of(&format!("{file}:{pick}"), &shape, &v)?,
                fps,
            })
        } else {
            let (shape, v) = parse_npy(&file, &bytes)?;
            Ok(JointsFile {
                frames: frames_of(&file, &shape, &v)?,
                fps: None,
            })
        }
    }

    /// Resample to 10 fps by linear interpolation from `fps`.
    pub fn resampled(&self, fps: f64) -> Vec<Frame> {
        if self.frames.is_empty() || fps <= 0.0 {
            return Vec::new();
        }
        let duration = (self.frames.len() - 1) as f64 / fps;
        let n = (duration * super::clip::FPS + 1e-6).floor() as usize + 1;
        (0..n)
            .map(|k| {
                let s = k as f64 / super::clip::FPS * fps;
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
