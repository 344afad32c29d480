//! The one error type of the frame pipeline, its kinds, and the table that maps each
//! kind onto HTTP and gRPC.
//!
//! [`ErrorKind`] is the table: [`ErrorKind::http_status`] and [`ErrorKind::grpc_code`]
//! are exhaustive `match`es, so a new kind does not compile until it has a row, and
//! [`ErrorKind::iter`] (derived) lets tests and docs walk every row.

use crate::auth::Denial;
use crate::engine::EngineError;
use crate::pointcloud::FrameError;
use axum::http::StatusCode;
use serde::Serialize;
use std::time::Duration;
use strum::{EnumIter, IntoStaticStr};

pub use strum::IntoEnumIterator;

/// A stable, machine-readable error kind: the `kind` of an error answer and the
/// `outcome` label of the metrics.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, EnumIter, IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum ErrorKind {
    /// The bytes are not a valid frame.
    BadFrame,
    /// The bytes are a file of another format (a pcap capture, a PCD file, gzip), not a
    /// frame.
    NotAFrame,
    /// A request parameter is invalid.
    BadRequest,
    /// No API key, or an unknown one (`cyolo serve --api-key-file`).
    Unauthorized,
    /// The API key's role may not call this.
    Forbidden,
    /// No such route.
    NotFound,
    /// A frame names a sensor (`x-sensor-id` with `x-capture-time`, or a gRPC `sensor_id`
    /// with `time_s`) that this instance does not serve.
    UnknownSensor,
    /// A frame names a sensor of the site that another instance serves (`--shard`): the
    /// message says which (its `--shard-peer-url`, else its shard index).
    ServedElsewhere,
    /// The route exists, the method does not.
    MethodNotAllowed,
    /// A sensor's frame captured no later than the last frame its tracker took: a sensor's
    /// frames are tracked in capture order.
    StaleFrame,
    /// More points, or more bytes, than allowed.
    TooLarge,
    /// A body media type other than `application/octet-stream`.
    UnsupportedMediaType,
    /// A model reload was refused (unreadable file, metadata that does not match its
    /// tensors, a failed warm-up run); the old model keeps serving.
    ModelRejected,
    /// The inference queue is full.
    QueueFull,
    /// Not answered in time.
    Timeout,
    /// The engine is not running (starting or shutting down).
    Unavailable,
    /// A bug or a runtime failure.
    Internal,
}

impl ErrorKind {
    /// The snake-case name, e.g. `queue_full`.
    pub fn as_str(self) -> &'static str {
        self.into()
    }

    /// The HTTP status of this kind.
    pub fn http_status(self) -> StatusCode {
        match self {
            ErrorKind::BadFrame | ErrorKind::BadRequest => StatusCode::BAD_REQUEST,
            ErrorKind::Unauthorized => StatusCode::UNAUTHORIZED,
            ErrorKind::Forbidden => StatusCode::FORBIDDEN,
            ErrorKind::NotFound | ErrorKind::UnknownSensor => StatusCode::NOT_FOUND,
            // RFC 9110 §15.5.20: this server is not the one to answer for the sensor; the
            // client may send the request to the instance the message names.
            ErrorKind::ServedElsewhere => StatusCode::MISDIRECTED_REQUEST,
            ErrorKind::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ErrorKind::StaleFrame => StatusCode::CONFLICT,
            ErrorKind::TooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            ErrorKind::NotAFrame | ErrorKind::UnsupportedMediaType => {
                StatusCode::UNSUPPORTED_MEDIA_TYPE
            }
            ErrorKind::ModelRejected => StatusCode::UNPROCESSABLE_ENTITY,
            ErrorKind::QueueFull | ErrorKind::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
            ErrorKind::Timeout => StatusCode::GATEWAY_TIMEOUT,
            ErrorKind::Internal => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The gRPC status code of this kind.
    pub fn grpc_code(self) -> tonic::Code {
        match self {
            ErrorKind::BadFrame
            | ErrorKind::NotAFrame
            | ErrorKind::BadRequest
            | ErrorKind::UnsupportedMediaType => tonic::Code::InvalidArgument,
            ErrorKind::Unauthorized => tonic::Code::Unauthenticated,
            ErrorKind::Forbidden => tonic::Code::PermissionDenied,
            ErrorKind::NotFound | ErrorKind::UnknownSensor => tonic::Code::NotFound,
            ErrorKind::MethodNotAllowed => tonic::Code::Unimplemented,
            ErrorKind::StaleFrame => tonic::Code::Aborted,
            // Not NOT_FOUND (the sensor exists) nor UNAVAILABLE (retrying here never
            // helps): this instance is not in the state the frame needs, another one is.
            ErrorKind::ModelRejected | ErrorKind::ServedElsewhere => {
                tonic::Code::FailedPrecondition
            }
            ErrorKind::TooLarge | ErrorKind::QueueFull => tonic::Code::ResourceExhausted,
            ErrorKind::Timeout => tonic::Code::DeadlineExceeded,
            ErrorKind::Unavailable => tonic::Code::Unavailable,
            ErrorKind::Internal => tonic::Code::Internal,
        }
    }

    /// Seconds to suggest in `Retry-After` / `grpc-retry-pushback-ms`, for the kinds
    /// worth retrying.
    pub fn retry_after(self) -> Option<u64> {
        match self {
            ErrorKind::QueueFull | ErrorKind::Unavailable => Some(RETRY_AFTER_SECS),
            _ => None,
        }
    }
}

impl std::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a frame was not answered with detections.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The bytes are not a valid frame (empty, length not a multiple of 16).
    #[error("{0}")]
    BadFrame(String),
    /// The bytes are a file of another format, named with the command that converts it.
    #[error("{0}")]
    NotAFrame(String),
    /// A request parameter is invalid.
    #[error("{0}")]
    BadRequest(String),
    /// No API key, or an unknown one.
    #[error("{0}")]
    Unauthorized(String),
    /// The API key's role may not call this.
    #[error("{0}")]
    Forbidden(String),
    /// No such route (HTTP routing).
    #[error("{0}")]
    NotFound(String),
    /// The frame names a sensor this instance does not serve.
    #[error("{0}")]
    UnknownSensor(String),
    /// The frame names a sensor of the site that another instance serves.
    #[error("{0}")]
    ServedElsewhere(String),
    /// The route does not take this method (HTTP routing).
    #[error("{0}")]
    MethodNotAllowed(String),
    /// A sensor's frame older than (or as old as) the last one its tracker took.
    #[error("{0}")]
    StaleFrame(String),
    /// The frame has more points, or the body more bytes, than allowed.
    #[error("{0}")]
    TooLarge(String),
    /// The body's media type is not `application/octet-stream`.
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// A model reload was refused, with the reason; the old model keeps serving.
    #[error("{0}")]
    ModelRejected(String),
    /// The inference queue is full: retry after [`RETRY_AFTER_SECS`].
    #[error("inference queue is full, retry later")]
    QueueFull,
    /// The frame was not answered within the configured time.
    #[error("frame not answered within {} ms", .0.as_millis())]
    Timeout(Duration),
    /// The service is shutting down.
    #[error("the inference engine is not running")]
    Unavailable,
    /// A bug or runtime failure; details are logged (once, by the pipeline), not sent
    /// to clients.
    #[error("internal error: {0}")]
    Internal(String),
}

