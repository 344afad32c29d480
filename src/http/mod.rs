//! The REST API (axum): `POST /v1/detect` (alias `/detect`), `POST /v1/render`,
//! `GET /healthz`, `GET /readyz`, `GET /v1/model`, `GET /v1/sensors`,
//! `GET /v1/sensors/{name}/detections`, `GET /v1/sensors/{name}/stream` (WebSocket),
//! `GET /metrics`, `GET /openapi.json`, `GET /v1/admin/keys` and `POST /v1/admin/reload`
//! ([`crate::reload`]).
//!
//! `POST /v1/detect` takes a raw KITTI/Velodyne frame (`application/octet-stream`,
//! little-endian f32 `x, y, z, reflectance` records) and answers JSON detections in the
//! LiDAR frame, or KITTI label lines with `?format=kitti` (camera frame of the
//! configured calibration, [`crate::kitti::Calib::typical`] when none is configured).
//! Frame identity headers (`x-frame-id`, `x-sensor-id`, `x-timestamp`) come back in the
//! JSON and as response headers; with `x-capture-time` too, `x-sensor-id` names the live
//! sensor whose frame it is, tracked by that sensor ([`crate::sensor::push`]). `POST /v1/render` takes the same body, headers and
//! `score` / `nms` query and answers `image/png`: the BEV map the network saw with the
//! detections drawn ([`crate::render::render_detections_png`]). Errors are JSON `{"error": "...", "kind": "..."}` with
//! the status of [`crate::pipeline::ErrorKind::http_status`]; `queue_full` carries `Retry-After`.
//! The OpenAPI 3.1 document of [`openapi`], generated from the handlers' annotations and
//! the body types, describes every route (the viewer's files too): the router and the
//! document are built from one list of endpoints.
//!
//! The handlers live by kind: `frames` (the two frame routes), `probes` (health,
//! readiness, the model, metrics, reload and the fallbacks), `sensors`, `stream` and
//! `viewer`; the bodies they answer are in `wire`, and [`openapi`] lists them all.
//!
//! With API keys ([`AppState::with_auth`]) every route but health, readiness, the viewer's
//! files and (unless [`HttpConfig::protect_metrics`]) `/metrics` needs a key: see `auth`.
//! The admin routes are off unless keys are configured or an admin listener serves them
//! ([`Scope`], see `admin`).

mod admin;
mod auth;
mod error;
mod frames;
pub mod openapi;
mod openapi_mqtt;
mod probes;
mod sensors;
mod server;
mod stream;
mod viewer;
mod wire;

pub use admin::Scope;
pub use error::ApiError;
pub use wire::{DetectResponse, MqttLinkReadiness, MqttProbe, MqttReadiness};

use crate::auth::KeySet;
use crate::kitti::Calib;
use crate::metrics::Metrics;
use crate::pipeline::Pipeline;
use crate::reload::Reloader;
use crate::sensor::SensorHub;
use crate::sensor::shard::ShardConfig;
use crate::tls::TlsIdentity;
use axum::Router;
use axum::body::Body;
use axum::extract::DefaultBodyLimit;
use axum::http::Request;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use tower_http::timeout::{RequestBodyTimeoutLayer, TimeoutBody};
use tower_http::trace::TraceLayer;

/// Default request body limit: 8 MiB (a 120k-point KITTI frame is ~1.9 MB).
pub const DEFAULT_BODY_LIMIT: usize = 8 << 20;
/// Default request body read timeout: 10 s without a byte of a frame body.
pub const DEFAULT_BODY_TIMEOUT: Duration = Duration::from_secs(10);
/// Default [`HttpConfig::header_timeout`].
pub const DEFAULT_HEADER_TIMEOUT: Duration = Duration::from_secs(10);
/// KITTI `image_2` size used for the 2D boxes of `format=kitti`.
pub const KITTI_IMAGE_SIZE: (u32, u32) = (1242, 375);

