//! Scenes: point clouds from real scans ([`pcd`]) and meshes ([`mesh`]), the voxel grid
//! ([`grid`]) and the occupancy grid the scene encoder reads ([`occupancy`]). (The MPC's
//! distance field is in `humanflow-navigation`, scenes built around motion in `humanflow-lab`.)

pub mod grid;
pub mod mesh;
pub mod occupancy;
pub mod pcd;

/// The points of a scan or mesh file: `.pcd` points as they are (points with a NaN or
/// infinite coordinate left out and counted in [`pcd::Cloud::non_finite`]); `.ply` / `.obj`
/// meshes sampled on their surface every 5 cm (a PLY without faces gives its vertices; a
/// non-finite vertex is an error). Errors name the file.
pub fn load_points(path: &std::path::Path) -> crate::Result<pcd::Cloud> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".pcd") || name.ends_with(".pcd.gz") {
        return Ok(pcd::read_points(path)?);
    }
    if name.ends_with(".ply") || name.ends_with(".obj") {
        let m = mesh::Mesh::load(path)?;
        let points = if m.triangles.is_empty() {
            m.vertices
        } else {
            m.sample_surface(0.05).map_err(|message| mesh::MeshError {
                file: path.display().to_string(),
                message,
            })?
        };
        return Ok(pcd::Cloud {
            points,
            non_finite: 0,
        });
    }
    Err(crate::Error::Mesh(mesh::MeshError {
        file: path.display().to_string(),
        message: "unknown scene format (expected .pcd, .ply or .obj)".into(),
    }))
}
