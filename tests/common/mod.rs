//! Helpers for the HTTP and gRPC integration tests: the served stack of `cyolo serve`
//! ([`Service`]) on real servers on port 0, over the real engine and the real model
//! ([`Setup::default`]: parity, smoke tests, real data, live captures) or over the
//! deterministic fake backend ([`Setup::fake`]: routing, errors, limits, auth), which
//! needs no model and no ONNX Runtime.

#![allow(dead_code)]

pub mod cdp;
pub mod hostile;
pub mod input;
pub mod live;
pub mod mosquitto;
pub mod process;
pub mod published;
pub mod senders;

use complex_yolo::auth::KeySet;
use complex_yolo::engine::fake::{self, FakeBackend};
use complex_yolo::engine::{Device, Engine, EngineConfig, WorkerBackend};
use complex_yolo::grpc::GrpcConfig;
use complex_yolo::http::HttpConfig;
use complex_yolo::metrics::Metrics;
use complex_yolo::pipeline::{Pipeline, PipelineConfig};
use complex_yolo::sensor::{SensorHub, SensorSpec};
use complex_yolo::service::{Service, ServiceConfig, ServiceError};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// The repository's model (the shipped, trained one).
pub const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/complex-yolo-v1.onnx");
/// Real KITTI frames.
pub const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti/training");

/// Frame `i` (0..=5) of the KITTI sample, as bytes.
pub fn frame(i: usize) -> Vec<u8> {
    std::fs::read(format!("{KITTI}/velodyne/{i:06}.bin")).expect("KITTI frame")
}

/// A car-sized block of points (1.6 m wide, `len` m long, 0.1 m apart) centred at `(x, y)`,
/// as frame bytes: what the fake backend reads as one car.
pub fn car_block(x: f32, y: f32, len: f32) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..(len / 0.1) as usize {
        for j in 0..16 {
            let p = [
                x - len / 2.0 + 0.05 + i as f32 * 0.1,
                y - 0.75 + j as f32 * 0.1,
                -1.0,
                0.3,
            ];
            out.extend(p.iter().flat_map(|v| v.to_le_bytes()));
        }
    }
    out
}

/// Everything a test may want to tweak.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The model file served (the repository's by default); unused with `fake`.
    pub model: std::path::PathBuf,
    /// Serve this deterministic fake (one worker) instead of `model` on ONNX Runtime.
    pub fake: Option<FakeBackend>,
    pub engine: EngineConfig,
    pub pipeline: PipelineConfig,
    pub http: HttpConfig,
    pub grpc: GrpcConfig,
    pub sensors: Vec<SensorSpec>,
    pub zones: Option<std::path::PathBuf>,
    /// `cyolo serve --sensor-silent-after-s`; `None`: the default.
    pub sensor_silent_after: Option<Duration>,
    /// `cyolo serve --background-state-dir` and its save interval; `None`: not kept.
    pub background_state: Option<complex_yolo::sensor::StateFile>,
    /// API keys (`cyolo serve --api-key-file`); `None`: everything open.
    pub auth: Option<Arc<KeySet>>,
    /// Serve the admin routes on a loopback listener of their own (`cyolo serve
    /// --admin-addr`), at [`Server::admin_url`]; the HTTP port then refuses them.
    pub admin: bool,
    pub wait_ready: bool,
}

impl Default for Setup {
    fn default() -> Self {
        Setup {
            model: MODEL.into(),
            fake: None,
            engine: EngineConfig {
                device: Device::Cpu,
                intra_threads: 1,
                workers: 1,
                queue_size: 8,
                max_batch: 1,
                batch_wait: Duration::from_millis(1),
                intra_spinning: true,
                ..EngineConfig::default()
            },
            pipeline: PipelineConfig::default(),
            http: HttpConfig::default(),
            grpc: GrpcConfig::default(),
            sensors: Vec::new(),
            zones: None,
            sensor_silent_after: None,
            background_state: None,
            auth: None,
            admin: false,
            wait_ready: true,
        }
    }
}

impl Setup {
    /// The stack over the deterministic fake backend ([`FakeBackend`]: one car at the
    /// centroid of each non-empty frame, a 64 × 128 grid over the thesis region), with
    /// every other setting as [`Setup::default`]: no model, no ONNX Runtime.
    pub fn fake() -> Setup {
        Setup {
            fake: Some(FakeBackend::new(fake::meta(64, 128, &[8, 16]))),
            ..Setup::default()
        }
    }

    /// [`Setup::fake`] taking `delay` a run (warm-up included): queues fill, deadlines
    /// pass, shutdown finds frames in flight.
    pub fn fake_slow(delay: Duration) -> Setup {
        Setup {
            fake: Some(FakeBackend::new(fake::meta(64, 128, &[8, 16])).with_delay(delay)),
            ..Setup::default()
        }
    }
}

