//! Holding a parked car's track while the network misses it
//! ([`RoadsideConfig::static_hold_s`]): a fixed sensor sees a parked car's points in every
//! rotation, while the network's box on it may drop below the tracker's scores for a few.
//! A confirmed `Car` track that has never moved ([`RoadsideConfig::still_s`]) and whose box
//! still holds points above the ground is kept and reported where it stands, for up to
//! `static_hold_s` since its latest match. A car that drives off leaves only ground in its
//! box, and its track ends as any other.

use super::{LabelledPoints, RoadsideConfig};
use crate::geometry::Box3d;
use crate::track::HoldCandidate;

/// Whether the tracker should hold candidate `c` this rotation (see the module docs).
pub fn holds(c: &HoldCandidate, points: &LabelledPoints, cfg: &RoadsideConfig) -> bool {
    cfg.static_hold_s > 0.0
        && c.class == "Car"
        && c.unseen_s <= cfg.static_hold_s
        && c.stillness.is_still(cfg.still_radius_m, cfg.still_s)
        && holds_points(&c.box3d, points, cfg)
}

/// True when at least [`RoadsideConfig::static_min_points`] known points lie inside `b`
/// above the ground ([`super::known_points_in`]).
pub fn holds_points(b: &Box3d, points: &LabelledPoints, cfg: &RoadsideConfig) -> bool {
    super::known_points_in(b, points, cfg).0 >= cfg.static_min_points
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::background::Label;
    use crate::track::Stillness;

    fn car() -> Box3d {
        // The detector frame's road is 1.73 m below the sensor: a car's centre 0.98 m
        // below it.
        Box3d {
            x: 10.0,
            y: 2.0,
            z: -0.98,
            l: 4.2,
            w: 1.8,
            h: 1.5,
            yaw: 0.0,
        }
    }

    fn candidate(unseen_s: f64, spread_m: f32) -> HoldCandidate<'static> {
        HoldCandidate {
            class: "Car",
            box3d: car(),
            stillness: Stillness {
                age_s: 30.0,
                spread_m,
            },
            unseen_s,
        }
    }

    /// Points on the car's roof (1.4 m up) or on the road under it.
    fn points(z: f32, n: usize) -> LabelledPoints {
        LabelledPoints {
            xyz: (0..n).map(|i| [9.0 + 0.1 * i as f32, 2.0, z]).collect(),
            labels: vec![Label::Background; n],
        }
    }

    #[test]
    fn a_parked_car_is_held_while_its_points_are_there() {
        let cfg = RoadsideConfig {
            static_hold_s: 10.0,
            ..RoadsideConfig::default()
        };
        let roof = points(-1.73 + 1.4, 12);
        assert!(holds(&candidate(2.0, 0.2), &roof, &cfg));
        // Too long unseen, moved, another class, or off: not held.
        assert!(!holds(&candidate(11.0, 0.2), &roof, &cfg));
        assert!(!holds(&candidate(2.0, 3.0), &roof, &cfg));
        let ped = HoldCandidate {
            class: "Pedestrian",
            ..candidate(2.0, 0.2)
        };
        assert!(!holds(&ped, &roof, &cfg));
        let off = RoadsideConfig::default();
        assert!(!holds(&candidate(2.0, 0.2), &roof, &off));
        // Gone: only the road under its box, or too few points, or unknown ones.
        assert!(!holds(&candidate(2.0, 0.2), &points(-1.73, 40), &cfg));
        assert!(!holds(&candidate(2.0, 0.2), &points(-1.73 + 1.4, 3), &cfg));
        let mut unknown = roof.clone();
        unknown.labels.fill(Label::Unknown);
        assert!(!holds(&candidate(2.0, 0.2), &unknown, &cfg));
    }
}
