//! Whether a static network `Car` box sits on structure rather than on a parked car
//! ([`RoadsideConfig::car_structure_top_m`], [`RoadsideConfig::car_structure_width_m`]):
//! a car is at most ~2.2 m tall and, seen from a pole, shows its roof across its width; a
//! façade is taller, and a wall, a fence or a hedge seen along its length is thin.

use super::{LabelledPoints, RoadsideConfig};
use crate::background::Label;
use crate::erpn::Detection3d;

/// True when `d` (a static network car) is on structure by either rule that is on (a
/// rule at 0 is off).
pub fn on_structure(d: &Detection3d, points: &LabelledPoints, cfg: &RoadsideConfig) -> bool {
    let (top, width) = (cfg.car_structure_top_m, cfg.car_structure_width_m);
    if top <= 0.0 && width <= 0.0 {
        return false;
    }
    let b = &d.box3d;
    let ground = cfg.clusters.ground.z_at(b.x, b.y);
    let floor = ground + cfg.clusters.min_height_m;
    let footprint = b.bev();
    let (mut tall, mut lo, mut hi) = (0usize, f32::INFINITY, f32::NEG_INFINITY);
    for (p, l) in points.xyz.iter().zip(&points.labels) {
        if *l == Label::Unknown || p[2] < floor || !footprint.contains(p[0], p[1], 0.0) {
            continue;
        }
        if top > 0.0 && p[2] > ground + top {
            tall += 1;
        } else if *l == Label::Background && p[2] <= b.z + b.h / 2.0 {
            let across = footprint.local(p[0], p[1]).1;
            (lo, hi) = (lo.min(across), hi.max(across));
        }
    }
    let is_tall = top > 0.0 && tall >= cfg.static_min_points;
    // No background point below the top: nothing shows a roof (`hi - lo` is -inf).
    let is_thin = width > 0.0 && hi - lo < width;
    is_tall || is_thin
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Box3d;

    fn car_box() -> Detection3d {
        let b = Box3d {
            x: 10.0,
            y: 0.0,
            z: -crate::model::SENSOR_HEIGHT + 0.8,
            l: 4.2,
            w: 2.0,
            h: 1.6,
            yaw: 0.0,
        };
        Detection3d::from_box3d("Car".into(), 0.9, &b)
    }

    /// Background points on a grid over x 8.1–11.9 m, `y` across, heights `z` above the
    /// road.
    fn block(y: [f32; 2], z: [f32; 2]) -> LabelledPoints {
        let ground = -crate::model::SENSOR_HEIGHT;
        let lerp = |a: [f32; 2], t: f32| a[0] + (a[1] - a[0]) * t;
        let mut out = LabelledPoints::default();
        for i in 0..=20 {
            for j in 0..=8 {
                for k in 0..=10 {
                    out.xyz.push([
                        8.1 + 0.19 * i as f32,
                        lerp(y, j as f32 / 8.0),
                        ground + lerp(z, k as f32 / 10.0),
                    ]);
                    out.labels.push(Label::Background);
                }
            }
        }
        out
    }

    #[test]
    fn a_roof_is_a_car_a_facade_or_a_thin_wall_is_not() {
        let both = RoadsideConfig {
            car_structure_top_m: 2.6,
            car_structure_width_m: 1.2,
            ..RoadsideConfig::default()
        };
        // A parked car: 1.8 m wide, up to 1.5 m.
        let car = block([-0.9, 0.9], [0.3, 1.5]);
        assert!(!on_structure(&car_box(), &car, &both));
        // A façade: points up to 6 m inside the box.
        let facade = block([-0.9, 0.9], [0.3, 6.0]);
        assert!(on_structure(&car_box(), &facade, &both));
        // A wall 0.3 m thick seen along its length, car-high.
        let wall = block([-0.15, 0.15], [0.3, 1.5]);
        assert!(on_structure(&car_box(), &wall, &both));
        // Each rule alone; both off by default.
        let top_only = RoadsideConfig {
            car_structure_width_m: 0.0,
            ..both
        };
        assert!(on_structure(&car_box(), &facade, &top_only));
        assert!(!on_structure(&car_box(), &wall, &top_only));
        let d = RoadsideConfig::default();
        assert!(!on_structure(&car_box(), &facade, &d));
        assert!(!on_structure(&car_box(), &wall, &d));
    }
}
