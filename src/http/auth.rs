//! API keys over HTTP (with `cyolo serve --api-key-file`): a middleware in front of every
//! route, and `GET /v1/admin/keys`.
//!
//! A key comes as `Authorization: Bearer KEY` or `x-api-key: KEY`; on `GET /v1/sensors*`
//! (the viewer's calls and its WebSocket, which browsers cannot give headers) also as the
//! `key` query parameter. Open without a key: `GET /healthz`, `/readyz`, the viewer's
//! page and files, and `/metrics` unless [`super::HttpConfig::protect_metrics`].
//! `/v1/admin/*` needs [`Role::Admin`], everything else (unknown paths too, so that
//! routes cannot be probed) [`Role::Detect`]. Each checked request counts in
//! `cyolo_auth_requests_total{transport="http"}`.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use crate::auth::{API_KEY_HEADER, KeySet, Role, bearer_token};
use crate::metrics::Metrics;
use crate::pipeline::{PipelineError, Transport};
use axum::Json;
use axum::extract::{Query, Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use std::sync::Arc;
use utoipa::ToSchema;

/// The query parameter that may carry a key on `GET /v1/sensors*`.
pub(super) const KEY_QUERY_PARAM: &str = "key";

/// What the middleware checks against.
#[derive(Clone, Debug)]
pub(super) struct Guard {
    keys: Arc<KeySet>,
    metrics: Arc<Metrics>,
    protect_metrics: bool,
}

impl Guard {
    /// A guard over `keys`, counting into `metrics`.
    pub(super) fn new(keys: Arc<KeySet>, metrics: Arc<Metrics>, protect_metrics: bool) -> Self {
        Guard {
            keys,
            metrics,
            protect_metrics,
        }
    }
}

/// The role `path` needs; `None`: open.
pub(super) fn needed_role(path: &str, protect_metrics: bool) -> Option<Role> {
    match path {
        "/healthz" | "/readyz" | "/" | "/viewer.js" | "/viewer.css" => None,
        "/metrics" if !protect_metrics => None,
        p if super::admin::is_admin_path(p) => Some(Role::Admin),
        _ => Some(Role::Detect),
    }
}

/// Whether the `key` query parameter is accepted: `GET /v1/sensors*` only.
fn takes_query_key(method: &Method, path: &str) -> bool {
    method == Method::GET && (path == "/v1/sensors" || path.starts_with("/v1/sensors/"))
}

/// The key the request presents: the bearer token, else `x-api-key`, else (where
/// accepted) the `key` query parameter.
fn presented_key(req: &Request) -> Option<String> {
    let headers = req.headers();
    let header_text = |name| headers.get(name).and_then(|v| v.to_str().ok());
    if let Some(key) = header_text(header::AUTHORIZATION.as_str()).and_then(bearer_token) {
        return Some(key.to_string());
    }
    if let Some(key) = header_text(API_KEY_HEADER)
        .map(str::trim)
        .filter(|k| !k.is_empty())
    {
        return Some(key.to_string());
    }
    if takes_query_key(req.method(), req.uri().path()) {
        let Query(pairs) = Query::<Vec<(String, String)>>::try_from_uri(req.uri()).ok()?;
        return pairs
            .into_iter()
            .find(|(k, v)| k == KEY_QUERY_PARAM && !v.is_empty())
            .map(|(_, v)| v);
    }
    None
}

/// The middleware: lets the request through, or answers 401 / 403.
pub(super) async fn require(State(guard): State<Guard>, req: Request, next: Next) -> Response {
    let Some(needed) = needed_role(req.uri().path(), guard.protect_metrics) else {
        return next.run(req).await;
    };
    let key = presented_key(&req);
    let checked = guard.keys.authorize(key.as_deref(), needed);
    guard.metrics.record_auth(Transport::Http, &checked);
    match checked {
        Ok(_) => next.run(req).await,
        Err(denial) => {
            tracing::debug!(path = req.uri().path(), client = denial.client(), %denial, "refused");
            ApiError::from(PipelineError::from(denial)).into_response()
        }
    }
}

/// The API key clients.
#[derive(Serialize, ToSchema)]
pub(super) struct ClientList<'a> {
    /// Whether keys are configured (`cyolo serve --api-key-file`).
    enabled: bool,
    clients: Vec<ClientInfo<'a>>,
}

