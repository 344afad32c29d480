//! `GET /v1/sensors` (every live sensor's configuration and counters) and
//! `GET /v1/sensors/{name}/detections` (the latest answered rotation of one).

use super::AppState;
use super::error::ApiError;
use crate::pipeline::PipelineError;
use axum::Json;
use axum::extract::{Path, State};
use axum::response::{IntoResponse, Response};

pub(super) async fn list(State(state): State<AppState>) -> Response {
    let sensors: Vec<_> = state.sensors.sensors().iter().map(|s| s.status()).collect();
    Json(serde_json::json!({ "sensors": sensors })).into_response()
}

pub(super) async fn latest(
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    let sensor = state.sensors.get(&name).ok_or_else(|| {
        ApiError::from(PipelineError::NotFound(format!("no sensor named {name:?}")))
    })?;
    match sensor.latest() {
        Some(frame) => Ok(Json(frame.as_ref()).into_response()),
        None => Err(PipelineError::NotFound(format!(
            "sensor {name:?} has not answered a rotation yet"
        ))
        .into()),
    }
}
