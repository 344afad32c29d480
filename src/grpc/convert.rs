//! The protobuf forms of the library's types: detections, tracks, timings, counts, sensor
//! frames and zones, and a refused frame's error and status. The service and `Subscribe`
//! build their messages here and nowhere else. A live sensor's detections and tracks
//! carry `source` and `static` as its JSON does: set with `background=learn`, unset
//! otherwise.

use super::pb;
use crate::cluster::Source;
use crate::erpn::Detection3d;
use crate::mount::Cover;
use crate::pipeline::{Counts, PipelineError, TimingsMs};
use crate::sensor::{FrameDetection, SensorFrame};
use crate::track::{TrackEvent, TrackedObject};
use crate::zone::{ZoneEvent, ZoneEventKind, ZoneStatus};
use tonic::Status;

/// A request's `cover` field: empty is [`Cover::Front`]; a value that names no cover is a
/// bad request that says which values there are.
pub fn cover(text: &str) -> Result<Cover, PipelineError> {
    if text.is_empty() {
        return Ok(Cover::Front);
    }
    text.parse::<Cover>()
        .map_err(|e| PipelineError::BadRequest(format!("`cover`: {e}")))
}

/// Point counts as their protobuf message.
pub fn counts(c: &Counts) -> pb::Counts {
    pb::Counts {
        points_in: c.points_in as u64,
        points_dropped: c.points_dropped as u64,
        points_in_region: c.points_in_region as u64,
    }
}

/// A refused stream frame's in-band error.
pub fn frame_error(e: &PipelineError) -> pb::FrameError {
    pb::FrameError {
        kind: e.kind().to_string(),
        message: e.public_message(),
        code: e.kind().grpc_code() as i32,
    }
}

/// A track as its protobuf message.
pub fn tracked(t: &TrackedObject) -> pb::TrackedObject {
    pb::TrackedObject {
        track_id: t.track_id,
        r#box: Some(detection(&t.object)),
        vx: t.velocity[0],
        vy: t.velocity[1],
        age: t.age,
        hits: t.hits,
        source: t.source.map(source),
        r#static: t.is_static,
    }
}

/// Where an object came from, as the JSON names it.
pub fn source(s: Source) -> String {
    match s {
        Source::Network => "network",
        Source::Cluster => "cluster",
    }
    .to_string()
}

/// An ended track as its protobuf message.
pub fn track_end(e: &TrackEvent) -> pb::TrackEnd {
    pb::TrackEnd {
        track_id: e.track_id,
        class_name: e.class.clone(),
        age: e.age,
        reason: serde_json::to_value(e.reason)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
    }
}

/// Stage timings as their protobuf message.
pub fn timings(ms: &TimingsMs) -> pb::TimingsMs {
    pb::TimingsMs {
        parse: ms.parse,
        bev: ms.bev,
        queue: ms.queue,
        inference: ms.inference,
        decode: ms.decode,
        total: ms.total,
    }
}

/// A detection as its protobuf message.
pub fn detection(d: &Detection3d) -> pb::Detection {
    pb::Detection {
        class_name: d.class.clone(),
        score: d.score,
        x: d.box3d.x,
        y: d.box3d.y,
        z: d.box3d.z,
        l: d.box3d.l,
        w: d.box3d.w,
        h: d.box3d.h,
        yaw: d.box3d.yaw,
        source: None,
        r#static: None,
    }
}

/// A live sensor's detection as its protobuf message, with its roadside flags.
pub fn frame_detection(d: &FrameDetection) -> pb::Detection {
    pb::Detection {
        source: d.source.map(source),
        r#static: d.is_static,
        ..detection(&d.detection)
    }
}

/// The status of a refused unary frame: the error table's code and the public message;
/// `queue_full` and `unavailable` carry `grpc-retry-pushback-ms`.
pub fn status(e: &PipelineError) -> Status {
    let mut status = Status::new(e.kind().grpc_code(), e.public_message());
    if let Some(secs) = e.retry_after() {
        status
            .metadata_mut()
            .insert("grpc-retry-pushback-ms", (secs * 1000).into());
    }
    status
}

/// A live sensor's answer as its protobuf message; `skipped`: answers the subscriber missed
/// before it.
pub fn sensor_frame(f: &SensorFrame, skipped: u64) -> pb::SensorFrame {
    pb::SensorFrame {
        version: f.version,
        sensor: f.sensor.clone(),
        sequence: f.sequence,
        received_unix_ms: f.received_unix_ms,
        instance_epoch_unix_ms: Some(f.instance_epoch_unix_ms),
        points: f.points as u64,
        points_in_region: f.points_in_region as u64,
        packets: f.packets as u64,
        gaps: f.gaps as u64,
        detections: f.detections.iter().map(frame_detection).collect(),
        tracks: f.tracks.iter().map(tracked).collect(),
        ended: f.ended.iter().map(track_end).collect(),
        timings_ms: Some(timings(&f.timings_ms)),
        skipped,
        zones: f.zones.iter().map(zone).collect(),
        zone_events: f.zone_events.iter().map(zone_event).collect(),
    }
}

