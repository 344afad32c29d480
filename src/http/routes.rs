//! The route handlers.

use super::AppState;
use super::error::{ApiError, ErrorBody, ErrorResponse, FrameRefusals};
use crate::engine::Device;
use crate::erpn::{self, Detection3d};
use crate::metrics::CONTENT_TYPE as METRICS_CONTENT_TYPE;
use crate::model::ModelMeta;
use crate::onnx::TensorInfo;
use crate::pipeline::{Counts, DetectOptions, FrameOutput, PipelineError, TimingsMs, Transport};
use crate::reload::ReloadReport;
use crate::{pointcloud, render};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, HeaderName, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use std::time::Instant;
use utoipa::ToSchema;

/// Identity headers echoed from request to response.
pub const IDENTITY_HEADERS: [&str; 3] = ["x-frame-id", "x-sensor-id", "x-timestamp"];

/// The decode parameters of both frame routes' query, for the OpenAPI document
/// ([`parse_query`] reads them; a test keeps the two equal).
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[allow(dead_code)]
struct DecodeParams {
    /// Minimum score σ(conf)·p(class); the model default when absent.
    #[param(minimum = 0, maximum = 1, nullable = false)]
    score: Option<f32>,
    /// Rotated BEV IoU above which NMS suppresses a box of the same class.
    #[param(minimum = 0, maximum = 1, nullable = false)]
    nms: Option<f32>,
}

/// The [`IDENTITY_HEADERS`] of both frame routes, echoed back, for the OpenAPI document.
#[derive(utoipa::IntoParams)]
#[into_params(parameter_in = Header)]
#[allow(dead_code)]
struct IdentityHeaders {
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
/// The only accepted request media type.
pub const FRAME_MEDIA_TYPE: &str = "application/octet-stream";
/// The media type of `/v1/render` answers.
pub const PNG_MEDIA_TYPE: &str = "image/png";
const TRANSPORT: Transport = Transport::Http;

/// The model that answered.
#[derive(Serialize, ToSchema)]
pub(super) struct ModelRef<'a> {
    name: &'a str,
    version: &'a str,
}

/// The detections of one frame, LiDAR frame (x forward, y left, z up, metres).
#[derive(Serialize, ToSchema)]
pub(super) struct DetectResponse<'a> {
    /// The request's `x-frame-id`.
    frame_id: Option<String>,
    /// The request's `x-sensor-id`.
    sensor_id: Option<String>,
    /// The request's `x-timestamp`.
    timestamp: Option<String>,
    model: ModelRef<'a>,
    counts: Counts,
    timings_ms: TimingsMs,
    /// Frames in the engine batch that ran this one.
    batch_size: usize,
    detections: &'a [Detection3d],
}

/// A liveness or readiness answer.
#[derive(Serialize, ToSchema)]
pub(super) struct Status {
    /// `ok` (`/healthz`), `ready` or `warming_up` (`/readyz`).
    status: &'static str,
}

/// The served model: metadata, the device used, inputs and outputs, engine settings.
#[derive(Serialize, ToSchema)]
#[schema(as = Model)]
pub(super) struct ModelResponse<'a> {
    name: &'a str,
    version: &'a str,
    /// The model file.
    path: String,
    /// The device inference runs on.
    device: Device,
    /// The device asked for (`auto`: CUDA when it can be registered, else CPU).
    requested_device: Device,
    /// Loaded and warmed up.
    ready: bool,
    inputs: &'a [TensorInfo],
    outputs: &'a [TensorInfo],
    engine: EngineSettings,
    limits: Limits,
    /// The model file's `complex_yolo` metadata.
    metadata: &'a ModelMeta,
}

/// The engine's settings.
#[derive(Serialize, ToSchema)]
pub(super) struct EngineSettings {
    /// Inference workers (sessions).
    workers: usize,
    /// ONNX Runtime intra-op threads a worker.
    intra_threads: usize,
    /// Frames the queue holds before it refuses (`queue_full`).
    queue_size: usize,
    /// Most frames in one batch.
    max_batch: usize,
    /// Longest wait for a batch to fill, ms.
    batch_wait_ms: f64,
}

