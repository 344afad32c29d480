//! A cluster object's class refined by its speed ([`SpeedRules`]): the size of a cluster
//! of foreground points says little when the object is seen in part (a car's near corner
//! is pedestrian-sized, a cyclist seen head-on is), but what it does over a few frames
//! says more. The tracker estimates every track's velocity ([`crate::track`]); a live
//! sensor with `background=learn` passes the speed of each track whose latest detection
//! is a cluster through [`SpeedRules::refine`] before it reports the track:
//!
//! | class by size | speed | class |
//! |---|---|---|
//! | `Pedestrian` | above `walk_max_mps` (3 m/s, a run) | `Cyclist` |
//! | `Pedestrian`, `Cyclist` | above `cycle_max_mps` (8 m/s, 29 km/h) | `Car` |
//! | `Unknown` | above `walk_max_mps` | `Car` when longer than `car_min_length_m` (2.3 m), else `Cyclist` |
//! | `Unknown` | above `cycle_max_mps` | `Car` |
//! | anything else | | unchanged |
//!
//! With `cycle_max_height_m` (the spec key `cluster_cycle_max_h_m`, 2.3 m by default; 0 is
//! off), an object taller than it is never made a `Cyclist`: it keeps its class by size
//! (a cyclist is under 2 m tall; a thin, tall cluster that moves is no road user of these
//! classes). The default passed a declared test in session 26
//! (`docs/runs/s26-declared.md`).
//!
//! A track younger than `min_age` updates keeps its class by size: the Kalman filter's
//! velocity starts at 0 and needs a few frames to settle. Speeds only ever raise a class
//! (a slow car is still a car: it may be queueing).

use serde::{Deserialize, Serialize};

/// The speeds that refine a cluster's class by size (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpeedRules {
    /// Fastest a pedestrian moves, m/s; a faster pedestrian-sized object is a cyclist.
    pub walk_max_mps: f32,
    /// Fastest a cyclist moves, m/s; a faster small object is a car seen in part.
    pub cycle_max_mps: f32,
    /// An `Unknown` cluster faster than walking this long (m) or longer is a car.
    pub car_min_length_m: f32,
    /// Updates a track needs before its speed counts.
    pub min_age: u32,
    /// Tallest object (m, its box's height) that speed may make a `Cyclist` (2.3); 0: no
    /// limit.
    pub cycle_max_height_m: f32,
}

impl Default for SpeedRules {
    fn default() -> Self {
        SpeedRules {
            walk_max_mps: 3.0,
            cycle_max_mps: 8.0,
            car_min_length_m: 2.3,
            min_age: 5,
            cycle_max_height_m: 2.3,
        }
    }
}

