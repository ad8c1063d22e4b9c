//! Tracking and forecasting metrics (SPEC §6, following RoHM). Motions are `[T][J][3]` in metres,
//! z up, 10 fps unless a rate is given.

use humanflow::motion::skeleton::{ANKLES, TOES};

/// A motion: frames of joint positions.
pub type Motion = [[[f64; 3]; 22]];

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// GMPJPE (mm): mean joint position error in the global frame, no alignment, over the joints
/// selected by `select(frame, joint)`. None when nothing is selected.
pub fn gmpjpe(pred: &Motion, gt: &Motion, select: impl Fn(usize, usize) -> bool) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (t, (p, g)) in pred.iter().zip(gt).enumerate() {
        for j in 0..22 {
            if select(t, j) {
                sum += dist(&p[j], &g[j]);
                n += 1;
            }
        }
    }
    (n > 0).then(|| 1000.0 * sum / n as f64)
}

/// Acceleration error (m/s²): mean norm of the difference of second differences × fps².
pub fn accel_error(pred: &Motion, gt: &Motion, fps: f64) -> Option<f64> {
    let t = pred.len().min(gt.len());
    if t < 3 {
        return None;
    }
    let mut sum = 0.0;
    for k in 1..t - 1 {
        for j in 0..22 {
            let mut e = [0.0; 3];
            for c in 0..3 {
                let ap = pred[k + 1][j][c] - 2.0 * pred[k][j][c] + pred[k - 1][j][c];
                let ag = gt[k + 1][j][c] - 2.0 * gt[k][j][c] + gt[k - 1][j][c];
                e[c] = ap - ag;
            }
            sum += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        }
    }
    Some(sum / ((t - 2) * 22) as f64 * fps * fps)
}

/// The ground height of a sequence: its lowest ground-truth joint.
pub fn ground_height(gt: &Motion) -> f64 {
    gt.iter()
        .flat_map(|f| f.iter().map(|p| p[2]))
        .fold(f64::INFINITY, f64::min)
}

/// Foot skating: the fraction of frame transitions in which both feet skate. A foot skates when
/// its ankle and its toe both move faster than 0.1 m/s horizontally while its toe is below
/// 0.10 m and its ankle below 0.15 m above `ground`.
pub fn foot_skating(pred: &Motion, ground: f64, fps: f64) -> Option<f64> {
    if pred.len() < 2 {
        return None;
    }
    let hspeed =
        |a: &[f64; 3], b: &[f64; 3]| ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() * fps;
    let mut skating = 0usize;
    for k in 0..pred.len() - 1 {
        let foot = |side: usize| {
            let (an, to) = (ANKLES[side], TOES[side]);
            let (f0, f1) = (&pred[k], &pred[k + 1]);
            hspeed(&f0[an], &f1[an]) > 0.1
                && hspeed(&f0[to], &f1[to]) > 0.1
                && f0[to][2] - ground < 0.10
                && f0[an][2] - ground < 0.15
        };
        if foot(0) && foot(1) {
            skating += 1;
        }
    }
    Some(skating as f64 / (pred.len() - 1) as f64)
}

/// Ground penetration (mm): mean depth of the toes below `ground`, positive part only.
pub fn penetration(pred: &Motion, ground: f64) -> Option<f64> {
    if pred.is_empty() {
        return None;
    }
    let sum: f64 = pred
        .iter()
        .map(|f| {
            TOES.iter()
                .map(|&j| (ground - f[j][2]).max(0.0))
                .sum::<f64>()
        })
        .sum();
    Some(1000.0 * sum / (pred.len() * TOES.len()) as f64)
}

/// ADE and FDE (mm) over frames `from..` : mean over those frames of the mean joint error, and
/// the mean joint error of the last frame.
pub fn ade_fde(pred: &Motion, gt: &Motion, from: usize) -> Option<(f64, f64)> {
    let t = pred.len().min(gt.len());
    if from >= t {
        return None;
    }
    let frame_err = |k: usize| (0..22).map(|j| dist(&pred[k][j], &gt[k][j])).sum::<f64>() / 22.0;
    let ade = (from..t).map(frame_err).sum::<f64>() / (t - from) as f64;
    Some((1000.0 * ade, 1000.0 * frame_err(t - 1)))
}

/// Best-of-S ADE and FDE (mm): each the minimum over the samples.
pub fn best_of(samples: &[Vec<[[f64; 3]; 22]>], gt: &Motion, from: usize) -> Option<(f64, f64)> {
    let all: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| ade_fde(s, gt, from))
        .collect();
    if all.is_empty() {
        return None;
    }
    Some((
        all.iter().map(|a| a.0).fold(f64::INFINITY, f64::min),
        all.iter().map(|a| a.1).fold(f64::INFINITY, f64::min),
    ))
}