/// A zone's state as its protobuf message (classes in name order).
pub fn zone(z: &ZoneStatus) -> pb::ZoneStatus {
    let mut classes: Vec<&String> = z.counts.keys().chain(z.occupancy.keys()).collect();
    classes.sort();
    classes.dedup();
    pb::ZoneStatus {
        name: z.name.clone(),
        kind: z.kind.to_string(),
        vertices: z.vertices.iter().flatten().copied().collect(),
        counts: classes
            .into_iter()
            .map(|c| {
                let n = z.counts.get(c).copied().unwrap_or_default();
                pb::ZoneClassCounts {
                    class_name: c.clone(),
                    r#in: n.inward,
                    out: n.outward,
                    occupancy: z.occupancy.get(c).copied().unwrap_or(0),
                    dwell_s_total: n.dwell_s_total.unwrap_or(0.0),
                }
            })
            .collect(),
    }
}

/// A zone event as its protobuf message.
pub fn zone_event(e: &ZoneEvent) -> pb::ZoneEvent {
    pb::ZoneEvent {
        zone: e.zone.clone(),
        kind: match e.kind {
            ZoneEventKind::Enter => "enter",
            ZoneEventKind::Exit => "exit",
            ZoneEventKind::Cross => "cross",
        }
        .to_string(),
        direction: e.direction.to_string(),
        track_id: e.track_id,
        class_name: e.class.clone(),
        dwell_s: e.dwell_s.unwrap_or(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Box3d;

    fn car() -> Detection3d {
        let b = Box3d {
            x: -12.0,
            y: 3.0,
            z: -1.0,
            l: 4.2,
            w: 1.8,
            h: 1.5,
            yaw: 0.5,
        };
        Detection3d::from_box3d("Car".into(), 0.4, &b)
    }

    fn track(source: Option<Source>, is_static: Option<bool>) -> TrackedObject {
        TrackedObject {
            track_id: 3,
            object: car(),
            velocity: [1.0, -2.0],
            age: 5,
            hits: 4,
            source,
            is_static,
        }
    }

    #[test]
    fn roadside_flags_come_through_as_the_json_names_them() {
        let cluster = FrameDetection {
            detection: car(),
            source: Some(Source::Cluster),
            is_static: Some(false),
        };
        let pb = frame_detection(&cluster);
        assert_eq!(pb.source.as_deref(), Some("cluster"));
        assert_eq!(pb.r#static, Some(false));
        assert_eq!((pb.class_name.as_str(), pb.x, pb.yaw), ("Car", -12.0, 0.5));
        // The JSON of the same detection uses the same words.
        let json = serde_json::to_value(&cluster).unwrap();
        assert_eq!(json["source"], pb.source.unwrap());

        let parked = frame_detection(&FrameDetection {
            source: Some(Source::Network),
            is_static: Some(true),
            ..cluster
        });
        assert_eq!(parked.source.as_deref(), Some("network"));
        assert_eq!(parked.r#static, Some(true));

        let t = tracked(&track(Some(Source::Cluster), Some(true)));
        assert_eq!(t.source.as_deref(), Some("cluster"));
        assert_eq!(t.r#static, Some(true));
        // The track carries the flags; its box does not repeat them.
        let b = t.r#box.unwrap();
        assert_eq!((b.source, b.r#static), (None, None));
    }

    #[test]
    fn without_background_learning_the_flags_are_unset() {
        let d = frame_detection(&FrameDetection::plain(car()));
        assert_eq!((&d.source, d.r#static), (&None, None));
        assert_eq!(d, detection(&car()));
        let t = tracked(&track(None, None));
        assert_eq!((&t.source, t.r#static), (&None, None));
        // An old client (the messages before the flags) reads a flagged track as before.
        #[derive(Clone, PartialEq, prost::Message)]
        struct OldTrack {
            #[prost(uint64, tag = "1")]
            track_id: u64,
            #[prost(float, tag = "3")]
            vx: f32,
            #[prost(uint32, tag = "6")]
            hits: u32,
        }
        use prost::Message;
        let flagged = tracked(&track(Some(Source::Cluster), Some(true)));
        let bytes = flagged.encode_to_vec();
        assert!(bytes.len() > t.encode_to_vec().len());
        let read = OldTrack::decode(bytes.as_slice()).unwrap();
        assert_eq!((read.track_id, read.vx, read.hits), (3, 1.0, 4));
        // And the flags survive the wire for a new one.
        assert_eq!(
            pb::TrackedObject::decode(bytes.as_slice()).unwrap(),
            flagged
        );
    }
}
