//! The served stack over the deterministic fake backend, shared by `http_detect` and
//! `grpc_detect`: one current-thread runtime and one [`Service`], built on first use.

use complex_yolo::engine::fake::{self, FakeBackend};
use complex_yolo::service::Service;
use std::sync::OnceLock;

/// Frames with more points are refused (`too_large`).
pub const MAX_POINTS: usize = 4000;
/// The HTTP body limit, and the largest gRPC request message.
pub const MAX_MESSAGE_BYTES: usize = 128 << 10;

/// The runtime the requests run on and the service they go to.
pub struct Served {
    /// A current-thread runtime (its blocking pool runs the BEV and the decode).
    pub runtime: tokio::runtime::Runtime,
    /// The stack over one fake worker, warmed up.
    pub service: Service,
}

/// The shared stack, built (and warmed up) by the first call.
pub fn served() -> &'static Served {
    static SERVED: OnceLock<Served> = OnceLock::new();
    SERVED.get_or_init(|| {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("tokio runtime");
        let service = {
            let _guard = runtime.enter();
            let backend = FakeBackend::new(fake::meta(64, 128, &[8, 16]));
            let engine = complex_yolo::engine::EngineConfig::default();
            Service::over_fake(backend, engine, MAX_POINTS, MAX_MESSAGE_BYTES)
                .expect("service over the fake backend")
        };
        assert!(service.wait_ready(std::time::Duration::from_secs(30)));
        Served { runtime, service }
    })
}
