//! Top-down and side-view pictures of a navigation episode: the MAV's path (red, start green,
//! goal blue), the human's joints over time (grey, darker when later), obstacles optional.

use image::{Rgba, RgbaImage};

use super::mpc::Joints;
use super::sim::Episode;

const S: u32 = 420;

fn dot(img: &mut RgbaImage, x: f64, y: f64, r: f64, c: Rgba<u8>) {
    for yy in (y - r).floor() as i64..=(y + r).ceil() as i64 {
        for xx in (x - r).floor() as i64..=(x + r).ceil() as i64 {
            if xx >= 0
                && yy >= 0
                && (xx as u32) < img.width()
                && (yy as u32) < img.height()
                && ((xx as f64 - x).powi(2) + (yy as f64 - y).powi(2)) <= r * r
            {
                img.put_pixel(xx as u32, yy as u32, c);
            }
        }
    }
}

/// Both views side by side: top-down (x right, y up) and side (the longer of x and y right,
/// z up), framed on the episode at one scale.
pub fn episode_views(ep: &Episode, human: &[Joints]) -> RgbaImage {
    let steps = ep.path.len().min(human.len());
    let mut pts: Vec<[f64; 3]> = ep.path.clone();
    pts.push(ep.goal);
    for f in &human[..steps] {
        pts.extend(f.iter().copied());
    }
    let lo = [0, 1, 2].map(|a| pts.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min));
    let hi = [0, 1, 2].map(|a| pts.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max));
    let span = (0..3).map(|a| hi[a] - lo[a]).fold(0.5, f64::max) * 1.1;
    let mut img = RgbaImage::from_pixel(2 * S, S, Rgba([252, 252, 250, 255]));
    let view = |p: [f64; 3], a: usize, b: usize, panel: u32| -> (f64, f64) {
        let u = (p[a] - lo[a]) / span * (S as f64 - 40.0) + 20.0 + (panel * S) as f64;
        let v = S as f64 - 20.0 - (p[b] - lo[b]) / span * (S as f64 - 40.0);
        (u, v)
    };
    // The side view looks across the episode's longer horizontal extent.
    let along = if hi[0] - lo[0] >= hi[1] - lo[1] { 0 } else { 1 };
    for (panel, (a, b)) in [(0u32, (0usize, 1usize)), (1, (along, 2))] {
        for (k, f) in human[..steps].iter().enumerate() {
            let shade = (210.0 - 130.0 * k as f64 / steps.max(1) as f64) as u8;
            for j in f {
                let (u, v) = view(*j, a, b, panel);
                dot(&mut img, u, v, 1.2, Rgba([shade, shade, shade, 255]));
            }
        }
        for w in ep.path.windows(2) {
            for i in 0..=10 {
                let t = i as f64 / 10.0;
                let p = [0, 1, 2].map(|c| w[0][c] + (w[1][c] - w[0][c]) * t);
                let (u, v) = view(p, a, b, panel);
                dot(&mut img, u, v, 1.5, Rgba([210, 40, 40, 255]));
            }
        }
        let (u, v) = view(ep.path[0], a, b, panel);
        dot(&mut img, u, v, 5.0, Rgba([40, 170, 60, 255]));
        let (u, v) = view(ep.goal, a, b, panel);
        dot(&mut img, u, v, 5.0, Rgba([40, 80, 220, 255]));
    }
    for y in 0..S {
        img.put_pixel(S, y, Rgba([120, 120, 120, 255]));
    }
    img
}