/// The request limits.
#[derive(Serialize, ToSchema)]
pub(super) struct Limits {
    /// Most points a frame may have.
    max_points: usize,
    /// Largest request body, bytes.
    body_limit: usize,
    /// Longest a frame may take, ms.
    request_timeout_ms: u64,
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

/// The query of `/v1/detect` (`allow_format`) or `/v1/render` (score and nms only).
fn parse_query(
    pairs: &[(String, String)],
    allow_format: bool,
) -> Result<(DetectOptions, Format), PipelineError> {
    let mut opts = DetectOptions::default();
    let mut format = Format::Json;
    let unit = |name: &str, v: &str| -> Result<f32, PipelineError> {
        match v.trim().parse::<f32>() {
            Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
            _ => Err(PipelineError::BadRequest(format!(
                "query `{name}` must be a number in [0, 1], got {v:?}"
            ))),
        }
    };
    for (k, v) in pairs {
        match k.as_str() {
            "score" => opts.score = Some(unit("score", v)?),
            "nms" => opts.nms_iou = Some(unit("nms", v)?),
            "format" if allow_format => {
                format = match v.as_str() {
                    "json" => Format::Json,
                    "kitti" => Format::Kitti,
                    other => {
                        return Err(PipelineError::BadRequest(format!(
                            "query `format` must be `json` or `kitti`, got {other:?}"
                        )));
                    }
                }
            }
            other => {
                let expected = if allow_format {
                    "score, nms, format"
                } else {
                    "score, nms"
                };
                return Err(PipelineError::BadRequest(format!(
                    "unknown query parameter `{other}` (expected {expected})"
                )));
            }
        }
    }
    Ok((opts, format))
}

fn check_media_type(headers: &HeaderMap) -> Result<(), PipelineError> {
    let got = headers
        .get(header::CONTENT_TYPE)
        .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
    let essence = got
        .as_deref()
        .and_then(|v| v.split(';').next())
        .map(str::trim);
    match essence {
        Some(m) if m.eq_ignore_ascii_case(FRAME_MEDIA_TYPE) => Ok(()),
        _ => Err(PipelineError::UnsupportedMediaType(format!(
            "Content-Type must be {FRAME_MEDIA_TYPE} (raw KITTI frame), got {}",
            got.as_deref()
                .map_or("none".to_string(), |g| format!("{g:?}"))
        ))),
    }
}

fn ms_header(v: f64) -> HeaderValue {
    HeaderValue::from_str(&format!("{v:.3}")).unwrap_or(HeaderValue::from_static("0"))
}

/// Which answer a frame route gives.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Answer {
    /// `/v1/detect`: JSON or KITTI label lines.
    Detect,
    /// `/v1/render`: PNG of the BEV map with the detections.
    Render,
}

/// The echoed identity headers of a request.
fn identity(headers: &HeaderMap) -> HeaderMap {
    let mut echo = HeaderMap::new();
    for name in IDENTITY_HEADERS {
        if let Some(v) = headers.get(name) {
            echo.insert(HeaderName::from_static(name), v.clone());
        }
    }
    echo
}

/// Checks the request and runs its frame through the pipeline (which records the
/// outcome, refusals here included); returns the answer, the requested format and the
/// body (for drawing).
async fn run_frame(
    state: &AppState,
    headers: &HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
    answer: Answer,
    start: Instant,
) -> Result<(FrameOutput, Format, Bytes), PipelineError> {
    let checked = check_request(state, headers, query, body, answer);
    let (opts, format, body) = checked.map_err(|e| state.pipeline.refuse(TRANSPORT, start, e))?;
    let out = state
        .pipeline
        .detect(body.clone(), opts, TRANSPORT, start)
        .await?;
    Ok((out, format, body))
}

