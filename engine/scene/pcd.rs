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

/// LZF decompression (the format PCL's binary_compressed uses).
pub fn lzf_decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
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
    }
    if out.len() != expected {
        return Err(format!(
            "LZF gave {} bytes, the header says {expected}",
            out.len()
        ));
    }
    Ok(out)
}

/// Read the x, y, z of every point.
pub fn read_points(path: impl AsRef<Path>) -> Result<Vec<[f32; 3]>, PcdError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let err = |m: String| PcdError {
        file: file.clone(),
        message: m,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let mut fields: Vec<String> = Vec::new();
    let (mut sizes, mut types, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    let mut points = 0usize;
    let mut pos = 0;
    let data_kind;
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| err("header ends before DATA".into()))?
            + pos;
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_string();
        pos = end + 1;
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        let mut t = line.split_whitespace();
        let key = t.next().unwrap_or("");
        let rest: Vec<String> = t.map(String::from).collect();
        match key {
            "FIELDS" => fields = rest,
            "SIZE" => {
                sizes = rest
                    .iter()
                    .map(|s| s.parse::<usize>().unwrap_or(0))
                    .collect()
            }
            "TYPE" => types = rest,
            "COUNT" => {
                counts = rest
                    .iter()
                    .map(|s| s.parse::<usize>().unwrap_or(0))
                    .collect()
            }
            "POINTS" => {
                points = rest
                    .first()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| err("bad POINTS".into()))?
            }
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
    if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
        return Err(err(format!(
            "FIELDS {fields:?} disagree with SIZE/TYPE/COUNT"
        )));
    }
    let xyz: Vec<usize> = ["x", "y", "z"]
        .iter()
        .map(|n| {
            fields
                .iter()
                .position(|f| f == n)
                .ok_or_else(|| err(format!("no {n} field")))
        })
        .collect::<Result<_, _>>()?;
    for &f in &xyz {
        if sizes[f] != 4 || types[f] != "F" || counts[f] != 1 {
            return Err(err(format!("field {} must be one float32", fields[f])));
        }
    }
    let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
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
    let mut out = Vec::with_capacity(points);
    match data_kind.as_str() {
        "ascii" => {
            for (n, line) in String::from_utf8_lossy(body)
                .lines()
                .filter(|l| !l.trim().is_empty())
                .enumerate()
            {
                let v: Vec<f32> = line
                    .split_whitespace()
                    .map(|s| {
                        s.parse()
                            .map_err(|_| err(format!("point {n}: {s:?} is not a number")))
                    })
                    .collect::<Result<_, _>>()?;
                out.push([v[xyz[0]], v[xyz[1]], v[xyz[2]]]);
            }
        }
        "binary" => {
            if body.len() < points * stride {
                return Err(err(format!(
                    "{} bytes of points, {} needed",
                    body.len(),
                    points * stride
                )));
            }
            for p in 0..points {
                let at = |f: usize| f32_at(body, p * stride + offsets[f]);
                out.push([at(xyz[0]), at(xyz[1]), at(xyz[2])]);
            }
        }
        "binary_compressed" => {
            if body.len() < 8 {
                return Err(err("compressed block header missing".into()));
            }
            let csize = u32::from_le_bytes(body[0..4].try_into().unwrap()) as usize;
            let usize_ = u32::from_le_bytes(body[4..8].try_into().unwrap()) as usize;
            let comp = body
                .get(8..8 + csize)
                .ok_or_else(|| err("compressed block truncated".into()))?;
            let raw = lzf_decompress(comp, usize_).map_err(err)?;
            // Decompressed data is field-major: every point's field 0, then field 1, …
            let field_start = |f: usize| offsets[f] * points;
            if raw.len() < points * stride {
                return Err(err("decompressed data too short".into()));
            }
            for p in 0..points {
                out.push([
                    f32_at(&raw, field_start(xyz[0]) + 4 * p),
                    f32_at(&raw, field_start(xyz[1]) + 4 * p),
                    f32_at(&raw, field_start(xyz[2]) + 4 * p),
                ]);
            }
        }
        other => {
            return Err(err(format!(
                "DATA {other:?} is not ascii, binary or binary_compressed"
            )))
        }
    }
    if out.len() != points {
        return Err(err(format!(
            "{} points read, POINTS says {points}",
            out.len()
        )));
    }
    Ok(out)
}
