//! The JSON messages of the MQTT topics, version 1 (`docs/mqtt.md`, JSON Schemas in
//! `docs/schema/mqtt-*.v1.json`): a sensor's tracked objects per answered rotation, its
//! zone events, its zones' counts and occupancy, and its status. Field names follow the
//! roadside products' object lists and the ETSI Collective Perception Message (the
//! mapping is in `docs/mqtt.md`). Within a version fields may be added, never renamed,
//! retyped or removed.

use crate::mount::Pose;
use crate::sensor::SensorFrame;
use crate::sensor::shard::track_uid;
use crate::track::TrackedObject;
use crate::zone::{ZoneEvent, ZoneStatus};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::SystemTime;

/// The `schema` value of an `objects` message.
pub const OBJECTS_SCHEMA: &str = "cyolo.mqtt.objects.v1";
/// The `schema` value of an `events` message.
pub const EVENTS_SCHEMA: &str = "cyolo.mqtt.events.v1";
/// The `schema` value of a `zones` message.
pub const ZONES_SCHEMA: &str = "cyolo.mqtt.zones.v1";
/// The `schema` value of a `status` message.
pub const STATUS_SCHEMA: &str = "cyolo.mqtt.status.v1";

/// `ms` since the Unix epoch as RFC 3339 in UTC with milliseconds
/// (`2026-12-22T08:04:53.123Z`).
pub fn rfc3339_ms(ms: u64) -> String {
    let ts = i64::try_from(ms)
        .ok()
        .and_then(|ms| jiff::Timestamp::from_millisecond(ms).ok())
        .unwrap_or(jiff::Timestamp::UNIX_EPOCH);
    format!("{ts:.3}")
}

/// Now, as [`rfc3339_ms`].
pub fn now_rfc3339() -> String {
    let ms = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    rfc3339_ms(ms)
}

/// A point or centre, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Xyz {
    /// Forward.
    pub x: f32,
    /// Left.
    pub y: f32,
    /// Up.
    pub z: f32,
}

/// A planar velocity, m/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Vxy {
    /// Along x.
    pub x: f32,
    /// Along y.
    pub y: f32,
}

/// A box's extent, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Size {
    /// Along the heading.
    pub length: f32,
    /// Across the heading.
    pub width: f32,
    /// Up.
    pub height: f32,
}

/// The sensor's mounting pose: sensor frame → detector frame (the frame of every
/// position in the messages).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SensorPose {
    /// Translation, metres.
    pub position: [f64; 3],
    /// Roll, pitch, yaw (Z-Y-X), degrees.
    pub rpy_deg: [f64; 3],
}

impl From<&Pose> for SensorPose {
    fn from(p: &Pose) -> Self {
        SensorPose {
            position: p.translation(),
            rpy_deg: p.rpy_deg(),
        }
    }
}

/// One tracked object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Object {
    /// Track ID, stable while the track lives, never reused by this sensor's tracker
    /// while its instance runs (from 1 again after a restart).
    pub track_id: u64,
    /// The track unique across restarts: `EPOCH-TRACK_ID`, EPOCH the instance's start in
    /// ms since the Unix epoch (a restarted instance's trackers start afresh).
    pub track_uid: String,
    /// Class name (the model's: e.g. `Car`, `Pedestrian`, `Cyclist`).
    pub class: String,
    /// Score of the last matched detection, `[0, 1]`.
    pub score: f32,
    /// Box centre (half-way up), detector frame, metres.
    pub center: Xyz,
    /// Box size, metres.
    pub size: Size,
    /// Heading about +z, counter-clockwise from +x, radians in `(-π, π]`.
    pub yaw: f32,
    /// Velocity over ground, m/s.
    pub velocity: Vxy,
    /// Speed, m/s.
    pub speed: f32,
    /// Tracker updates since the track was born (0 in its first rotation).
    pub age: u32,
    /// Rotations with a matched detection.
    pub hits: u32,
    /// What found it: `network` (the detector) or `cluster` (foreground points).
    pub source: &'static str,
    /// Whether it is part of the learned static scene (parked, standing).
    #[serde(rename = "static")]
    pub is_static: bool,
}

impl Object {
    /// The object of track `t` of an instance started at `epoch` (ms since the Unix epoch).
    pub fn of(t: &TrackedObject, epoch: u64) -> Self {
        let b = &t.object.box3d;
        Object {
            track_id: t.track_id,
            track_uid: track_uid(epoch, t.track_id),
            class: t.object.class.clone(),
            score: t.object.score,
            center: Xyz {
                x: b.x,
                y: b.y,
                z: b.z,
            },
            size: Size {
                length: b.l,
                width: b.w,
                height: b.h,
            },
            yaw: crate::track::wrap_angle(f64::from(b.yaw)) as f32,
            velocity: Vxy {
                x: t.velocity[0],
                y: t.velocity[1],
            },
            speed: t.speed(),
            age: t.age,
            hits: t.hits,
            // Sensors without background learning carry neither flag: network, moving.
            source: match t.source {
                Some(crate::cluster::Source::Cluster) => "cluster",
                _ => "network",
            },
            is_static: t.is_static.unwrap_or(false),
        }
    }
}

