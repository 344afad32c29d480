//! Seeded training-time augmentation of a frame and its boxes, applied in the LiDAR frame
//! before BEV encoding: global rotation about z, global scaling, mirror in y, and optional
//! per-object jitter (the points inside a box move and turn with it). The global part is
//! returned as a [`View`], so masks of the recorded frame (the camera's field of view)
//! can be looked up from the augmented one.

use burn::config::Config;
use rand::Rng;

use super::targets::GtBox;
use crate::geometry::{RotRect, normalize_angle};
use crate::pointcloud::Point;

/// Which augmentations run, and how strongly.
#[derive(Config, Debug, PartialEq)]
pub struct AugmentConfig {
    /// Master switch (augmentation only ever applies to the training split).
    #[config(default = true)]
    pub enabled: bool,
    /// Global rotation about z, uniform in ±this, radians.
    #[config(default = "std::f32::consts::FRAC_PI_4")]
    pub rotation: f32,
    /// Global rotation of the frames labelled all round (a `fov=all` source: a pole's),
    /// ± radians, in place of [`AugmentConfig::rotation`] (`None`: the same). Turned by up
    /// to π, the part of a pole's frame behind the sensor lands in the region the
    /// network sees; a frame labelled only in the camera's view gains nothing from that.
    pub rotation_all_round: Option<f32>,
    /// Global scale, lower bound.
    #[config(default = 0.95)]
    pub scale_min: f32,
    /// Global scale, upper bound.
    #[config(default = 1.05)]
    pub scale_max: f32,
    /// Mirror in y (y → −y, yaw → −yaw) with probability 1/2.
    #[config(default = true)]
    pub flip_y: bool,
    /// Per-object translation, uniform in ±this metres (0 = off).
    #[config(default = 0.0)]
    pub jitter_translation: f32,
    /// Per-object rotation about its centre, uniform in ±this radians (0 = off).
    #[config(default = 0.0)]
    pub jitter_rotation: f32,
}

/// The global part of an augmentation as a map of the LiDAR plane: a point `p` of the
/// frame as recorded lands at `flip(scale · R(theta) · p)` (per-object jitter aside).
/// Masks defined in the recorded frame (the camera's field of view) are looked up through
/// [`View::invert`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Rotation about z, radians (applied first).
    pub theta: f32,
    /// Scale about the sensor (second).
    pub scale: f32,
    /// Mirror in y (last).
    pub flip_y: bool,
}

impl View {
    /// No transform.
    pub const IDENTITY: View = View {
        theta: 0.0,
        scale: 1.0,
        flip_y: false,
    };

    /// Recorded frame → augmented frame.
    pub fn apply(&self, x: f32, y: f32) -> (f32, f32) {
        let (s, c) = self.theta.sin_cos();
        let (x, y) = (self.scale * (c * x - s * y), self.scale * (s * x + c * y));
        if self.flip_y { (x, -y) } else { (x, y) }
    }

    /// Augmented frame → recorded frame (the inverse of [`Self::apply`]).
    pub fn invert(&self, x: f32, y: f32) -> (f32, f32) {
        let y = if self.flip_y { -y } else { y };
        let (x, y) = (x / self.scale, y / self.scale);
        let (s, c) = self.theta.sin_cos();
        (c * x + s * y, -s * x + c * y)
    }

    /// A footprint moved by [`Self::apply`].
    pub fn apply_rect(&self, r: &RotRect) -> RotRect {
        let (x, y) = self.apply(r.x, r.y);
        let yaw = if self.flip_y {
            -(r.yaw + self.theta)
        } else {
            r.yaw + self.theta
        };
        RotRect {
            x,
            y,
            l: r.l * self.scale,
            w: r.w * self.scale,
            yaw: normalize_angle(yaw),
        }
    }
}

/// Applies `cfg` to `points` and `boxes` in place, drawing from `rng`; returns the
/// global transform it applied.
pub fn augment(
    points: &mut [Point],
    boxes: &mut [GtBox],
    cfg: &AugmentConfig,
    rng: &mut impl Rng,
) -> View {
    augment_turning(points, boxes, cfg, cfg.rotation, rng)
}