/// HTTP-specific settings.
#[derive(Debug, Clone)]
pub struct HttpConfig {
    /// Largest accepted request body, bytes (413 above).
    pub body_limit: usize,
    /// Longest wait for the next bytes of a frame body (`/v1/detect`, `/v1/render`);
    /// a body stalled longer is refused (`bad_frame`) and its connection closed. An idle
    /// timeout: it restarts with every chunk received.
    pub body_timeout: Duration,
    /// Longest wait for a request head (request line and headers), from the connection's
    /// start or the end of its previous request: a connection that has not sent a whole
    /// head by then is closed (slow-loris clients, idle keep-alive connections).
    pub header_timeout: Duration,
    /// Serve HTTPS with this certificate (`cyolo serve --tls-cert/--tls-key`); plain
    /// HTTP when `None`.
    pub tls: Option<TlsIdentity>,
    /// Calibration for `format=kitti`; [`Calib::typical`] when `None`.
    pub calib: Option<Calib>,
    /// `(width, height)` of the camera image for `format=kitti` 2D boxes.
    pub image_size: (u32, u32),
    /// With API keys: `/metrics` needs a key too (`cyolo serve --protect-metrics`).
    pub protect_metrics: bool,
}

impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            body_limit: DEFAULT_BODY_LIMIT,
            body_timeout: DEFAULT_BODY_TIMEOUT,
            header_timeout: DEFAULT_HEADER_TIMEOUT,
            tls: None,
            calib: None,
            image_size: KITTI_IMAGE_SIZE,
            protect_metrics: false,
        }
    }
}

/// Everything the handlers share.
#[derive(Clone, Debug)]
pub struct AppState {
    /// The frame pipeline (and through it the engine).
    pub pipeline: Arc<Pipeline>,
    /// The metrics registry.
    pub metrics: Arc<Metrics>,
    /// HTTP settings.
    pub config: Arc<HttpConfig>,
    /// The live sensors (none unless `--sensor` was given).
    pub sensors: SensorHub,
    /// Turns true when the server shuts down: open WebSocket streams end.
    pub shutdown: watch::Receiver<bool>,
    /// The API keys every request but the open ones needs (`None`: no keys, all open).
    pub auth: Option<Arc<KeySet>>,
    /// Reloads the model for `POST /v1/admin/reload` (`None`: refused).
    pub reloader: Option<Arc<Reloader>>,
    /// The MQTT publisher's state in `/readyz` (`None`: no `--mqtt-url`).
    pub mqtt: Option<MqttProbe>,
    /// This instance's shard of the site's sensors (`None`: it serves them all).
    pub shard: Option<Arc<ShardConfig>>,
    calib: Arc<Calib>,
}

impl AppState {
    /// Builds the state and sets `cyolo_model_info` from the engine's model.
    pub fn new(pipeline: Arc<Pipeline>, metrics: Arc<Metrics>, config: HttpConfig) -> Self {
        metrics.set_model_in_service(&pipeline.engine());
        let calib = Arc::new(config.calib.clone().unwrap_or_else(Calib::typical));
        AppState {
            pipeline,
            metrics,
            config: Arc::new(config),
            sensors: SensorHub::default(),
            shutdown: never(),
            auth: None,
            reloader: None,
            mqtt: None,
            shard: None,
            calib,
        }
    }

    /// The same state with `shutdown` ending its WebSocket streams.
    pub fn with_shutdown(mut self, shutdown: watch::Receiver<bool>) -> Self {
        self.shutdown = shutdown;
        self
    }

    /// The same state with requests checked against `keys`.
    pub fn with_auth(mut self, keys: Option<Arc<KeySet>>) -> Self {
        self.auth = keys;
        self
    }

    /// The same state with `reloader` behind `POST /v1/admin/reload`.
    pub fn with_reloader(mut self, reloader: Arc<Reloader>) -> Self {
        self.reloader = Some(reloader);
        self
    }

    /// The same state with the MQTT publisher's state in `/readyz`.
    pub fn with_mqtt(mut self, probe: MqttProbe) -> Self {
        self.mqtt = Some(probe);
        self
    }

