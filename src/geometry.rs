//! Rotated bird's-eye-view rectangles and oriented 3D boxes in the LiDAR frame
//! (x forward, y left, z up, metres), with exact polygon IoU.
//!
//! - [`RotRect`]: a BEV rectangle; `l` lies along its heading `(cos yaw, sin yaw)`,
//!   `w` across it. Yaw is counter-clockwise from +x toward +y.
//! - [`intersection_area`] clips one convex quadrilateral against the other
//!   (Sutherland–Hodgman) and measures the result with the shoelace formula;
//!   [`iou_bev`] and [`iou_3d`] build on it.
//! - Degenerate input (zero or negative size, non-finite values) gives an area and an
//!   IoU of 0, never NaN.
//!
//! The arithmetic runs in `f64` around a local origin (the first box's centre), so
//! the results do not depend on how far the boxes are from the sensor.

use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// Wraps an angle to `(-π, π]`. `f32`'s `±PI` (what `atan2` returns on the negative
/// x axis) both give `PI`. Non-finite input is returned unchanged.
pub fn normalize_angle(a: f32) -> f32 {
    if !a.is_finite() {
        return a;
    }
    if a == -PI {
        return PI;
    }
    let tau = std::f64::consts::TAU;
    let mut r = (a as f64).rem_euclid(tau);
    // f32's π is a little above the real one: treat it as the top of the interval.
    if r > PI as f64 {
        r -= tau;
    }
    let r = r as f32;
    // Rounding to f32 can land on -π, which lies outside the interval.
    if r <= -PI { PI } else { r }
}

/// A rotated rectangle in the BEV plane of the LiDAR frame, metres / radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotRect {
    /// Centre x (forward).
    pub x: f32,
    /// Centre y (left).
    pub y: f32,
    /// Length, along the heading.
    pub l: f32,
    /// Width, across the heading.
    pub w: f32,
    /// Heading, counter-clockwise from +x.
    pub yaw: f32,
}

impl RotRect {
    /// The four corners, counter-clockwise, starting at front-right
    /// (`+l/2` along the heading, `-w/2` across it).
    pub fn corners(&self) -> [[f32; 2]; 4] {
        let c = self.corners_f64(0.0, 0.0);
        c.map(|p| [p[0] as f32, p[1] as f32])
    }

    /// Area `l·w`; 0 for a degenerate rectangle.
    pub fn area(&self) -> f32 {
        if self.is_valid() {
            self.l * self.w
        } else {
            0.0
        }
    }

    /// Whether `(x, y)` lies in the rectangle grown by `margin` metres on every side.
    pub fn contains(&self, x: f32, y: f32, margin: f32) -> bool {
        let (along, across) = self.local(x, y);
        along.abs() <= self.l / 2.0 + margin && across.abs() <= self.w / 2.0 + margin
    }

