//! PCD point clouds (ascii, binary and binary_compressed/LZF), x y z fields as float32.

use std::path::Path;

/// A problem reading a PCD file.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct PcdError {
    /// File.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

/// The largest output LZF can make per input byte: a 3-byte back-reference copies 264 bytes.
pub const LZF_MAX_RATIO: usize = 88;

/// LZF decompression (the format PCL's binary_compressed uses). `expected` is the size the
/// header declares; it is checked against what the input can possibly produce before
/// anything is allocated.
pub fn lzf_decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    if expected > input.len().saturating_mul(LZF_MAX_RATIO) {
        return Err(format!(
            "LZF header declares {expected} bytes, more than {} compressed bytes can hold",
            input.len()
        ));
    }
    let mut out = Vec::with_capacity(expected);
    let mut i = 0;
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            let n = ctrl + 1;
            let lit = input
                .get(i..i + n)
                .ok_or("LZF literal runs past the input")?;
            out.extend_from_slice(lit);
            i += n;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(i).ok_or("LZF length byte missing")? as usize;
                i += 1;
            }
            let back =
                ((ctrl & 0x1f) << 8) + *input.get(i).ok_or("LZF offset byte missing")? as usize + 1;
            i += 1;
            if back > out.len() {
                return Err(format!("LZF back-reference {back} before the start"));
            }
            let start = out.len() - back;
            for k in 0..len + 2 {
                let b = out[start + k];
                out.push(b);
            }
        }
        if out.len() > expected {
            return Err(format!(
                "LZF output exceeds the {expected} bytes the header says"
            ));
        }
    }
    if out.len() != expected {
        return Err(format!(
            "LZF gave {} bytes, the header says {expected}",
            out.len()
        ));
    }
    Ok(out)
}

/// The points of a PCD file: every point with finite x, y, z, and how many points were left out
/// because a coordinate was NaN or infinite (PCL's organized clouds mark "no return" with NaN).
#[derive(Debug, Clone, Default)]
pub struct Cloud {
    /// Points with finite coordinates, in file order.
    pub points: Vec<[f32; 3]>,
    /// Points of the file left out for a non-finite coordinate.
    pub non_finite: usize,
}

impl Cloud {
    fn push(&mut self, p: [f32; 3]) {
        if p.iter().all(|c| c.is_finite()) {
            self.points.push(p);
        } else {
            self.non_finite += 1;
        }
    }
}

fn parse_list(key: &str, rest: &[String]) -> Result<Vec<usize>, String> {
    rest.iter()
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("{key} entry {s:?} is not a count"))
        })
        .collect()
}

/// Read the x, y, z of every point (ascii, binary or binary_compressed). Every size the
/// header declares is checked against the bytes present; points with a non-finite
/// coordinate are left out and counted ([`Cloud::non_finite`]).
pub fn read_points(path: impl AsRef<Path>) -> Result<Cloud, PcdError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let err = |m: String| PcdError {
        file: file.clone(),
        message: m,
    };
    let bytes = crate::io::read_file(path).map_err(&err)?;
    parse(&bytes).map_err(err)
}

