//! What a sensor's detector looks at: its **cover**, the views of one rotation that go
//! through the network, and where each view lies in the sensor's frame.
//!
//! The network sees one rectangle of the ground, the model's BEV region (`meta.bev.region`,
//! x 0–40 m, y ±40 m for the thesis's model): the area *ahead* of a car-roof sensor.
//!
//! * [`Cover::Front`] (the default): one view, the points as they are; the detector sees
//!   the region and nothing else.
//! * [`Cover::Surround`]: two views of the same rotation, run in one batch: the points as
//!   they are ([`View::Ahead`]) and the points turned by 180° about the sensor's z axis
//!   ([`View::Behind`]), so the second view's region lies behind the sensor (x −40–0 m for
//!   the thesis's model). The boxes of the second view are turned back; the pipeline merges
//!   the views across the seam, the line x = 0 (`crate::pipeline`'s `cover` merge).
//!
//! [`Cover::regions`] is the one answer to "what does this sensor's detector see": the
//! regions of its views in the sensor frame, for `GET /v1/sensors`, the viewer and checks
//! that a zone lies where the detector looks.

use crate::geometry::{RotRect, normalize_angle};
use crate::model::Region;
use crate::pointcloud::Point;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which views of a rotation the detector runs (see the module docs).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum Cover {
    /// The model's region ahead of the sensor only (one view).
    #[default]
    Front,
    /// Ahead and behind: the points as they are and turned by 180°, in one batch.
    Surround,
}

/// A value that is not `front` or `surround`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown cover {0:?} (expected front or surround)")]
pub struct CoverError(pub String);

impl Cover {
    /// Every cover, in documentation order.
    pub const ALL: [Cover; 2] = [Cover::Front, Cover::Surround];

    /// The name, as the spec key, the query and the flag take it.
    pub fn as_str(self) -> &'static str {
        match self {
            Cover::Front => "front",
            Cover::Surround => "surround",
        }
    }

    /// The views the detector runs, in batch order (the first is always [`View::Ahead`]).
    pub fn views(self) -> &'static [View] {
        match self {
            Cover::Front => &[View::Ahead],
            Cover::Surround => &[View::Ahead, View::Behind],
        }
    }

    /// The regions the detector covers with this cover for a model whose BEV region is
    /// `region`, one per view in batch order, in the sensor (detector) frame.
    pub fn regions(self, region: &Region) -> Vec<Region> {
        self.views().iter().map(|v| v.region(region)).collect()
    }

    /// Whether the point `(x, y)` of the sensor frame (metres) lies in one of the views'
    /// regions for a model over `region` (edges included).
    pub fn covers(self, region: &Region, x: f32, y: f32) -> bool {
        self.regions(region)
            .iter()
            .any(|r| (r.x_min..=r.x_max).contains(&x) && (r.y_min..=r.y_max).contains(&y))
    }
}

impl fmt::Display for Cover {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Cover {
    type Err = CoverError;

    /// `front` or `surround`, any case, surrounding blanks ignored.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "front" => Ok(Cover::Front),
            "surround" => Ok(Cover::Surround),
            _ => Err(CoverError(s.to_string())),
        }
    }
}

impl TryFrom<String> for Cover {
    type Error = CoverError;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

/// One view of a rotation: how the points are turned about the sensor's z axis before
/// the network sees them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum View {
    /// The points as they are.
    Ahead,
    /// The points turned by 180° (`x, y → −x, −y`, exact): what lies behind the sensor
    /// falls into the model's region.
    Behind,
}

