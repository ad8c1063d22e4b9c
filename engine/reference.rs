//! Plain-Rust definitions of what every kernel computes, accumulating in f64.
//!
//! These are the oracles of the kernel tests and of `humanflow info --self-check`. They take
//! the same layouts as the kernels (row-major, channels last) and PyTorch's weight layouts.

use crate::ops::Activation;
use crate::rng::Rng;

/// The activation in f64 (GELU with the exact erf).
pub fn activate(a: Activation, v: f64) -> f64 {
    match a {
        Activation::None => v,
        Activation::Relu => v.max(0.0),
        Activation::Gelu => 0.5 * v * (1.0 + libm::erf(v / std::f64::consts::SQRT_2)),
        Activation::GeluTanh => {
            let c = (2.0 / std::f64::consts::PI).sqrt();
            0.5 * v * (1.0 + (c * (v + 0.044715 * v * v * v)).tanh())
        }
        Activation::Silu => v / (1.0 + (-v).exp()),
    }
}

/// `y[m, n] = act(Σ_k x[m, k]·w[n, k] + b[n])`.
pub fn linear(
    x: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
    m: usize,
    k: usize,
    n: usize,
    act: Activation,
) -> Vec<f64> {
    let mut y = vec![0.0; m * n];
    for r in 0..m {
        for o in 0..n {
            let mut s = b.map_or(0.0, |b| b[o] as f64);
            for i in 0..k {
                s += x[r * k + i] as f64 * w[o * k + i] as f64;
            }
            y[r * n + o] = activate(act, s);
        }
    }
    y
}

/// Layer norm of `x (+ residual)` over rows of `d`, biased variance.
pub fn layer_norm(
    x: &[f32],
    residual: Option<&[f32]>,
    g: &[f32],
    b: &[f32],
    rows: usize,
    d: usize,
    eps: f64,
) -> Vec<f64> {
    let mut y = vec![0.0; rows * d];
    for r in 0..rows {
        let v: Vec<f64> = (0..d)
            .map(|i| x[r * d + i] as f64 + residual.map_or(0.0, |res| res[r * d + i] as f64))
            .collect();
        let mean = v.iter().sum::<f64>() / d as f64;
        let var = v.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / d as f64;
        let inv = 1.0 / (var + eps).sqrt();
        for i in 0..d {
            y[r * d + i] = (v[i] - mean) * inv * g[i] as f64 + b[i] as f64;
        }
    }
    y
}

/// Multi-head self-attention core on the fused `qkv` `[b·t, 3·h·dh]` → `[b·t, h·dh]`.
pub fn attention(qkv: &[f32], batch: usize, t: usize, h: usize, dh: usize) -> Vec<f64> {
    let d = h * dh;
    let mut out = vec![0.0; batch * t * d];
    let scale = 1.0 / (dh as f64).sqrt();
    let at = |row: usize, col: usize| qkv[row * 3 * d + col] as f64;
    for b in 0..batch {
        for head in 0..h {
            for i in 0..t {
                let scores: Vec<f64> = (0..t)
                    .map(|j| {
                        (0..dh)
                            .map(|e| {
                                at(b * t + i, head * dh + e) * at(b * t + j, d + head * dh + e)
                            })
                            .sum::<f64>()
                            * scale
                    })
                    .collect();
                let mx = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let p: Vec<f64> = scores.iter().map(|s| (s - mx).exp()).collect();
                let z: f64 = p.iter().sum();
                for e in 0..dh {
                    let v: f64 = (0..t)
                        .map(|j| p[j] * at(b * t + j, 2 * d + head * dh + e))
                        .sum();
                    out[(b * t + i) * d + head * dh + e] = v / z;
                }
            }
        }
    }
    out
}

/// FiLM: `h ⊙ (1 + γ[b]) + β[b]` with `gamma_beta` `[b, 2d]`.
pub fn film(h: &[f32], gamma_beta: &[f32], batch: usize, t: usize, d: usize) -> Vec<f64> {
    let mut y = vec![0.0; batch * t * d];
    for b in 0..batch {
        for i in 0..t {
            for c in 0..d {
                let g = gamma_beta[b * 2 * d + c] as f64;
                let be = gamma_beta[b * 2 * d + d + c] as f64;
                y[(b * t + i) * d + c] = h[(b * t + i) * d + c] as f64 * (1.0 + g) + be;
            }
        }
    }
    y
}

/// Conv1d on `[batch, len, cin]` with PyTorch weight `[cout, cin, k]`.
#[allow(clippy::too_many_arguments)]
pub fn conv1d(
    x: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
    batch: usize,
    len: usize,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
    act: Activation,
) -> Vec<f64> {
    let lo = (len + 2 * pad - k) / stride + 1;
    let mut y = vec![0.0; batch * lo * cout];
    for bb in 0..batch {
        for l in 0..lo {
            for o in 0..cout {
                let mut s = b.map_or(0.0, |b| b[o] as f64);
                for kk in 0..k {
                    let pos = (l * stride + kk) as isize - pad as isize;
                    if pos < 0 || pos >= len as isize {
                        continue;
                    }
                    for ci in 0..cin {
                        s += x[(bb * len + pos as usize) * cin + ci] as f64
                            * w[(o * cin + ci) * k + kk] as f64;
                    }
                }
                y[(bb * lo + l) * cout + o] = activate(act, s);
            }
        }
    }
    y
}

