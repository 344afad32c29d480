//! The REST API's wire types: the JSON bodies the handlers answer, the frame routes'
//! media types, identity headers and documented query, each deriving its schema for the
//! OpenAPI document.

use crate::engine::Device;
use crate::erpn::Detection3d;
use crate::model::ModelMeta;
use crate::onnx::TensorInfo;
use crate::pipeline::{Counts, FrameOutput, TimingsMs};
use crate::sensor::SensorFrame;
use crate::track::{TrackEvent, TrackedObject};
use crate::zone::{ZoneEvent, ZoneStatus};
use serde::Serialize;
use utoipa::ToSchema;

/// Identity headers echoed from request to response.
pub const IDENTITY_HEADERS: [&str; 3] = ["x-frame-id", "x-sensor-id", "x-timestamp"];

/// The header that makes a `/v1/detect` frame with `x-sensor-id` a frame of that live
/// sensor: its capture time, RFC 3339 (`2026-01-01T00:00:00.100Z`) or seconds since the
/// Unix epoch (`1767225600.1`).
pub const CAPTURE_TIME_HEADER: &str = "x-capture-time";

/// The decode parameters of both frame routes' query, for the OpenAPI document
/// ([`super::frames`] parses them; a test keeps the two equal).
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[allow(dead_code)]
pub(super) struct DecodeParams {
    /// Minimum score σ(conf)·p(class); the model default when absent.
    #[param(minimum = 0, maximum = 1, nullable = false)]
    score: Option<f32>,
    /// Rotated BEV IoU above which NMS suppresses a box of the same class.
    #[param(minimum = 0, maximum = 1, nullable = false)]
    nms: Option<f32>,
    /// Views of the frame the network runs: `front` (default; the model's region ahead of
    /// the sensor) or `surround` (ahead and behind, the points turned by 180° as a second
    /// view in the same batch, the boxes merged across the seam x = 0).
    #[param(inline, nullable = false)]
    cover: Option<crate::mount::Cover>,
}

/// The [`IDENTITY_HEADERS`] of both frame routes, echoed back, for the OpenAPI document.
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Header)]
#[allow(dead_code)]
pub(super) struct IdentityHeaders {
    /// Frame identifier, echoed back.
    #[param(rename = "x-frame-id", nullable = false)]
    frame_id: Option<String>,
    /// Sensor identifier, echoed back.
    #[param(rename = "x-sensor-id", nullable = false)]
    sensor_id: Option<String>,
    /// Capture timestamp (any string), echoed back.
    #[param(rename = "x-timestamp", nullable = false)]
    timestamp: Option<String>,
}

/// The [`CAPTURE_TIME_HEADER`] of `/v1/detect`, for the OpenAPI document.
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Header)]
#[allow(dead_code)]
pub(super) struct CaptureHeader {
    /// With `x-sensor-id`: the frame's capture time, RFC 3339 (`2026-01-01T00:00:00.100Z`)
    /// or seconds since the Unix epoch (`1767225600.1`), at most 10 s ahead of the server's
    /// clock. The frame is then a frame of that live sensor (`GET /v1/sensors`): run with
    /// the sensor's pose and cover, tracked by the sensor's one tracker and zones (those its
    /// UDP rotations and gRPC frames feed) at this time, and sent to its subscribers; the
    /// answer adds `sensor_sequence`, `tracks`, `ended`, `zones` and `zone_events`. A sensor
    /// of the site that another instance serves (`--shard`) answers 421 `served_elsewhere`,
    /// naming that instance; a sensor the site does not have 404 `unknown_sensor`; a frame
    /// captured no later than the sensor's last tracked frame 409 `stale_frame`. Ignored
    /// without `x-sensor-id`.
    #[param(rename = "x-capture-time", nullable = false)]
    capture_time: Option<String>,
}

/// The only accepted request media type.
pub const FRAME_MEDIA_TYPE: &str = "application/octet-stream";
/// The media type of `/v1/render` answers.
pub const PNG_MEDIA_TYPE: &str = "image/png";

/// The model that answered.
#[derive(Serialize, ToSchema)]
pub struct ModelRef<'a> {
    /// The model's name.
    pub name: &'a str,
    /// The model's version.
    pub version: &'a str,
}

/// The detections of one frame, LiDAR frame (x forward, y left, z up, metres): the JSON
/// answer of `POST /v1/detect`, and what `cyolo detect` prints.
#[derive(Serialize, ToSchema)]
pub struct DetectResponse<'a> {
    /// The request's `x-frame-id`.
    pub frame_id: Option<String>,
    /// The request's `x-sensor-id`.
    pub sensor_id: Option<String>,
    /// The request's `x-timestamp`.
    pub timestamp: Option<String>,
    /// The model that answered.
    pub model: ModelRef<'a>,
    /// Point counts.
    pub counts: Counts,
    /// Stage timings, ms.
    pub timings_ms: TimingsMs,
    /// Frames in the engine batch that ran this one.
    pub batch_size: usize,
    /// The detections, best first per class.
    pub detections: &'a [Detection3d],
    /// A live sensor's frame (`x-sensor-id` with `x-capture-time`) only: its number in the
    /// sensor's frames (the `sequence` of its `SensorFrame`, shared with UDP rotations).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub sensor_sequence: Option<u64>,
    /// A live sensor's frame only: the sensor's confirmed tracks after it, by ID.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub tracks: Option<&'a [TrackedObject]>,
    /// A live sensor's frame only: the tracks that ended with it.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub ended: Option<&'a [TrackEvent]>,
    /// A live sensor's frame only: the sensor's zones after it.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub zones: Option<&'a [ZoneStatus]>,
    /// A live sensor's frame only: its zone events.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub zone_events: Option<&'a [ZoneEvent]>,
}

