//! Pictures of a navigation episode (plotters): a top-down view (x, y) and a side view (along
//! the start→goal line, z), both in metres at one scale, with the scene's obstacles (grey
//! dots), the human as a skeleton at a few instants (light to dark with time, each labelled),
//! the MAV's path coloured by time, the start, the goal, and the closest approach to the body
//! marked with its distance.

use plotters::prelude::*;

use super::episodes::EpisodeSetup;
use super::mpc::{closest_body_point, Joints};
use super::sim::{Episode, Outcome};
use humanflow::motion::skeleton::SMPL_PARENTS;

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// Picture size, pixels.
pub const SIZE: (u32, u32) = (1400, 640);

/// Height of the title band (two lines) above the two views, pixels.
const TITLE_HEIGHT: u32 = 52;

fn register_font() -> Result<(), String> {
    static ONCE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| "the bundled font assets/fonts/DejaVuSans.ttf did not load".to_string())
    })
    .clone()
}

/// Colour of time fraction `f` ∈ [0, 1] along the path (dark blue → red → yellow).
fn time_colour(f: f64) -> RGBColor {
    let f = f.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t) as u8;
    if f < 0.5 {
        let t = f / 0.5;
        RGBColor(
            lerp(40.0, 220.0, t),
            lerp(40.0, 50.0, t),
            lerp(150.0, 60.0, t),
        )
    } else {
        let t = (f - 0.5) / 0.5;
        RGBColor(
            lerp(220.0, 240.0, t),
            lerp(50.0, 200.0, t),
            lerp(60.0, 30.0, t),
        )
    }
}

/// A time label's extent in the views, metres (13-pixel text at the pictures' scale).
const LABEL_BOX: (f64, f64) = (0.35, 0.15);

/// Where the skeletons' time labels go: above each head (in a view's coordinates), moved up
/// past every label placed before it that it would cover, so that a human who stands still
/// does not print its times over each other.
fn label_positions(heads: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(heads.len());
    for &(x, y) in heads {
        let mut p = (x, y + 0.25);
        while out
            .iter()
            .any(|q| (q.0 - p.0).abs() < LABEL_BOX.0 && (q.1 - p.1).abs() < LABEL_BOX.1)
        {
            p.1 += LABEL_BOX.1;
        }
        out.push(p);
    }
    out
}

/// The instants at which the human is drawn: the start, two in between, and the episode's end.
fn instants(steps: usize) -> Vec<usize> {
    let mut v: Vec<usize> = [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]
        .iter()
        .map(|f| (f * steps as f64).round() as usize)
        .collect();
    v.dedup();
    v
}

/// Draw `episode` (flown by `planner` on `setup`) into an RGB buffer of [`SIZE`]; `dt` is the
/// step in seconds.
pub fn episode_picture(
    setup: &EpisodeSetup,
    episode: &Episode,
    planner: &str,
    dt: f64,
) -> Result<image::RgbImage, String> {
    register_font()?;
    let (w, h) = SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    draw(&mut buf, setup, episode, planner, dt).map_err(|e| format!("drawing: {e}"))?;
    image::RgbImage::from_raw(w, h, buf).ok_or_else(|| "picture buffer size".to_string())
}

