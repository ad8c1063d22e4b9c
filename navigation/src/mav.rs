//! The per-axis second-order MAV model of the paper's eq. (3) (SPEC §5), with attitude damping:
//!
//!   ẍ = g·θ − c_x·ẋ,   ÿ = −g·φ − c_y·ẏ,   z̈ = τ − c_z·ż,
//!   θ̈ = −b₁·θ − d_θ·θ̇ + b₂·θʳ,   φ̈ = −b₃·φ − d_φ·φ̇ + b₄·φʳ,
//!
//! state x = [x, y, z, ẋ, ẏ, ż, θ, φ, θ̇, φ̇], input u = [τ, θʳ, φʳ] (τ the vertical acceleration
//! command, gravity compensated). Discretised exactly for a zero-order hold: [A B; 0 0]·T_s is
//! exponentiated (scaling and squaring, Taylor series), then stacked over the horizon:
//! x_{0:T} = Φ·x₀ + Γ·u_{0:T−1}.

/// Number of states.
pub const NX: usize = 10;
/// Number of inputs.
pub const NU: usize = 3;

/// Constants and limits of the model (SI units, radians).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MavParams {
    /// Gravity.
    pub g: f64,
    /// Linear drag along x, y, z.
    pub c: [f64; 3],
    /// Pitch loop: stiffness b₁, gain b₂, damping d_θ.
    pub pitch: [f64; 3],
    /// Roll loop: stiffness b₃, gain b₄, damping d_φ.
    pub roll: [f64; 3],
    /// Sampling time T_s.
    pub dt: f64,
    /// |θ|, |φ| and |θʳ|, |φʳ| limit.
    pub max_tilt: f64,
    /// τ bounds.
    pub thrust: [f64; 2],
    /// |velocity| limit per axis.
    pub max_speed: f64,
}

impl Default for MavParams {
    /// Values of a small quadrotor's identified attitude loop (about 0.25 s settling).
    fn default() -> Self {
        MavParams {
            g: 9.81,
            c: [0.3, 0.3, 0.5],
            pitch: [40.0, 40.0, 10.0],
            roll: [40.0, 40.0, 10.0],
            dt: 0.1,
            max_tilt: 25f64.to_radians(),
            thrust: [-4.0, 4.0],
            max_speed: 3.0,
        }
    }
}

/// A dense row-major matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Mat {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Values.
    pub data: Vec<f64>,
}

impl Mat {
    /// Zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Mat {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }
    /// Identity.
    pub fn eye(n: usize) -> Self {
        let mut m = Self::zeros(n, n);
        for i in 0..n {
            m[(i, i)] = 1.0;
        }
        m
    }
    /// Product.
    pub fn mul(&self, o: &Mat) -> Mat {
        assert_eq!(self.cols, o.rows);
        let mut m = Mat::zeros(self.rows, o.cols);
        for i in 0..self.rows {
            for k in 0..self.cols {
                let a = self[(i, k)];
                if a != 0.0 {
                    for j in 0..o.cols {
                        m.data[i * o.cols + j] += a * o[(k, j)];
                    }
                }
            }
        }
        m
    }
    /// Matrix–vector product.
    pub fn apply(&self, v: &[f64]) -> Vec<f64> {
        (0..self.rows)
            .map(|i| (0..self.cols).map(|j| self[(i, j)] * v[j]).sum())
            .collect()
    }
    fn scaled(&self, s: f64) -> Mat {
        Mat {
            rows: self.rows,
            cols: self.cols,
            data: self.data.iter().map(|v| v * s).collect(),
        }
    }
    fn add(&self, o: &Mat) -> Mat {
        Mat {
            rows: self.rows,
            cols: self.cols,
            data: self.data.iter().zip(&o.data).map(|(a, b)| a + b).collect(),
        }
    }
    fn norm1(&self) -> f64 {
        (0..self.cols)
            .map(|j| (0..self.rows).map(|i| self[(i, j)].abs()).sum::<f64>())
            .fold(0.0, f64::max)
    }
    /// e^M by scaling and squaring with a degree-18 Taylor series.
    pub fn expm(&self) -> Mat {
        let s = self.norm1().max(1e-300).log2().ceil().max(0.0) as i32 + 1;
        let a = self.scaled(0.5f64.powi(s));
        let mut term = Mat::eye(self.rows);
        let mut sum = Mat::eye(self.rows);
        for k in 1..=18 {
            term = term.mul(&a).scaled(1.0 / k as f64);
            sum = sum.add(&term);
        }
        for _ in 0..s {
            sum = sum.mul(&sum);
        }
        sum
    }
}