impl<'a> DetectResponse<'a> {
    /// The answer for `out` by the model of `meta`, with the frame's identity.
    pub fn new(identity: [Option<String>; 3], meta: &'a ModelMeta, out: &'a FrameOutput) -> Self {
        let [frame_id, sensor_id, timestamp] = identity;
        DetectResponse {
            frame_id,
            sensor_id,
            timestamp,
            model: ModelRef {
                name: &meta.name,
                version: &meta.version,
            },
            counts: out.counts,
            timings_ms: out.timings.ms(),
            batch_size: out.batch_size,
            detections: &out.detections,
            sensor_sequence: None,
            tracks: None,
            ended: None,
            zones: None,
            zone_events: None,
        }
    }

    /// The same answer with live sensor frame `frame`'s tracks and zones.
    pub fn with_sensor_frame(self, frame: &'a SensorFrame) -> Self {
        DetectResponse {
            sensor_sequence: Some(frame.sequence),
            tracks: Some(&frame.tracks),
            ended: Some(&frame.ended),
            zones: Some(&frame.zones),
            zone_events: Some(&frame.zone_events),
            ..self
        }
    }
}

/// A liveness or readiness answer.
#[derive(Serialize, ToSchema)]
pub(super) struct Status {
    /// `ok` (`/healthz`), `ready` or `warming_up` (`/readyz`).
    pub(super) status: &'static str,
    /// `/readyz` with live sensors configured: each sensor's reception (`waiting`,
    /// `receiving`, `silent`), by name. A silent sensor does not make the service unready:
    /// the other sensors and the frame routes still work.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub(super) sensors: Option<std::collections::BTreeMap<String, crate::sensor::Reception>>,
    /// `/readyz` with `--mqtt-url`: the MQTT publisher's connections. A broker that is down
    /// does not make the service unready (the detector keeps answering; see `docs/mqtt.md`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub(super) mqtt: Option<MqttReadiness>,
}

/// The MQTT publisher's connections, as `/readyz` reports them.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct MqttReadiness {
    /// The broker, `mqtt://HOST:PORT` or `mqtts://HOST:PORT`.
    pub broker: String,
    /// Whether every sensor's connection is up.
    pub connected: bool,
    /// Each sensor's connection, by sensor name.
    pub sensors: std::collections::BTreeMap<String, MqttLinkReadiness>,
}

/// One sensor's MQTT connection.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct MqttLinkReadiness {
    /// Whether it is up.
    pub connected: bool,
    /// The last connection error (kept after a reconnect), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub last_error: Option<String>,
}

/// Reads the MQTT publisher's state for `/readyz`.
#[derive(Clone)]
pub struct MqttProbe(pub std::sync::Arc<dyn Fn() -> MqttReadiness + Send + Sync>);

impl std::fmt::Debug for MqttProbe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MqttProbe")
    }
}

/// The served model: metadata, the device used, inputs and outputs, engine settings.
#[derive(Serialize, ToSchema)]
#[schema(as = Model)]
pub(super) struct ModelResponse<'a> {
    pub(super) name: &'a str,
    pub(super) version: &'a str,
    /// The model file.
    pub(super) path: String,
    /// The device inference runs on.
    pub(super) device: Device,
    /// The device asked for (`auto`: CUDA when it can be registered, else CPU).
    pub(super) requested_device: Device,
    /// Loaded and warmed up.
    pub(super) ready: bool,
    pub(super) inputs: &'a [TensorInfo],
    pub(super) outputs: &'a [TensorInfo],
    pub(super) engine: EngineSettings,
    pub(super) limits: Limits,
    /// The model file's `complex_yolo` metadata.
    pub(super) metadata: &'a ModelMeta,
}

/// The engine's settings.
#[derive(Serialize, ToSchema)]
pub(super) struct EngineSettings {
    /// Inference workers (sessions).
    pub(super) workers: usize,
    /// ONNX Runtime intra-op threads a worker.
    pub(super) intra_threads: usize,
    /// Frames the queue holds before it refuses (`queue_full`).
    pub(super) queue_size: usize,
    /// Most frames in one batch.
    pub(super) max_batch: usize,
    /// Longest wait for a batch to fill, ms.
    pub(super) batch_wait_ms: f64,
}

/// The request limits.
#[derive(Serialize, ToSchema)]
pub(super) struct Limits {
    /// Most points a frame may have.
    pub(super) max_points: usize,
    /// Largest request body, bytes.
    pub(super) body_limit: usize,
    /// Longest a frame may take, ms.
    pub(super) request_timeout_ms: u64,
}

/// The answer format of `/v1/detect` (`?format=`).
#[derive(Debug, Clone, Copy, PartialEq, ToSchema)]
#[schema(rename_all = "lowercase")]
pub(super) enum Format {
    /// JSON detections.
    Json,
    /// KITTI label lines.
    Kitti,
}
