//! Triangle meshes from OBJ and PLY (ascii or binary little-endian) files, and surface sampling
//! for occupancy grids.

use std::path::Path;

/// A problem reading a mesh.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct MeshError {
    /// File.
    pub file: String,
    /// What is wrong (with the line where there is one).
    pub message: String,
}

/// The most surface points [`Mesh::sample_surface`] makes (20 M, 240 MB).
pub const MAX_SURFACE_SAMPLES: usize = 20_000_000;

/// A triangle mesh.
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Vertex positions.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

/// A PLY property: name, scalar type, and (count type, item type) for lists.
type PlyProperty = (String, String, Option<(String, String)>);
/// A PLY element: name, count, properties.
type PlyElement = (String, usize, Vec<PlyProperty>);

fn fan(face: &[u32], out: &mut Vec<[u32; 3]>) {
    for k in 1..face.len().saturating_sub(1) {
        out.push([face[0], face[k], face[k + 1]]);
    }
}

impl Mesh {
    /// Load an `.obj` or `.ply` file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MeshError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let err = |m: String| MeshError {
            file: file.clone(),
            message: m,
        };
        let bytes = crate::io::read_file(path).map_err(&err)?;
        let mesh = match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("obj") => Self::parse_obj(&String::from_utf8_lossy(&bytes)).map_err(err)?,
            Some("ply") => Self::parse_ply(&bytes).map_err(err)?,
            other => return Err(err(format!("unknown mesh extension {other:?} (obj, ply)"))),
        };
        if let Some((i, v)) = mesh
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| v.iter().any(|c| !c.is_finite()))
        {
            return Err(err(format!("vertex {i} is not finite: {v:?}")));
        }
        if let Some(t) = mesh
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= mesh.vertices.len()))
        {
            return Err(err(format!(
                "triangle {t:?} indexes past the {} vertices",
                mesh.vertices.len()
            )));
        }
        Ok(mesh)
    }

    /// Parse OBJ text: `v x y z` and `f a b c …` (any `a/b/c` form, 1-based or negative).
    pub fn parse_obj(text: &str) -> Result<Self, String> {
        let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
        for (n, line) in text.lines().enumerate() {
            let mut t = line.split_whitespace();
            match t.next() {
                Some("v") => {
                    let v: Vec<f32> = t
                        .take(3)
                        .map(|s| {
                            s.parse().map_err(|_| {
                                format!("line {}: vertex value {s:?} is not a number", n + 1)
                            })
                        })
                        .collect::<Result<_, _>>()?;
                    if v.len() != 3 {
                        return Err(format!("line {}: a vertex needs x y z", n + 1));
                    }
                    vertices.push([v[0], v[1], v[2]]);
                }
                Some("f") => {
                    let mut face = Vec::new();
                    for s in t {
                        let first = s.split('/').next().unwrap_or("");
                        let i: i64 = first.parse().map_err(|_| {
                            format!("line {}: face index {s:?} is not a number", n + 1)
                        })?;
                        let idx = if i > 0 {
                            i - 1
                        } else {
                            vertices.len() as i64 + i
                        };
                        if idx < 0 || idx >= vertices.len() as i64 {
                            return Err(format!("line {}: face index {i} names no vertex", n + 1));
                        }
                        face.push(idx as u32);
                    }
                    if face.len() < 3 {
                        return Err(format!("line {}: a face needs 3 vertices", n + 1));
                    }
                    fan(&face, &mut triangles);
                }
                _ => {}
            }
        }
        Ok(Mesh {
            vertices,
            triangles,
        })
    }

    /// Parse PLY: `element vertex` with float/double x y z, `element face` with a list of
    /// vertex indices; ascii or binary_little_endian.
    pub fn parse_ply(bytes: &[u8]) -> Result<Self, String> {
        let end = bytes
            .windows(10)
            .position(|w| w == b"end_header")
            .ok_or("no end_header")?;
        let header = String::from_utf8_lossy(&bytes[..end]);
        let mut body = end + 10;
        while body < bytes.len() && (bytes[body] == b'\r' || bytes[body] == b'\n') {
            body += 1;
            if bytes[body - 1] == b'\n' {
                break;
            }
        }
        let mut format = "";
        let mut elements: Vec<PlyElement> = Vec::new();
        for line in header.lines() {
            let t: Vec<&str> = line.split_whitespace().collect();
            match t.as_slice() {
                ["format", f, ..] => {
                    format = if *f == "ascii" {
                        "ascii"
                    } else if *f == "binary_little_endian" {
                        "le"
                    } else {
                        "other"
                    }
                }
                ["element", name, count] => elements.push((
                    name.to_string(),
                    count
                        .parse()
                        .map_err(|_| format!("bad element count {count:?}"))?,
                    Vec::new(),
                )),
                ["property", "list", ct, it, name] => elements
                    .last_mut()
                    .ok_or("property before element")?
                    .2
                    .push((
                        name.to_string(),
                        String::new(),
                        Some((ct.to_string(), it.to_string())),
                    )),
                ["property", ty, name] => elements
                    .last_mut()
                    .ok_or("property before element")?
                    .2
                    .push((name.to_string(), ty.to_string(), None)),
                _ => {}
            }
        }
        let size = |ty: &str| -> Result<usize, String> {
            Ok(match ty {
                "char" | "uchar" | "int8" | "uint8" => 1,
                "short" | "ushort" | "int16" | "uint16" => 2,
                "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
                "double" | "float64" => 8,
                other => return Err(format!("unknown PLY type {other:?}")),
            })
        };
        if format == "other" {
            return Err("only ascii and binary_little_endian PLY are read".into());
        }
        if format.is_empty() {
            return Err("no `format` line in the header".into());
        }
        // Every row of an element takes at least a byte per property (binary: its scalar sizes
        // and list counts; ascii: a character and a separator per value): counts that the bytes
        // present cannot hold are refused before anything is read or allocated.
        if let Some((_, _, props)) = elements.iter().find(|e| e.0 == "vertex") {
            for axis in ["x", "y", "z"] {
                if !props.iter().any(|p| p.0 == axis && p.2.is_none()) {
                    return Err(format!("element vertex has no scalar property {axis}"));
                }
            }
        }
        let mut min_bytes = 0usize;
        for (name, count, props) in &elements {
            if props.is_empty() && *count > 0 {
                return Err(format!(
                    "element {name} declares {count} rows but no properties"
                ));
            }
            let mut row = 0usize;
            for (_, ty, list) in props {
                row += if format == "ascii" {
                    2
                } else {
                    match list {
                        Some((ct, _)) => size(ct)?,
                        None => size(ty)?,
                    }
                };
            }
            min_bytes = count
                .checked_mul(row)
                .and_then(|b| b.checked_add(min_bytes))
                .ok_or_else(|| format!("element {name}: {count} rows overflow"))?;
        }
        let present = bytes.len() - body.min(bytes.len());
        if min_bytes > present + 1 {
            return Err(format!(
                "the header declares rows needing at least {min_bytes} bytes, the file has {present}"
            ));
        }
        let read_le = |b: &[u8], ty: &str| -> f64 {
            match ty {
                "char" | "int8" => b[0] as i8 as f64,
                "uchar" | "uint8" => b[0] as f64,
                "short" | "int16" => i16::from_le_bytes([b[0], b[1]]) as f64,
                "ushort" | "uint16" => u16::from_le_bytes([b[0], b[1]]) as f64,
                "int" | "int32" => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
                "uint" | "uint32" => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
                "float" | "float32" => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
                _ => f64::from_le_bytes(b[..8].try_into().unwrap()),
            }
        };
        let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
        let mut tokens = String::from_utf8_lossy(&bytes[body..]).into_owned();
        let mut ascii = tokens
            .split_whitespace()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .into_iter();
        if format != "ascii" {
            tokens.clear();
        }
        let mut pos = body;
        for (name, count, props) in &elements {
            for e in 0..*count {
                let mut xyz = [0f64; 3];
                let mut face = Vec::new();
                for (pname, ty, list) in props {
                    if let Some((ct, it)) = list {
                        let n = if format == "ascii" {
                            ascii
                                .next()
                                .ok_or("PLY ends early")?
                                .parse::<usize>()
                                .map_err(|_| "bad list count")?
                        } else {
                            let s = size(ct)?;
                            let v = read_le(bytes.get(pos..pos + s).ok_or("PLY ends early")?, ct)
                                as usize;
                            pos += s;
                            v
                        };
                        for _ in 0..n {
                            let v = if format == "ascii" {
                                ascii
                                    .next()
                                    .ok_or("PLY ends early")?
                                    .parse::<f64>()
                                    .map_err(|_| "bad index")?
                            } else {
                                let s = size(it)?;
                                let v =
                                    read_le(bytes.get(pos..pos + s).ok_or("PLY ends early")?, it);
                                pos += s;
                                v
                            };
                            if pname == "vertex_indices" || pname == "vertex_index" {
                                if !(v >= 0.0 && v <= u32::MAX as f64 && v.fract() == 0.0) {
                                    return Err(format!(
                                        "{name} {e}: vertex index {v} is not a non-negative integer"
                                    ));
                                }
                                face.push(v as u32);
                            }
                        }
                    } else {
                        let v = if format == "ascii" {
                            ascii
                                .next()
                                .ok_or("PLY ends early")?
                                .parse::<f64>()
                                .map_err(|_| format!("{name} {e}: {pname} is not a number"))?
                        } else {
                            let s = size(ty)?;
                            let v = read_le(bytes.get(pos..pos + s).ok_or("PLY ends early")?, ty);
                            pos += s;
                            v
                        };
                        if name == "vertex" {
                            match pname.as_str() {
                                "x" => xyz[0] = v,
                                "y" => xyz[1] = v,
                                "z" => xyz[2] = v,
                                _ => {}
                            }
                        }
                    }
                }
                if name == "vertex" {
                    vertices.push(xyz.map(|v| v as f32));
                } else if name == "face" {
                    fan(&face, &mut triangles);
                }
            }
        }
        Ok(Mesh {
            vertices,
            triangles,
        })
    }

    /// Points on the surface, at most `spacing` apart along each triangle's edges (for
    /// occupancy grids and the ESDF). A mesh that would need more than
    /// [`MAX_SURFACE_SAMPLES`] points at this spacing (a huge extent) is an error, counted
    /// before anything is allocated.
    pub fn sample_surface(&self, spacing: f32) -> Result<Vec<[f32; 3]>, String> {
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(format!("sample spacing {spacing} must be positive"));
        }
        let len = |p: [f32; 3], q: [f32; 3]| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        };
        let mut per_triangle = Vec::with_capacity(self.triangles.len());
        let mut total = 0f64;
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (len(a, b).max(len(a, c)).max(len(b, c)) / spacing)
                .ceil()
                .max(1.0) as f64;
            total += (n + 1.0) * (n + 2.0) / 2.0;
            if total.is_nan() || total > MAX_SURFACE_SAMPLES as f64 {
                return Err(format!(
                    "sampling the surface every {spacing} m needs more than {MAX_SURFACE_SAMPLES} points (the mesh spans too far)"
                ));
            }
            per_triangle.push(n as usize);
        }
        let mut out = Vec::with_capacity(total as usize);
        for (t, &n) in self.triangles.iter().zip(&per_triangle) {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            for i in 0..=n {
                for j in 0..=n - i {
                    let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                    out.push([0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * u + (c[k] - a[k]) * v));
                }
            }
        }
        Ok(out)
    }
}