/// The request's options, format and body, or why it is refused.
fn check_request(
    state: &AppState,
    headers: &HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
    answer: Answer,
) -> Result<(DetectOptions, Format, Bytes), PipelineError> {
    check_media_type(headers)?;
    let Query(pairs) =
        query.map_err(|e| PipelineError::BadRequest(format!("malformed query string: {e}")))?;
    let (opts, format) = parse_query(&pairs, answer == Answer::Detect)?;
    let body = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            PipelineError::TooLarge(format!(
                "request body exceeds the limit of {} bytes",
                state.config.body_limit
            ))
        } else {
            PipelineError::BadFrame(format!("cannot read the request body: {e}"))
        }
    })?;
    Ok((opts, format, body))
}

/// The JSON error answer of a frame route (already logged and recorded).
fn refuse(error: PipelineError, echo: HeaderMap) -> Response {
    ApiError {
        error,
        headers: echo,
    }
    .into_response()
}

/// Adds the echoed identity and the timing headers to a frame route's answer.
fn finish(mut resp: Response, echo: HeaderMap, out: &FrameOutput) -> Response {
    let ms = out.timings.ms();
    let h = resp.headers_mut();
    h.extend(echo);
    h.insert("x-inference-time-ms", ms_header(ms.inference));
    h.insert("x-total-time-ms", ms_header(ms.total));
    resp
}

/// Detect objects in one raw LiDAR frame
///
/// The answer: JSON detections in the LiDAR frame (x forward, y left, z up, metres; yaw
/// counter-clockwise from +x, radians), or with `format=kitti` KITTI label lines with
/// scores, in the camera frame of the server's calibration (the typical KITTI calibration
/// unless one is configured).
#[utoipa::path(
    post,
    path = "/v1/detect",
    params(
        DecodeParams,
        ("format" = inline(Option<Format>), Query, description = "`json` (default) or `kitti`."),
        IdentityHeaders,
    ),
    request_body(
        description = "Little-endian float32 records x, y, z, reflectance (16 bytes a point). \
            Non-finite points are dropped and counted.",
        content(("application/octet-stream")),
    ),
    responses(
        (status = 200, description = "Detections: JSON, or KITTI label lines (`format=kitti`), \
            one detection a line.",
            headers(
                ("x-frame-id" = String, description = "Echo of the request header."),
                ("x-sensor-id" = String, description = "Echo of the request header."),
                ("x-timestamp" = String, description = "Echo of the request header."),
                ("x-inference-time-ms" = String,
                    description = "Inference time of the frame's batch, ms."),
                ("x-total-time-ms" = String, description = "Arrival to answer, ms."),
            ),
            content(
                (DetectResponse = "application/json"),
                (String = "text/plain"),
            )),
        FrameRefusals,
    ),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"])),
)]
pub(super) async fn detect(
    State(state): State<AppState>,
    headers: HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let start = Instant::now();
    let echo = identity(&headers);
    let (out, format) = match run_frame(&state, &headers, query, body, Answer::Detect, start).await
    {
        Ok((out, format, _)) => (out, format),
        Err(error) => return refuse(error, echo),
    };
    let ident = |name: &str| {
        headers
            .get(name)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned())
    };
    let meta = state.pipeline.meta();
    let resp = match format {
        Format::Json => Json(DetectResponse {
            frame_id: ident("x-frame-id"),
            sensor_id: ident("x-sensor-id"),
            timestamp: ident("x-timestamp"),
            model: ModelRef {
                name: &meta.name,
                version: &meta.version,
            },
            counts: out.counts,
            timings_ms: out.timings.ms(),
            batch_size: out.batch_size,
            detections: &out.detections,
        })
        .into_response(),
        Format::Kitti => (
            [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
            erpn::kitti_lines(&out.detections, &state.calib, state.config.image_size),
        )
            .into_response(),
    };
    finish(resp, echo, &out)
}

