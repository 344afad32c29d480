//! The gRPC API (tonic): the `complex_yolo.v1.Detector` service of
//! `proto/complex_yolo/v1/detector.proto` — unary `Detect`, the bidirectional
//! `DetectStream` for a sensor's continuous stream (with a tracker per stream, or a live
//! sensor's one track state for frames with `sensor_id` and `time_s`),
//! `Subscribe` to a live sensor's answers, `GetModel` — beside `grpc.health.v1.Health`
//! and gRPC server reflection.
//!
//! Frames go through the same [`Pipeline`] as HTTP, which counts them in the same
//! [`Metrics`] (`transport="grpc"`). A refused unary frame answers the status of
//! [`crate::pipeline::ErrorKind::grpc_code`] (`queue_full` / `unavailable` carry
//! `grpc-retry-pushback-ms`); a refused frame of a stream is answered in-band
//! ([`pb::FrameError`]) so the stream goes on. A stream keeps at most
//! [`GrpcConfig::stream_window`] frames in flight and answers them in request order; when
//! the window is full it stops reading, and HTTP/2 flow control holds the sender back.
//! Dropping the call (the client goes) drops the frames in flight with it. On shutdown
//! the health status turns `NOT_SERVING`, streams stop reading new frames, answer the
//! ones in flight and end, and the server waits for the calls it accepted.
//!
//! Messages above [`GrpcConfig::max_message_bytes`] are refused by the transport itself
//! (`OUT_OF_RANGE`); frames within it but over the pipeline's point limit get
//! `RESOURCE_EXHAUSTED` (`too_large`).
//!
//! With API keys every Detector call needs one ([`AuthInterceptor`]); health and
//! reflection stay open. The protobuf forms of the library's types are built in one
//! place, `convert`, for the service and `Subscribe` alike.

mod auth;
mod convert;
mod incoming;
mod service;
mod subscribe;

pub use auth::AuthInterceptor;
pub use service::DetectorService;

use crate::auth::KeySet;
use crate::metrics::Metrics;
use crate::pipeline::Pipeline;
use crate::sensor::SensorHub;
use crate::tls::TlsIdentity;
use crate::track::TrackerConfig;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tonic::server::NamedService;

/// The messages and service code generated from `proto/` (by `build.rs`).
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod pb {
    tonic::include_proto!("complex_yolo.v1");

    /// The encoded file descriptor set of `proto/` (served by reflection).
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        include_bytes!(concat!(env!("OUT_DIR"), "/complex_yolo_descriptor.bin"));
}

/// The service's full name, `complex_yolo.v1.Detector`.
pub const SERVICE_NAME: &str =
    <pb::detector_server::DetectorServer<DetectorService> as NamedService>::NAME;

/// Default largest accepted message: 8 MiB (a 120k-point KITTI frame is ~1.9 MB).
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 8 << 20;
/// Default frames in flight per stream.
pub const DEFAULT_STREAM_WINDOW: usize = 4;

/// gRPC-specific settings.
#[derive(Debug, Clone, PartialEq)]
pub struct GrpcConfig {
    /// Largest accepted request message, bytes (`OUT_OF_RANGE` above, from the transport).
    pub max_message_bytes: usize,
    /// Frames of one `DetectStream` in flight at once (at least 1).
    pub stream_window: usize,
    /// Serve gRPC over TLS with this certificate (`cyolo serve --tls-cert/--tls-key`).
    pub tls: Option<TlsIdentity>,
}

impl Default for GrpcConfig {
    fn default() -> Self {
        GrpcConfig {
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            stream_window: DEFAULT_STREAM_WINDOW,
            tls: None,
        }
    }
}

/// The gRPC server could not start or failed.
#[derive(Debug, thiserror::Error)]
pub enum GrpcError {
    /// The transport (listening socket, HTTP/2) failed.
    #[error("gRPC transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The reflection service could not read the built-in descriptors (a build bug).
    #[error("gRPC reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
}

/// Serves the detector (its streams tracked with `tracking.1`, `Subscribe` over the
/// sensors of `tracking.0`), health and reflection services on `listener` until `shutdown`
/// resolves; then health turns `NOT_SERVING`, streams stop reading, and the server
/// waits for the calls it accepted to finish. The health status of [`SERVICE_NAME`] is
/// `NOT_SERVING` until the engine has warmed up. With `auth`, detector calls need a key.
pub async fn serve(
    listener: tokio::net::TcpListener,
    pipeline: Arc<Pipeline>,
    metrics: Arc<Metrics>,
    config: GrpcConfig,
    tracking: (SensorHub, TrackerConfig),
    auth: Option<Arc<KeySet>>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), GrpcError> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(%addr, tls = config.tls.is_some(), "gRPC listening");
    }
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_service_status(SERVICE_NAME, tonic_health::ServingStatus::NotServing)
        .await;
    let ready_watch = {
        let health = health.clone();
        let pipeline = pipeline.clone();
        let mut stop = stop_rx.clone();
        tokio::spawn(async move {
            loop {
                if pipeline.is_ready() {
                    health
                        .set_service_status(SERVICE_NAME, tonic_health::ServingStatus::Serving)
                        .await;
                    return;
                }
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                    _ = stop.wait_for(|s| *s) => return,
                }
            }
        })
    };
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let limit = config.max_message_bytes;
    let tls = config.tls.clone();
    let (sensors, tracker) = tracking;
    let interceptor = AuthInterceptor::new(auth, metrics.clone());
    let detector = pb::detector_server::DetectorServer::new(
        DetectorService::new(pipeline, metrics, config, stop_rx).with_tracking(sensors, tracker),
    )
    .max_decoding_message_size(limit)
    .max_encoding_message_size(DEFAULT_MAX_MESSAGE_BYTES.max(limit));
    let detector = tonic::service::interceptor::InterceptedService::new(detector, interceptor);
    let signal = {
        let health = health.clone();
        async move {
            shutdown.await;
            ready_watch.abort();
            health
                .set_service_status("", tonic_health::ServingStatus::NotServing)
                .await;
            health
                .set_service_status(SERVICE_NAME, tonic_health::ServingStatus::NotServing)
                .await;
            let _ = stop_tx.send(true);
            tracing::info!("gRPC: draining");
        }
    };
    let router = tonic::transport::Server::builder()
        .add_service(health_service)
        .add_service(reflection)
        .add_service(detector);
    match tls {
        Some(tls) => {
            let incoming = incoming::tls(listener, tls.grpc.clone());
            router
                .serve_with_incoming_shutdown(incoming, signal)
                .await?
        }
        None => {
            let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
            router
                .serve_with_incoming_shutdown(incoming, signal)
                .await?
        }
    }
    tracing::info!("gRPC server stopped");
    Ok(())
}