fn draw(
    buf: &mut [u8],
    setup: &EpisodeSetup,
    ep: &Episode,
    planner: &str,
    dt: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::with_buffer(buf, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let steps = ep.path.len() - 1;
    let outcome = match ep.outcome {
        Outcome::GoalReached => format!("goal reached in {:.2} s", ep.time_to_goal.unwrap_or(0.0)),
        Outcome::HumanCollision => "collision with the human".into(),
        Outcome::SceneCollision => "collision with the scene".into(),
        Outcome::TimedOut => format!("timed out after {:.1} s", steps as f64 * dt),
    };
    // Two lines, so that a long planner name or clip name is not cut at the right edge.
    let mut title = format!(
        "{planner} — {outcome}, {} planner failures",
        ep.planner_failures.len()
    );
    if ep.fallback_steps > 0 {
        title += &format!(", {} steps on a fallback", ep.fallback_steps);
    }
    let subtitle = format!(
        "episode {}: {}, from frame {}",
        setup.index,
        setup.clip.rsplit('/').next().unwrap_or(&setup.clip),
        setup.human_start,
    );
    let (top, rest) = root.split_vertically(TITLE_HEIGHT);
    top.draw(&Text::new(
        title,
        (20, 8),
        ("sans-serif", 17).into_font().color(&BLACK),
    ))?;
    top.draw(&Text::new(
        subtitle,
        (20, 30),
        ("sans-serif", 14).into_font().color(&RGBColor(80, 80, 80)),
    ))?;
    let (left, right) = rest.split_horizontally(SIZE.0 / 2);
    // The side view looks across the start→goal line: its horizontal axis is the distance
    // along it from the start.
    let dir = {
        let d = [ep.goal[0] - ep.start[0], ep.goal[1] - ep.start[1]];
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-9);
        [d[0] / n, d[1] / n]
    };
    let along = |p: &[f64; 3]| (p[0] - ep.start[0]) * dir[0] + (p[1] - ep.start[1]) * dir[1];
    let humans: Vec<(usize, &Joints)> = instants(steps)
        .into_iter()
        .map(|k| (k, setup.human_at(k)))
        .collect();
    let obstacles: Vec<[f64; 3]> = setup
        .scene
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p[2] > 0.05 && p[2] < 3.0)
        .step_by(3)
        .copied()
        .collect();
    // The closest approach: the MAV at step k + 1 and the nearest point of the body then.
    let k = ep.min_distance_step;
    let near = ep.path.get(k + 1).map(|&p| {
        let (c, d) = closest_body_point(p, setup.human_at(k + 1));
        (p, c, d)
    });

    for (panel, area) in [(0, &left), (1, &right)] {
        let project = |p: &[f64; 3]| -> (f64, f64) {
            if panel == 0 {
                (p[0], p[1])
            } else {
                (along(p), p[2])
            }
        };
        let mut pts: Vec<(f64, f64)> = ep.path.iter().map(project).collect();
        pts.push(project(&ep.goal));
        for (_, hmn) in &humans {
            pts.extend(hmn.iter().map(project));
        }
        let (mut lo, mut hi) = (
            (f64::INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for &(a, b) in &pts {
            lo = (lo.0.min(a), lo.1.min(b));
            hi = (hi.0.max(a), hi.1.max(b));
        }
        if panel == 1 {
            lo.1 = lo.1.min(0.0);
        }
        // One scale on both axes: widen the shorter span to the panel's aspect.
        let (pw, ph) = (
            SIZE.0 as f64 / 2.0 - 90.0,
            SIZE.1 as f64 - TITLE_HEIGHT as f64 - 90.0,
        );
        let pad = 0.6;
        let (mut sx, mut sy) = (hi.0 - lo.0 + 2.0 * pad, hi.1 - lo.1 + 2.0 * pad);
        if sx / pw > sy / ph {
            sy = sx / pw * ph;
        } else {
            sx = sy / ph * pw;
        }
        let cx = 0.5 * (lo.0 + hi.0);
        let cy = if panel == 1 {
            lo.1 - pad + 0.5 * sy
        } else {
            0.5 * (lo.1 + hi.1)
        };
        let (x0, x1, y0, y1) = (cx - 0.5 * sx, cx + 0.5 * sx, cy - 0.5 * sy, cy + 0.5 * sy);
        let marks = [project(&ep.start), project(&ep.goal)];
        let ((x0, x1, y0, y1), corner) = if panel == 0 {
            legend_view(&pts, &marks, (x0, x1, y0, y1))
        } else {
            ((x0, x1, y0, y1), SeriesLabelPosition::UpperRight)
        };
        let (sx, sy) = (x1 - x0, y1 - y0);
        let mut chart = ChartBuilder::on(area)
            .caption(
                if panel == 0 {
                    "top-down view"
                } else {
                    "side view across the start→goal line"
                },
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(if panel == 0 {
                "x (m)"
            } else {
                "along start→goal (m)"
            })
            .y_desc(if panel == 0 { "y (m)" } else { "z (m)" })
            .label_style(("sans-serif", 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        // The side view shows the obstacles within 1 m of the start→goal line (the rest would
        // hide it).
        let shown: Vec<&[f64; 3]> = obstacles
            .iter()
            .filter(|p| {
                panel == 0
                    || ((p[0] - ep.start[0]) * dir[1] - (p[1] - ep.start[1]) * dir[0]).abs() < 1.0
            })
            .collect();
        if !shown.is_empty() {
            chart
                .draw_series(shown.iter().map(|p| {
                    let (a, b) = project(p);
                    Circle::new((a, b), 1, RGBColor(150, 150, 150).filled())
                }))?
                .label(format!(
                    "scene ({}; side view: within 1 m of the line)",
                    setup.scene.as_ref().map_or("", |s| s.kind.as_str())
                ))
                .legend(|(x, y)| Circle::new((x + 10, y), 3, RGBColor(150, 150, 150).filled()));
        }
        if panel == 1 {
            chart.draw_series(LineSeries::new(
                [(x0, 0.0), (x1, 0.0)],
                BLACK.stroke_width(1),
            ))?;
        }
        let labels = label_positions(
            &humans
                .iter()
                .map(|(_, h)| project(&h[15]))
                .collect::<Vec<_>>(),
        );
        for (n, (step, hmn)) in humans.iter().enumerate() {
            let shade = (200.0 - 150.0 * n as f64 / (humans.len().max(2) - 1) as f64) as u8;
            let c = RGBColor(shade, shade, shade);
            let series = chart.draw_series(SMPL_PARENTS.iter().enumerate().skip(1).map(
                |(j, &parent)| {
                    PathElement::new(
                        vec![project(&hmn[j]), project(&hmn[parent as usize])],
                        c.stroke_width(3),
                    )
                },
            ))?;
            if n == 0 {
                series
                    .label("human at the labelled times")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                    });
            }
            chart.draw_series(std::iter::once(Text::new(
                format!("{:.1} s", *step as f64 * dt),
                labels[n],
                ("sans-serif", 13).into_font().color(&c),
            )))?;
        }
        let n = ep.path.len().max(2) - 1;
        chart
            .draw_series(ep.path.windows(2).enumerate().map(|(i, s)| {
                PathElement::new(
                    vec![project(&s[0]), project(&s[1])],
                    time_colour(i as f64 / n as f64).stroke_width(3),
                )
            }))?
            .label(format!(
                "MAV path, colour = time (0 → {:.1} s)",
                steps as f64 * dt
            ))
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], time_colour(0.6).stroke_width(3))
            });
        chart
            .draw_series(std::iter::once(Circle::new(
                project(&ep.start),
                7,
                RGBColor(30, 160, 60).filled(),
            )))?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, RGBColor(30, 160, 60).filled()));
        chart
            .draw_series(std::iter::once(Cross::new(
                project(&ep.goal),
                8,
                RGBColor(30, 70, 220).stroke_width(3),
            )))?
            .label("goal")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, RGBColor(30, 70, 220).stroke_width(2)));
        if let Some((p, c, d)) = near {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![project(&p), project(&c)],
                    RED.stroke_width(2),
                )))?
                .label(format!(
                    "closest approach {d:.2} m at {:.1} s",
                    (k + 1) as f64 * dt
                ))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
        // Scale bar: 1 m.
        let (bx, by) = (x0 + 0.05 * sx, y0 + 0.06 * sy);
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(bx, by), (bx + 1.0, by)],
            BLACK.stroke_width(4),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            "1 m",
            (bx + 0.3, by + 0.04 * sy),
            ("sans-serif", 14),
        )))?;
        if panel == 0 {
            chart
                .configure_series_labels()
                .position(corner)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 12))
                .draw()?;
        }
    }
    root.present()?;
    Ok(())
}

