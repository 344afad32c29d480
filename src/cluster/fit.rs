//! An oriented rectangle around a cluster's BEV points: the L-shape fit by the *closeness*
//! criterion.
//!
//! A LiDAR sees a car from one corner as two perpendicular sides (an "L") and from above as
//! its filled outline; the box's sides are the directions along which the points crowd
//! against the edges of their bounding rectangle. For every heading θ in `[0°, 90°)` (1°
//! steps, then 0.1° steps around the best), the points are projected on `e1 = (cos θ,
//! sin θ)` and `e2 = (−sin θ, cos θ)`; each point's distance to the nearer edge of the
//! bounding rectangle in that frame is `d = min(d1, d2)` (floored at [`D0`]) and the heading's
//! score is `Σ 1/d`. The best heading's bounding rectangle is the box. (The minimum-area
//! rectangle cannot tell the two sides of an "L" from its hypotenuse: for a right triangle
//! both rectangles have the same area.)

use crate::geometry::{RotRect, normalize_angle};

/// Floor of a point's edge distance in the score (m): points on an edge count alike.
const D0: f64 = 0.02;
/// At most this many points enter the search (an even subsample of larger clusters).
const MAX_POINTS: usize = 600;
/// The smallest side a fitted rectangle gets (m).
pub const MIN_SIDE: f32 = 0.1;

/// Score of heading `theta` (radians) and the bounding rectangle in its frame
/// `(min1, max1, min2, max2)`.
fn score(pts: &[[f64; 2]], theta: f64) -> (f64, [f64; 4]) {
    let (s, c) = theta.sin_cos();
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in pts {
        let (u, v) = (p[0] * c + p[1] * s, -p[0] * s + p[1] * c);
        b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
    }
    let mut total = 0.0;
    for p in pts {
        let (u, v) = (p[0] * c + p[1] * s, -p[0] * s + p[1] * c);
        let d1 = (u - b[0]).min(b[1] - u);
        let d2 = (v - b[2]).min(b[3] - v);
        total += 1.0 / d1.min(d2).max(D0);
    }
    (total, b)
}

/// The oriented rectangle of `xy` (see the module docs): `l` along the longer side, yaw in
/// `(−π/2, π/2]` (a shape has no front), both sides at least [`MIN_SIDE`]. `None` for no
/// finite point.
pub fn fit_rect(xy: &[[f32; 2]]) -> Option<RotRect> {
    let finite: Vec<[f32; 2]> = xy
        .iter()
        .copied()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    if finite.is_empty() {
        return None;
    }
    let stride = finite.len().div_ceil(MAX_POINTS);
    let (mut ox, mut oy) = (0.0f64, 0.0f64);
    for p in &finite {
        ox += p[0] as f64;
        oy += p[1] as f64;
    }
    let n = finite.len() as f64;
    let (ox, oy) = (ox / n, oy / n);
    let pts: Vec<[f64; 2]> = finite
        .iter()
        .step_by(stride)
        .map(|p| [p[0] as f64 - ox, p[1] as f64 - oy])
        .collect();
    let best = |thetas: &mut dyn Iterator<Item = f64>| {
        thetas
            .map(|t| (t, score(&pts, t).0))
            .fold(
                (0.0, f64::NEG_INFINITY),
                |a, b| if b.1 > a.1 { b } else { a },
            )
            .0
    };
    let coarse = best(&mut (0..90).map(|d| (d as f64).to_radians()));
    let fine = best(&mut (-10..=10).map(|k| coarse + (k as f64 * 0.1).to_radians()));
    // The bounding rectangle over every point, not only the subsample.
    let (s, c) = fine.sin_cos();
    let all: Vec<[f64; 2]> = finite
        .iter()
        .map(|p| [p[0] as f64 - ox, p[1] as f64 - oy])
        .collect();
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in &all {
        let (u, v) = (p[0] * c + p[1] * s, -p[0] * s + p[1] * c);
        b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
    }
    let (cu, cv) = ((b[0] + b[1]) / 2.0, (b[2] + b[3]) / 2.0);
    let (x, y) = (ox + cu * c - cv * s, oy + cu * s + cv * c);
    let (side1, side2) = ((b[1] - b[0]) as f32, (b[3] - b[2]) as f32);
    let (l, w, yaw) = if side1 >= side2 {
        (side1, side2, fine)
    } else {
        (side2, side1, fine + std::f64::consts::FRAC_PI_2)
    };
    Some(RotRect {
        x: x as f32,
        y: y as f32,
        l: l.max(MIN_SIDE),
        w: w.max(MIN_SIDE),
        yaw: half_turn(yaw as f32),
    })
}

/// `a` wrapped to `(−π/2, π/2]`.
pub fn half_turn(a: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let mut a = normalize_angle(a);
    if a > FRAC_PI_2 {
        a -= PI;
    } else if a <= -FRAC_PI_2 {
        a += PI;
    }
    a
}