    /// `(x, y)` in the rectangle's own frame: its offsets from the centre along the length
    /// and across the width, metres.
    pub fn local(&self, x: f32, y: f32) -> (f32, f32) {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (x - self.x, y - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// True when every field is finite and both sides are positive.
    pub fn is_valid(&self) -> bool {
        [self.x, self.y, self.l, self.w, self.yaw]
            .iter()
            .all(|v| v.is_finite())
            && self.l > 0.0
            && self.w > 0.0
    }

    /// Corners relative to the origin `(ox, oy)`, counter-clockwise, in f64.
    fn corners_f64(&self, ox: f64, oy: f64) -> [[f64; 2]; 4] {
        let (s, c) = (self.yaw as f64).sin_cos();
        let (hl, hw) = (self.l as f64 / 2.0, self.w as f64 / 2.0);
        let (cx, cy) = (self.x as f64 - ox, self.y as f64 - oy);
        // Local (along, across) offsets in counter-clockwise order.
        [(hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)]
            .map(|(a, b)| [cx + a * c - b * s, cy + a * s + b * c])
    }
}

/// Area of the intersection of two rotated rectangles, square metres.
/// 0 when either is degenerate or they do not touch.
pub fn intersection_area(a: &RotRect, b: &RotRect) -> f32 {
    if !a.is_valid() || !b.is_valid() {
        return 0.0;
    }
    // Quick reject: circumscribed circles apart.
    let (dx, dy) = ((a.x - b.x) as f64, (a.y - b.y) as f64);
    let ra = ((a.l as f64).hypot(a.w as f64)) / 2.0;
    let rb = ((b.l as f64).hypot(b.w as f64)) / 2.0;
    if dx * dx + dy * dy >= (ra + rb) * (ra + rb) {
        return 0.0;
    }
    let (ox, oy) = (a.x as f64, a.y as f64);
    let pa = a.corners_f64(ox, oy);
    let pb = b.corners_f64(ox, oy);
    let area = polygon_area(clip_convex(&pa, &pb).as_slice());
    let max = (a.l as f64 * a.w as f64).min(b.l as f64 * b.w as f64);
    area.clamp(0.0, max) as f32
}

/// Intersection over union of two rotated rectangles, in `[0, 1]`.
pub fn iou_bev(a: &RotRect, b: &RotRect) -> f32 {
    let inter = intersection_area(a, b) as f64;
    let union = a.area() as f64 + b.area() as f64 - inter;
    ratio(inter, union)
}

/// `num / den` clamped to `[0, 1]`, 0 when the denominator vanishes.
fn ratio(num: f64, den: f64) -> f32 {
    if den.is_nan() || den <= 1e-12 || !num.is_finite() {
        return 0.0;
    }
    (num / den).clamp(0.0, 1.0) as f32
}

/// A convex polygon of at most 8 vertices on the stack: what clipping a rectangle by the
/// four half-planes of another can give (each half-plane adds at most one vertex).
#[derive(Clone, Copy)]
struct Poly8 {
    pts: [[f64; 2]; 8],
    n: usize,
}

impl Poly8 {
    fn from_quad(q: &[[f64; 2]; 4]) -> Self {
        let mut pts = [[0.0; 2]; 8];
        pts[..4].copy_from_slice(q);
        Poly8 { pts, n: 4 }
    }

    fn push(&mut self, p: [f64; 2]) {
        // Never more than 8 for convex inputs; a ninth (numerically degenerate) is dropped.
        if self.n < self.pts.len() {
            self.pts[self.n] = p;
            self.n += 1;
        }
    }

    fn as_slice(&self) -> &[[f64; 2]] {
        &self.pts[..self.n]
    }
}

/// Sutherland–Hodgman: the part of convex rectangle `subject` inside convex,
/// counter-clockwise polygon `clip`. No allocation: NMS calls this for every pair.
fn clip_convex(subject: &[[f64; 2]; 4], clip: &[[f64; 2]; 4]) -> Poly8 {
    let mut out = Poly8::from_quad(subject);
    for k in 0..clip.len() {
        if out.n == 0 {
            break;
        }
        let e0 = clip[k];
        let e1 = clip[(k + 1) % clip.len()];
        // Signed distance (scaled) of p to the left of the edge e0→e1: ≥ 0 is inside.
        let side =
            |p: [f64; 2]| (e1[0] - e0[0]) * (p[1] - e0[1]) - (e1[1] - e0[1]) * (p[0] - e0[0]);
        let input = out;
        out.n = 0;
        let pts = input.as_slice();
        for idx in 0..pts.len() {
            let cur = pts[idx];
            let prev = pts[(idx + pts.len() - 1) % pts.len()];
            let (dc, dp) = (side(cur), side(prev));
            if dc >= 0.0 {
                if dp < 0.0 {
                    out.push(cross_point(prev, cur, dp, dc));
                }
                out.push(cur);
            } else if dp >= 0.0 {
                out.push(cross_point(prev, cur, dp, dc));
            }
        }
    }
    out
}

/// The point where segment p→q crosses the clip line, given the signed sides `dp`, `dq`
/// (of opposite sign).
fn cross_point(p: [f64; 2], q: [f64; 2], dp: f64, dq: f64) -> [f64; 2] {
    let t = dp / (dp - dq);
    [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]
}

/// Shoelace area (absolute) of a simple polygon.
fn polygon_area(p: &[[f64; 2]]) -> f64 {
    if p.len() < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..p.len() {
        let (a, b) = (p[i], p[(i + 1) % p.len()]);
        s += a[0] * b[1] - a[1] * b[0];
    }
    (s / 2.0).abs()
}

/// An oriented 3D box in the LiDAR frame: centre, size (`l` along the heading, `w`
/// across, `h` up) and yaw about +z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Box3d {
    /// Centre x.
    pub x: f32,
    /// Centre y.
    pub y: f32,
    /// Centre z (half-way up the box).
    pub z: f32,
    /// Length along the heading.
    pub l: f32,
    /// Width across the heading.
    pub w: f32,
    /// Height.
    pub h: f32,
    /// Heading about +z, counter-clockwise from +x.
    pub yaw: f32,
}

impl Box3d {
    /// The BEV footprint.
    pub fn bev(&self) -> RotRect {
        RotRect {
            x: self.x,
            y: self.y,
            l: self.l,
            w: self.w,
            yaw: self.yaw,
        }
    }

