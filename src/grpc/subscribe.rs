//! `Subscribe`: a live sensor's answers as a server stream. Each subscriber reads the
//! sensor's broadcast on its own; one that falls behind skips the oldest answers (and
//! says how many in `skipped`) instead of holding the sensor back.

use super::pb;
use super::service::{detection, timings, track_end, tracked};
use crate::sensor::hub::Next;
use crate::sensor::{SensorFrame, SensorState};
use crate::zone::{ZoneEvent, ZoneEventKind, ZoneStatus};
use futures_util::Stream;
use std::pin::Pin;
use std::sync::Arc;
use tokio::sync::watch;
use tonic::Status;

/// The stream `Subscribe` answers.
pub type FrameStream = Pin<Box<dyn Stream<Item = Result<pb::SensorFrame, Status>> + Send>>;

/// `sensor`'s answers from the next one on, until the sensor stops or `stop` turns true.
pub fn frames(sensor: Arc<SensorState>, stop: watch::Receiver<bool>) -> FrameStream {
    let state = (sensor.subscription(), stop);
    Box::pin(futures_util::stream::unfold(
        state,
        |(mut sub, mut stop)| async move {
            match sub.next(&mut stop).await {
                Next::Frame(frame, skipped) => Some((Ok(message(&frame, skipped)), (sub, stop))),
                Next::SensorStopped | Next::Stopped => None,
            }
        },
    ))
}

/// A sensor frame as its protobuf message.
pub fn message(f: &SensorFrame, skipped: u64) -> pb::SensorFrame {
    pb::SensorFrame {
        version: f.version,
        sensor: f.sensor.clone(),
        sequence: f.sequence,
        received_unix_ms: f.received_unix_ms,
        points: f.points as u64,
        points_in_region: f.points_in_region as u64,
        packets: f.packets as u64,
        gaps: f.gaps as u64,
        detections: f.detections.iter().map(detection).collect(),
        tracks: f.tracks.iter().map(tracked).collect(),
        ended: f.ended.iter().map(track_end).collect(),
        timings_ms: Some(timings(&f.timings_ms)),
        skipped,
        zones: f.zones.iter().map(zone).collect(),
        zone_events: f.zone_events.iter().map(zone_event).collect(),
    }
}

fn zone(z: &ZoneStatus) -> pb::ZoneStatus {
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
                    dwell_s_total: n.dwell_s_total,
                }
            })
            .collect(),
    }
}

fn zone_event(e: &ZoneEvent) -> pb::ZoneEvent {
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