    /// The same state with `shard` in `/v1/sensors` (the sensors served elsewhere).
    pub fn with_shard(mut self, shard: Option<Arc<ShardConfig>>) -> Self {
        self.shard = shard;
        self
    }

    /// The same state with `sensors` behind `/v1/sensors`.
    pub fn with_sensors(mut self, sensors: SensorHub) -> Self {
        self.sensors = sensors;
        self
    }
}

/// A shutdown signal that never fires (its sender lives for the program).
fn never() -> watch::Receiver<bool> {
    static NEVER: std::sync::OnceLock<watch::Sender<bool>> = std::sync::OnceLock::new();
    NEVER.get_or_init(|| watch::channel(false).0).subscribe()
}

/// The router with every route, the body limit and read timeout, the API key check
/// (when keys are configured) and request tracing: [`router_for`] the main listener of a
/// server without an admin listener ([`Scope::All`]).
pub fn router(state: AppState) -> Router {
    router_for(state, Scope::All)
}

/// The router of a listener that serves `scope`: its routes, the body limit and read
/// timeout, the refusal of the admin routes where this listener does not serve them, the
/// API key check (when keys are configured) and request tracing.
pub fn router_for(state: AppState, scope: Scope) -> Router {
    let limit = state.config.body_limit;
    // The frame routes read a body: bound both its size and the wait for its bytes.
    let frame_body = tower::ServiceBuilder::new()
        .layer(DefaultBodyLimit::max(limit))
        .layer(RequestBodyTimeoutLayer::new(state.config.body_timeout))
        .map_request(|r: Request<TimeoutBody<Body>>| r.map(Body::new));
    // Each route at the method and path of its handler's `#[utoipa::path]`, the ones the
    // document describes.
    let router = openapi::endpoints()
        .into_iter()
        .filter(|e| scope != Scope::Admin || admin::is_admin_path(&e.path))
        .fold(Router::new(), |router, e| {
            let handler = match e.reads_frame {
                true => e.handler.layer(frame_body.clone()),
                false => e.handler,
            };
            router.route(&e.path, handler)
        });
    // On the routes alone (an unknown path stays 404, a wrong method 405) and inside the
    // key check: a listener that does not serve the admin routes says so.
    let router = match admin::refusal(scope, state.auth.is_some()) {
        Some(reason) => {
            router.route_layer(axum::middleware::from_fn_with_state(reason, admin::gate))
        }
        None => router,
    }
    .method_not_allowed_fallback(probes::method_not_allowed);
    let router = match scope {
        Scope::Admin => router.fallback(admin::not_served_here),
        _ => router.fallback(probes::not_found),
    };
    let router = match &state.auth {
        Some(keys) => {
            let guard = auth::Guard::new(
                keys.clone(),
                state.metrics.clone(),
                state.config.protect_metrics,
            );
            router.layer(axum::middleware::from_fn_with_state(guard, auth::require))
        }
        None => router,
    };
    router.layer(TraceLayer::new_for_http()).with_state(state)
}

/// Serves the routes of `scope` until `shutdown` resolves, then stops accepting
/// connections and waits for the requests already accepted to finish.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    scope: Scope,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        let tls = state.config.tls.is_some();
        if scope != Scope::Admin {
            tracing::info!(%addr, tls, "HTTP listening");
        }
        admin::log_scope(scope, state.auth.is_some(), addr);
    }
    let header_timeout = state.config.header_timeout;
    let tls = state
        .config
        .tls
        .as_ref()
        .map(|t| tokio_rustls::TlsAcceptor::from(t.http.clone()));
    let linger = server::Linger::new(state.config.body_limit, state.config.body_timeout);
    server::run(
        listener,
        router_for(state, scope),
        header_timeout,
        tls,
        linger,
        shutdown,
    )
    .await?;
    match scope {
        Scope::Admin => tracing::info!("admin listener stopped"),
        _ => tracing::info!("HTTP server stopped"),
    }
    Ok(())
}
