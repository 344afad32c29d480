//! The live web viewer: `GET /` (the page), `GET /viewer.js` and `GET /viewer.css`, embedded
//! from `assets/viewer/` at build time (nothing is fetched from elsewhere). The page lists
//! `GET /v1/sensors`, opens the chosen sensor's WebSocket `/v1/sensors/{name}/stream` and
//! draws every frame as a bird's-eye view: points by height, detections, tracks with their
//! trails, zones, and a status panel (sequence, FPS, stage latency).

use super::AppState;
use axum::Router;
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;

const INDEX_HTML: &str = include_str!("../../assets/viewer/index.html");
const VIEWER_JS: &str = include_str!("../../assets/viewer/viewer.js");
const VIEWER_CSS: &str = include_str!("../../assets/viewer/viewer.css");

/// The viewer's three routes.
pub(super) fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(|| asset("text/html; charset=utf-8", INDEX_HTML)))
        .route(
            "/viewer.js",
            get(|| asset("text/javascript; charset=utf-8", VIEWER_JS)),
        )
        .route(
            "/viewer.css",
            get(|| asset("text/css; charset=utf-8", VIEWER_CSS)),
        )
}

/// An embedded file; `no-cache` so that a browser revalidates it after an upgrade.
async fn asset(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
}
