//! `GET /v1/sensors` (every live sensor's configuration and counters) and
//! `GET /v1/sensors/{name}/detections` (the latest answered rotation of one).

use super::AppState;
use super::error::{ApiError, ErrorBody};
use crate::sensor::shard::{Placement, ServedElsewhere, Shard, instance_epoch};
use crate::sensor::{CoveredRegion, SensorFrame, SensorStatus};
use axum::Json;
use axum::extract::{Path, State};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

/// Every sensor of the site: those served here, and (with `--shard`) where the others are.
#[derive(Serialize, ToSchema)]
pub(super) struct SensorList {
    /// The sensors this instance serves (binds, tracks, counts, publishes).
    sensors: Vec<SensorEntry>,
    /// This instance: its shard and its epoch.
    instance: InstanceInfo,
    /// The site's sensors that other instances serve (`--shard`; empty without it): not
    /// bound here (no UDP socket), their zones not counted here. By name.
    served_elsewhere: Vec<ServedElsewhere>,
}

/// This instance within the site.
#[derive(Serialize, ToSchema)]
pub(super) struct InstanceInfo {
    /// Its shard (`--shard INDEX/COUNT`; `0/1` without it): it serves the sensors whose
    /// names rendezvous hashing assigns to `index` of `count`.
    shard: Shard,
    /// When it started, ms since the Unix epoch: the prefix of every `track_uid` in its
    /// MQTT messages (`EPOCH-TRACK_ID`). A restart changes it and starts every tracker
    /// afresh (track IDs from 1 again).
    epoch_unix_ms: u64,
}

/// One sensor: its configuration and counters, and what its detector covers.
#[derive(Serialize, ToSchema)]
pub(super) struct SensorEntry {
    #[serde(flatten)]
    status: SensorStatus,
    /// How its instance was chosen: `pinned` (its spec's `shard=INDEX`) or `hashed`
    /// (rendezvous hashing of its name; every sensor without `--shard` is served here).
    placement: Placement,
    /// The region each view of its cover shows the network, in the detector frame (after
    /// the pose), in batch order: one for `front`, `ahead` and `behind` for `surround`.
    views: Vec<CoveredRegion>,
}

/// Live sensors (`cyolo serve --sensor`): configuration (with the cover and the region
/// each of its views covers), reception (`silent` after a few seconds without a packet),
/// packet and frame counters, FPS; with `--shard`, the site's other sensors and the shard
/// (and, with `--shard-peer-url`, the URL) of the instance that serves each
#[utoipa::path(get, path = "/v1/sensors", operation_id = "sensors",
    responses((status = 200, description = "The sensors served here (`sensors`), this \
        instance's shard and epoch (`instance`), and the site's sensors other instances \
        serve (`served_elsewhere`: name, shard, and the instance URL when \
        `--shard-peer-url` is set).", body = SensorList)),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"]), ("apiKeyQuery" = ["detect"])),
)]
pub(super) async fn list(State(state): State<AppState>) -> Response {
    let region = state.pipeline.meta().bev.region;
    let sensors = state
        .sensors
        .sensors()
        .iter()
        .map(|s| SensorEntry {
            status: s.status(),
            placement: Placement::of(s.spec()),
            views: s.covered(&region),
        })
        .collect();
    let (shard, served_elsewhere) = match &state.shard {
        Some(s) => (s.shard, s.served_elsewhere()),
        None => (Shard::default(), Vec::new()),
    };
    Json(SensorList {
        sensors,
        instance: InstanceInfo {
            shard,
            epoch_unix_ms: instance_epoch(),
        },
        served_elsewhere,
    })
    .into_response()
}

/// The latest answered rotation of one sensor (an empty `waiting` frame before the first)
#[utoipa::path(get, path = "/v1/sensors/{name}/detections",
    operation_id = "sensorDetections",
    params(("name" = String, Path, description = "The sensor's name.")),
    responses(
        (status = 200, description = "Detections of the sensor's latest answered rotation \
            (`status` `answered`); before its first one, an empty frame with `status` \
            `waiting` (sequence, time and counts 0, no detections or tracks, its zones at 0).",
            body = SensorFrame),
        (status = 404, description = "No such sensor.", body = ErrorBody),
        (status = 421, description = "A sensor of the site that another instance serves \
            (`served_elsewhere`, naming it).", body = ErrorBody),
    ),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"]), ("apiKeyQuery" = ["detect"])),
)]
pub(super) async fn latest(
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    let sensor = state
        .sensors
        .get(&name)
        .ok_or_else(|| ApiError::from(crate::sensor::answer::not_here(&state.sensors, &name)))?;
    Ok(match sensor.latest() {
        Some(frame) => Json(frame.as_ref()).into_response(),
        None => Json(sensor.waiting_frame()).into_response(),
    })
}