impl std::ops::Index<(usize, usize)> for Mat {
    type Output = f64;
    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        &self.data[i * self.cols + j]
    }
}

impl std::ops::IndexMut<(usize, usize)> for Mat {
    fn index_mut(&mut self, (i, j): (usize, usize)) -> &mut f64 {
        &mut self.data[i * self.cols + j]
    }
}

/// The model: continuous and exactly discretised matrices.
#[derive(Debug, Clone)]
pub struct MavModel {
    /// Parameters.
    pub params: MavParams,
    /// Continuous A (NX×NX).
    pub a_c: Mat,
    /// Continuous B (NX×NU).
    pub b_c: Mat,
    /// Discrete A.
    pub a: Mat,
    /// Discrete B.
    pub b: Mat,
}

impl MavModel {
    /// Build and discretise.
    pub fn new(p: MavParams) -> Self {
        let mut a = Mat::zeros(NX, NX);
        let mut b = Mat::zeros(NX, NU);
        for k in 0..3 {
            a[(k, 3 + k)] = 1.0; // position' = velocity
            a[(3 + k, 3 + k)] = -p.c[k];
        }
        a[(3, 6)] = p.g; // ẍ = gθ
        a[(4, 7)] = -p.g; // ÿ = −gφ
        b[(5, 0)] = 1.0; // z̈ = τ
        a[(6, 8)] = 1.0;
        a[(7, 9)] = 1.0;
        a[(8, 6)] = -p.pitch[0];
        a[(8, 8)] = -p.pitch[2];
        b[(8, 1)] = p.pitch[1];
        a[(9, 7)] = -p.roll[0];
        a[(9, 9)] = -p.roll[2];
        b[(9, 2)] = p.roll[1];
        let mut m = Mat::zeros(NX + NU, NX + NU);
        for i in 0..NX {
            for j in 0..NX {
                m[(i, j)] = a[(i, j)] * p.dt;
            }
            for j in 0..NU {
                m[(i, NX + j)] = b[(i, j)] * p.dt;
            }
        }
        let e = m.expm();
        let mut ad = Mat::zeros(NX, NX);
        let mut bd = Mat::zeros(NX, NU);
        for i in 0..NX {
            for j in 0..NX {
                ad[(i, j)] = e[(i, j)];
            }
            for j in 0..NU {
                bd[(i, j)] = e[(i, NX + j)];
            }
        }
        MavModel {
            params: p,
            a_c: a,
            b_c: b,
            a: ad,
            b: bd,
        }
    }

    /// x_{k+1} = A x_k + B u_k.
    pub fn step(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        let ax = self.a.apply(x);
        let bu = self.b.apply(u);
        ax.iter().zip(&bu).map(|(a, b)| a + b).collect()
    }

    /// `u` = [τ, θʳ, φʳ] within the model's command limits (τ bounds, |θʳ|, |φʳ| ≤ the tilt
    /// limit): what the vehicle's autopilot accepts of a command.
    pub fn saturate(&self, u: &[f64; 3]) -> [f64; 3] {
        let p = &self.params;
        [
            u[0].clamp(p.thrust[0], p.thrust[1]),
            u[1].clamp(-p.max_tilt, p.max_tilt),
            u[2].clamp(-p.max_tilt, p.max_tilt),
        ]
    }

    /// Φ ((T+1)·NX × NX) and Γ ((T+1)·NX × T·NU) with x_{0:T} = Φ x₀ + Γ u_{0:T−1}.
    pub fn stacked(&self, horizon: usize) -> (Mat, Mat) {
        let mut phi = Mat::zeros((horizon + 1) * NX, NX);
        let mut gamma = Mat::zeros((horizon + 1) * NX, horizon * NU);
        let mut powers = vec![Mat::eye(NX)];
        for k in 1..=horizon {
            let next = powers[k - 1].mul(&self.a);
            powers.push(next);
        }
        let ab: Vec<Mat> = powers.iter().map(|p| p.mul(&self.b)).collect();
        for k in 0..=horizon {
            for i in 0..NX {
                for j in 0..NX {
                    phi[(k * NX + i, j)] = powers[k][(i, j)];
                }
            }
            for j in 0..k {
                let blk = &ab[k - 1 - j];
                for i in 0..NX {
                    for c in 0..NU {
                        gamma[(k * NX + i, j * NU + c)] = blk[(i, c)];
                    }
                }
            }
        }
        (phi, gamma)
    }

    /// ẋ = A_c x + B_c u (for integration).
    pub fn derivative(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        let ax = self.a_c.apply(x);
        let bu = self.b_c.apply(u);
        ax.iter().zip(&bu).map(|(a, b)| a + b).collect()
    }
}
