//! The JSON error response: `{"error": "...", "kind": "..."}` with the status of the
//! kind (see [`crate::pipeline::ErrorKind::http_status`]); `unauthorized` answers carry
//! `WWW-Authenticate: Bearer`.

use crate::pipeline::{ErrorKind, PipelineError};
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};

/// The `WWW-Authenticate` challenge of a 401.
const WWW_AUTHENTICATE: &str = "Bearer realm=\"cyolo\"";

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

/// A JSON error body of `kind`, with that kind's status.
fn json_error(kind: ErrorKind, message: &str) -> Response {
    let body = serde_json::json!({ "error": message, "kind": kind });
    (kind.http_status(), axum::Json(body)).into_response()
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let e = &self.error;
        let mut resp = json_error(e.kind(), &e.public_message());
        resp.headers_mut().extend(self.headers);
        if let Some(secs) = e.retry_after() {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        if e.kind() == ErrorKind::TooLarge {
            // The rest of an over-limit body is never read: tell the client that this
            // connection ends here, so that it does not send its next request on it.
            resp.headers_mut()
                .insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        if e.kind() == ErrorKind::Unauthorized {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static(WWW_AUTHENTICATE),
            );
        }
        resp
    }
}