/// A view `(x0, x1, y0, y1)` of the top-down panel: the legend goes to the corner where it
/// hides the fewest of `pts` (the path and the human) and of `marks` (the start and the goal,
/// each weighing as much as 20 points); it spans about 3/5 of the width and 1/4 of the height,
/// and the scale bar holds the lower left. Where every corner would hide something, the view
/// grows upwards, at the same scale on both axes, until its top quarter is clear of
/// everything drawn. Returns the view and the corner.
fn legend_view(
    pts: &[(f64, f64)],
    marks: &[(f64, f64)],
    view: (f64, f64, f64, f64),
) -> ((f64, f64, f64, f64), SeriesLabelPosition) {
    let hidden = |(x0, x1, y0, y1): (f64, f64, f64, f64), left: bool, top: bool| {
        let (lw, lh) = (0.6 * (x1 - x0), 0.25 * (y1 - y0));
        let (ax, ay) = (
            if left { x0 } else { x1 - lw },
            if top { y1 - lh } else { y0 },
        );
        let inside = |(a, b): &&(f64, f64)| *a >= ax && *a <= ax + lw && *b >= ay && *b <= ay + lh;
        pts.iter().filter(inside).count() + 20 * marks.iter().filter(inside).count()
    };
    let corners = [(false, true), (true, true), (false, false)];
    let best = |v| {
        corners
            .iter()
            .enumerate()
            .min_by_key(|(_, &(l, t))| hidden(v, l, t))
            .map_or((0, 0), |(i, &(l, t))| (i, hidden(v, l, t)))
    };
    let (x0, x1, y0, y1) = view;
    let mut v = view;
    if best(v).1 > 0 {
        let top = pts.iter().chain(marks).map(|p| p.1).fold(y0, f64::max);
        let (sx, sy) = (x1 - x0, y1 - y0);
        let grown = ((top + 0.1 - y0) / 0.75).max(sy);
        let (cx, gx) = (0.5 * (x0 + x1), sx * grown / sy);
        v = (cx - 0.5 * gx, cx + 0.5 * gx, y0, y0 + grown);
    }
    let corner = match best(v).0 {
        1 => SeriesLabelPosition::UpperLeft,
        2 => SeriesLabelPosition::LowerRight,
        _ => SeriesLabelPosition::UpperRight,
    };
    (v, corner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_legend_takes_a_clear_corner_or_the_view_grows_to_make_one() {
        let count_hidden = |(x0, x1, y0, y1): (f64, f64, f64, f64),
                            c: &SeriesLabelPosition,
                            pts: &[(f64, f64)]| {
            let (lw, lh) = (0.6 * (x1 - x0), 0.25 * (y1 - y0));
            let (ax, ay) = match c {
                SeriesLabelPosition::UpperLeft => (x0, y1 - lh),
                SeriesLabelPosition::LowerRight => (x1 - lw, y0),
                _ => (x1 - lw, y1 - lh),
            };
            pts.iter()
                .filter(|(a, b)| *a >= ax && *a <= ax + lw && *b >= ay && *b <= ay + lh)
                .count()
        };
        let view = (0.0, 10.0, 0.0, 10.0);
        // A clear upper left: taken, the view unchanged.
        let path = [(9.0, 9.0), (9.0, 1.0), (5.0, 5.0)];
        let (v, c) = legend_view(&path, &[(9.0, 9.0), (5.0, 5.0)], view);
        assert_eq!(v, view);
        assert!(matches!(c, SeriesLabelPosition::UpperLeft));
        // The start at the upper left, the goal at the upper right, the path down the lower
        // right: every corner hides something, so the view grows upwards at the same aspect
        // and the legend hides nothing.
        let path = [(1.0, 9.0), (9.0, 1.0), (9.0, 5.0)];
        let marks = [(1.0, 9.0), (9.0, 9.5)];
        let (v, c) = legend_view(&path, &marks, view);
        assert!(v.3 > view.3 && v.2 == view.2, "{v:?}");
        assert!(((v.1 - v.0) / (v.3 - v.2) - 1.0).abs() < 1e-12, "{v:?}");
        let all: Vec<_> = path.iter().chain(&marks).copied().collect();
        assert_eq!(count_hidden(v, &c, &all), 0, "{v:?}");
        assert!(count_hidden(view, &c, &all) > 0);
    }

    #[test]
    fn time_labels_of_a_still_human_stack_instead_of_overprinting() {
        // Four heads: three at one place (a human standing still), one far away.
        let heads = [(1.0, 1.7), (1.02, 1.71), (1.0, 1.7), (3.0, 1.7)];
        let p = label_positions(&heads);
        let near =
            |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
        assert!(near(p[0], (1.0, 1.95)), "{:?}", p[0]);
        assert!(
            near(p[3], (3.0, 1.95)),
            "a label clear of the others stays above its head: {:?}",
            p[3]
        );
        for i in 0..p.len() {
            for j in 0..i {
                let (dx, dy) = ((p[i].0 - p[j].0).abs(), (p[i].1 - p[j].1).abs());
                assert!(
                    dx >= LABEL_BOX.0 || dy >= LABEL_BOX.1 - 1e-12,
                    "labels {j} and {i} overlap: {:?} {:?}",
                    p[j],
                    p[i]
                );
            }
        }
        assert!(p[1].1 > p[0].1 && p[2].1 > p[1].1, "{p:?}");
    }
}
