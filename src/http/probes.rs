//! The probes and the admin routes: liveness, readiness, the served model, Prometheus
//! metrics, the model reload, and the answers for an unknown route or method.

use super::AppState;
use super::error::{ApiError, ErrorBody, ErrorResponse};
use super::wire::{EngineSettings, Limits, ModelResponse, Status};
use crate::metrics::CONTENT_TYPE as METRICS_CONTENT_TYPE;
use crate::pipeline::PipelineError;
use crate::reload::ReloadReport;
use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

/// Liveness
#[utoipa::path(get, path = "/healthz",
    responses((status = 200, description = "Alive.", body = Status)))]
pub(super) async fn healthz() -> Response {
    Json(Status {
        status: "ok",
        sensors: None,
        mqtt: None,
    })
    .into_response()
}

/// Readiness: model loaded and warmed up
///
/// With live sensors, `sensors` gives each one's reception; a `silent` sensor is reported,
/// never a reason for 503. With `--mqtt-url`, `mqtt` gives the publisher's connections;
/// a broker that is down is reported, never a reason for 503.
#[utoipa::path(get, path = "/readyz", responses(
    (status = 200, description = "Ready.", body = Status),
    (status = 503, description = "Still warming up; retry after Retry-After seconds.", body = Status,
        headers(("Retry-After" = u32, description = "Seconds."))),
))]
pub(super) async fn readyz(State(state): State<AppState>) -> Response {
    let now = std::time::Instant::now();
    let sensors = (!state.sensors.is_empty()).then(|| {
        state
            .sensors
            .sensors()
            .iter()
            .map(|s| (s.name().to_string(), s.silence().reception(now)))
            .collect()
    });
    let mqtt = state.mqtt.as_ref().map(|probe| (probe.0)());
    if state.pipeline.is_ready() {
        Json(Status {
            status: "ready",
            sensors,
            mqtt,
        })
        .into_response()
    } else {
        let body = Status {
            status: "warming_up",
            sensors,
            mqtt,
        };
        (
            StatusCode::SERVICE_UNAVAILABLE,
            [(header::RETRY_AFTER, "1")],
            Json(body),
        )
            .into_response()
    }
}

/// The served model: metadata, device actually used, inputs and outputs
#[utoipa::path(get, path = "/v1/model",
    responses((status = 200, description = "Model description.", body = ModelResponse)),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"])),
)]
pub(super) async fn model(State(state): State<AppState>) -> Response {
    let model = state.pipeline.meta();
    let c = model.engine_config();
    Json(ModelResponse {
        name: &model.name,
        version: &model.version,
        path: model.path().display().to_string(),
        device: model.device(),
        requested_device: c.device,
        ready: state.pipeline.is_ready(),
        inputs: model.inputs(),
        outputs: model.outputs(),
        engine: EngineSettings {
            workers: c.workers,
            intra_threads: c.intra_threads,
            queue_size: c.queue_size,
            max_batch: c.max_batch,
            batch_wait_ms: c.batch_wait.as_secs_f64() * 1e3,
        },
        limits: Limits {
            max_points: state.pipeline.config().max_points,
            body_limit: state.config.body_limit,
            request_timeout_ms: state.pipeline.config().timeout.as_millis() as u64,
        },
        metadata: &model,
    })
    .into_response()
}

/// Load the model file again and put it in service
///
/// Loads the model file again (after replacing it), checks its metadata against its tensors,
/// runs a warm-up frame, then puts it in service with no request failing (SIGHUP does the
/// same). Off unless API keys are configured (admin role) or an admin listener
/// (`cyolo serve --admin-addr`) serves it: otherwise 403 (kind forbidden) with what to
/// configure.
#[utoipa::path(post, path = "/v1/admin/reload", operation_id = "adminReload",
    responses(
        (status = 200, description = "The model now in service and the one it replaced.",
            body = ReloadReport),
        (status = 403, description = "Kind forbidden: the admin routes are off (no API keys and \
            no admin listener), served on the admin listener instead of this one, or the key's \
            role is not admin.", body = ErrorBody),
        (status = 422, description = "Refused (kind model_rejected), with the reason; the old \
            model keeps serving.", body = ErrorBody),
        (status = 500, response = ErrorResponse),
    ),
    security((), ("bearer" = ["admin"]), ("apiKeyHeader" = ["admin"])),
)]
pub(super) async fn reload(State(state): State<AppState>) -> Response {
    let result = match &state.reloader {
        Some(reloader) => reloader.reload().await,
        None => Err(crate::reload::ReloadError::NoModelFile),
    };
    match result {
        Ok(report) => Json(report).into_response(),
        Err(e) => ApiError::from(PipelineError::from(e)).into_response(),
    }
}

/// Prometheus metrics (text exposition 0.0.4)
///
/// Open unless `cyolo serve --protect-metrics`.
#[utoipa::path(get, path = "/metrics",
    responses((status = 200, description = "Metrics.", body = String, content_type = "text/plain")),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"])),
)]
pub(super) async fn metrics(State(state): State<AppState>) -> Response {
    state.metrics.set_queue_depth(state.pipeline.queue_depth());
    match state.metrics.render() {
        Ok(text) => ([(header::CONTENT_TYPE, METRICS_CONTENT_TYPE)], text).into_response(),
        Err(e) => ApiError::from(PipelineError::Internal(e.to_string())).into_response(),
    }
}

pub(super) async fn not_found() -> ApiError {
    PipelineError::NotFound("no such route (see /openapi.json)".into()).into()
}

pub(super) async fn method_not_allowed() -> ApiError {
    PipelineError::MethodNotAllowed("method not allowed on this route (see /openapi.json)".into())
        .into()
}