/// Why [`SpeedRules`] were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid cluster speeds: {0}")]
pub struct SpeedError(pub &'static str);

impl SpeedRules {
    /// Checks the settings: `0 < walk_max_mps < cycle_max_mps`, a positive length.
    pub fn validate(&self) -> Result<(), SpeedError> {
        if !(self.walk_max_mps.is_finite() && self.walk_max_mps > 0.0) {
            Err(SpeedError("cluster_walk_max_mps must be positive"))
        } else if !(self.cycle_max_mps.is_finite() && self.cycle_max_mps > self.walk_max_mps) {
            Err(SpeedError(
                "cluster_cycle_max_mps must be above cluster_walk_max_mps",
            ))
        } else if !(self.car_min_length_m.is_finite() && self.car_min_length_m > 0.0) {
            Err(SpeedError("car_min_length_m must be positive"))
        } else if !(self.cycle_max_height_m.is_finite() && self.cycle_max_height_m >= 0.0) {
            Err(SpeedError(
                "cluster_cycle_max_h_m must be a height of at least 0 m (0: off)",
            ))
        } else {
            Ok(())
        }
    }

    /// The class of a cluster track classed `class` by size, `length_m` long and
    /// `height_m` tall (its box's), moving at `speed_mps` after `age` updates (see the
    /// [module docs](self); the height matters only to [`SpeedRules::cycle_max_height_m`]).
    pub fn refine<'a>(
        &self,
        class: &'a str,
        length_m: f32,
        height_m: f32,
        speed_mps: f32,
        age: u32,
    ) -> &'a str {
        let refined = self.by_speed(class, length_m, speed_mps, age);
        let limit = self.cycle_max_height_m;
        if refined == "Cyclist" && class != "Cyclist" && limit > 0.0 && height_m > limit {
            return class;
        }
        refined
    }

    fn by_speed<'a>(&self, class: &'a str, length_m: f32, speed_mps: f32, age: u32) -> &'a str {
        if age < self.min_age || !speed_mps.is_finite() || speed_mps <= self.walk_max_mps {
            return class;
        }
        let car_fast = speed_mps > self.cycle_max_mps;
        match class {
            "Pedestrian" if car_fast => "Car",
            "Pedestrian" => "Cyclist",
            "Cyclist" if car_fast => "Car",
            super::UNKNOWN if car_fast || length_m >= self.car_min_length_m => "Car",
            super::UNKNOWN => "Cyclist",
            other => other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_raises_a_small_cluster_to_the_class_that_moves_so() {
        let r = SpeedRules::default();
        // Walking and standing: as sized.
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 1.4, 10), "Pedestrian");
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 3.0, 10), "Pedestrian");
        // A pedestrian-sized object at 5 m/s is a cyclist; at 14 m/s (50 km/h) a car.
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 5.0, 10), "Cyclist");
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 14.0, 10), "Car");
        assert_eq!(r.refine("Cyclist", 1.8, 0.0, 6.0, 10), "Cyclist");
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 9.0, 10), "Car");
        assert_eq!(r.refine("Cyclist", 1.8, 0.0, 14.0, 10), "Car");
        // Unknown by size: by length and speed.
        assert_eq!(r.refine("Unknown", 0.3, 0.0, 1.0, 10), "Unknown");
        assert_eq!(r.refine("Unknown", 0.8, 0.0, 5.0, 10), "Cyclist");
        assert_eq!(r.refine("Unknown", 6.5, 0.0, 5.0, 10), "Car");
        assert_eq!(r.refine("Unknown", 0.8, 0.0, 20.0, 10), "Car");
        // A slow car stays a car; a young track keeps its size class.
        assert_eq!(r.refine("Car", 4.0, 0.0, 0.0, 10), "Car");
        assert_eq!(r.refine("Car", 4.0, 0.0, 30.0, 10), "Car");
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 14.0, 4), "Pedestrian");
        // With the height limit (2.3 m), a tall object is never made a cyclist; a car
        // still a car.
        let tall = r;
        let r = SpeedRules {
            cycle_max_height_m: 0.0,
            ..r
        };
        assert_eq!(tall.refine("Unknown", 0.8, 3.0, 5.0, 10), "Unknown");
        assert_eq!(tall.refine("Pedestrian", 0.6, 2.9, 5.0, 10), "Pedestrian");
        assert_eq!(tall.refine("Unknown", 0.8, 1.8, 5.0, 10), "Cyclist");
        assert_eq!(tall.refine("Unknown", 0.8, 3.0, 20.0, 10), "Car");
        assert_eq!(r.refine("Unknown", 0.8, 3.0, 5.0, 10), "Cyclist", "off");
        assert!(
            SpeedRules {
                cycle_max_height_m: -1.0,
                ..r
            }
            .validate()
            .is_err()
        );
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, f32::NAN, 10), "Pedestrian");
    }

    #[test]
    fn the_limits_are_configurable_and_checked() {
        let r = SpeedRules {
            walk_max_mps: 1.0,
            cycle_max_mps: 4.0,
            min_age: 0,
            ..SpeedRules::default()
        };
        assert!(r.validate().is_ok());
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 2.0, 0), "Cyclist");
        assert_eq!(r.refine("Pedestrian", 0.6, 0.0, 5.0, 0), "Car");
        let bad = SpeedRules {
            cycle_max_mps: 1.0,
            ..r
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("cluster_cycle_max_mps")
        );
        let bad = SpeedRules {
            walk_max_mps: 0.0,
            ..r
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("cluster_walk_max_mps")
        );
    }
}