/// Assembles the served stack with `setup` (the repository model, or `setup.fake`),
/// waiting for its warm-up if `setup.wait_ready`.
pub async fn start_service(setup: &Setup) -> Service {
    let config = ServiceConfig {
        engine: setup.engine.clone(),
        pipeline: setup.pipeline.clone(),
        http: setup.http.clone(),
        grpc: setup.grpc.clone(),
        sensors: setup.sensors.clone(),
        zones: setup.zones.clone(),
        sensor_silent_after: setup.sensor_silent_after,
        background_state: setup.background_state.clone(),
        auth: setup.auth.clone(),
        ..ServiceConfig::default()
    };
    let model = setup.model.clone();
    let fake = setup.fake.clone();
    let service = tokio::task::spawn_blocking(move || match fake {
        Some(f) => Service::from_backends(vec![Box::new(f) as WorkerBackend], config),
        None => Service::start(&model, config),
    })
    .await
    .unwrap()
    .expect("the served stack assembles (the repository model loads)");
    if setup.wait_ready {
        let s = service.clone();
        let ready = tokio::task::spawn_blocking(move || s.wait_ready(Duration::from_secs(120)))
            .await
            .unwrap();
        assert!(ready, "warm-up did not finish");
    }
    service
}

/// A running server: HTTP on `addr`, gRPC on `grpc_addr`, the configured sensors, one
/// shutdown for all.
pub struct Server {
    pub addr: SocketAddr,
    pub grpc_addr: SocketAddr,
    /// The admin listener's address, with [`Setup::admin`].
    pub admin_addr: Option<SocketAddr>,
    pub engine: Arc<Engine>,
    pub pipeline: Arc<Pipeline>,
    pub metrics: Arc<Metrics>,
    pub sensors: SensorHub,
    shutdown: Option<oneshot::Sender<()>>,
    pub handle: Option<JoinHandle<Result<(), ServiceError>>>,
}

impl Server {
    /// Starts the served stack with `setup` (must be called inside a tokio runtime).
    pub async fn start(setup: Setup) -> Server {
        let service = start_service(&setup).await;
        let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let (addr, grpc_addr) = (http.local_addr().unwrap(), grpc.local_addr().unwrap());
        let admin = match setup.admin {
            true => Some(tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap()),
            false => None,
        };
        let admin_addr = admin.as_ref().map(|l| l.local_addr().unwrap());
        let (engine, pipeline, metrics) = (
            service.engine().clone(),
            service.pipeline().clone(),
            service.metrics().clone(),
        );
        let sensors = service.sensors().clone();
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(service.serve_with_admin(http, Some(grpc), admin, async {
            let _ = rx.await;
        }));
        Server {
            addr,
            grpc_addr,
            admin_addr,
            engine,
            pipeline,
            metrics,
            sensors,
            shutdown: Some(tx),
            handle: Some(handle),
        }
    }

    /// `http://addr{path}`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// `http://admin_addr{path}` (panics without [`Setup::admin`]).
    pub fn admin_url(&self, path: &str) -> String {
        let addr = self.admin_addr.expect("Setup::admin");
        format!("http://{addr}{path}")
    }

    /// Triggers graceful shutdown.
    pub fn trigger_shutdown(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
    }

    /// Triggers graceful shutdown and waits for the server to stop.
    pub async fn stop(mut self) {
        self.trigger_shutdown();
        if let Some(h) = self.handle.take() {
            tokio::time::timeout(Duration::from_secs(60), h)
                .await
                .expect("server stops")
                .unwrap()
                .unwrap();
        }
    }
}

/// A client with no connection reuse surprises.
pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap()
}

/// POSTs a frame to `/v1/detect{query}`.
pub async fn post_frame(
    c: &reqwest::Client,
    s: &Server,
    query: &str,
    body: Vec<u8>,
) -> reqwest::Response {
    c.post(s.url(&format!("/v1/detect{query}")))
        .header("content-type", "application/octet-stream")
        .body(body)
        .send()
        .await
        .expect("request sent")
}

/// The body of `r` as JSON (panics with the text when it is not).
pub async fn json(r: reqwest::Response) -> serde_json::Value {
    let text = r.text().await.unwrap();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// Asserts a JSON error answer (`{"error": "...", "kind": "..."}`) of `status` and
/// `kind`; returns the body.
pub async fn expect_error(r: reqwest::Response, status: u16, kind: &str) -> serde_json::Value {
    assert_eq!(r.status().as_u16(), status, "status of {}", r.url());
    let ct = r.headers()["content-type"].to_str().unwrap().to_string();
    assert!(ct.starts_with("application/json"), "{ct}");
    let v = json(r).await;
    assert_eq!(v["kind"], kind, "{v}");
    assert!(v["error"].as_str().is_some_and(|e| !e.is_empty()), "{v}");
    v
}

/// Sends `request` and reads its answer's body as text (panics if either fails).
pub async fn text(request: reqwest::RequestBuilder) -> String {
    request.send().await.unwrap().text().await.unwrap()
}

/// The server's `/metrics` text.
pub async fn metrics_text(c: &reqwest::Client, s: &Server) -> String {
    text(c.get(s.url("/metrics"))).await
}

/// A gRPC `DetectRequest` of `points` (raw frame bytes) with frame id `id`, and a sensor id
/// and timestamp for the answer to echo.
pub fn request(points: Vec<u8>, id: &str) -> complex_yolo::grpc::pb::DetectRequest {
    complex_yolo::grpc::pb::DetectRequest {
        points: points.into(),
        frame_id: id.to_string(),
        sensor_id: "hdl64-front".into(),
        timestamp: "2011-09-26T13:02:25.964Z".into(),
        ..Default::default()
    }
}
