//! One rotation on its way through a live sensor: the rotation waiting for the detector
//! ([`PendingFrame`]), its answer as `/v1/sensors/{name}/detections` and subscribers see
//! it ([`SensorFrame`], its detections with their source, [`FrameDetection`]), what the
//! tracker and the zones made of it ([`Tracked`]) and the points kept for viewers.

use crate::background::Label;
use crate::cluster::Source;
use crate::erpn::Detection3d;
use crate::pipeline::TimingsMs;
use crate::pointcloud::Point;
use crate::track::{TrackEvent, TrackedObject};
use crate::zone::{ZoneEvent, ZoneStatus};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One rotation waiting for the detector.
#[derive(Debug)]
pub struct PendingFrame {
    /// Sequence number of the rotation (from 0, per sensor).
    pub sequence: u64,
    /// When its last packet arrived (the kernel's receive time where the socket has it).
    pub arrived: Instant,
    /// How long that packet waited in the socket buffer before it was read.
    pub socket_wait: Duration,
    /// Its points in the detector's frame (the sensor's pose applied).
    pub points: Vec<Point>,
    /// Packets in the rotation.
    pub packets: usize,
    /// Gaps (lost packets) inside it.
    pub gaps: usize,
    /// With `background=learn`, one background label a point of `points`.
    pub labels: Option<Vec<Label>>,
}

/// The version of [`SensorFrame`]'s JSON (its `version` field): raised when a field
/// changes meaning or goes away; new fields may appear within a version.
pub const SENSOR_FRAME_VERSION: u32 = 1;

/// Most points a frame keeps for viewers ([`SensorFrame::cloud`]).
pub const CLOUD_MAX_POINTS: usize = 30_000;

/// Whether a [`SensorFrame`] is a rotation's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FrameStatus {
    /// The answer of a rotation.
    Answered,
    /// No rotation of the sensor answered yet (`/v1/sensors/{name}/detections` only):
    /// sequence, time and counts are 0, the lists empty but for the zones at 0.
    Waiting,
}

/// A sensor frame's answer, as `/v1/sensors/{name}/detections` and subscribers see it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SensorFrame {
    /// Schema version, [`SENSOR_FRAME_VERSION`].
    pub version: u32,
    /// `answered`, or `waiting` before the sensor's first answered rotation.
    pub status: FrameStatus,
    /// The sensor.
    pub sensor: String,
    /// Sequence number of the rotation (from 0; a skipped number was dropped).
    pub sequence: u64,
    /// The frame's capture time, ms since the Unix epoch: when a rotation's last packet
    /// arrived, the time a pushed frame (HTTP, gRPC) carried.
    pub received_unix_ms: u64,
    /// When the instance that tracked it started, ms since the Unix epoch
    /// ([`super::shard::instance_epoch`]): with `track_id`, a track's ID unique across
    /// restarts (`EPOCH-TRACK_ID`, the MQTT messages' `track_uid`); a restarted instance's
    /// tracks start from 1 again under a new epoch.
    pub instance_epoch_unix_ms: u64,
    /// Points in the rotation.
    pub points: usize,
    /// Points inside the model's BEV region, summed over the views of the sensor's cover
    /// (with `surround`, the region ahead and the one behind).
    pub points_in_region: usize,
    /// Packets in the rotation.
    pub packets: usize,
    /// Gaps (lost packets) inside the rotation.
    pub gaps: usize,
    /// Detections in the detector's frame; with `background=learn` the network's
    /// (`source: "network"`) and then the clusters of foreground points no network box
    /// explains (`source: "cluster"`).
    pub detections: Vec<FrameDetection>,
    /// Confirmed tracks after this frame (the sensor's tracker), by ID.
    pub tracks: Vec<TrackedObject>,
    /// Tracks that ended with this frame.
    pub ended: Vec<TrackEvent>,
    /// The sensor's zones after this frame: counts by class, occupancy.
    pub zones: Vec<ZoneStatus>,
    /// Zone events of this frame (enter, exit, cross).
    pub zone_events: Vec<ZoneEvent>,
    /// Per-stage timings, ms (total: last packet to answer).
    pub timings_ms: TimingsMs,
    /// An evenly strided subset of the rotation's points (at most [`CLOUD_MAX_POINTS`]),
    /// `[x, y, z]` after the pose, for viewers; sent only to subscribers that ask.
    #[serde(skip)]
    pub cloud: Arc<[[f32; 3]]>,
    /// With `background=learn`: the first this many points of [`SensorFrame::cloud`] are
    /// foreground, the rest background or not learned yet ([`cloud_split`]); sent with
    /// the cloud.
    #[serde(skip)]
    pub cloud_foreground: Option<usize>,
}