/// `…/<sensor>/objects`: one answered rotation's tracked objects (QoS 0).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectsMessage {
    /// [`OBJECTS_SCHEMA`].
    pub schema: &'static str,
    /// The site.
    pub site: String,
    /// The sensor.
    pub sensor: String,
    /// The rotation's sequence number (from 0 per sensor run; a gap is a rotation not
    /// answered or not published).
    pub sequence: u64,
    /// When the rotation's last packet arrived, RFC 3339 UTC.
    pub capture_time: String,
    /// The same, ms since the Unix epoch.
    pub capture_unix_ms: u64,
    /// When this message was built, RFC 3339 UTC.
    pub sent_time: String,
    /// The sensor's pose.
    pub sensor_pose: SensorPose,
    /// Confirmed tracks, by ID.
    pub objects: Vec<Object>,
}

/// One zone event.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// The zone.
    pub zone: String,
    /// `enter`, `exit` (polygons) or `cross` (lines).
    pub kind: crate::zone::ZoneEventKind,
    /// `in` or `out`.
    pub direction: &'static str,
    /// The track.
    pub track_id: u64,
    /// The track unique across restarts, as the `objects` message's `track_uid`.
    pub track_uid: String,
    /// Its class.
    pub class: String,
    /// Its speed in this rotation, m/s (`null`: the track ended with it).
    pub speed: Option<f32>,
    /// On `exit`: seconds it spent inside; else `null`.
    pub dwell_s: Option<f64>,
}

/// `…/<sensor>/events`: one rotation's zone events (QoS 1), sent only when it has some.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventsMessage {
    /// [`EVENTS_SCHEMA`].
    pub schema: &'static str,
    /// The site.
    pub site: String,
    /// The sensor.
    pub sensor: String,
    /// The rotation's sequence number.
    pub sequence: u64,
    /// When its last packet arrived, RFC 3339 UTC.
    pub capture_time: String,
    /// Its events, in the order the zones gave them.
    pub events: Vec<Event>,
}

/// Counts of one class at one zone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Counts {
    /// Crossings `in` (lines) or entries (polygons).
    #[serde(rename = "in")]
    pub inward: u64,
    /// Crossings `out` (lines) or exits (polygons).
    #[serde(rename = "out")]
    pub outward: u64,
    /// Polygons: seconds spent inside by the tracks that left, summed; lines: `null`.
    pub dwell_s_total: Option<f64>,
}

/// One zone's state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Zone {
    /// Name.
    pub name: String,
    /// `line` or `polygon`.
    pub kind: &'static str,
    /// Counts by class since the zone was (re)defined or the service started.
    pub counts: BTreeMap<String, Counts>,
    /// Polygons: tracks inside now, by class; lines: empty.
    pub occupancy: BTreeMap<String, u32>,
}

impl From<&ZoneStatus> for Zone {
    fn from(z: &ZoneStatus) -> Self {
        Zone {
            name: z.name.clone(),
            kind: z.kind,
            counts: z
                .counts
                .iter()
                .map(|(class, c)| {
                    let counts = Counts {
                        inward: c.inward,
                        outward: c.outward,
                        dwell_s_total: c.dwell_s_total,
                    };
                    (class.clone(), counts)
                })
                .collect(),
            occupancy: z.occupancy.clone(),
        }
    }
}

/// `…/<sensor>/zones`: every zone's counts and occupancy (QoS 1, retained), every
/// `--mqtt-zones-interval-s`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ZonesMessage {
    /// [`ZONES_SCHEMA`].
    pub schema: &'static str,
    /// The site.
    pub site: String,
    /// The sensor.
    pub sensor: String,
    /// The sequence of the latest answered rotation (`null`: none yet).
    pub sequence: Option<u64>,
    /// When the counts were read, RFC 3339 UTC.
    pub time: String,
    /// The zones of this sensor.
    pub zones: Vec<Zone>,
}

/// `online` or `offline`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Connected and publishing.
    Online,
    /// Stopped (`reason` says how).
    Offline,
}

/// The model in service.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelInfo {
    /// Its name.
    pub name: String,
    /// Its version.
    pub version: String,
}

/// `…/<sensor>/status` (QoS 1, retained): `online` on every connection; `offline` as the
/// last will (the broker sends it when the connection is lost) or on a clean shutdown.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatusMessage {
    /// [`STATUS_SCHEMA`].
    pub schema: &'static str,
    /// The site.
    pub site: String,
    /// The sensor.
    pub sensor: String,
    /// `online` or `offline`.
    pub state: State,
    /// `offline` only: `connection_lost` (the last will) or `shutdown`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<&'static str>,
    /// The service's version (`cyolo --version`).
    pub service_version: &'static str,
    /// `online` only: the model in service when it connected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelInfo>,
    /// The MQTT client ID of this connection.
    pub client_id: String,
    /// The instance's epoch, ms since the Unix epoch (the prefix of `track_uid`): a new
    /// value is a restart, after which the sensor's tracks start afresh.
    pub instance_epoch_unix_ms: u64,
    /// When the connection was made (`online`) or it was given (last will), RFC 3339 UTC.
    pub time: String,
}

