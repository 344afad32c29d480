//! The JSON error response: `{"error": "...", "kind": "..."}` with the status of the
//! kind (see [`crate::pipeline::ERROR_TABLE`]).

use crate::pipeline::PipelineError;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// An error answer: a pipeline error plus the identity headers to echo.
#[derive(Debug)]
pub struct ApiError {
    /// What went wrong.
    pub error: PipelineError,
    /// Headers to add (the echoed frame identity).
    pub headers: HeaderMap,
}

impl From<PipelineError> for ApiError {
    fn from(error: PipelineError) -> Self {
        ApiError {
            error,
            headers: HeaderMap::new(),
        }
    }
}

/// A JSON error body with an arbitrary status and kind (routing errors).
pub(crate) fn json_error(status: StatusCode, kind: &str, message: &str) -> Response {
    let body = serde_json::json!({ "error": message, "kind": kind });
    (status, axum::Json(body)).into_response()
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let e = &self.error;
        if let PipelineError::Internal(detail) = e {
            tracing::error!(detail = %detail, "internal error");
        }
        let status =
            StatusCode::from_u16(e.http_status()).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let mut resp = json_error(status, e.kind(), &e.public_message());
        resp.headers_mut().extend(self.headers);
        if let Some(secs) = e.retry_after() {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        resp
    }
}
