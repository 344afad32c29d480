//! The live web viewer: `GET /` (the page), `GET /viewer.js` and `GET /viewer.css`, embedded
//! from `assets/viewer/` at build time (nothing is fetched from elsewhere). The page lists
//! `GET /v1/sensors`, opens the chosen sensor's WebSocket `/v1/sensors/{name}/stream` and
//! draws every frame as a bird's-eye view: points by height, detections, tracks with their
//! trails, zones, the region of every view of the sensor's cover (dashed; ahead and behind
//! for `cover=surround`), objects of foreground clusters (`source: cluster`, with
//! `background=learn`) dashed, and a status panel (sequence, cover, FPS, stage latency,
//! the background's state).

use axum::http::header;
use axum::response::IntoResponse;

const INDEX_HTML: &str = include_str!("../../assets/viewer/index.html");
const VIEWER_JS: &str = include_str!("../../assets/viewer/viewer.js");
const VIEWER_CSS: &str = include_str!("../../assets/viewer/viewer.css");

/// The live viewer's page
#[utoipa::path(get, path = "/", operation_id = "viewerPage",
    responses((status = 200, description = "The page.", body = String, content_type = "text/html")))]
pub(super) async fn index() -> impl IntoResponse {
    asset("text/html; charset=utf-8", INDEX_HTML)
}

/// The live viewer's script
#[utoipa::path(get, path = "/viewer.js", operation_id = "viewerScript",
    responses((status = 200, description = "The script.", body = String,
        content_type = "text/javascript")))]
pub(super) async fn script() -> impl IntoResponse {
    asset("text/javascript; charset=utf-8", VIEWER_JS)
}

/// The live viewer's style sheet
#[utoipa::path(get, path = "/viewer.css", operation_id = "viewerStyle",
    responses((status = 200, description = "The style sheet.", body = String,
        content_type = "text/css")))]
pub(super) async fn style() -> impl IntoResponse {
    asset("text/css; charset=utf-8", VIEWER_CSS)
}

/// An embedded file; `no-cache` so that a browser revalidates it after an upgrade.
fn asset(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
}
