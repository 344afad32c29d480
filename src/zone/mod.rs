//! Counting zones over tracked objects: polygons (entry, exit, dwell time, occupancy)
//! and counting lines (crossings by direction), per sensor, from a YAML file that is
//! reloaded without a restart.
//!
//! - this module: the file format ([`ZoneFile`], [`ZoneSpec`]), its validation and the
//!   geometry (point in polygon, segment crossing);
//! - [`check`]: the file against what is served ([`ZoneContext`]): the model's classes,
//!   the configured sensors and the regions their detectors cover;
//! - [`counter`]: one sensor's counting state, fed each frame's tracks
//!   ([`ZoneCounter::update`]), with the events and counts of the frame;
//! - [`reload`]: the shared, hot-reloadable configuration ([`ZoneConfig`]).
//!
//! ```yaml
//! zones:
//!   - name: crossing          # a counting line, vertices A → B
//!     sensor: pole            # optional: every sensor when absent
//!     line: [[10, -6], [10, 6]]
//!   - name: bus-stop          # a polygon, at least 3 vertices, any orientation
//!     polygon: [[5, 3], [15, 3], [15, 8], [5, 8]]
//!     classes: [Pedestrian]   # optional: every model class when absent
//! ```
//!
//! Coordinates are the detector's frame (metres, x forward, y left), as the tracks'. A
//! track crosses a line when the segment between its centres of two consecutive frames
//! intersects the line: `in` when it passes from the right of A → B to its left, `out`
//! the other way. A track is inside a polygon when its centre is.

pub mod check;
pub mod counter;
pub mod reload;

pub use check::{Coverage, SensorCoverage, ZoneContext};
pub use counter::{ZoneCounter, ZoneEvent, ZoneEventKind, ZoneStatus};
pub use reload::{ContextFn, ZoneConfig, ZoneSet};

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Most zones a file may hold, and most vertices a polygon may have.
pub const MAX_ZONES: usize = 256;
/// Most vertices of one polygon.
pub const MAX_VERTICES: usize = 256;

/// Why a zone file was refused (the zones in use stay as they were).
#[derive(Debug, thiserror::Error)]
pub enum ZoneError {
    /// The file could not be read.
    #[error("zone file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The file is not valid YAML of the zone format.
    #[error("zone file {path}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A zone is not valid.
    #[error("zone {name:?}: {reason}")]
    Invalid {
        /// The zone.
        name: String,
        /// What is wrong.
        reason: String,
    },
}

/// A zone file: `zones:` then a list of [`ZoneSpec`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZoneFile {
    /// The zones.
    #[serde(default)]
    pub zones: Vec<ZoneSpec>,
}

/// One zone as written in the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZoneSpec {
    /// Unique name (a Prometheus label value).
    pub name: String,
    /// The sensor it belongs to; every sensor when absent.
    #[serde(default)]
    pub sensor: Option<String>,
    /// A counting line: exactly two vertices A, B.
    #[serde(default)]
    pub line: Option<Vec<[f32; 2]>>,
    /// A polygon: at least three vertices.
    #[serde(default)]
    pub polygon: Option<Vec<[f32; 2]>>,
    /// Classes counted; every class when absent.
    #[serde(default)]
    pub classes: Option<Vec<String>>,
}

/// A checked zone.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    /// Its name.
    pub name: String,
    /// Its sensor; `None`: every sensor.
    pub sensor: Option<String>,
    /// Its shape.
    pub shape: Shape,
    /// Classes counted; `None`: every class.
    pub classes: Option<Vec<String>>,
}

/// A zone's shape.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A counting line A → B.
    Line([[f32; 2]; 2]),
    /// A simple polygon.
    Polygon(Vec<[f32; 2]>),
}

impl Shape {
    /// `"line"` or `"polygon"`.
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Line(_) => "line",
            Shape::Polygon(_) => "polygon",
        }
    }

    /// The vertices.
    pub fn vertices(&self) -> &[[f32; 2]] {
        match self {
            Shape::Line(v) => v,
            Shape::Polygon(v) => v,
        }
    }
}

impl Zone {
    /// Whether the zone counts `class`.
    pub fn counts(&self, class: &str) -> bool {
        self.classes
            .as_ref()
            .is_none_or(|c| c.iter().any(|k| k == class))
    }

    /// Whether the zone belongs to `sensor`.
    pub fn applies_to(&self, sensor: &str) -> bool {
        self.sensor.as_deref().is_none_or(|s| s == sensor)
    }
}

