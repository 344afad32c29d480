//! `GET /v1/sensors/{name}/stream`: a WebSocket that pushes the sensor's every answered
//! rotation as one JSON text message ([`SensorFrame`](crate::sensor::SensorFrame):
//! `version`, detections, tracks, ended tracks), the latest one first.
//!
//! `?points=N` adds `cloud`, a flat `[x, y, z, ...]` array of at most `N` of the
//! rotation's points (evenly strided, centimetres), for viewers; on a sensor with
//! `background=learn` the foreground points come first and `cloud_foreground` counts them.
//! Each subscriber reads the
//! sensor's broadcast on its own: one that reads too slowly skips the oldest answers
//! (`skipped` in the next message says how many) and never slows the sensor; one whose
//! socket stays blocked for [`SEND_TIMEOUT`] is closed. The stream ends with a close frame
//! when the sensor stops or the server shuts down; pings are answered, anything else the
//! client sends is ignored.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use crate::pipeline::PipelineError;
use crate::sensor::Next;
use crate::sensor::{SensorFrame, SensorState};
use axum::extract::rejection::QueryRejection;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade, close_code};
use axum::extract::{Path, Query, State};
use axum::response::Response;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use utoipa::{IntoParams, ToSchema};

/// Longest a single message may wait for a blocked client before the socket is closed.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(5);

/// Most points `?points=` may ask for.
pub const MAX_CLOUD_POINTS: usize = crate::sensor::hub::CLOUD_MAX_POINTS;

/// The query of `GET /v1/sensors/{name}/stream`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct StreamQuery {
    /// Add `cloud`: at most this many of the rotation's points, flat `[x, y, z, ...]` in
    /// metres (0: none).
    #[serde(default)]
    #[param(maximum = 30000)]
    points: usize,
}

/// WebSocket: every answered rotation of one sensor, the latest first
///
/// Each one is a JSON text message (StreamMessage: a SensorFrame plus `skipped`, and `cloud`
/// when asked). A subscriber that reads too slowly skips the oldest answers (`skipped` counts
/// them) and never slows the sensor; one blocked for 5 s is closed. The stream ends with a
/// close frame (1001) when the sensor stops or the server shuts down.
#[utoipa::path(get, path = "/v1/sensors/{name}/stream", operation_id = "sensorStream",
    params(("name" = String, Path, description = "The sensor's name."), StreamQuery),
    responses(
        (status = 101, description = "Switching to the WebSocket protocol; then messages of \
            schema StreamMessage.", body = Push),
        (status = 400, description = "Not a WebSocket upgrade, or `points` too large.",
            body = ErrorBody),
        (status = 404, description = "No such sensor.", body = ErrorBody),
        (status = 421, description = "A sensor of the site that another instance serves \
            (`served_elsewhere`, naming it).", body = ErrorBody),
    ),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"]), ("apiKeyQuery" = ["detect"])),
)]
pub(super) async fn subscribe(
    State(state): State<AppState>,
    Path(name): Path<String>,
    query: Result<Query<StreamQuery>, QueryRejection>,
    upgrade: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    // Checked in the documented order, each refusal the JSON error of its kind (axum's
    // own rejections are plain text).
    let sensor =
        state.sensors.get(&name).cloned().ok_or_else(|| {
            ApiError::from(crate::sensor::answer::not_here(&state.sensors, &name))
        })?;
    let Query(query) = query.map_err(|e| {
        PipelineError::BadRequest(format!(
            "bad query (expected points=N, N ≤ {MAX_CLOUD_POINTS}): {}",
            e.body_text()
        ))
    })?;
    let upgrade = upgrade.map_err(|e| {
        PipelineError::BadRequest(format!(
            "not a WebSocket upgrade (connect with a WebSocket client): {}",
            e.body_text()
        ))
    })?;
    if query.points > MAX_CLOUD_POINTS {
        return Err(PipelineError::BadRequest(format!(
            "points={} is more than {MAX_CLOUD_POINTS}",
            query.points
        ))
        .into());
    }
    let shutdown = state.shutdown.clone();
    Ok(upgrade.on_upgrade(move |socket| relay(socket, sensor, query.points, shutdown)))
}

/// One message: the frame's fields, how many answers this subscriber skipped before
/// it, and the cloud when asked for.
#[derive(Serialize, ToSchema)]
#[schema(as = StreamMessage)]
pub(super) struct Push<'a> {
    #[serde(flatten)]
    frame: &'a SensorFrame,
    /// Answers this subscriber skipped before this one.
    skipped: u64,
    /// With `?points=N` only: flat `[x, y, z, ...]`, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    cloud: Option<Vec<f32>>,
    /// With `?points=N` on a sensor with `background=learn` only: the first this many
    /// points of `cloud` are foreground (closer than the learned background), the rest
    /// background or not learned yet.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    cloud_foreground: Option<usize>,
}

fn encode(frame: &SensorFrame, skipped: u64, points: usize) -> Utf8Bytes {
    let stride = frame.cloud.len().div_ceil(points.max(1)).max(1);
    let cloud = (points > 0).then(|| {
        frame
            .cloud
            .iter()
            .step_by(stride)
            .flat_map(|p| p.map(|v| (v * 100.0).round() / 100.0))
            .collect()
    });
    // Every `stride`-th point of a cloud whose first `n` are foreground keeps
    // `n.div_ceil(stride)` of them first (`cloud_split`).
    let cloud_foreground = frame
        .cloud_foreground
        .filter(|_| points > 0)
        .map(|n| n.div_ceil(stride));
    let push = Push {
        frame,
        skipped,
        cloud,
        cloud_foreground,
    };
    // A frame of plain numbers and strings always serialises.
    serde_json::to_string(&push).unwrap_or_default().into()
}

/// Why the relay stopped.
enum End {
    /// The sensor answered its last rotation.
    SensorStopped,
    /// The server is shutting down.
    Shutdown,
    /// The client went, or its socket failed or stayed blocked.
    Client,
}

async fn relay(
    mut socket: WebSocket,
    sensor: Arc<SensorState>,
    points: usize,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut sub = sensor.subscription();
    let mut next = sensor.latest().map(|f| (f, 0));
    let end = loop {
        if let Some((frame, skipped)) = next.take() {
            let msg = Message::Text(encode(&frame, skipped, points));
            match tokio::time::timeout(SEND_TIMEOUT, socket.send(msg)).await {
                Ok(Ok(())) => {}
                _ => break End::Client,
            }
        }
        tokio::select! {
            biased;
            n = sub.next(&mut shutdown) => match n {
                Next::Frame(frame, skipped) => next = Some((frame, skipped)),
                Next::SensorStopped => break End::SensorStopped,
                Next::Stopped => break End::Shutdown,
            },
            msg = socket.recv() => match msg {
                // Pings are answered by axum; text, binary and pongs are ignored.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break End::Client,
                Some(Ok(_)) => {}
            },
        }
    };
    let reason = match end {
        End::Client => return,
        End::SensorStopped => "sensor stopped",
        End::Shutdown => "server shutting down",
    };
    let close = CloseFrame {
        code: close_code::AWAY,
        reason: reason.into(),
    };
    let _ = tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Close(Some(close)))).await;
}