/// Parse the bytes of a PCD file (see [`read_points`]).
pub fn parse(bytes: &[u8]) -> Result<Cloud, String> {
    let mut fields: Vec<String> = Vec::new();
    let (mut sizes, mut types, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    let mut points: Option<usize> = None;
    let (mut width, mut height) = (None, None);
    let mut pos = 0;
    let data_kind;
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .ok_or("header ends before DATA")?
            + pos;
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_string();
        pos = end + 1;
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        let mut t = line.split_whitespace();
        let key = t.next().unwrap_or("");
        let rest: Vec<String> = t.map(String::from).collect();
        let count = |rest: &[String]| -> Result<usize, String> {
            match rest {
                [n] => n.parse().map_err(|_| format!("{key} {n:?} is not a count")),
                _ => Err(format!("{key} needs one count, found {rest:?}")),
            }
        };
        match key {
            "FIELDS" => fields = rest,
            "SIZE" => sizes = parse_list(key, &rest)?,
            "TYPE" => types = rest,
            "COUNT" => counts = parse_list(key, &rest)?,
            "WIDTH" => width = Some(count(&rest)?),
            "HEIGHT" => height = Some(count(&rest)?),
            "POINTS" => points = Some(count(&rest)?),
            "DATA" => {
                data_kind = rest.first().cloned().unwrap_or_default();
                break;
            }
            _ => {}
        }
    }
    if counts.is_empty() {
        counts = vec![1; fields.len()];
    }
    if fields.is_empty() {
        return Err("no FIELDS".into());
    }
    if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
        return Err(format!("FIELDS {fields:?} disagree with SIZE/TYPE/COUNT"));
    }
    if let Some((f, s)) = fields
        .iter()
        .zip(&sizes)
        .find(|(_, s)| ![1, 2, 4, 8].contains(*s))
    {
        return Err(format!("field {f}: SIZE {s} is not 1, 2, 4 or 8"));
    }
    if let Some((f, c)) = fields
        .iter()
        .zip(&counts)
        .find(|(_, c)| **c == 0 || **c > 1 << 16)
    {
        return Err(format!("field {f}: COUNT {c} is not in 1..=65536"));
    }
    let from_dims = match (width, height) {
        (Some(w), Some(h)) => Some(
            w.checked_mul(h)
                .ok_or_else(|| format!("WIDTH {w} × HEIGHT {h} overflows"))?,
        ),
        (Some(w), None) => Some(w),
        _ => None,
    };
    let points = match (points, from_dims) {
        (Some(p), Some(d)) if p != d => {
            return Err(format!("POINTS {p} disagrees with WIDTH × HEIGHT = {d}"))
        }
        (Some(p), _) => p,
        (None, Some(d)) => d,
        (None, None) => return Err("no POINTS (nor WIDTH)".into()),
    };
    let xyz: Vec<usize> = ["x", "y", "z"]
        .iter()
        .map(|n| {
            fields
                .iter()
                .position(|f| f == n)
                .ok_or_else(|| format!("no {n} field"))
        })
        .collect::<Result<_, _>>()?;
    for &f in &xyz {
        if sizes[f] != 4 || types[f] != "F" || counts[f] != 1 {
            return Err(format!("field {} must be one float32", fields[f]));
        }
    }
    // Sizes ≤ 8 and counts ≤ 65536 per field: these sums cannot overflow for any sane number of
    // fields, and the header line bounds the number of fields.
    let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
    let values_per_point: usize = counts.iter().sum();
    let offsets: Vec<usize> = (0..fields.len())
        .map(|f| {
            sizes[..f]
                .iter()
                .zip(&counts[..f])
                .map(|(s, c)| s * c)
                .sum()
        })
        .collect();
    let f32_at = |b: &[u8], o: usize| f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    let body = &bytes[pos..];
    let needed = points.checked_mul(stride);
    let mut out = Cloud::default();
    match data_kind.as_str() {
        "ascii" => {
            // A point needs at least one character and a separator per value.
            if points > body.len() / (2 * values_per_point).max(1) + 1 {
                return Err(format!(
                    "POINTS {points} cannot fit in {} bytes of ascii data",
                    body.len()
                ));
            }
            out.points.reserve(points);
            let text = String::from_utf8_lossy(body);
            for (n, line) in text.lines().filter(|l| !l.trim().is_empty()).enumerate() {
                if n >= points {
                    return Err(format!(
                        "more point lines than the POINTS {points} declared"
                    ));
                }
                let v: Vec<f32> = line
                    .split_whitespace()
                    .map(|s| {
                        s.parse()
                            .map_err(|_| format!("point {n}: {s:?} is not a number"))
                    })
                    .collect::<Result<_, _>>()?;
                if v.len() != values_per_point {
                    return Err(format!(
                        "point {n}: {} values, the header has {values_per_point}",
                        v.len()
                    ));
                }
                let at = |f: usize| v[counts[..f].iter().sum::<usize>()];
                out.push([at(xyz[0]), at(xyz[1]), at(xyz[2])]);
            }
        }
        "binary" => {
            let needed =
                needed.ok_or_else(|| format!("POINTS {points} × {stride} bytes overflows"))?;
            if body.len() != needed {
                return Err(format!(
                    "{} bytes of points, POINTS {points} × {stride} bytes needs {needed}",
                    body.len()
                ));
            }
            out.points.reserve(points);
            for p in 0..points {
                let at = |f: usize| f32_at(body, p * stride + offsets[f]);
                out.push([at(xyz[0]), at(xyz[1]), at(xyz[2])]);
            }
        }
        "binary_compressed" => {
            if body.len() < 8 {
                return Err("compressed block header missing".into());
            }
            let csize = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
            let usize_ = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as usize;
            let needed =
                needed.ok_or_else(|| format!("POINTS {points} × {stride} bytes overflows"))?;
            if usize_ != needed {
                return Err(format!(
                    "the compressed block holds {usize_} bytes, POINTS {points} × {stride} bytes needs {needed}"
                ));
            }
            let comp = body.get(8..8 + csize).ok_or_else(|| {
                format!(
                    "compressed block of {csize} bytes truncated to {}",
                    body.len() - 8
                )
            })?;
            let raw = lzf_decompress(comp, usize_)?;
            // Decompressed data is field-major: every point's field 0, then field 1, …
            let field_start = |f: usize| offsets[f] * points;
            out.points.reserve(points);
            for p in 0..points {
                out.push([
                    f32_at(&raw, field_start(xyz[0]) + 4 * p),
                    f32_at(&raw, field_start(xyz[1]) + 4 * p),
                    f32_at(&raw, field_start(xyz[2]) + 4 * p),
                ]);
            }
        }
        other => {
            return Err(format!(
                "DATA {other:?} is not ascii, binary or binary_compressed"
            ))
        }
    }
    let read = out.points.len() + out.non_finite;
    if read != points {
        return Err(format!("{read} points read, POINTS says {points}"));
    }
    Ok(out)
}