impl ZoneSpec {
    /// Checks the zone: a name, exactly one of `line` / `polygon`, finite vertices, a
    /// line of two distinct points, a polygon of 3 to [`MAX_VERTICES`] with an area.
    pub fn check(self) -> Result<Zone, ZoneError> {
        let bad = |reason: &str| ZoneError::Invalid {
            name: self.name.clone(),
            reason: reason.to_string(),
        };
        let label_ok = |s: &str| {
            !s.is_empty()
                && s.len() <= 64
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        };
        if !label_ok(&self.name) {
            return Err(bad("a name is 1-64 letters, digits, '-', '_' or '.'"));
        }
        let finite = |v: &[[f32; 2]]| v.iter().flatten().all(|c| c.is_finite());
        let shape = match (&self.line, &self.polygon) {
            (Some(l), None) => {
                if l.len() != 2 || !finite(l) || l[0] == l[1] {
                    return Err(bad("a line has exactly two distinct, finite vertices"));
                }
                Shape::Line([l[0], l[1]])
            }
            (None, Some(p)) => {
                if p.len() < 3 || p.len() > MAX_VERTICES || !finite(p) {
                    return Err(bad("a polygon has 3 to 256 finite vertices"));
                }
                if area(p).abs() < 1e-3 {
                    return Err(bad("the polygon has no area"));
                }
                Shape::Polygon(p.clone())
            }
            _ => return Err(bad("give exactly one of `line` and `polygon`")),
        };
        Ok(Zone {
            name: self.name,
            sensor: self.sensor,
            shape,
            classes: self.classes,
        })
    }
}

/// Reads and checks a zone file: names unique per sensor, at most [`MAX_ZONES`].
pub fn read_file(path: &Path) -> Result<Vec<Zone>, ZoneError> {
    let text = std::fs::read_to_string(path).map_err(|source| ZoneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text).map_err(|e| match e {
        ZoneError::Parse { reason, .. } => ZoneError::Parse {
            path: path.to_path_buf(),
            reason,
        },
        other => other,
    })
}

/// Parses and checks zone YAML (see [`read_file`]).
pub fn parse(text: &str) -> Result<Vec<Zone>, ZoneError> {
    let file: ZoneFile = serde_norway::from_str(text).map_err(|e| ZoneError::Parse {
        path: PathBuf::new(),
        reason: e.to_string(),
    })?;
    if file.zones.len() > MAX_ZONES {
        return Err(ZoneError::Parse {
            path: PathBuf::new(),
            reason: format!("{} zones, at most {MAX_ZONES}", file.zones.len()),
        });
    }
    let zones = file
        .zones
        .into_iter()
        .map(ZoneSpec::check)
        .collect::<Result<Vec<_>, _>>()?;
    for (i, a) in zones.iter().enumerate() {
        if zones[..i].iter().any(|b| {
            b.name == a.name && (b.sensor.is_none() || a.sensor.is_none() || b.sensor == a.sensor)
        }) {
            return Err(ZoneError::Invalid {
                name: a.name.clone(),
                reason: "two zones of one sensor share this name".into(),
            });
        }
    }
    Ok(zones)
}

