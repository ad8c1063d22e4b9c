//! Scenes: point clouds from real scans ([`pcd`]) and the distance field the MPC needs
//! ([`esdf`]).

pub mod esdf;
pub mod mesh;
pub mod occupancy;
pub mod pcd;
pub mod synth;

/// The points of a scan or mesh file: `.pcd` points as they are; `.ply` / `.obj` meshes
/// sampled on their surface every 5 cm (a PLY without faces gives its vertices). Errors name
/// the file.
pub fn load_points(path: &std::path::Path) -> Result<Vec<[f32; 3]>, String> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".pcd") {
        return pcd::read_points(path).map_err(|e| e.to_string());
    }
    if name.ends_with(".ply") || name.ends_with(".obj") {
        let m = mesh::Mesh::load(path).map_err(|e| e.to_string())?;
        return Ok(if m.triangles.is_empty() {
            m.vertices
        } else {
            m.sample_surface(0.05)
        });
    }
    Err(format!(
        "{}: unknown scene format (expected .pcd, .ply or .obj)",
        path.display()
    ))
}