/// What one sensor's messages share: site, sensor, pose.
#[derive(Debug, Clone)]
pub struct Source {
    /// The site.
    pub site: String,
    /// The sensor.
    pub sensor: String,
    /// Its pose.
    pub pose: SensorPose,
    /// The instance's epoch ([`crate::sensor::shard::instance_epoch`]), the prefix of
    /// every `track_uid`.
    pub epoch: u64,
}

impl Source {
    /// The `objects` message of an answered `frame`.
    pub fn objects(&self, frame: &SensorFrame) -> ObjectsMessage {
        ObjectsMessage {
            schema: OBJECTS_SCHEMA,
            site: self.site.clone(),
            sensor: self.sensor.clone(),
            sequence: frame.sequence,
            capture_time: rfc3339_ms(frame.received_unix_ms),
            capture_unix_ms: frame.received_unix_ms,
            sent_time: now_rfc3339(),
            sensor_pose: self.pose,
            objects: frame
                .tracks
                .iter()
                .map(|t| Object::of(t, self.epoch))
                .collect(),
        }
    }

    /// The `events` message of `frame`, `None` when it has no zone event.
    pub fn events(&self, frame: &SensorFrame) -> Option<EventsMessage> {
        if frame.zone_events.is_empty() {
            return None;
        }
        let event = |e: &ZoneEvent| Event {
            zone: e.zone.clone(),
            kind: e.kind,
            direction: e.direction,
            track_id: e.track_id,
            track_uid: track_uid(self.epoch, e.track_id),
            class: e.class.clone(),
            speed: frame
                .tracks
                .iter()
                .find(|t| t.track_id == e.track_id)
                .map(TrackedObject::speed),
            dwell_s: e.dwell_s,
        };
        Some(EventsMessage {
            schema: EVENTS_SCHEMA,
            site: self.site.clone(),
            sensor: self.sensor.clone(),
            sequence: frame.sequence,
            capture_time: rfc3339_ms(frame.received_unix_ms),
            events: frame.zone_events.iter().map(event).collect(),
        })
    }

    /// The `zones` message of `zones` now, after rotation `sequence`.
    pub fn zones(&self, sequence: Option<u64>, zones: &[ZoneStatus]) -> ZonesMessage {
        ZonesMessage {
            schema: ZONES_SCHEMA,
            site: self.site.clone(),
            sensor: self.sensor.clone(),
            sequence,
            time: now_rfc3339(),
            zones: zones.iter().map(Zone::from).collect(),
        }
    }

    /// A `status` message.
    pub fn status(
        &self,
        state: State,
        reason: Option<&'static str>,
        model: Option<ModelInfo>,
        client_id: &str,
    ) -> StatusMessage {
        StatusMessage {
            schema: STATUS_SCHEMA,
            site: self.site.clone(),
            sensor: self.sensor.clone(),
            state,
            reason,
            service_version: env!("CARGO_PKG_VERSION"),
            model,
            client_id: client_id.to_string(),
            instance_epoch_unix_ms: self.epoch,
            time: now_rfc3339(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::erpn::Detection3d;
    use crate::geometry::Box3d;

    #[test]
    fn times_are_utc_rfc3339_with_milliseconds() {
        assert_eq!(rfc3339_ms(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339_ms(1_798_013_093_123), "2026-12-23T08:04:53.123Z");
    }

    #[test]
    fn a_track_becomes_an_object_with_the_documented_names() {
        let t = TrackedObject {
            track_id: 7,
            object: Detection3d::from_box3d(
                "Car".into(),
                0.9,
                &Box3d {
                    x: 10.0,
                    y: -2.0,
                    z: -0.8,
                    l: 4.2,
                    w: 1.8,
                    h: 1.5,
                    yaw: 0.5,
                },
            ),
            velocity: [3.0, 4.0],
            age: 12,
            hits: 11,
            source: None,
            is_static: None,
        };
        let v = serde_json::to_value(Object::of(&t, 1_766_570_000_123)).unwrap();
        assert_eq!(v["track_id"], 7);
        assert_eq!(v["track_uid"], "1766570000123-7");
        assert_eq!(v["speed"], 5.0);
        assert_eq!(v["size"]["length"].as_f64().unwrap() as f32, 4.2);
        assert_eq!(v["center"]["y"], -2.0);
        assert_eq!(v["static"], false);
        assert_eq!(v["source"], "network");
        assert_eq!(v["velocity"]["x"], 3.0);
        // A roadside sensor's flags come through as they are.
        let parked = TrackedObject {
            source: Some(crate::cluster::Source::Cluster),
            is_static: Some(true),
            ..t
        };
        let v = serde_json::to_value(Object::of(&parked, 1)).unwrap();
        assert_eq!(v["static"], true);
        assert_eq!(v["source"], "cluster");
    }
}