/// One detection of a [`SensorFrame`]: the network's box, and with `background=learn`
/// where it came from and whether it sits on background (both absent otherwise).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct FrameDetection {
    /// Class, score and box.
    #[serde(flatten)]
    pub detection: Detection3d,
    /// `network` or `cluster` (`background=learn` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<Source>,
    /// True when nearly all of its points are background (`background=learn` only).
    #[serde(rename = "static", skip_serializing_if = "Option::is_none")]
    pub is_static: Option<bool>,
}

impl FrameDetection {
    /// A detection without roadside fields (`background=off`).
    pub fn plain(detection: Detection3d) -> Self {
        FrameDetection {
            detection,
            source: None,
            is_static: None,
        }
    }
}

/// The network's (or the cluster's) detection, so a frame's detections read as before.
impl std::ops::Deref for FrameDetection {
    type Target = Detection3d;

    fn deref(&self) -> &Detection3d {
        &self.detection
    }
}

/// What the tracker and the zones made of one frame.
#[derive(Debug, Clone)]
pub struct Tracked {
    /// Confirmed tracks.
    pub tracks: Vec<TrackedObject>,
    /// Tracks that ended.
    pub ended: Vec<TrackEvent>,
    /// Zone statuses.
    pub zones: Vec<ZoneStatus>,
    /// Zone events.
    pub zone_events: Vec<ZoneEvent>,
}

/// Every `stride`-th point of `points` so that at most `max` remain, as `[x, y, z]`.
pub fn cloud_subset(points: &[Point], max: usize) -> Arc<[[f32; 3]]> {
    if max == 0 {
        return Arc::from(Vec::new());
    }
    let stride = points.len().div_ceil(max).max(1);
    points
        .iter()
        .step_by(stride)
        .map(|p| [p.x, p.y, p.z])
        .collect()
}

/// [`cloud_subset`] of a labelled rotation, its foreground points first: every `stride`-th
/// foreground point, then every `stride`-th of the others, so that at most `max` remain
/// (one stride for both, so both keep their share). Returns the cloud and how many of
/// its first points are foreground. Taking every `s`-th point of the result again keeps
/// `count.div_ceil(s)` foreground points first.
pub fn cloud_split(points: &[Point], labels: &[Label], max: usize) -> (Arc<[[f32; 3]]>, usize) {
    if max == 0 {
        return (Arc::from(Vec::new()), 0);
    }
    let stride = points.len().div_ceil(max).max(1);
    let is_fg = |i: usize| labels.get(i) == Some(&Label::Foreground);
    let pick = |fg: bool| {
        points
            .iter()
            .enumerate()
            .filter(move |(i, _)| is_fg(*i) == fg)
            .step_by(stride)
            .map(|(_, p)| [p.x, p.y, p.z])
    };
    let mut cloud: Vec<[f32; 3]> = pick(true).collect();
    let n = cloud.len();
    cloud.extend(pick(false));
    cloud.truncate(max);
    (Arc::from(cloud), n.min(max))
}

