//! A regular voxel grid (the occupancy grids the scene encoder reads and the ESDF is computed on)
//! and the occupied voxels of a point set.

/// A regular grid of voxels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// World position of voxel (0, 0, 0)'s lower corner.
    pub origin: [f64; 3],
    /// Voxel edge, metres.
    pub voxel: f64,
    /// Voxels along x, y, z.
    pub dims: [usize; 3],
}

impl GridSpec {
    /// Flat index of a voxel.
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (i * self.dims[1] + j) * self.dims[2] + k
    }
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }
    /// Whether the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The voxel containing a point, if inside (a non-finite point is never inside).
    pub fn voxel_of(&self, p: [f64; 3]) -> Option<[usize; 3]> {
        let mut v = [0usize; 3];
        for a in 0..3 {
            let f = ((p[a] - self.origin[a]) / self.voxel).floor();
            // Written so that NaN (a non-finite point) is outside too.
            if !(f >= 0.0 && f < self.dims[a] as f64) {
                return None;
            }
            v[a] = f as usize;
        }
        Some(v)
    }
    /// Centre of a voxel.
    pub fn centre(&self, v: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.origin[a] + (v[a] as f64 + 0.5) * self.voxel)
    }
}

/// Occupied voxels from points (points outside the grid, and non-finite points, are counted
/// in the second value, not silently dropped).
pub fn occupancy_from_points(spec: &GridSpec, points: &[[f32; 3]]) -> (Vec<bool>, usize) {
    let mut occ = vec![false; spec.len()];
    let mut outside = 0;
    for p in points {
        match spec.voxel_of([p[0] as f64, p[1] as f64, p[2] as f64]) {
            Some([i, j, k]) => occ[spec.index(i, j, k)] = true,
            None => outside += 1,
        }
    }
    (occ, outside)
}
