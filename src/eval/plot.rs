//! Precision–recall curves as PNG: axes, a 0.1 grid, tick labels and one curve per
//! difficulty, drawn with the raster canvas of [`crate::render::canvas`].
//!
//! As in the devkit's plots, point `i` of a curve sits at recall `i/40` with the
//! interpolated precision of threshold `i`.

use super::{Difficulty, EvalReport, IouSet, Metric};
use crate::render::canvas::{Rgb, RgbImage, Stroke, encode_png, text_width};

/// Plot size in pixels.
pub const WIDTH: u32 = 640;
/// Plot size in pixels.
pub const HEIGHT: u32 = 480;

const LEFT: f32 = 64.0;
const RIGHT: f32 = 24.0;
const TOP: f32 = 44.0;
const BOTTOM: f32 = 52.0;

/// Curve colour of a difficulty.
pub fn difficulty_color(d: Difficulty) -> Rgb {
    match d {
        Difficulty::Easy => [0, 150, 60],
        Difficulty::Moderate => [30, 90, 220],
        Difficulty::Hard => [210, 40, 40],
        Difficulty::All => [90, 90, 90],
    }
}

/// One curve to draw: legend text, colour, 41 precision values.
#[derive(Debug, Clone, PartialEq)]
pub struct Series<'a> {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: Rgb,
    /// Interpolated precision at recall `i/40`.
    pub precision: &'a [f64],
}

/// Draws a precision–recall plot.
pub fn pr_plot(title: &str, series: &[Series]) -> RgbImage {
    let mut img = RgbImage::new(WIDTH, HEIGHT, [255, 255, 255]);
    let (x0, x1) = (LEFT, WIDTH as f32 - RIGHT);
    let (y0, y1) = (TOP, HEIGHT as f32 - BOTTOM);
    let px = |r: f64| x0 + (x1 - x0) * r as f32;
    let py = |p: f64| y1 - (y1 - y0) * p as f32;
    let grid = Stroke::solid([225, 225, 225], 1);
    let axis = Stroke::solid([0, 0, 0], 1);
    for k in 0..=10 {
        let t = k as f64 / 10.0;
        img.line([px(t), y0], [px(t), y1], grid);
        img.line([x0, py(t)], [x1, py(t)], grid);
        let label = format!("{t:.1}");
        let w = text_width(&label, 1);
        img.text(px(t) as i64 - w / 2, y1 as i64 + 6, &label, [0; 3], 1);
        img.text(x0 as i64 - w - 6, py(t) as i64 - 4, &label, [0; 3], 1);
    }
    img.polygon(&[[x0, y0], [x1, y0], [x1, y1], [x0, y1]], axis);
    let tw = text_width(title, 2);
    img.text((WIDTH as i64 - tw) / 2, 12, title, [0; 3], 2);
    let xl = "Recall";
    img.text(
        ((x0 + x1) / 2.0) as i64 - text_width(xl, 1),
        HEIGHT as i64 - 24,
        xl,
        [0; 3],
        2,
    );
    // Vertical axis label, one letter a line.
    for (i, ch) in "Precision".chars().enumerate() {
        img.text(
            6,
            (y0 + 60.0) as i64 + i as i64 * 18,
            &ch.to_string(),
            [0; 3],
            2,
        );
    }
    for s in series {
        let pts: Vec<[f32; 2]> = s
            .precision
            .iter()
            .enumerate()
            .map(|(i, &p)| [px(i as f64 / 40.0), py(p.clamp(0.0, 1.0))])
            .collect();
        for w in pts.windows(2) {
            img.line(w[0], w[1], Stroke::solid(s.color, 2));
        }
    }
    // Legend, bottom left inside the axes.
    for (i, s) in series.iter().enumerate() {
        let y = y1 as i64 - 20 - (series.len() - 1 - i) as i64 * 16;
        let x = x0 as i64 + 12;
        img.fill_rect(x, y + 2, x + 18, y + 6, s.color);
        img.text(x + 24, y, &s.label, [0; 3], 1);
    }
    img
}

fn file_stem(class: &str) -> String {
    class
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect()
}

/// The PR-curve PNGs of a report, as `(file name, bytes)`: `pr_<class>.png` (BEV),
/// `pr3d_<class>.png` (3D) and, with image boxes, `pr2d_<class>.png`, all at the
/// official IoU.
pub fn pr_curves(report: &EvalReport) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for class in &report.config.classes {
        for (metric, prefix, what) in [
            (Metric::Bev, "pr", "BEV"),
            (Metric::Box3d, "pr3d", "3D"),
            (Metric::Image, "pr2d", "2D"),
        ] {
            let entries: Vec<_> = Difficulty::ALL
                .iter()
                .filter_map(|&d| report.entry(class, metric, IouSet::Official, d))
                .collect();
            if entries.is_empty() {
                continue;
            }
            let series: Vec<Series> = entries
                .iter()
                .map(|e| Series {
                    label: format!(
                        "{} AP40 {}",
                        e.difficulty.name(),
                        e.curve
                            .ap_r40
                            .map_or("n/a".to_string(), |v| format!("{v:.2}"))
                    ),
                    color: difficulty_color(e.difficulty),
                    precision: &e.curve.precision,
                })
                .collect();
            let title = format!(
                "{class} {what} (IoU {})",
                IouSet::Official.min_overlap(class)
            );
            let img = pr_plot(&title, &series);
            out.push((
                format!("{prefix}_{}.png", file_stem(class)),
                encode_png(&img),
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_draws_curves_in_their_colours() {
        let p = vec![1.0; 41];
        let img = pr_plot(
            "Car BEV",
            &[Series {
                label: "easy".into(),
                color: difficulty_color(Difficulty::Easy),
                precision: &p,
            }],
        );
        assert_eq!((img.width, img.height), (WIDTH, HEIGHT));
        // The precision-1 line runs along the top of the axes.
        let top = TOP as u32;
        let n = img.count_color(
            difficulty_color(Difficulty::Easy),
            0,
            top - 2,
            WIDTH,
            top + 2,
        );
        assert!(n > 400, "{n}");
        assert_eq!(file_stem("Person_sitting"), "person_sitting");
    }
}