/// Nearest upsampling over time: `[batch, len, c]` → `[batch, len·factor, c]`.
pub fn upsample(x: &[f32], batch: usize, len: usize, c: usize, factor: usize) -> Vec<f64> {
    let mut y = Vec::with_capacity(batch * len * factor * c);
    for b in 0..batch {
        for l in 0..len * factor {
            for ch in 0..c {
                y.push(x[(b * len + l / factor) * c + ch] as f64);
            }
        }
    }
    y
}

/// Conv3d k3 p1 on channels-last `[batch, X, Y, Z, cin]` with PyTorch weight `[cout, cin, 3, 3, 3]`.
#[allow(clippy::too_many_arguments)]
pub fn conv3d(
    x: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
    batch: usize,
    grid: [usize; 3],
    cin: usize,
    cout: usize,
    act: Activation,
) -> Vec<f64> {
    let [gx, gy, gz] = grid;
    let mut y = vec![0.0; batch * gx * gy * gz * cout];
    for bb in 0..batch {
        for vx in 0..gx {
            for vy in 0..gy {
                for vz in 0..gz {
                    let out = (((bb * gx + vx) * gy + vy) * gz + vz) * cout;
                    for o in 0..cout {
                        let mut s = b.map_or(0.0, |b| b[o] as f64);
                        for dx in 0..3 {
                            for dy in 0..3 {
                                for dz in 0..3 {
                                    let (ix, iy, iz) = (vx + dx, vy + dy, vz + dz);
                                    if ix < 1 || iy < 1 || iz < 1 || ix > gx || iy > gy || iz > gz {
                                        continue;
                                    }
                                    let xi =
                                        (((bb * gx + ix - 1) * gy + iy - 1) * gz + iz - 1) * cin;
                                    for ci in 0..cin {
                                        let wi = (o * cin + ci) * 27 + (dx * 3 + dy) * 3 + dz;
                                        s += x[xi + ci] as f64 * w[wi] as f64;
                                    }
                                }
                            }
                        }
                        y[out + o] = activate(act, s);
                    }
                }
            }
        }
    }
    y
}

/// Global average over positions: `[batch, v, c]` → `[batch, c]`.
pub fn global_average(x: &[f32], batch: usize, v: usize, c: usize) -> Vec<f64> {
    let mut y = vec![0.0; batch * c];
    for b in 0..batch {
        for p in 0..v {
            for ch in 0..c {
                y[b * c + ch] += x[(b * v + p) * c + ch] as f64;
            }
        }
    }
    y.iter_mut().for_each(|s| *s /= v as f64);
    y
}

/// Sinusoidal positional encoding PE(t, d) (SPEC §2).
pub fn positional(t: usize, d: usize, dim: usize) -> f64 {
    let pair = (d - d % 2) as f64;
    let angle = t as f64 / 10000f64.powf(pair / dim as f64);
    if d.is_multiple_of(2) {
        angle.sin()
    } else {
        angle.cos()
    }
}

/// `x + PE` over `[batch, seq, dim]`.
pub fn add_positional(x: &[f32], batch: usize, seq: usize, dim: usize) -> Vec<f64> {
    let mut y = Vec::with_capacity(batch * seq * dim);
    for _ in 0..batch {
        for t in 0..seq {
            for d in 0..dim {
                y.push(x[y.len()] as f64 + positional(t, d, dim));
            }
        }
    }
    y
}

/// One round key and the ten rounds of Philox4x32-10.
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let (mut c, mut k) = (counter, key);
    for _ in 0..10 {
        let p0 = 0xD251_1F53u64 * c[0] as u64;
        let p1 = 0xCD9E_8D57u64 * c[2] as u64;
        c = [
            (p1 >> 32) as u32 ^ c[1] ^ k[0],
            p1 as u32,
            (p0 >> 32) as u32 ^ c[3] ^ k[1],
            p0 as u32,
        ];
        k = [
            k[0].wrapping_add(0x9E37_79B9),
            k[1].wrapping_add(0xBB67_AE85),
        ];
    }
    c
}

/// The `n` normals the GPU generator writes for (seed, stream), computed in f64.
pub fn normals(seed: u64, stream: u32, n: usize) -> Vec<f64> {
    let unit = |u: u32| ((u >> 9) as f64 + 0.5) / 8_388_608.0;
    let mut out = Vec::with_capacity(n);
    let mut block = 0u32;
    while out.len() < n {
        let w = philox4x32_10([block, stream, 0, 0], [seed as u32, (seed >> 32) as u32]);
        for pair in [[w[0], w[1]], [w[2], w[3]]] {
            let r = (-2.0 * unit(pair[0]).ln()).sqrt();
            let a = std::f64::consts::TAU * unit(pair[1]);
            out.push(r * a.cos());
            out.push(r * a.sin());
        }
        block += 1;
    }
    out.truncate(n);
    out
}

