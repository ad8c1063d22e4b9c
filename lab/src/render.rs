//! Pictures of skeleton sequences the way the paper's qualitative figures show them: the
//! ground truth (grey), what was observed (blue: visible joints and the bones between them) and
//! a prediction (red; several samples drawn thinner), as a PNG strip of key frames and an
//! animated GIF. Drawn in the canonical frame from a fixed three-quarter view, floor grid at z = 0.

use image::{Rgba, RgbaImage};

use humanflow::motion::skeleton::{J, SMPL_PARENTS};
use humanflow::motion::window::Frame;

/// What to draw in one panel.
pub struct Scene<'a> {
    /// Ground truth, if known.
    pub truth: Option<&'a Frame>,
    /// Observed joints and their visibility.
    pub observed: Option<(&'a Frame, &'a [bool; J])>,
    /// Predicted samples.
    pub predicted: &'a [Frame],
    /// Scene points (world frame, metres) to draw under the skeletons; those beyond the
    /// panel's ±1 m square around its centre are left out of the drawing.
    pub points: &'a [[f64; 3]],
}

const W: u32 = 260;
const H: u32 = 300;
const SCALE: f64 = 120.0;

/// View: rotate the canonical frame 35° about z, look along the new x with a little elevation.
fn project(p: [f64; 3], centre: [f64; 2]) -> (f64, f64) {
    let (s, c) = 35f64.to_radians().sin_cos();
    let (x, y) = (p[0] - centre[0], p[1] - centre[1]);
    let xr = c * x - s * y;
    let yr = s * x + c * y;
    let u = W as f64 / 2.0 - yr * SCALE;
    let v = H as f64 - 30.0 - (p[2] - 0.18 * xr) * SCALE;
    (u, v)
}

fn blend(img: &mut RgbaImage, x: i64, y: i64, c: Rgba<u8>, a: f64) {
    if x < 0 || y < 0 || x >= W as i64 || y >= H as i64 {
        return;
    }
    let px = img.get_pixel_mut(x as u32, y as u32);
    for k in 0..3 {
        px[k] = (px[k] as f64 * (1.0 - a) + c[k] as f64 * a).round() as u8;
    }
}

fn disc(img: &mut RgbaImage, (u, v): (f64, f64), r: f64, c: Rgba<u8>, alpha: f64) {
    let (x0, x1, y0, y1) = (
        (u - r - 1.0) as i64,
        (u + r + 1.0) as i64,
        (v - r - 1.0) as i64,
        (v + r + 1.0) as i64,
    );
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = ((x as f64 - u).powi(2) + (y as f64 - v).powi(2)).sqrt();
            let cover = (r + 0.5 - d).clamp(0.0, 1.0);
            if cover > 0.0 {
                blend(img, x, y, c, cover * alpha);
            }
        }
    }
}

fn segment(img: &mut RgbaImage, a: (f64, f64), b: (f64, f64), r: f64, c: Rgba<u8>, alpha: f64) {
    let n = ((b.0 - a.0).hypot(b.1 - a.1) / 0.7).ceil().max(1.0) as usize;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        disc(
            img,
            (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t),
            r,
            c,
            alpha,
        );
    }
}

fn skeleton(
    img: &mut RgbaImage,
    f: &Frame,
    centre: [f64; 2],
    visible: Option<&[bool; J]>,
    r: f64,
    c: Rgba<u8>,
    alpha: f64,
) {
    for j in 1..J {
        let p = SMPL_PARENTS[j] as usize;
        if visible.is_none_or(|v| v[j] && v[p]) {
            segment(
                img,
                project(f[j], centre),
                project(f[p], centre),
                r,
                c,
                alpha,
            );
        }
    }
    for j in 0..J {
        if visible.is_none_or(|v| v[j]) {
            disc(img, project(f[j], centre), r + 1.2, c, alpha);
        }
    }
}