impl View {
    /// The name, e.g. `behind`.
    pub fn as_str(self) -> &'static str {
        match self {
            View::Ahead => "ahead",
            View::Behind => "behind",
        }
    }

    /// The turn about z from the sensor frame to this view's frame, radians.
    pub fn turn(self) -> f32 {
        match self {
            View::Ahead => 0.0,
            View::Behind => std::f32::consts::PI,
        }
    }

    /// A sensor-frame point in this view's frame (and, the turn being a half turn, back).
    pub fn point(self, p: &Point) -> Point {
        match self {
            View::Ahead => *p,
            View::Behind => Point {
                x: -p.x,
                y: -p.y,
                ..*p
            },
        }
    }

    /// Writes `points` turned into this view's frame into `out` (cleared first).
    pub fn turn_points(self, points: &[Point], out: &mut Vec<Point>) {
        out.clear();
        out.extend(points.iter().map(|p| self.point(p)));
    }

    /// A box found in this view's frame, in the sensor frame: centre turned back, heading
    /// turned by the same angle (into `(−π, π]`).
    pub fn rect_to_sensor(self, r: &RotRect) -> RotRect {
        match self {
            View::Ahead => *r,
            View::Behind => RotRect {
                x: -r.x,
                y: -r.y,
                yaw: normalize_angle(r.yaw + std::f32::consts::PI),
                ..*r
            },
        }
    }

    /// The part of the sensor frame this view shows the network for a model over `region`.
    pub fn region(self, region: &Region) -> Region {
        match self {
            View::Ahead => *region,
            View::Behind => Region {
                x_min: -region.x_max,
                x_max: -region.x_min,
                y_min: -region.y_max,
                y_max: -region.y_min,
                ..*region
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_refuses_with_the_choices_named() {
        assert_eq!("front".parse::<Cover>().unwrap(), Cover::Front);
        assert_eq!(" Surround ".parse::<Cover>().unwrap(), Cover::Surround);
        assert_eq!(Cover::default(), Cover::Front);
        let e = "around".parse::<Cover>().unwrap_err().to_string();
        assert!(
            e.contains("\"around\"") && e.contains("front or surround"),
            "{e}"
        );
        for c in Cover::ALL {
            assert_eq!(c.to_string().parse::<Cover>().unwrap(), c);
        }
    }

    #[test]
    fn surround_covers_the_square_around_the_sensor() {
        let r = Region::THESIS;
        assert_eq!(Cover::Front.regions(&r), vec![r]);
        let both = Cover::Surround.regions(&r);
        assert_eq!(both.len(), 2);
        assert_eq!(both[0], r);
        let back = both[1];
        assert_eq!((back.x_min, back.x_max), (-40.0, 0.0));
        assert_eq!((back.y_min, back.y_max), (-40.0, 40.0));
        assert_eq!((back.z_min, back.z_max), (r.z_min, r.z_max));
        assert!(!Cover::Front.covers(&r, -10.0, 3.0));
        assert!(Cover::Surround.covers(&r, -10.0, 3.0));
        assert!(!Cover::Surround.covers(&r, -41.0, 0.0));
        // An off-centre region turns into its mirror image about the sensor.
        let v4 = Region::V4;
        let b = View::Behind.region(&v4);
        assert_eq!(
            (b.x_min, b.x_max, b.y_min, b.y_max),
            (-50.0, 0.0, -25.0, 25.0)
        );
    }

    #[test]
    fn a_box_seen_behind_turns_back_to_where_its_points_were() {
        let p = Point {
            x: -12.0,
            y: 3.0,
            z: -1.0,
            r: 0.4,
        };
        let q = View::Behind.point(&p);
        assert_eq!((q.x, q.y, q.z, q.r), (12.0, -3.0, -1.0, 0.4));
        assert_eq!(View::Behind.point(&q), p);
        // A car seen at (12, −3) heading 0.3 rad in the turned view is at (−12, 3) heading
        // 0.3 − π in the sensor frame.
        let seen = RotRect {
            x: 12.0,
            y: -3.0,
            l: 3.9,
            w: 1.6,
            yaw: 0.3,
        };
        let back = View::Behind.rect_to_sensor(&seen);
        assert_eq!((back.x, back.y, back.l, back.w), (-12.0, 3.0, 3.9, 1.6));
        assert!(
            (back.yaw - (0.3 - std::f32::consts::PI)).abs() < 1e-6,
            "{}",
            back.yaw
        );
        assert_eq!(View::Ahead.rect_to_sensor(&seen), seen);
    }
}