pub use crate::models::transformer::EncoderLayerWeights;

impl EncoderLayerWeights {
    /// Random weights of a plausible scale.
    pub fn random(rng: &mut Rng, d: usize, ff: usize) -> Self {
        let s = 1.0 / (d as f32).sqrt();
        let sf = 1.0 / (ff as f32).sqrt();
        EncoderLayerWeights {
            in_proj_weight: rng.vec(3 * d * d, -s, s),
            in_proj_bias: rng.vec(3 * d, -0.1, 0.1),
            out_proj_weight: rng.vec(d * d, -s, s),
            out_proj_bias: rng.vec(d, -0.1, 0.1),
            linear1_weight: rng.vec(ff * d, -s, s),
            linear1_bias: rng.vec(ff, -0.1, 0.1),
            linear2_weight: rng.vec(d * ff, -sf, sf),
            linear2_bias: rng.vec(d, -0.1, 0.1),
            norm1: (rng.vec(d, 0.5, 1.5), rng.vec(d, -0.2, 0.2)),
            norm2: (rng.vec(d, 0.5, 1.5), rng.vec(d, -0.2, 0.2)),
        }
    }
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&a| a as f32).collect()
}

/// `nn.TransformerEncoderLayer` (eval mode) on `[batch·seq, d]`, PyTorch semantics:
/// post-norm `x = LN1(x + SA(x)); x = LN2(x + FF(x))`, pre-norm
/// `x = x + SA(LN1(x)); x = x + FF(LN2(x))`. Intermediate values are rounded to f32 between
/// sub-layers, as the engine stores them.
#[allow(clippy::too_many_arguments)]
pub fn encoder_layer(
    x: &[f32],
    w: &EncoderLayerWeights,
    batch: usize,
    seq: usize,
    d: usize,
    heads: usize,
    ff: usize,
    norm_first: bool,
    act: Activation,
    eps: f64,
) -> Vec<f64> {
    let rows = batch * seq;
    let sa = |inp: &[f32]| {
        let qkv = to_f32(&linear(
            inp,
            &w.in_proj_weight,
            Some(&w.in_proj_bias),
            rows,
            d,
            3 * d,
            Activation::None,
        ));
        let att = to_f32(&attention(&qkv, batch, seq, heads, d / heads));
        to_f32(&linear(
            &att,
            &w.out_proj_weight,
            Some(&w.out_proj_bias),
            rows,
            d,
            d,
            Activation::None,
        ))
    };
    let ffn = |inp: &[f32]| {
        let h = to_f32(&linear(
            inp,
            &w.linear1_weight,
            Some(&w.linear1_bias),
            rows,
            d,
            ff,
            act,
        ));
        to_f32(&linear(
            &h,
            &w.linear2_weight,
            Some(&w.linear2_bias),
            rows,
            ff,
            d,
            Activation::None,
        ))
    };
    let add = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(p, q)| p + q).collect::<Vec<f32>>();
    if norm_first {
        let n1 = to_f32(&layer_norm(x, None, &w.norm1.0, &w.norm1.1, rows, d, eps));
        let x1 = add(x, &sa(&n1));
        let n2 = to_f32(&layer_norm(&x1, None, &w.norm2.0, &w.norm2.1, rows, d, eps));
        add(&x1, &ffn(&n2)).iter().map(|&v| v as f64).collect()
    } else {
        let x1 = to_f32(&layer_norm(
            x,
            Some(&sa(x)),
            &w.norm1.0,
            &w.norm1.1,
            rows,
            d,
            eps,
        ));
        layer_norm(&x1, Some(&ffn(&x1)), &w.norm2.0, &w.norm2.1, rows, d, eps)
    }
}

/// Largest error of `got` against `want` measured as |got − want| / (|want| + rms(want)):
/// relative where values are large, relative to the output's scale where they pass near zero.
/// Returns (max abs error, max scaled error, index of the worst). NaN counts as infinite.
pub fn compare(got: &[f32], want: &[f64]) -> (f64, f64, usize) {
    assert_eq!(got.len(), want.len(), "compare: lengths differ");
    let rms = (want.iter().map(|v| v * v).sum::<f64>() / want.len().max(1) as f64).sqrt();
    let floor = if rms > 0.0 { rms } else { 1.0 };
    let (mut max_abs, mut max_rel, mut worst) = (0.0f64, 0.0f64, 0usize);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g as f64 - w).abs();
        let err = if err.is_nan() { f64::INFINITY } else { err };
        let rel = err / (w.abs() + floor);
        max_abs = max_abs.max(err);
        if rel > max_rel || (i == 0 && rel.is_infinite()) {
            max_rel = rel;
            worst = i;
        }
    }
    (max_abs, max_rel, worst)
}
