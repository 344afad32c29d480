//! Multi-object tracking of [`Detection3d`](crate::erpn::Detection3d)s over time.
//!
//! - [`kalman`]: a constant-velocity Kalman filter over `[x, y, vx, vy]`, plus exponential
//!   smoothing of size and of a continuous yaw (heading flips of a BEV detector undone).
//! - [`assign`](mod@assign): optimal assignment on a rectangular, gated cost matrix (O(n³)).
//! - [`tracker`]: the track life cycle: two-stage per-class association (high-score
//!   detections first, then low-score ones to extend remaining tracks), confirmation after
//!   `min_hits`, ending after `max_misses` (later in a fixed sensor's blind disc,
//!   [`blind`], or while the caller holds a track, [`HoldCandidate`]), IDs from 1 never
//!   reused.
//! - [`blind`]: the disc around a pole-mounted sensor's foot that its lowest laser passes
//!   over, where a car is not seen.
//! - [`mot`]: tracking metrics against ground truth in the bird's-eye view: CLEAR MOT
//!   (MOTA, MOTP, ID switches, fragmentations), IDF1, mostly tracked / lost.

pub mod assign;
pub mod blind;
pub mod kalman;
pub mod mot;
pub mod tracker;

use crate::erpn::Detection3d;
use serde::Serialize;
use std::collections::BTreeMap;

pub use assign::assign;
pub use blind::BlindZone;
pub use kalman::{CvKalman, CvParams, smooth, smooth_yaw, wrap_angle};
pub use tracker::{HoldCandidate, Stillness, Tracker};

/// Settings of a [`Tracker`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Matched frames (birth included) before a track is confirmed and reported.
    pub min_hits: u32,
    /// Consecutive frames without a match that end a track.
    pub max_misses: u32,
    /// Score from which a detection may start a track or extend one (first stage).
    pub high_score: f32,
    /// Per-class [`high_score`](Self::high_score)s (`Car`, `Pedestrian`, …); a class not
    /// named takes `high_score` ([`TrackerConfig::high_score_for`]).
    pub class_high_score: BTreeMap<String, f32>,
    /// Score from which a detection may extend a track left over by the first stage;
    /// detections between this and [`high_score`](Self::high_score) never start one.
    pub low_score: f32,
    /// Largest centre distance, metres, between a predicted track and a detection of a
    /// vehicle class (and of any class not named in [`gate_m`](Self::gate_m)).
    pub vehicle_gate_m: f32,
    /// Largest centre distance, metres, for `Pedestrian`, `Cyclist` and `Person_sitting`.
    pub vru_gate_m: f32,
    /// Motion model noise.
    pub motion: CvParams,
    /// Exponential smoothing factor of yaw, in `[0, 1]` (1 takes the measurement).
    pub yaw_alpha: f64,
    /// Exponential smoothing factor of `z`, `l`, `w`, `h`, in `[0, 1]`.
    pub size_alpha: f64,
    /// Also report confirmed tracks that were not matched in this frame (coasting on
    /// their prediction).
    pub report_coasting: bool,
    /// A fixed sensor's blind disc ([`BlindZone`]): a confirmed track that goes unmatched
    /// there is kept, its misses not counted, for up to [`BlindZone::max_s`] since its
    /// last match (unreported until it is matched again; once out of the disc unmatched,
    /// it ends after its remaining misses). `None`: no such disc.
    pub blind: Option<BlindZone>,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            min_hits: 3,
            max_misses: 3,
            high_score: 0.5,
            class_high_score: BTreeMap::new(),
            low_score: 0.2,
            vehicle_gate_m: 3.0,
            vru_gate_m: 1.5,
            motion: CvParams::default(),
            yaw_alpha: 0.5,
            size_alpha: 0.3,
            report_coasting: false,
            blind: None,
        }
    }
}

impl TrackerConfig {
    /// The score from which a detection of `class` may start a track.
    pub fn high_score_for(&self, class: &str) -> f32 {
        self.class_high_score
            .get(class)
            .copied()
            .unwrap_or(self.high_score)
    }