/// Detect objects in one raw LiDAR frame and answer a PNG of its BEV map with the boxes drawn
///
/// The BEV map the network saw (height red, intensity green, density blue; forward up, one
/// pixel a cell: width = the model's grid columns, height = its rows) with each detection's
/// rotated box, heading mark and score in its class colour. Same body, headers and errors as
/// `POST /v1/detect`.
#[utoipa::path(
    post,
    path = "/v1/render",
    params(DecodeParams, IdentityHeaders),
    request_body(
        description = "Little-endian float32 records x, y, z, reflectance (16 bytes a point).",
        content(("application/octet-stream")),
    ),
    responses(
        (status = 200, description = "PNG (8-bit RGB) of the BEV map with the detections.",
            headers(
                ("x-frame-id" = String, description = "Echo of the request header."),
                ("x-sensor-id" = String, description = "Echo of the request header."),
                ("x-timestamp" = String, description = "Echo of the request header."),
                ("x-inference-time-ms" = String,
                    description = "Inference time of the frame's batch, ms."),
                ("x-total-time-ms" = String,
                    description = "Arrival to detections (before drawing), ms."),
            ),
            content(("image/png"))),
        FrameRefusals,
    ),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"])),
)]
pub(super) async fn render(
    State(state): State<AppState>,
    headers: HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let start = Instant::now();
    let echo = identity(&headers);
    let result = async {
        let (out, _, body) =
            run_frame(&state, &headers, query, body, Answer::Render, start).await?;
        let pipeline = state.pipeline.clone();
        let dets = out.detections.clone();
        let png = tokio::task::spawn_blocking(move || {
            // Parsed a second time for drawing (cheap next to inference).
            let frame = pointcloud::parse(&body, pipeline.config().max_points)?;
            Ok::<_, PipelineError>(render::render_detections_png(
                &frame.points,
                &pipeline.meta().bev,
                &dets,
            ))
        })
        .await
        .map_err(|e| PipelineError::Internal(format!("render task failed: {e}")))??;
        if png.is_empty() {
            // After the frame's outcome was recorded: logged here, not recorded twice.
            tracing::error!("PNG encoding failed");
            return Err(PipelineError::Internal("PNG encoding failed".into()));
        }
        Ok((out, png))
    }
    .await;
    let (out, png) = match result {
        Ok(v) => v,
        Err(error) => return refuse(error, echo),
    };
    let resp = ([(header::CONTENT_TYPE, PNG_MEDIA_TYPE)], png).into_response();
    finish(resp, echo, &out)
}

/// Liveness
#[utoipa::path(get, path = "/healthz",
    responses((status = 200, description = "Alive.", body = Status)))]
pub(super) async fn healthz() -> Response {
    Json(Status { status: "ok" }).into_response()
}

/// Readiness: model loaded and warmed up
#[utoipa::path(get, path = "/readyz", responses(
    (status = 200, description = "Ready.", body = Status),
    (status = 503, description = "Still warming up; retry after Retry-After seconds.", body = Status,
        headers(("Retry-After" = u32, description = "Seconds."))),
))]
pub(super) async fn readyz(State(state): State<AppState>) -> Response {
    if state.pipeline.engine().is_ready() {
        Json(Status { status: "ready" }).into_response()
    } else {
        let body = Status {
            status: "warming_up",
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
    let engine = state.pipeline.engine();
    let c = engine.config();
    Json(ModelResponse {
        name: &engine.meta().name,
        version: &engine.meta().version,
        path: engine.path().display().to_string(),
        device: engine.device(),
        requested_device: c.device,
        ready: engine.is_ready(),
        inputs: engine.inputs(),
        outputs: engine.outputs(),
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
        metadata: engine.meta(),
    })
    .into_response()
}

/// Load the model file again and put it in service
///
/// Loads the model file again (after replacing it), checks its metadata against its tensors,
/// runs a warm-up frame, then puts it in service with no request failing (admin role with
/// API keys; SIGHUP does the same).
#[utoipa::path(post, path = "/v1/admin/reload", operation_id = "adminReload",
    responses(
        (status = 200, description = "The model now in service and the one it replaced.",
            body = ReloadReport),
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
    state
        .metrics
        .set_queue_depth(state.pipeline.engine().queue_depth());
    match state.metrics.render() {
        Ok(text) => ([(header::CONTENT_TYPE, METRICS_CONTENT_TYPE)], text).into_response(),
        Err(e) => ApiError::from(PipelineError::Internal(e.to_string())).into_response(),
    }
}

/// This document
#[utoipa::path(get, path = "/openapi.json",
    responses((status = 200, description = "OpenAPI 3.1.", body = Object)),
    security((), ("bearer" = ["detect"]), ("apiKeyHeader" = ["detect"])),
)]
pub(super) async fn openapi() -> Response {
    Json(super::openapi::document()).into_response()
}

