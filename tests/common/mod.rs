//! Helpers for the HTTP and gRPC integration tests: the real engine on the real model,
//! a real server on port 0.

#![allow(dead_code)]

use complex_yolo::engine::{BatchObserver, Device, Engine, EngineConfig};
use complex_yolo::http::{self, AppState, HttpConfig};
use complex_yolo::metrics::Metrics;
use complex_yolo::pipeline::{Pipeline, PipelineConfig};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// The repository's model (random weights, real architecture and metadata).
pub const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/complex-yolo-v1.onnx");
/// Real KITTI frames.
pub const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti/training");

/// Frame `i` (0..=5) of the KITTI sample, as bytes.
pub fn frame(i: usize) -> Vec<u8> {
    std::fs::read(format!("{KITTI}/velodyne/{i:06}.bin")).expect("KITTI frame")
}

/// Everything a test may want to tweak.
#[derive(Clone, Debug)]
pub struct Setup {
    pub engine: EngineConfig,
    pub pipeline: PipelineConfig,
    pub http: HttpConfig,
    pub wait_ready: bool,
}

impl Default for Setup {
    fn default() -> Self {
        Setup {
            engine: EngineConfig {
                device: Device::Cpu,
                intra_threads: 1,
                workers: 1,
                queue_size: 8,
                max_batch: 1,
                batch_wait: Duration::from_millis(1),
            },
            pipeline: PipelineConfig::default(),
            http: HttpConfig::default(),
            wait_ready: true,
        }
    }
}

/// Starts the engine on the repository model with `setup` (waiting for its warm-up if
/// `setup.wait_ready`) and a fresh metrics registry observing its batches.
pub async fn start_engine(setup: &Setup) -> (Arc<Engine>, Arc<Metrics>) {
    let metrics = Arc::new(Metrics::new().unwrap());
    let m = metrics.clone();
    let observer: BatchObserver = Arc::new(move |b| m.observe_batch(b.size));
    let path = PathBuf::from(MODEL);
    let cfg = setup.engine.clone();
    let engine = tokio::task::spawn_blocking(move || Engine::start(&path, cfg, Some(observer)))
        .await
        .unwrap()
        .expect("the repository model loads");
    let engine = Arc::new(engine);
    if setup.wait_ready {
        let e = engine.clone();
        let ready = tokio::task::spawn_blocking(move || e.wait_ready(Duration::from_secs(120)))
            .await
            .unwrap();
        assert!(ready, "warm-up did not finish");
    }
    (engine, metrics)
}

/// A running server.
pub struct Server {
    pub addr: SocketAddr,
    pub engine: Arc<Engine>,
    pub metrics: Arc<Metrics>,
    shutdown: Option<oneshot::Sender<()>>,
    pub handle: Option<JoinHandle<std::io::Result<()>>>,
}

impl Server {
    /// Starts a server with `setup` (must be called inside a tokio runtime).
    pub async fn start(setup: Setup) -> Server {
        let (engine, metrics) = start_engine(&setup).await;
        let pipeline = Arc::new(Pipeline::new(engine.clone(), setup.pipeline));
        let state = AppState::new(pipeline, metrics.clone(), setup.http);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(http::serve(listener, state, async {
            let _ = rx.await;
        }));
        Server {
            addr,
            engine,
            metrics,
            shutdown: Some(tx),
            handle: Some(handle),
        }
    }

    /// `http://addr{path}`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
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