/// Seconds a client is asked to wait after `queue_full` / `unavailable`.
pub const RETRY_AFTER_SECS: u64 = 1;

impl PipelineError {
    /// This error's kind.
    pub fn kind(&self) -> ErrorKind {
        match self {
            PipelineError::BadFrame(_) => ErrorKind::BadFrame,
            PipelineError::NotAFrame(_) => ErrorKind::NotAFrame,
            PipelineError::BadRequest(_) => ErrorKind::BadRequest,
            PipelineError::Unauthorized(_) => ErrorKind::Unauthorized,
            PipelineError::Forbidden(_) => ErrorKind::Forbidden,
            PipelineError::NotFound(_) => ErrorKind::NotFound,
            PipelineError::UnknownSensor(_) => ErrorKind::UnknownSensor,
            PipelineError::ServedElsewhere(_) => ErrorKind::ServedElsewhere,
            PipelineError::MethodNotAllowed(_) => ErrorKind::MethodNotAllowed,
            PipelineError::StaleFrame(_) => ErrorKind::StaleFrame,
            PipelineError::TooLarge(_) => ErrorKind::TooLarge,
            PipelineError::UnsupportedMediaType(_) => ErrorKind::UnsupportedMediaType,
            PipelineError::ModelRejected(_) => ErrorKind::ModelRejected,
            PipelineError::QueueFull => ErrorKind::QueueFull,
            PipelineError::Timeout(_) => ErrorKind::Timeout,
            PipelineError::Unavailable => ErrorKind::Unavailable,
            PipelineError::Internal(_) => ErrorKind::Internal,
        }
    }

    /// The HTTP status code.
    pub fn http_status(&self) -> StatusCode {
        self.kind().http_status()
    }

    /// The message safe to show a client: internal details are replaced.
    pub fn public_message(&self) -> String {
        match self {
            PipelineError::Internal(_) => "internal error (see the server log)".into(),
            other => other.to_string(),
        }
    }

    /// Seconds to suggest in `Retry-After`, for the kinds worth retrying.
    pub fn retry_after(&self) -> Option<u64> {
        self.kind().retry_after()
    }
}

/// `e` and its sources, `: `-separated, each once (a source whose text the outer
/// message already ends with is not repeated).
pub fn cause_chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !out.ends_with(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = s.source();
    }
    out
}

impl From<FrameError> for PipelineError {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::TooManyPoints { .. } => PipelineError::TooLarge(e.to_string()),
            FrameError::Io { .. } => PipelineError::Internal(cause_chain(&e)),
            FrameError::NotAFrame(_) => PipelineError::NotAFrame(e.to_string()),
            FrameError::Empty | FrameError::BadLength { .. } => {
                PipelineError::BadFrame(e.to_string())
            }
        }
    }
}

impl From<EngineError> for PipelineError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::QueueFull => PipelineError::QueueFull,
            EngineError::Stopped => PipelineError::Unavailable,
            other => PipelineError::Internal(cause_chain(&other)),
        }
    }
}

impl From<Denial> for PipelineError {
    fn from(d: Denial) -> Self {
        match d {
            Denial::Missing | Denial::Unknown => PipelineError::Unauthorized(d.to_string()),
            Denial::Forbidden { .. } => PipelineError::Forbidden(d.to_string()),
        }
    }
}