    /// The eight corners: the bottom face counter-clockwise (as [`RotRect::corners`]),
    /// then the top face in the same order.
    pub fn corners(&self) -> [[f32; 3]; 8] {
        let c = self.bev().corners();
        let (z0, z1) = (self.z - self.h / 2.0, self.z + self.h / 2.0);
        std::array::from_fn(|i| {
            let p = c[i % 4];
            [p[0], p[1], if i < 4 { z0 } else { z1 }]
        })
    }

    /// Volume `l·w·h`; 0 for a degenerate box.
    pub fn volume(&self) -> f32 {
        if self.bev().is_valid() && self.h.is_finite() && self.h > 0.0 && self.z.is_finite() {
            self.l * self.w * self.h
        } else {
            0.0
        }
    }
}

/// 3D intersection over union: BEV intersection × height overlap over the union of
/// the volumes, in `[0, 1]`.
pub fn iou_3d(a: &Box3d, b: &Box3d) -> f32 {
    let (va, vb) = (a.volume() as f64, b.volume() as f64);
    if va <= 0.0 || vb <= 0.0 {
        return 0.0;
    }
    let top = ((a.z + a.h / 2.0) as f64).min((b.z + b.h / 2.0) as f64);
    let bottom = ((a.z - a.h / 2.0) as f64).max((b.z - b.h / 2.0) as f64);
    let dz = top - bottom;
    if dz <= 0.0 {
        return 0.0;
    }
    let inter = intersection_area(&a.bev(), &b.bev()) as f64 * dz;
    ratio(inter, va + vb - inter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};

    fn rect(x: f32, y: f32, l: f32, w: f32, yaw: f32) -> RotRect {
        RotRect { x, y, l, w, yaw }
    }

    #[test]
    fn contains_follows_the_heading_and_the_margin() {
        // 4 m along a heading of 90°, 2 m across: it spans y ∈ [-2, 2], x ∈ [-1, 1].
        let r = rect(0.0, 0.0, 4.0, 2.0, FRAC_PI_2);
        assert!(r.contains(0.0, 1.9, 0.0));
        assert!(!r.contains(1.9, 0.0, 0.0));
        assert!(!r.contains(0.0, 2.2, 0.0));
        assert!(r.contains(0.0, 2.2, 0.25));
        assert!(r.contains(1.2, 0.0, 0.25));
    }

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn normalize_wraps_into_half_open_interval() {
        assert!(close(normalize_angle(0.0), 0.0, 1e-7));
        assert_eq!(normalize_angle(PI), PI);
        assert_eq!(normalize_angle(-PI), PI);
        let wrapped = normalize_angle(-PI - 1e-6);
        assert!(wrapped > 0.0 && close(wrapped, PI, 1e-5), "{wrapped}");
        assert!(close(normalize_angle(3.0 * PI), PI, 1e-5));
        assert!(close(
            normalize_angle(-FRAC_PI_2 - 2.0 * PI),
            -FRAC_PI_2,
            1e-5
        ));
        assert!(close(normalize_angle(1.5 * PI), -FRAC_PI_2, 1e-5));
        for k in -20..20 {
            let a = normalize_angle(k as f32 * 0.77);
            assert!(a > -PI && a <= PI, "{a}");
        }
        assert!(normalize_angle(f32::NAN).is_nan());
    }

    #[test]
    fn corners_are_counter_clockwise_and_heading_along_l() {
        let r = rect(1.0, 2.0, 4.0, 2.0, FRAC_PI_2);
        let c = r.corners();
        // Heading +y: front-right corner is at (x + w/2, y + l/2).
        assert!(
            close(c[0][0], 2.0, 1e-6) && close(c[0][1], 4.0, 1e-6),
            "{c:?}"
        );
        assert!(
            close(c[1][0], 0.0, 1e-6) && close(c[1][1], 4.0, 1e-6),
            "{c:?}"
        );
        let signed: f32 = (0..4)
            .map(|i| {
                let (a, b) = (c[i], c[(i + 1) % 4]);
                a[0] * b[1] - a[1] * b[0]
            })
            .sum::<f32>()
            / 2.0;
        assert!(close(signed, 8.0, 1e-5), "CCW signed area {signed}");
        assert_eq!(r.area(), 8.0);
    }

    #[test]
    fn identical_boxes() {
        let a = rect(10.0, -3.0, 3.9, 1.6, 0.3);
        assert!(close(intersection_area(&a, &a), 3.9 * 1.6, 1e-5));
        assert!(close(iou_bev(&a, &a), 1.0, 1e-6));
    }

    #[test]
    fn square_rotated_by_90_degrees_is_itself() {
        let a = rect(0.0, 0.0, 2.0, 2.0, 0.0);
        let b = rect(0.0, 0.0, 2.0, 2.0, FRAC_PI_2);
        assert!(close(iou_bev(&a, &b), 1.0, 1e-6));
    }

    #[test]
    fn square_rotated_by_45_degrees() {
        // Unit-side squares, one turned by 45°: the intersection is a regular octagon
        // of area 2(√2 − 1) ≈ 0.828427.
        let a = rect(0.0, 0.0, 1.0, 1.0, 0.0);
        let b = rect(0.0, 0.0, 1.0, 1.0, FRAC_PI_4);
        let inter = 2.0 * (2f32.sqrt() - 1.0);
        assert!(close(intersection_area(&a, &b), inter, 1e-5));
        assert!(close(iou_bev(&a, &b), inter / (2.0 - inter), 1e-5));
    }

    #[test]
    fn long_box_crossing_at_right_angle() {
        // 4×2 box along x and the same along y: overlap is the central 2×2 square.
        let a = rect(0.0, 0.0, 4.0, 2.0, 0.0);
        let b = rect(0.0, 0.0, 4.0, 2.0, FRAC_PI_2);
        assert!(close(intersection_area(&a, &b), 4.0, 1e-5));
        assert!(close(iou_bev(&a, &b), 4.0 / 12.0, 1e-6));
    }

    #[test]
    fn half_overlap() {
        // Shifted by half the length: intersection 2×2 = 4 of 8 each → 4/12.
        let a = rect(0.0, 0.0, 4.0, 2.0, 0.0);
        let b = rect(2.0, 0.0, 4.0, 2.0, 0.0);
        assert!(close(intersection_area(&a, &b), 4.0, 1e-5));
        assert!(close(iou_bev(&a, &b), 1.0 / 3.0, 1e-6));
    }

    #[test]
    fn disjoint_and_touching() {
        let a = rect(0.0, 0.0, 2.0, 2.0, 0.0);
        assert_eq!(iou_bev(&a, &rect(5.0, 5.0, 2.0, 2.0, 0.3)), 0.0);
        // Sharing an edge: zero area.
        assert!(iou_bev(&a, &rect(2.0, 0.0, 2.0, 2.0, 0.0)) < 1e-6);
        // Circumcircles overlap but the boxes do not.
        assert!(iou_bev(&a, &rect(2.3, 2.3, 2.0, 2.0, 0.0)) == 0.0);
    }

    #[test]
    fn nested() {
        let outer = rect(0.0, 0.0, 4.0, 4.0, 0.0);
        let inner = rect(0.5, 0.0, 1.0, 2.0, 0.7);
        assert!(close(intersection_area(&outer, &inner), 2.0, 1e-5));
        assert!(close(iou_bev(&outer, &inner), 2.0 / 16.0, 1e-6));
        assert!(close(iou_bev(&inner, &outer), 2.0 / 16.0, 1e-6));
    }

    #[test]
    fn degenerate_boxes_give_zero() {
        let a = rect(0.0, 0.0, 2.0, 2.0, 0.0);
        for bad in [
            rect(0.0, 0.0, 0.0, 2.0, 0.0),
            rect(0.0, 0.0, 2.0, 0.0, 0.0),
            rect(0.0, 0.0, 0.0, 0.0, 0.0),
            rect(0.0, 0.0, -1.0, 2.0, 0.0),
            rect(f32::NAN, 0.0, 2.0, 2.0, 0.0),
            rect(0.0, 0.0, f32::INFINITY, 2.0, 0.0),
            rect(0.0, 0.0, 2.0, 2.0, f32::NAN),
        ] {
            assert_eq!(iou_bev(&a, &bad), 0.0, "{bad:?}");
            assert_eq!(iou_bev(&bad, &bad), 0.0, "{bad:?}");
            assert_eq!(intersection_area(&bad, &a), 0.0);
            assert_eq!(bad.area(), 0.0);
        }
        let b = Box3d {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            l: 1.0,
            w: 1.0,
            h: 0.0,
            yaw: 0.0,
        };
        assert_eq!(iou_3d(&b, &b), 0.0);
    }

    fn cube(x: f32, z: f32, h: f32) -> Box3d {
        Box3d {
            x,
            y: 0.0,
            z,
            l: 2.0,
            w: 2.0,
            h,
            yaw: 0.0,
        }
    }

    #[test]
    fn iou_3d_hand_computed() {
        let a = cube(0.0, 0.0, 2.0);
        assert!(close(iou_3d(&a, &a), 1.0, 1e-6));
        // Half the height overlapping: 4 / (8 + 8 - 4).
        assert!(close(iou_3d(&a, &cube(0.0, 1.0, 2.0)), 4.0 / 12.0, 1e-6));
        // Half in x and half in z: 2 / (16 - 2).
        assert!(close(iou_3d(&a, &cube(1.0, 1.0, 2.0)), 2.0 / 14.0, 1e-6));
        // Stacked, touching: 0.
        assert_eq!(iou_3d(&a, &cube(0.0, 2.0, 2.0)), 0.0);
        assert_eq!(iou_3d(&a, &cube(0.0, 5.0, 2.0)), 0.0);
    }

    #[test]
    fn box_corners() {
        let b = Box3d {
            x: 1.0,
            y: 2.0,
            z: 0.5,
            l: 4.0,
            w: 2.0,
            h: 1.0,
            yaw: 0.0,
        };
        let c = b.corners();
        assert_eq!(c[0], [3.0, 1.0, 0.0]);
        assert_eq!(c[1], [3.0, 3.0, 0.0]);
        assert_eq!(c[2], [-1.0, 3.0, 0.0]);
        assert_eq!(c[3], [-1.0, 1.0, 0.0]);
        assert_eq!(c[4], [3.0, 1.0, 1.0]);
        assert_eq!(c[7], [-1.0, 1.0, 1.0]);
        assert_eq!(b.bev().area(), 8.0);
        assert_eq!(b.volume(), 8.0);
    }

    fn any_rect() -> impl Strategy<Value = RotRect> {
        (
            -40.0f32..40.0,
            -40.0f32..40.0,
            0.2f32..8.0,
            0.2f32..8.0,
            -4.0f32..4.0,
        )
            .prop_map(|(x, y, l, w, yaw)| rect(x, y, l, w, yaw))
    }

    /// A second box near the first, so that overlaps are common.
    fn pair() -> impl Strategy<Value = (RotRect, RotRect)> {
        (
            any_rect(),
            -4.0f32..4.0,
            -4.0f32..4.0,
            0.2f32..8.0,
            0.2f32..8.0,
            -4.0f32..4.0,
        )
            .prop_map(|(a, dx, dy, l, w, yaw)| (a, rect(a.x + dx, a.y + dy, l, w, yaw)))
    }

    fn moved(r: &RotRect, tx: f32, ty: f32, th: f32) -> RotRect {
        let (s, c) = th.sin_cos();
        rect(
            c * r.x - s * r.y + tx,
            s * r.x + c * r.y + ty,
            r.l,
            r.w,
            r.yaw + th,
        )
    }

    proptest! {
        #[test]
        fn iou_is_symmetric_and_bounded((a, b) in pair()) {
            let ab = iou_bev(&a, &b);
            let ba = iou_bev(&b, &a);
            prop_assert!((0.0..=1.0).contains(&ab), "{ab}");
            prop_assert!((ab - ba).abs() < 1e-4, "{ab} vs {ba}");
            let inter = intersection_area(&a, &b);
            prop_assert!(inter <= a.area().min(b.area()) + 1e-4);
        }

        #[test]
        fn iou_with_itself_is_one(a in any_rect()) {
            prop_assert!((iou_bev(&a, &a) - 1.0).abs() < 1e-4);
        }

        #[test]
        fn iou_is_invariant_under_rigid_motion(
            (a, b) in pair(),
            tx in -30.0f32..30.0,
            ty in -30.0f32..30.0,
            th in -3.2f32..3.2,
        ) {
            let before = iou_bev(&a, &b);
            let after = iou_bev(&moved(&a, tx, ty, th), &moved(&b, tx, ty, th));
            prop_assert!((before - after).abs() < 2e-3, "{before} vs {after}");
        }

        #[test]
        fn iou_3d_is_symmetric_and_bounded(
            (a, b) in pair(),
            za in -2.0f32..2.0,
            zb in -2.0f32..2.0,
            ha in 0.2f32..3.0,
            hb in 0.2f32..3.0,
        ) {
            let a3 = Box3d { x: a.x, y: a.y, z: za, l: a.l, w: a.w, h: ha, yaw: a.yaw };
            let b3 = Box3d { x: b.x, y: b.y, z: zb, l: b.l, w: b.w, h: hb, yaw: b.yaw };
            let ab = iou_3d(&a3, &b3);
            prop_assert!((0.0..=1.0).contains(&ab));
            prop_assert!((ab - iou_3d(&b3, &a3)).abs() < 1e-4);
            prop_assert!(ab <= iou_bev(&a, &b) + 1e-4);
            prop_assert!((iou_3d(&a3, &a3) - 1.0).abs() < 1e-4);
        }
    }
}
