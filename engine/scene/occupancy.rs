//! The human-centric occupancy grid the scene encoder reads (SPEC §2): voxels of the canonical
//! frame marked occupied (+1), free (−1) or unknown (0). A voxel is occupied when a scan point
//! falls in it, free when a ray from the sensor to a point passes through it before the hit,
//! and unknown otherwise — so space behind walls and outside the sensor's view stays unknown.
//! Rays are traversed voxel by voxel (Amanatides & Woo).

use super::grid::GridSpec;
use crate::motion::window::CanonicalTransform;
use crate::weights::config::SceneConfig;

/// The three states and their encoded values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Occupancy {
    /// Never observed.
    Unknown,
    /// Seen through.
    Free,
    /// Holds a surface.
    Occupied,
}

/// A grid of occupancy states.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    /// Geometry.
    pub spec: GridSpec,
    /// One state per voxel, x-major then y then z.
    pub cells: Vec<Occupancy>,
}

impl OccupancyGrid {
    /// All unknown.
    pub fn unknown(spec: GridSpec) -> Self {
        OccupancyGrid {
            spec,
            cells: vec![Occupancy::Unknown; spec.len()],
        }
    }

    /// Integrate one scan: `points` seen from `sensor`, both already in the grid's frame.
    /// Points with a non-finite coordinate mark nothing and are counted in the returned value;
    /// a non-finite sensor marks nothing at all (every point is counted).
    pub fn integrate(&mut self, sensor: [f64; 3], points: &[[f64; 3]]) -> usize {
        let finite = |p: &[f64; 3]| p.iter().all(|c| c.is_finite());
        if !finite(&sensor) {
            return points.len();
        }
        let mut skipped = 0;
        for p in points {
            if finite(p) {
                self.cast(sensor, *p);
            } else {
                skipped += 1;
            }
        }
        for p in points {
            if let Some([i, j, k]) = self.spec.voxel_of(*p) {
                let idx = self.spec.index(i, j, k);
                self.cells[idx] = Occupancy::Occupied;
            }
        }
        skipped
    }

    /// Mark the voxels a ray passes through before `end` as free (occupied voxels stay).
    fn cast(&mut self, start: [f64; 3], end: [f64; 3]) {
        let s = self.spec;
        let dir = [end[0] - start[0], end[1] - start[1], end[2] - start[2]];
        let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        if len < 1e-12 {
            return;
        }
        // Clip the segment to the grid box.
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for a in 0..3 {
            let lo = s.origin[a];
            let hi = s.origin[a] + s.voxel * s.dims[a] as f64;
            if dir[a].abs() < 1e-15 {
                if start[a] < lo || start[a] >= hi {
                    return;
                }
            } else {
                let (ta, tb) = ((lo - start[a]) / dir[a], (hi - start[a]) / dir[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 >= t1 {
            return;
        }
        let entry = [0, 1, 2].map(|a| start[a] + dir[a] * (t0 + 1e-9));
        let Some(mut v) = s.voxel_of(entry) else {
            return;
        };
        let target = s.voxel_of(end);
        let step = dir.map(|d| if d > 0.0 { 1i64 } else { -1 });
        let mut t_max = [0f64; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for a in 0..3 {
            if dir[a].abs() > 1e-15 {
                let boundary =
                    s.origin[a] + s.voxel * (v[a] as f64 + if dir[a] > 0.0 { 1.0 } else { 0.0 });
                t_max[a] = (boundary - start[a]) / dir[a];
                t_delta[a] = s.voxel / dir[a].abs();
            } else {
                t_max[a] = f64::INFINITY;
            }
        }
        loop {
            if Some(v) == target {
                return;
            }
            let idx = s.index(v[0], v[1], v[2]);
            if self.cells[idx] == Occupancy::Unknown {
                self.cells[idx] = Occupancy::Free;
            }
            let a = (0..3)
                .min_by(|&x, &y| t_max[x].total_cmp(&t_max[y]))
                .unwrap_or(0);
            if t_max[a] > t1 {
                return;
            }
            let next = v[a] as i64 + step[a];
            if next < 0 || next >= s.dims[a] as i64 {
                return;
            }
            v[a] = next as usize;
            t_max[a] += t_delta[a];
        }
    }

    /// The encoder's input `[X·Y·Z]` with the config's values (occupied +1, unknown 0,
    /// free −1 by default).
    pub fn encode(&self, values: &crate::weights::config::OccupancyValues) -> Vec<f32> {
        self.cells
            .iter()
            .map(|c| match c {
                Occupancy::Occupied => values.occupied,
                Occupancy::Free => values.free,
                Occupancy::Unknown => values.unknown,
            })
            .collect()
    }
}

/// The human-centric grid of a window: the scene config's grid in the window's canonical frame,
/// from scans given in the world frame (sensor poses with their points).
pub fn human_centric_grid(
    cfg: &SceneConfig,
    transform: &CanonicalTransform,
    scans: &[([f64; 3], &[[f64; 3]])],
) -> OccupancyGrid {
    let spec = GridSpec {
        origin: cfg.origin,
        voxel: cfg.voxel_size,
        dims: cfg.grid,
    };
    let mut g = OccupancyGrid::unknown(spec);
    for (sensor, points) in scans {
        let pts: Vec<[f64; 3]> = points.iter().map(|p| transform.to_canonical(*p)).collect();
        // Non-finite points mark nothing (OccupancyGrid::integrate); the loaders have already
        // left them out and counted them.
        g.integrate(transform.to_canonical(*sensor), &pts);
    }
    g
}