/// [`augment`] with the global rotation drawn in ±`rotation`.
fn augment_turning(
    points: &mut [Point],
    boxes: &mut [GtBox],
    cfg: &AugmentConfig,
    rotation: f32,
    rng: &mut impl Rng,
) -> View {
    let mut view = View::IDENTITY;
    if !cfg.enabled {
        return view;
    }
    if cfg.jitter_translation > 0.0 || cfg.jitter_rotation > 0.0 {
        jitter_objects(points, boxes, cfg, rng);
    }
    if rotation > 0.0 {
        let theta = rng.random_range(-rotation..=rotation);
        rotate(points, boxes, theta);
        view.theta = theta;
    }
    if cfg.scale_max > cfg.scale_min && cfg.scale_min > 0.0 {
        let s = rng.random_range(cfg.scale_min..=cfg.scale_max);
        scale(points, boxes, s);
        view.scale = s;
    }
    if cfg.flip_y && rng.random_bool(0.5) {
        flip_y(points, boxes);
        view.flip_y = true;
    }
    view
}

/// [`augment`] on a whole sample: its points and boxes, and its ignore regions and view
/// moved by the same global transform; a sample labelled all round (no camera view) is
/// turned by [`AugmentConfig::rotation_all_round`] where set.
pub fn augment_sample(s: &mut super::Sample, cfg: &AugmentConfig, rng: &mut impl Rng) {
    let rotation = match (&s.fov, cfg.rotation_all_round) {
        (None, Some(r)) => r,
        _ => cfg.rotation,
    };
    let view = augment_turning(&mut s.points, &mut s.boxes, cfg, rotation, rng);
    for r in &mut s.ignore {
        *r = view.apply_rect(r);
    }
    s.view = view;
}

/// Rotates everything about the sensor's z axis by `theta` (counter-clockwise).
pub fn rotate(points: &mut [Point], boxes: &mut [GtBox], theta: f32) {
    let (s, c) = theta.sin_cos();
    for p in points.iter_mut() {
        let (x, y) = (p.x, p.y);
        p.x = c * x - s * y;
        p.y = s * x + c * y;
    }
    for b in boxes.iter_mut() {
        let r = &mut b.rect;
        let (x, y) = (r.x, r.y);
        r.x = c * x - s * y;
        r.y = s * x + c * y;
        r.yaw = normalize_angle(r.yaw + theta);
    }
}

/// Scales everything about the sensor by `s`.
pub fn scale(points: &mut [Point], boxes: &mut [GtBox], s: f32) {
    for p in points.iter_mut() {
        p.x *= s;
        p.y *= s;
        p.z *= s;
    }
    for b in boxes.iter_mut() {
        let r = &mut b.rect;
        r.x *= s;
        r.y *= s;
        r.l *= s;
        r.w *= s;
    }
}

/// Mirrors in y: `y → −y`, `yaw → −yaw`.
pub fn flip_y(points: &mut [Point], boxes: &mut [GtBox]) {
    for p in points.iter_mut() {
        p.y = -p.y;
    }
    for b in boxes.iter_mut() {
        b.rect.y = -b.rect.y;
        b.rect.yaw = normalize_angle(-b.rect.yaw);
    }
}

