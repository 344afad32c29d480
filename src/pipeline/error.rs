//! The one error type of the frame pipeline and its mapping onto HTTP and gRPC.

use crate::engine::EngineError;
use crate::pointcloud::FrameError;
use std::time::Duration;

/// Why a frame was not answered with detections. Every transport maps
/// [`PipelineError::kind`] through [`ERROR_TABLE`].
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The bytes are not a valid frame (empty, length not a multiple of 16).
    #[error("{0}")]
    BadFrame(String),
    /// A request parameter is invalid.
    #[error("{0}")]
    BadRequest(String),
    /// The frame has more points, or the body more bytes, than allowed.
    #[error("{0}")]
    TooLarge(String),
    /// The body's media type is not `application/octet-stream`.
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// The inference queue is full: retry after [`RETRY_AFTER_SECS`].
    #[error("inference queue is full, retry later")]
    QueueFull,
    /// The frame was not answered within the configured time.
    #[error("frame not answered within {} ms", .0.as_millis())]
    Timeout(Duration),
    /// The service is shutting down.
    #[error("the inference engine is not running")]
    Unavailable,
    /// A bug or runtime failure; details are logged, not sent to clients.
    #[error("internal error: {0}")]
    Internal(String),
}

/// Seconds a client is asked to wait after `queue_full` / `unavailable`.
pub const RETRY_AFTER_SECS: u64 = 1;

/// How one error kind maps onto each transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorMapping {
    /// [`PipelineError::kind`].
    pub kind: &'static str,
    /// HTTP status code.
    pub http: u16,
    /// gRPC status code name.
    pub grpc: &'static str,
    /// gRPC status code number.
    pub grpc_code: i32,
}

/// Error kind → HTTP status and gRPC code.
pub const ERROR_TABLE: [ErrorMapping; 8] = [
    ErrorMapping {
        kind: "bad_frame",
        http: 400,
        grpc: "INVALID_ARGUMENT",
        grpc_code: 3,
    },
    ErrorMapping {
        kind: "bad_request",
        http: 400,
        grpc: "INVALID_ARGUMENT",
        grpc_code: 3,
    },
    ErrorMapping {
        kind: "too_large",
        http: 413,
        grpc: "RESOURCE_EXHAUSTED",
        grpc_code: 8,
    },
    ErrorMapping {
        kind: "unsupported_media_type",
        http: 415,
        grpc: "INVALID_ARGUMENT",
        grpc_code: 3,
    },
    ErrorMapping {
        kind: "queue_full",
        http: 503,
        grpc: "RESOURCE_EXHAUSTED",
        grpc_code: 8,
    },
    ErrorMapping {
        kind: "timeout",
        http: 504,
        grpc: "DEADLINE_EXCEEDED",
        grpc_code: 4,
    },
    ErrorMapping {
        kind: "unavailable",
        http: 503,
        grpc: "UNAVAILABLE",
        grpc_code: 14,
    },
    ErrorMapping {
        kind: "internal",
        http: 500,
        grpc: "INTERNAL",
        grpc_code: 13,
    },
];

impl PipelineError {
    /// A stable machine-readable kind, e.g. `bad_frame`.
    pub fn kind(&self) -> &'static str {
        match self {
            PipelineError::BadFrame(_) => "bad_frame",
            PipelineError::BadRequest(_) => "bad_request",
            PipelineError::TooLarge(_) => "too_large",
            PipelineError::UnsupportedMediaType(_) => "unsupported_media_type",
            PipelineError::QueueFull => "queue_full",
            PipelineError::Timeout(_) => "timeout",
            PipelineError::Unavailable => "unavailable",
            PipelineError::Internal(_) => "internal",
        }
    }

    /// This kind's row of [`ERROR_TABLE`].
    pub fn mapping(&self) -> ErrorMapping {
        let kind = self.kind();
        ERROR_TABLE
            .iter()
            .copied()
            .find(|m| m.kind == kind)
            .unwrap_or(ERROR_TABLE[ERROR_TABLE.len() - 1])
    }

    /// The HTTP status code.
    pub fn http_status(&self) -> u16 {
        self.mapping().http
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
        matches!(self, PipelineError::QueueFull | PipelineError::Unavailable)
            .then_some(RETRY_AFTER_SECS)
    }
}

impl From<FrameError> for PipelineError {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::TooManyPoints { .. } => PipelineError::TooLarge(e.to_string()),
            FrameError::Io { .. } => PipelineError::Internal(e.to_string()),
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
            other => PipelineError::Internal(other.to_string()),
        }
    }
}
