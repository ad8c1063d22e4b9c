//! A voxel occupancy grid and its Euclidean signed distance field (ESDF): exact squared
//! distance transform (Felzenszwalb & Huttenlocher's lower envelope of parabolas), separable
//! over x, y, z; positive outside obstacles (distance to the nearest occupied voxel centre),
//! negative inside (minus the distance to the nearest free voxel centre). Queries interpolate
//! trilinearly and give the gradient, as the MPC's linearised constraints need.

use humanflow::scene::grid::GridSpec;

const INF: f64 = 1e20;

/// 1-D squared distance transform of `f` (0 at sites, INF elsewhere), in place.
fn dt1(f: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f64; n + 1];
    let mut k = 0usize;
    let src: Vec<f64> = f.to_vec();
    let first = match (0..n).find(|&q| src[q] < INF) {
        Some(q) => q,
        None => return,
    };
    v[0] = first;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in first + 1..n {
        if src[q] >= INF {
            continue;
        }
        loop {
            let p = v[k];
            let s = ((src[q] + (q * q) as f64) - (src[p] + (p * p) as f64))
                / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola dominates everywhere.
                v[0] = q;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    let mut k = 0;
    for (q, out) in f.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *out = (q as f64 - p as f64).powi(2) + src[p];
    }
}

/// Squared distance (in voxels²) from every voxel to the nearest voxel where `site` is true.
fn squared_edt(spec: &GridSpec, site: &[bool]) -> Vec<f64> {
    let [nx, ny, nz] = spec.dims;
    let mut d: Vec<f64> = site.iter().map(|&s| if s { 0.0 } else { INF }).collect();
    let mut line = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            line.clear();
            line.extend((0..nz).map(|k| d[spec.index(i, j, k)]));
            dt1(&mut line);
            for k in 0..nz {
                d[spec.index(i, j, k)] = line[k];
            }
        }
    }
    for i in 0..nx {
        for k in 0..nz {
            line.clear();
            line.extend((0..ny).map(|j| d[spec.index(i, j, k)]));
            dt1(&mut line);
            for j in 0..ny {
                d[spec.index(i, j, k)] = line[j];
            }
        }
    }
    for j in 0..ny {
        for k in 0..nz {
            line.clear();
            line.extend((0..nx).map(|i| d[spec.index(i, j, k)]));
            dt1(&mut line);
            for i in 0..nx {
                d[spec.index(i, j, k)] = line[i];
            }
        }
    }
    d
}

/// The signed distance field of an occupancy grid.
#[derive(Debug, Clone)]
pub struct Esdf {
    /// The grid.
    pub spec: GridSpec,
    /// Signed distance per voxel centre, metres (INF-like 1e10 where there is no obstacle).
    pub distance: Vec<f64>,
}

impl Esdf {
    /// Compute from occupancy.
    pub fn new(spec: GridSpec, occupied: &[bool]) -> Self {
        let outside = squared_edt(&spec, occupied);
        let free: Vec<bool> = occupied.iter().map(|&o| !o).collect();
        let inside = squared_edt(&spec, &free);
        let distance = occupied
            .iter()
            .enumerate()
            .map(|(i, &o)| {
                if o {
                    -(inside[i].min(INF).sqrt()) * spec.voxel
                } else if outside[i] >= INF {
                    1e10
                } else {
                    outside[i].sqrt() * spec.voxel
                }
            })
            .collect();
        Esdf { spec, distance }
    }

    fn at(&self, i: isize, j: isize, k: isize) -> f64 {
        let d = self.spec.dims;
        let c = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
        self.distance[self.spec.index(c(i, d[0]), c(j, d[1]), c(k, d[2]))]
    }

    /// Trilinearly interpolated distance at a world point (clamped to the grid).
    pub fn distance_at(&self, p: [f64; 3]) -> f64 {
        let s = &self.spec;
        let g = [0, 1, 2].map(|a| (p[a] - s.origin[a]) / s.voxel - 0.5);
        let b = g.map(|v| v.floor());
        let f = [g[0] - b[0], g[1] - b[1], g[2] - b[2]];
        let (i, j, k) = (b[0] as isize, b[1] as isize, b[2] as isize);
        let mut val = 0.0;
        for di in 0..2 {
            for dj in 0..2 {
                for dk in 0..2 {
                    let w = (if di == 1 { f[0] } else { 1.0 - f[0] })
                        * (if dj == 1 { f[1] } else { 1.0 - f[1] })
                        * (if dk == 1 { f[2] } else { 1.0 - f[2] });
                    val += self.at(i + di, j + dj, k + dk) * w;
                }
            }
        }
        val
    }

    /// Distance and gradient (central differences of the interpolated field over half a
    /// voxel) at a world point.
    pub fn query(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let h = 0.5 * self.spec.voxel;
        let grad = [0, 1, 2].map(|a| {
            let (mut lo, mut hi) = (p, p);
            lo[a] -= h;
            hi[a] += h;
            (self.distance_at(hi) - self.distance_at(lo)) / (2.0 * h)
        });
        (self.distance_at(p), grad)
    }
}