fn jitter_objects(
    points: &mut [Point],
    boxes: &mut [GtBox],
    cfg: &AugmentConfig,
    rng: &mut impl Rng,
) {
    let range = |rng: &mut dyn rand::RngCore, m: f32| {
        if m > 0.0 {
            rng.random_range(-m..=m)
        } else {
            0.0
        }
    };
    for k in 0..boxes.len() {
        let old = boxes[k].rect;
        let dx = range(rng, cfg.jitter_translation);
        let dy = range(rng, cfg.jitter_translation);
        let dt = range(rng, cfg.jitter_rotation);
        let mut new = old;
        new.x += dx;
        new.y += dy;
        new.yaw = normalize_angle(old.yaw + dt);
        // Skip a move that would make the box overlap another one.
        let clash = boxes
            .iter()
            .enumerate()
            .any(|(m, other)| m != k && crate::geometry::iou_bev(&new, &other.rect) > 0.0);
        if clash {
            continue;
        }
        let (s, c) = dt.sin_cos();
        for p in points.iter_mut() {
            if old.contains(p.x, p.y, 0.1) {
                let (lx, ly) = (p.x - old.x, p.y - old.y);
                p.x = new.x + c * lx - s * ly;
                p.y = new.y + s * lx + c * ly;
            }
        }
        boxes[k].rect = new;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn pt(x: f32, y: f32) -> Point {
        Point {
            x,
            y,
            z: -1.0,
            r: 0.5,
        }
    }

    fn car(x: f32, y: f32, yaw: f32) -> GtBox {
        GtBox {
            class: 0,
            rect: RotRect {
                x,
                y,
                l: 4.0,
                w: 1.6,
                yaw,
            },
        }
    }

    #[test]
    fn points_inside_a_box_stay_inside_under_every_transform() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let cfg = AugmentConfig::new()
            .with_jitter_translation(0.5)
            .with_jitter_rotation(0.3);
        for _ in 0..50 {
            let mut boxes = vec![car(20.0, 5.0, 0.4), car(10.0, -8.0, -2.0)];
            let mut points: Vec<Point> = boxes
                .iter()
                .flat_map(|b| {
                    let r = b.rect;
                    let (s, c) = r.yaw.sin_cos();
                    [(-1.5f32, -0.6f32), (1.8, 0.7), (0.0, 0.0)]
                        .map(|(a, b)| pt(r.x + c * a - s * b, r.y + s * a + c * b))
                })
                .collect();
            let view = augment(&mut points, &mut boxes, &cfg, &mut rng);
            let (x, y) = view.invert(view.apply(12.0, -3.0).0, view.apply(12.0, -3.0).1);
            assert!(
                (x - 12.0).abs() < 1e-4 && (y + 3.0).abs() < 1e-4,
                "{view:?}"
            );
            for (k, b) in boxes.iter().enumerate() {
                for p in &points[k * 3..k * 3 + 3] {
                    assert!(b.rect.contains(p.x, p.y, 1e-3), "{p:?} left {b:?}");
                }
                assert!(b.rect.yaw > -std::f32::consts::PI && b.rect.yaw <= std::f32::consts::PI);
            }
        }
    }

    #[test]
    fn view_moves_a_footprint_as_the_boxes_move() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let cfg = AugmentConfig::new();
        for _ in 0..20 {
            let rect = car(15.0, 4.0, 0.7).rect;
            let mut boxes = vec![GtBox { class: 0, rect }];
            let view = augment(&mut [], &mut boxes, &cfg, &mut rng);
            let moved = view.apply_rect(&rect);
            let b = boxes[0].rect;
            assert!((moved.x - b.x).abs() < 1e-4 && (moved.y - b.y).abs() < 1e-4);
            assert!((moved.l - b.l).abs() < 1e-5 && (moved.w - b.w).abs() < 1e-5);
            assert!(
                normalize_angle(moved.yaw - b.yaw).abs() < 1e-5,
                "{moved:?} {b:?}"
            );
        }
    }

    #[test]
    fn flip_and_rotate_are_exact() {
        let mut boxes = vec![car(10.0, 2.0, 0.5)];
        let mut points = vec![pt(10.0, 2.0)];
        flip_y(&mut points, &mut boxes);
        assert_eq!(
            (points[0].y, boxes[0].rect.y, boxes[0].rect.yaw),
            (-2.0, -2.0, -0.5)
        );
        rotate(&mut points, &mut boxes, std::f32::consts::FRAC_PI_2);
        assert!((points[0].x - 2.0).abs() < 1e-5 && (points[0].y - 10.0).abs() < 1e-5);
        assert!((boxes[0].rect.yaw - (std::f32::consts::FRAC_PI_2 - 0.5)).abs() < 1e-6);
        scale(&mut points, &mut boxes, 2.0);
        assert!((boxes[0].rect.l - 8.0).abs() < 1e-6 && (points[0].z + 2.0).abs() < 1e-6);
    }

    #[test]
    fn disabled_does_nothing_and_same_seed_same_result() {
        let cfg = AugmentConfig::new();
        let run = |seed: u64, cfg: &AugmentConfig| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut boxes = vec![car(10.0, 2.0, 0.5)];
            let mut points = vec![pt(10.0, 2.0), pt(30.0, -10.0)];
            let _ = augment(&mut points, &mut boxes, cfg, &mut rng);
            let xyz: Vec<[f32; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
            (xyz, boxes)
        };
        assert_eq!(run(1, &cfg), run(1, &cfg));
        assert_ne!(run(1, &cfg), run(2, &cfg));
        let (p, b) = run(1, &AugmentConfig::new().with_enabled(false));
        assert_eq!((p[0][0], b[0].rect.yaw), (10.0, 0.5));
    }
}