    /// The association gate (largest centre distance, metres) for `class`.
    pub fn gate_m(&self, class: &str) -> f32 {
        match class {
            "Pedestrian" | "Cyclist" | "Person_sitting" => self.vru_gate_m,
            _ => self.vehicle_gate_m,
        }
    }
}

/// A confirmed track as reported by [`Tracker::update`], LiDAR frame: its filtered box
/// (serialised flat, the fields of a detection) plus the track's identity and motion.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TrackedObject {
    /// Track ID, from 1, never reused (per tracker: per sensor or per stream).
    pub track_id: u64,
    /// The filtered box: centre x, y filtered, z and size smoothed, yaw continuous; the
    /// score of the last matched detection.
    #[serde(flatten)]
    pub object: Detection3d,
    /// Estimated velocity `[vx, vy]`, m/s, in the detector's frame.
    #[schema(min_items = 2, max_items = 2)]
    pub velocity: [f32; 2],
    /// Updates since birth (0 in the frame of birth).
    pub age: u32,
    /// Frames with a matched detection, birth included.
    pub hits: u32,
    /// Where its latest matched detection came from, `network` or `cluster` (a live
    /// sensor with `background=learn` only; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<crate::cluster::Source>,
    /// True while its latest matched detection sits on background (a live sensor with
    /// `background=learn` only; absent otherwise). Zones do not count static tracks.
    #[serde(rename = "static", skip_serializing_if = "Option::is_none")]
    pub is_static: Option<bool>,
}

impl TrackedObject {
    /// Speed, m/s.
    pub fn speed(&self) -> f32 {
        self.velocity[0].hypot(self.velocity[1])
    }
}

/// Why a track ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrackEndReason {
    /// A confirmed track went `max_misses` frames without a match.
    Missed,
    /// A track went `max_misses` frames without a match before it was ever confirmed
    /// (or, at a sensor with `background=learn`, before it was ever reported: a
    /// cluster's track held until it moved).
    Unconfirmed,
}

/// A track that ended in an update.
#[derive(utoipa::ToSchema)]
#[schema(as = TrackEnd)]
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackEvent {
    /// Track ID.
    pub track_id: u64,
    /// Class name.
    pub class: String,
    /// Updates since birth when it ended.
    pub age: u32,
    /// Why it ended.
    pub reason: TrackEndReason,
}

/// The outcome of one [`Tracker::update`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackFrame {
    /// The frame's timestamp, seconds.
    pub timestamp_s: f64,
    /// Confirmed tracks, by ID.
    pub tracks: Vec<TrackedObject>,
    /// Tracks that ended in this update, by ID.
    pub ended: Vec<TrackEvent>,
}

/// Test fixtures shared by the submodules.
#[cfg(test)]
mod fixtures {
    use crate::erpn::Detection3d;

    /// A detection with the size of a typical `class` object at `z = -0.9`.
    pub fn det(class: &str, score: f32, x: f32, y: f32, yaw: f32) -> Detection3d {
        let (l, w, h) = match class {
            "Pedestrian" => (0.8, 0.6, 1.75),
            _ => (3.9, 1.6, 1.5),
        };
        Detection3d {
            class: class.to_string(),
            score,
            box3d: crate::geometry::Box3d {
                x,
                y,
                z: -0.9,
                l,
                w,
                h,
                yaw,
            },
        }
    }

    /// Deterministic noise in `[-a, a]`.
    pub struct Lcg(pub u64);
    impl Lcg {
        pub fn noise(&mut self, a: f32) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (self.0 >> 40) as f32 / (1u64 << 24) as f32;
            (2.0 * u - 1.0) * a
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gates_per_class() {
        let c = TrackerConfig::default();
        assert_eq!(c.gate_m("Car"), 3.0);
        assert_eq!(c.gate_m("Pedestrian"), 1.5);
        assert_eq!(c.gate_m("Cyclist"), 1.5);
    }
}
