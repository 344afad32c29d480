//! The frame routes, `POST /v1/detect` (and its alias `/detect`) and `POST /v1/render`:
//! the request's checks (media type, query, body), the frame through the pipeline, and
//! the answer in the asked format with the echoed identity and timing headers. A
//! `/v1/detect` frame with `x-sensor-id` and `x-capture-time` is a frame of that live
//! sensor: it goes through the sensor's track state ([`crate::sensor::push`]) and its
//! answer carries the sensor's tracks and zones.

use super::AppState;
use super::error::SensorRefusals;
use super::error::{ApiError, FrameRefusals};
use super::wire::{
    CAPTURE_TIME_HEADER, CaptureHeader, DecodeParams, DetectResponse, FRAME_MEDIA_TYPE, Format,
    IDENTITY_HEADERS, IdentityHeaders, PNG_MEDIA_TYPE,
};
use crate::erpn;
use crate::mount::Cover;
use crate::pipeline::{DetectOptions, FrameOutput, PipelineError, Transport};
use crate::pointcloud::Point;
use crate::render;
use crate::sensor::{Answered, Pushed, SensorFrame};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, HeaderName, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::time::Instant;

const TRANSPORT: Transport = Transport::Http;

/// The query of `/v1/detect` (`allow_format`) or `/v1/render` (score, nms and cover only).
pub(super) fn parse_query(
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
            "cover" => {
                opts.cover = v
                    .parse::<Cover>()
                    .map_err(|e| PipelineError::BadRequest(format!("query `cover`: {e}")))?
            }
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
                    "score, nms, cover, format"
                } else {
                    "score, nms, cover"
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

/// A capture time, RFC 3339 with an offset (`2026-01-01T00:00:00.100Z`) or seconds since
/// the Unix epoch (`1767225600.1`), as seconds since the Unix epoch.
pub(super) fn parse_capture_time(text: &str) -> Result<f64, PipelineError> {
    let text = text.trim();
    let bad = || {
        PipelineError::BadRequest(format!(
            "header `{CAPTURE_TIME_HEADER}` must be RFC 3339 (2026-01-01T00:00:00.100Z) or \
             seconds since the Unix epoch, got {text:?}"
        ))
    };
    if let Ok(s) = text.parse::<f64>() {
        return if s.is_finite() && s >= 0.0 {
            Ok(s)
        } else {
            Err(bad())
        };
    }
    let ts: jiff::Timestamp = text.parse().map_err(|_| bad())?;
    Ok(ts.as_microsecond() as f64 / 1e6)
}

/// The live sensor and capture time a `/v1/detect` frame names (`x-sensor-id` with
/// `x-capture-time`), if it names both.
fn sensor_capture(headers: &HeaderMap) -> Result<Option<(String, f64)>, PipelineError> {
    let (Some(sensor), Some(time)) = (
        headers.get(IDENTITY_HEADERS[1]),
        headers.get(CAPTURE_TIME_HEADER),
    ) else {
        return Ok(None);
    };
    let text = |v: &HeaderValue, name: &str| {
        v.to_str()
            .map(str::to_string)
            .map_err(|_| PipelineError::BadRequest(format!("header `{name}` is not visible ASCII")))
    };
    let sensor = text(sensor, IDENTITY_HEADERS[1])?;
    let t = parse_capture_time(&text(time, CAPTURE_TIME_HEADER)?)?;
    Ok(Some((sensor, t)))
}

/// Checks a live sensor's frame and runs it through the sensor's track state.
async fn run_sensor_frame(
    state: &AppState,
    headers: &HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
    (sensor, captured_unix_s): (String, f64),
    start: Instant,
) -> Result<(Answered, Format, Option<f32>), PipelineError> {
    let cover_asked = query
        .as_ref()
        .is_ok_and(|Query(pairs)| pairs.iter().any(|(k, _)| k == "cover"));
    let checked = check_request(state, headers, query, body, Answer::Detect);
    let (opts, format, body) = checked.map_err(|e| state.pipeline.refuse(TRANSPORT, start, e))?;
    let asked = opts.score;
    let pushed = Pushed {
        sensor,
        captured_unix_s,
        body,
        arrived: start,
        opts,
        cover_asked,
    };
    let answered = crate::sensor::push(&state.sensors, &state.pipeline, pushed, TRANSPORT).await?;
    Ok((answered, format, asked))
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
/// outcome, refusals here included); returns the answer, the requested format and, for
/// `/v1/render`, the frame's points as the pipeline parsed them (for drawing).
async fn run_frame(
    state: &AppState,
    headers: &HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
    body: Result<Bytes, BytesRejection>,
    answer: Answer,
    start: Instant,
) -> Result<(FrameOutput, Format, Vec<Point>), PipelineError> {
    let checked = check_request(state, headers, query, body, answer);
    let (opts, format, body) = checked.map_err(|e| state.pipeline.refuse(TRANSPORT, start, e))?;
    let pipeline = &state.pipeline;
    match answer {
        Answer::Detect => {
            let out = pipeline.detect(body, opts, TRANSPORT, start).await?;
            Ok((out, format, Vec::new()))
        }
        Answer::Render => {
            let (out, points) = pipeline
                .detect_keeping_points(body, opts, TRANSPORT, start)
                .await?;
            Ok((out, format, points))
        }
    }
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
        CaptureHeader,
    ),
    request_body(
        description = "Little-endian float32 records x, y, z, reflectance (16 bytes a point). \
            Non-finite points are dropped and counted. A file of another format (pcap, pcapng, \
            PCD, LAS, PLY, gzip) is refused (415, kind not_a_frame) with the way to convert it.",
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
        SensorRefusals,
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
    let ran = match sensor_capture(&headers) {
        Err(e) => Err(state.pipeline.refuse(TRANSPORT, start, e)),
        Ok(None) => run_frame(&state, &headers, query, body, Answer::Detect, start)
            .await
            .map(|(out, format, _)| (out, format, None)),
        Ok(Some(named)) => run_sensor_frame(&state, &headers, query, body, named, start)
            .await
            .map(|(a, format, asked)| {
                let Answered { mut output, frame } = a;
                let meta = state.pipeline.meta();
                output
                    .detections
                    .retain(|d| d.score >= asked.unwrap_or_else(|| meta.default_score(&d.class)));
                (output, format, Some(frame))
            }),
    };
    let (out, format, frame): (FrameOutput, Format, Option<std::sync::Arc<SensorFrame>>) = match ran
    {
        Ok(v) => v,
        Err(error) => return refuse(error, echo),
    };
    let ident = |name: &str| {
        headers
            .get(name)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned())
    };
    let meta = state.pipeline.meta();
    let resp = match format {
        Format::Json => {
            let answer = DetectResponse::new(IDENTITY_HEADERS.map(ident), &meta, &out);
            match &frame {
                Some(f) => Json(answer.with_sensor_frame(f)).into_response(),
                None => Json(answer).into_response(),
            }
        }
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
        let (out, _, points) =
            run_frame(&state, &headers, query, body, Answer::Render, start).await?;
        let pipeline = state.pipeline.clone();
        let dets = out.detections.clone();
        let png = tokio::task::spawn_blocking(move || {
            render::render_detections_png(&points, &pipeline.meta().bev, &dets)
        })
        .await
        .map_err(|e| PipelineError::Internal(format!("render task failed: {e}")))?;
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
        // `cover` is front unless asked; a value that names no cover says which there are.
        assert_eq!(parse_query(&[], true).unwrap().0.cover, Cover::Front);
        let (o, _) = parse_query(&q(&[("cover", "surround")]), true).unwrap();
        assert_eq!(o.cover, Cover::Surround);
        let e = parse_query(&q(&[("cover", "all")]), false).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::BadRequest);
        let msg = e.to_string();
        assert!(
            msg.contains("`cover`") && msg.contains("front or surround"),
            "{msg}"
        );
        // `/v1/render` takes score, nms and cover only.
        let (o, _) = parse_query(&q(&[("score", "0.2"), ("nms", "0.5")]), false).unwrap();
        assert_eq!((o.score, o.nms_iou), (Some(0.2), Some(0.5)));
        let e = parse_query(&q(&[("format", "json")]), false).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::BadRequest);
        assert!(e.to_string().contains("`format`"), "{e}");
    }

    #[test]
    fn capture_times_read_as_rfc_3339_or_unix_seconds() {
        let t = parse_capture_time("2026-01-01T00:00:00.100Z").unwrap();
        assert!((t - 1_767_225_600.1).abs() < 1e-6, "{t}");
        let t = parse_capture_time("2026-01-01T01:00:00.100+01:00").unwrap();
        assert!((t - 1_767_225_600.1).abs() < 1e-6, "{t}");
        assert_eq!(
            parse_capture_time(" 1767225600.25 ").unwrap(),
            1_767_225_600.25
        );
        for bad in ["", "yesterday", "NaN", "inf", "-5", "2026-01-01T00:00:00"] {
            let e = parse_capture_time(bad).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::BadRequest, "{bad:?}");
            assert!(e.to_string().contains("x-capture-time"), "{e}");
        }
        // Both headers or neither: x-sensor-id alone is only echoed.
        let mut h = HeaderMap::new();
        h.insert("x-sensor-id", HeaderValue::from_static("north"));
        assert_eq!(sensor_capture(&h).unwrap(), None);
        h.insert("x-capture-time", HeaderValue::from_static("1767225600.5"));
        assert_eq!(
            sensor_capture(&h).unwrap(),
            Some(("north".to_string(), 1_767_225_600.5))
        );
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