/// An answered frame with nothing in it, number `sequence` (tests of this module and the hub).
#[cfg(test)]
pub(crate) fn answer(sequence: u64) -> SensorFrame {
    SensorFrame {
        version: SENSOR_FRAME_VERSION,
        status: FrameStatus::Answered,
        sensor: "s".into(),
        sequence,
        received_unix_ms: 0,
        instance_epoch_unix_ms: 1,
        points: 0,
        points_in_region: 0,
        packets: 1,
        gaps: 0,
        detections: Vec::new(),
        tracks: Vec::new(),
        ended: Vec::new(),
        zones: Vec::new(),
        zone_events: Vec::new(),
        timings_ms: crate::pipeline::Timings::default().ms(),
        cloud: cloud_subset(&[], 0),
        cloud_foreground: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_labelled_cloud_puts_its_foreground_first() {
        // 1000 points, every 10th foreground (x marks which), a few unknown.
        let points: Vec<Point> = (0..1000)
            .map(|i| Point::new(i as f32, 0.0, 0.0, 0.0))
            .collect();
        let labels: Vec<Label> = (0..1000)
            .map(|i| match i % 10 {
                0 => Label::Foreground,
                1 => Label::Unknown,
                _ => Label::Background,
            })
            .collect();
        let fg = |p: &[f32; 3]| (p[0] as usize).is_multiple_of(10);
        let (c, n) = cloud_split(&points, &labels, 5000);
        assert_eq!((c.len(), n), (1000, 100));
        assert!(c[..n].iter().all(fg));
        assert!(c[n..].iter().all(|p| !fg(p)));
        // Strided to 300: one stride (4) for both parts.
        let (c, n) = cloud_split(&points, &labels, 300);
        assert_eq!(n, 25);
        assert!(c.len() <= 300 && c.len() >= 240, "{}", c.len());
        assert!(c[..n].iter().all(fg));
        assert!(c[n..].iter().all(|p| !fg(p)));
        // The stream's second striding keeps n.div_ceil(s) foreground points first.
        let s = 3;
        let kept: Vec<_> = c.iter().step_by(s).collect();
        let first = kept.iter().take_while(|p| fg(p)).count();
        assert_eq!(first, n.div_ceil(s));
        assert_eq!(cloud_split(&points, &labels, 0).1, 0);
    }

    #[test]
    fn the_cloud_keeps_at_most_its_limit_evenly() {
        let points: Vec<Point> = (0..1000)
            .map(|i| Point {
                x: i as f32,
                y: 0.0,
                z: 0.0,
                r: 0.0,
            })
            .collect();
        let c = cloud_subset(&points, 300);
        assert!(c.len() <= 300 && c.len() >= 250, "{}", c.len());
        assert_eq!(c[1][0] - c[0][0], 4.0);
        assert_eq!(cloud_subset(&points, 5000).len(), 1000);
        assert!(cloud_subset(&points, 0).is_empty());
        let json = serde_json::to_value(answer(3)).unwrap();
        assert_eq!(json["version"], 1);
        assert_eq!(json["status"], "answered");
        assert!(
            json.get("cloud").is_none(),
            "only subscribers that ask get points"
        );
    }

    #[test]
    fn roadside_fields_show_only_when_set() {
        let b = crate::geometry::Box3d {
            x: 1.0,
            y: 2.0,
            z: -1.0,
            l: 4.0,
            w: 1.8,
            h: 1.5,
            yaw: 0.0,
        };
        let d = Detection3d::from_box3d("Car".into(), 0.9, &b);
        let plain = serde_json::to_value(FrameDetection::plain(d.clone())).unwrap();
        assert_eq!(plain, serde_json::to_value(&d).unwrap());
        let flagged = FrameDetection {
            detection: d,
            source: Some(Source::Cluster),
            is_static: Some(true),
        };
        let json = serde_json::to_value(flagged).unwrap();
        assert_eq!(json["source"], "cluster");
        assert_eq!(json["static"], true);
        assert_eq!(json["class"], "Car");
    }
}