/// Signed area (positive counter-clockwise).
fn area(p: &[[f32; 2]]) -> f32 {
    let n = p.len();
    (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f32>()
        / 2.0
}

/// Whether `q` lies inside polygon `p` (even-odd rule).
pub fn contains(p: &[[f32; 2]], q: [f32; 2]) -> bool {
    let mut inside = false;
    let n = p.len();
    for i in 0..n {
        let (a, b) = (p[i], p[(i + n - 1) % n]);
        if (a[1] > q[1]) != (b[1] > q[1]) {
            let x = a[0] + (q[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if q[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Which side of line A → B point `q` is on: > 0 left, < 0 right, 0 on it.
fn side([a, b]: [[f32; 2]; 2], q: [f32; 2]) -> f32 {
    (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])
}

/// Whether moving from `from` to `to` crosses the segment A → B, and how: `Some(true)`
/// right to left (`in`), `Some(false)` left to right (`out`). Touching an end point or
/// ending exactly on the line counts on the frame that leaves the right or left side.
pub fn crossing(line: [[f32; 2]; 2], from: [f32; 2], to: [f32; 2]) -> Option<bool> {
    let (s0, s1) = (side(line, from), side(line, to));
    if s0 == 0.0 || (s0 > 0.0) == (s1 > 0.0) || s1 == 0.0 {
        return None;
    }
    // The movement's own line must separate A and B too.
    let seg = [from, to];
    let (t0, t1) = (side(seg, line[0]), side(seg, line[1]));
    if (t0 > 0.0) == (t1 > 0.0) && t0 != 0.0 && t1 != 0.0 {
        return None;
    }
    Some(s0 < 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_parses_and_bad_zones_are_named() {
        let zones = parse(
            "zones:\n  - name: crossing\n    sensor: pole\n    line: [[10, -6], [10, 6]]\n  \
             - name: stop\n    polygon: [[5, 3], [15, 3], [15, 8]]\n    classes: [Pedestrian]\n",
        )
        .unwrap();
        assert_eq!(zones.len(), 2);
        assert_eq!(zones[0].shape, Shape::Line([[10.0, -6.0], [10.0, 6.0]]));
        assert!(zones[0].applies_to("pole") && !zones[0].applies_to("other"));
        assert!(zones[1].counts("Pedestrian") && !zones[1].counts("Car"));
        for (yaml, what) in [
            ("zones:\n  - name: a\n    line: [[0, 0]]\n", "two distinct"),
            (
                "zones:\n  - name: a\n    line: [[0, 0], [0, 0]]\n",
                "two distinct",
            ),
            (
                "zones:\n  - name: a\n    polygon: [[0, 0], [1, 1], [2, 2]]\n",
                "no area",
            ),
            ("zones:\n  - name: a\n", "exactly one"),
            (
                "zones:\n  - name: 'a b'\n    line: [[0, 0], [1, 0]]\n",
                "name",
            ),
            (
                "zones:\n  - name: a\n    line: [[0, 0], [1, 0]]\n  - name: a\n    line: [[0, 1], [1, 1]]\n",
                "share",
            ),
            (
                "zones:\n  - name: a\n    line: [[0, 0], [1, .nan]]\n",
                "finite",
            ),
            (
                "zones:\n  - name: a\n    lines: [[0, 0], [1, 0]]\n",
                "unknown field",
            ),
        ] {
            let e = parse(yaml).unwrap_err().to_string();
            assert!(e.contains(what), "{yaml}: {e}");
        }
    }

    #[test]
    fn polygon_containment_and_line_crossings() {
        let square = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(contains(&square, [1.0, 1.0]));
        assert!(!contains(&square, [3.0, 1.0]));
        assert!(!contains(&square, [1.0, -0.5]));
        // A → B along +y at x = 10: its left is −x, so moving +x is `out`.
        let line = [[10.0, -5.0], [10.0, 5.0]];
        assert_eq!(crossing(line, [9.0, 0.0], [11.0, 0.0]), Some(false));
        assert_eq!(crossing(line, [11.0, 0.0], [9.0, 0.0]), Some(true));
        // Past the end of the segment: no crossing.
        assert_eq!(crossing(line, [9.0, 6.0], [11.0, 6.0]), None);
        // Same side, or parallel: none.
        assert_eq!(crossing(line, [8.0, 0.0], [9.0, 0.0]), None);
        assert_eq!(crossing(line, [9.0, -1.0], [9.0, 1.0]), None);
    }

    use proptest::prelude::*;

    proptest! {
        #[test]
        fn any_text_is_parsed_or_refused_never_a_panic(text in "\\PC{0,200}") {
            let _ = parse(&text);
            let _ = parse(&format!("zones:\n  - name: a\n    polygon: {text}\n"));
        }

        #[test]
        fn geometry_takes_any_floats(
            v in proptest::collection::vec(any::<f32>(), 10),
        ) {
            let p = [[v[0], v[1]], [v[2], v[3]], [v[4], v[5]]];
            let _ = contains(&p, [v[6], v[7]]);
            let _ = crossing([p[0], p[1]], [v[6], v[7]], [v[8], v[9]]);
        }

        #[test]
        fn a_crossing_is_undone_by_going_back(
            (x0, y0, x1, y1) in (-50f32..50.0, -50f32..50.0, -50f32..50.0, -50f32..50.0),
        ) {
            let line = [[10.0, -20.0], [10.0, 20.0]];
            let there = crossing(line, [x0, y0], [x1, y1]);
            let back = crossing(line, [x1, y1], [x0, y0]);
            prop_assert_eq!(there.map(|d| !d), back);
        }
    }
}