pub(super) async fn not_found() -> ApiError {
    PipelineError::NotFound("no such route (see /openapi.json)".into()).into()
}

pub(super) async fn method_not_allowed() -> ApiError {
    PipelineError::MethodNotAllowed("method not allowed on this route (see /openapi.json)".into())
        .into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::ErrorKind;

    fn q(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn query_validation() {
        let (o, f) = parse_query(
            &q(&[("score", "0.3"), ("nms", "1"), ("format", "kitti")]),
            true,
        )
        .unwrap();
        assert_eq!(
            (o.score, o.nms_iou, f),
            (Some(0.3), Some(1.0), Format::Kitti)
        );
        for bad in [
            ("score", "1.5"),
            ("score", "-0.1"),
            ("nms", "abc"),
            ("score", "NaN"),
            ("format", "xml"),
            ("thresh", "1"),
        ] {
            let e = parse_query(&q(&[bad]), true).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::BadRequest, "{bad:?}");
            assert!(e.to_string().contains(bad.0), "{e}");
        }
        // `/v1/render` takes score and nms only.
        let (o, _) = parse_query(&q(&[("score", "0.2"), ("nms", "0.5")]), false).unwrap();
        assert_eq!((o.score, o.nms_iou), (Some(0.2), Some(0.5)));
        let e = parse_query(&q(&[("format", "json")]), false).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::BadRequest);
        assert!(e.to_string().contains("`format`"), "{e}");
    }

    #[test]
    fn the_documented_query_is_the_one_parsed() {
        let d = crate::http::openapi::document();
        for (path, allow_format, want) in [
            ("/v1/detect", true, &["score", "nms", "format"][..]),
            ("/v1/render", false, &["score", "nms"][..]),
        ] {
            let params = d["paths"][path]["post"]["parameters"].as_array().unwrap();
            let query: Vec<_> = params.iter().filter(|p| p["in"] == "query").collect();
            let names: Vec<&str> = query.iter().filter_map(|p| p["name"].as_str()).collect();
            assert_eq!(names, want, "{path}");
            for p in query {
                let name = p["name"].as_str().unwrap();
                let values: Vec<String> = match p["schema"]["enum"].as_array() {
                    Some(values) => values.iter().map(|v| v.as_str().unwrap().into()).collect(),
                    None => vec!["0".into(), "0.5".into(), "1".into()],
                };
                for v in values {
                    let parsed = parse_query(&q(&[(name, &v)]), allow_format);
                    assert!(parsed.is_ok(), "{path}: {name}={v}: {parsed:?}");
                }
            }
        }
    }

    #[test]
    fn media_type() {
        let mut h = HeaderMap::new();
        assert_eq!(
            check_media_type(&h).unwrap_err().kind(),
            ErrorKind::UnsupportedMediaType
        );
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        );
        assert!(check_media_type(&h).is_err());
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("Application/Octet-Stream; x=1"),
        );
        check_media_type(&h).unwrap();
    }
}