/// Draw one panel centred on `centre` (canonical x, y).
pub fn panel(scene: &Scene, centre: [f64; 2], label: &str) -> RgbaImage {
    let mut img = RgbaImage::from_pixel(W, H, Rgba([250, 250, 248, 255]));
    let grid = Rgba([200, 200, 195, 255]);
    for k in -4..=4 {
        let g = k as f64 * 0.25;
        segment(
            &mut img,
            project([centre[0] + g, centre[1] - 1.0, 0.0], centre),
            project([centre[0] + g, centre[1] + 1.0, 0.0], centre),
            0.3,
            grid,
            1.0,
        );
        segment(
            &mut img,
            project([centre[0] - 1.0, centre[1] + g, 0.0], centre),
            project([centre[0] + 1.0, centre[1] + g, 0.0], centre),
            0.3,
            grid,
            1.0,
        );
    }
    let ink = Rgba([90, 130, 90, 255]);
    for q in scene.points {
        if (q[0] - centre[0]).abs() <= 1.0 && (q[1] - centre[1]).abs() <= 1.0 {
            disc(&mut img, project(*q, centre), 1.0, ink, 0.6);
        }
    }
    if let Some(t) = scene.truth {
        skeleton(
            &mut img,
            t,
            centre,
            None,
            2.2,
            Rgba([150, 150, 150, 255]),
            1.0,
        );
    }
    let alpha = if scene.predicted.len() > 1 { 0.45 } else { 1.0 };
    for p in scene.predicted {
        skeleton(
            &mut img,
            p,
            centre,
            None,
            if scene.predicted.len() > 1 { 1.0 } else { 1.6 },
            Rgba([215, 40, 40, 255]),
            alpha,
        );
    }
    if let Some((o, v)) = scene.observed {
        skeleton(
            &mut img,
            o,
            centre,
            Some(v),
            1.3,
            Rgba([30, 90, 220, 255]),
            1.0,
        );
    }
    draw_label(&mut img, label);
    img
}

/// A 3×5 bitmap font for digits and a few letters: enough for frame labels.
fn glyph(ch: char) -> [u8; 5] {
    match ch {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        't' => [2, 7, 2, 2, 3],
        '=' => [0, 7, 0, 7, 0],
        '.' => [0, 0, 0, 0, 2],
        's' => [3, 4, 2, 1, 6],
        '*' => [0, 5, 2, 5, 0],
        _ => [0, 0, 0, 0, 0],
    }
}

fn draw_label(img: &mut RgbaImage, text: &str) {
    let mut x0 = 8i64;
    for ch in text.chars() {
        let g = glyph(ch);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..2 {
                        for dx in 0..2 {
                            blend(
                                img,
                                x0 + col * 2 + dx,
                                8 + row as i64 * 2 + dy,
                                Rgba([40, 40, 40, 255]),
                                1.0,
                            );
                        }
                    }
                }
            }
        }
        x0 += 8;
    }
}

/// Panels side by side.
pub fn strip(panels: &[RgbaImage]) -> RgbaImage {
    let mut out = RgbaImage::from_pixel(W * panels.len() as u32, H, Rgba([255, 255, 255, 255]));
    for (i, p) in panels.iter().enumerate() {
        image::imageops::overlay(&mut out, p, (i as u32 * W) as i64, 0);
    }
    out
}

/// Write frames as an animated GIF at `fps`.
pub fn write_gif(
    path: &std::path::Path,
    frames: Vec<RgbaImage>,
    fps: u32,
) -> image::ImageResult<()> {
    let file = std::fs::File::create(path).map_err(image::ImageError::IoError)?;
    let mut enc = image::codecs::gif::GifEncoder::new_with_speed(file, 10);
    enc.set_repeat(image::codecs::gif::Repeat::Infinite)?;
    let delay = image::Delay::from_numer_denom_ms(1000, fps.max(1));
    enc.encode_frames(
        frames
            .into_iter()
            .map(|f| image::Frame::from_parts(f, 0, 0, delay)),
    )
}