/// One client of the key file.
#[derive(Serialize, ToSchema)]
pub(super) struct ClientInfo<'a> {
    name: &'a str,
    role: Role,
}

/// With API keys (admin role): the configured clients' names and roles, never their digests
///
/// Off unless API keys are configured or an admin listener (`cyolo serve --admin-addr`)
/// serves it: otherwise 403 (kind forbidden).
#[utoipa::path(get, path = "/v1/admin/keys", operation_id = "adminKeys",
    responses(
        (status = 200, description = "The clients.", body = ClientList),
        (status = 403, description = "Kind forbidden: the admin routes are off (no API keys and \
            no admin listener), served on the admin listener instead of this one, or the key's \
            role is not admin.", body = ErrorBody),
    ),
    security((), ("bearer" = ["admin"]), ("apiKeyHeader" = ["admin"])),
)]
pub(super) async fn keys(State(state): State<AppState>) -> Response {
    let clients = state
        .auth
        .iter()
        .flat_map(|k| k.clients())
        .map(|c| ClientInfo {
            name: c.name(),
            role: c.role(),
        })
        .collect();
    let enabled = state.auth.is_some();
    Json(ClientList { enabled, clients }).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;

    #[test]
    fn routes_need_their_roles() {
        for open in [
            "/healthz",
            "/readyz",
            "/",
            "/viewer.js",
            "/viewer.css",
            "/metrics",
        ] {
            assert_eq!(needed_role(open, false), None, "{open}");
        }
        assert_eq!(needed_role("/metrics", true), Some(Role::Detect));
        for detect in [
            "/v1/detect",
            "/detect",
            "/v1/render",
            "/v1/model",
            "/v1/sensors",
            "/v1/sensors/a/stream",
            "/openapi.json",
            "/nope",
            "/healthz/x",
            "/v1/administrator",
        ] {
            assert_eq!(needed_role(detect, false), Some(Role::Detect), "{detect}");
        }
        for admin in ["/v1/admin", "/v1/admin/keys", "/v1/admin/future"] {
            assert_eq!(needed_role(admin, false), Some(Role::Admin), "{admin}");
        }
    }

    fn req(method: Method, uri: &str, headers: &[(&str, &str)]) -> Request {
        let mut b = Request::builder().method(method).uri(uri);
        for (k, v) in headers {
            b = b.header(*k, *v);
        }
        b.body(Body::empty()).unwrap()
    }

    #[test]
    fn keys_come_from_headers_and_only_sometimes_the_query() {
        let get = |uri: &str, h: &[(&str, &str)]| presented_key(&req(Method::GET, uri, h));
        assert_eq!(
            get("/v1/model", &[("authorization", "Bearer k1")]).as_deref(),
            Some("k1")
        );
        assert_eq!(
            get("/v1/model", &[("x-api-key", "k2")]).as_deref(),
            Some("k2")
        );
        // The bearer token wins; a non-bearer scheme is no key.
        let both = [("authorization", "Bearer k1"), ("x-api-key", "k2")];
        assert_eq!(get("/v1/model", &both).as_deref(), Some("k1"));
        assert_eq!(get("/v1/model", &[("authorization", "Basic k1")]), None);
        assert_eq!(get("/v1/model?key=k3", &[]), None);
        assert_eq!(get("/v1/sensors?key=k3", &[]).as_deref(), Some("k3"));
        assert_eq!(
            get("/v1/sensors/a/stream?points=10&key=a%2Bb", &[]).as_deref(),
            Some("a+b")
        );
        assert_eq!(get("/v1/sensors", &[]), None);
        let post = presented_key(&req(Method::POST, "/v1/sensors?key=k3", &[]));
        assert_eq!(post, None);
    }
}
