//! The JSON error response: `{"error": "...", "kind": "..."}` with the status of the
//! kind (see [`crate::pipeline::ErrorKind::http_status`]); `unauthorized` answers carry
//! `WWW-Authenticate: Bearer`.

use crate::pipeline::{ErrorKind, PipelineError};
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use std::collections::BTreeMap;
use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::openapi::{Content, Header, Ref, RefOr, ResponseBuilder};
use utoipa::{IntoResponses, PartialSchema, ToResponse, ToSchema};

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

/// The JSON body of every error answer.
#[derive(Serialize, ToSchema)]
#[schema(as = Error)]
pub(super) struct ErrorBody<'a> {
    /// Human-readable message.
    error: &'a str,
    #[schema(inline)]
    kind: ErrorKind,
}

/// The schema of [`ErrorKind`]: a string, one of the kinds, taken from the one table
/// ([`ErrorKind::iter`]) so that the document cannot miss one.
impl PartialSchema for ErrorKind {
    fn schema() -> RefOr<Schema> {
        use crate::pipeline::IntoEnumIterator;
        ObjectBuilder::new()
            .schema_type(Type::String)
            .description(Some("Machine-readable kind; it sets the status."))
            .enum_values(Some(ErrorKind::iter().map(ErrorKind::as_str)))
            .into()
    }
}

impl ToSchema for ErrorKind {}

/// The `Error` response of the OpenAPI document: an [`ErrorBody`].
pub(super) struct ErrorResponse;

impl<'r> ToResponse<'r> for ErrorResponse {
    fn response() -> (&'r str, RefOr<utoipa::openapi::Response>) {
        let response = ResponseBuilder::new()
            .description("Error.")
            .content("application/json", error_content())
            .build();
        ("Error", response.into())
    }
}

/// The refusals both frame routes (`POST /v1/detect`, `POST /v1/render`) document: 400,
/// 413, 415, 500 and 504 as [`ErrorResponse`], 503 as [`BusyResponse`].
pub(super) struct FrameRefusals;

impl IntoResponses for FrameRefusals {
    fn responses() -> BTreeMap<String, RefOr<utoipa::openapi::Response>> {
        let by_name = |name: &str| RefOr::Ref(Ref::from_response_name(name));
        ["400", "413", "415", "500", "503", "504"]
            .into_iter()
            .map(|status| {
                let name = if status == "503" { "Busy" } else { "Error" };
                (status.to_string(), by_name(name))
            })
            .collect()
    }
}

/// What `POST /v1/detect` adds for a live sensor's frame (`x-sensor-id` with
/// `x-capture-time`): 404 (`unknown_sensor`), 421 (`served_elsewhere`) and 409
/// (`stale_frame`) as [`ErrorResponse`].
pub(super) struct SensorRefusals;

impl IntoResponses for SensorRefusals {
    fn responses() -> BTreeMap<String, RefOr<utoipa::openapi::Response>> {
        ["404", "409", "421"]
            .into_iter()
            .map(|status| {
                (
                    status.to_string(),
                    RefOr::Ref(Ref::from_response_name("Error")),
                )
            })
            .collect()
    }
}

/// The `Busy` response of the OpenAPI document: `queue_full` or `unavailable`, with
/// `Retry-After`.
pub(super) struct BusyResponse;

impl<'r> ToResponse<'r> for BusyResponse {
    fn response() -> (&'r str, RefOr<utoipa::openapi::Response>) {
        let retry_after = Header::builder()
            .schema(u32::schema())
            .description(Some("Seconds."))
            .build();
        let response = ResponseBuilder::new()
            .description(
                "Queue full (kind queue_full) or shutting down (kind unavailable); retry after \
                 Retry-After seconds.",
            )
            .header("Retry-After", retry_after)
            .content("application/json", error_content())
            .build();
        ("Busy", response.into())
    }
}

/// `application/json` content of schema [`ErrorBody`].
fn error_content() -> Content {
    Content::new(Some(Ref::from_schema_name(ErrorBody::name())))
}

/// A JSON error body of `kind`, with that kind's status.
fn json_error(kind: ErrorKind, message: &str) -> Response {
    let body = ErrorBody {
        error: message,
        kind,
    };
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
        if matches!(
            e.kind(),
            ErrorKind::TooLarge
                | ErrorKind::Unauthorized
                | ErrorKind::Forbidden
                | ErrorKind::UnsupportedMediaType
        ) {
            // Refused before the body is read: the connection closes lingering after this
            // answer (`server::Linger`). Say so, so that a client does not send its next
            // request on it (a pooled client that did saw the connection end under it).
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
