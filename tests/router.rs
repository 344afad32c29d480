//! Fast tests of the served stack over the deterministic fake backend: the router
//! driven with `oneshot` (no socket), the real pipeline, decoder and metrics. Over real
//! sockets, `tests/http.rs` runs the errors and limits on the fake too and its smoke test
//! on ONNX Runtime and the real model.

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use complex_yolo::engine::EngineConfig;
use complex_yolo::engine::fake::{self, FakeBackend, Fault};
use complex_yolo::pipeline::{ErrorKind, IntoEnumIterator};
use complex_yolo::service::Service;
use std::time::Duration;
use tower::ServiceExt;

fn service(backend: FakeBackend, engine: EngineConfig) -> Service {
    let s = Service::over_fake(backend, engine, 1000, 64 << 10).unwrap();
    assert!(s.wait_ready(Duration::from_secs(10)));
    s
}

fn fake() -> FakeBackend {
    FakeBackend::new(fake::meta(64, 128, &[8, 16]))
}

/// A 60-point cluster around (20, 3) as a raw frame.
fn cluster() -> Vec<u8> {
    (0..60)
        .flat_map(|i| {
            let p = [
                19.5 + (i % 6) as f32 * 0.2,
                2.5 + (i / 6) as f32 * 0.1,
                -1.0,
                0.4,
            ];
            p.into_iter().flat_map(f32::to_le_bytes)
        })
        .collect()
}

fn post(uri: &str, body: Vec<u8>, content_type: &str) -> Request<Body> {
    Request::post(uri)
        .header(header::CONTENT_TYPE, content_type)
        .body(Body::from(body))
        .unwrap()
}

async fn send(s: &Service, req: Request<Body>) -> (StatusCode, serde_json::Value) {
    let resp = s.router().oneshot(req).await.unwrap();
    let status = resp.status();
    let body = axum::body::to_bytes(resp.into_body(), 1 << 20)
        .await
        .unwrap();
    (status, serde_json::from_slice(&body).unwrap_or_default())
}

fn count(s: &Service, outcome: &str) -> u64 {
    let want = format!("cyolo_frames_total{{outcome=\"{outcome}\",transport=\"http\"}} ");
    s.metrics()
        .render()
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix(want.as_str())?.parse().ok())
        .unwrap_or(0)
}

const OCTETS: &str = "application/octet-stream";

/// A gzip header padded to 64 bytes: four whole "records".
fn gzip_of_whole_records() -> Vec<u8> {
    let mut bytes = vec![0x1f, 0x8b, 0x08, 0x00];
    bytes.resize(64, 0);
    bytes
}

#[tokio::test]
async fn a_frame_goes_through_the_pipeline_and_is_counted_once() {
    let s = service(fake(), EngineConfig::default());
    let (status, v) = send(&s, post("/v1/detect", cluster(), OCTETS)).await;
    assert_eq!(status, StatusCode::OK, "{v}");
    let dets = v["detections"].as_array().unwrap();
    assert_eq!(dets.len(), 1, "{v}");
    assert_eq!(dets[0]["class"], "Car");
    let (x, y) = (
        dets[0]["x"].as_f64().unwrap(),
        dets[0]["y"].as_f64().unwrap(),
    );
    assert!((x - 20.0).abs() < 0.6 && (y - 2.95).abs() < 0.6, "{v}");
    assert_eq!(v["counts"]["points_in_region"], 60);
    assert_eq!(v["model"]["name"], "fake");
    assert_eq!(count(&s, "ok"), 1);
}

#[tokio::test]
async fn every_error_kind_answers_its_status_and_is_counted_once() {
    let s = service(fake(), EngineConfig::default());
    let cases: Vec<(Request<Body>, ErrorKind)> = vec![
        (post("/v1/detect", vec![0; 15], OCTETS), ErrorKind::BadFrame),
        (
            post("/v1/detect", gzip_of_whole_records(), OCTETS),
            ErrorKind::NotAFrame,
        ),
        (
            post("/v1/detect?score=2", cluster(), OCTETS),
            ErrorKind::BadRequest,
        ),
        (
            Request::get("/nope").body(Body::empty()).unwrap(),
            ErrorKind::NotFound,
        ),
        (
            Request::get("/v1/detect").body(Body::empty()).unwrap(),
            ErrorKind::MethodNotAllowed,
        ),
        (
            post("/v1/detect", vec![0; 16 * 1001], OCTETS),
            ErrorKind::TooLarge,
        ),
        (
            post("/v1/detect", cluster(), "application/json"),
            ErrorKind::UnsupportedMediaType,
        ),
    ];
    for (req, kind) in cases {
        let (status, v) = send(&s, req).await;
        assert_eq!(status, kind.http_status(), "{kind}: {v}");
        assert_eq!(v["kind"], kind.as_str(), "{v}");
    }
    // Frame refusals are counted once each; routing errors are not frames.
    for kind in ErrorKind::iter() {
        let want = match kind {
            ErrorKind::BadFrame
            | ErrorKind::NotAFrame
            | ErrorKind::BadRequest
            | ErrorKind::TooLarge
            | ErrorKind::UnsupportedMediaType => 1,
            _ => 0,
        };
        assert_eq!(count(&s, kind.as_str()), want, "{kind}");
    }
    assert_eq!(count(&s, "ok"), 0);
}

#[tokio::test]
async fn a_failing_or_panicking_backend_answers_500_and_the_worker_goes_on() {
    for fault in [Fault::Fail, Fault::Panic] {
        // Spare the warm-up run (batch 1 only, as max_batch is 1).
        let s = service(fake().with_fault(fault, 1), EngineConfig::default());
        for _ in 0..2 {
            let (status, v) = send(&s, post("/v1/detect", cluster(), OCTETS)).await;
            assert_eq!(status, StatusCode::INTERNAL_SERVER_ERROR, "{fault:?}: {v}");
            assert_eq!(v["kind"], "internal");
            let msg = v["error"].as_str().unwrap();
            assert!(!msg.contains("injected"), "detail leaked: {msg}");
        }
        assert_eq!(count(&s, "internal"), 2, "{fault:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_burst_over_a_small_queue_is_shed_and_every_accepted_frame_answered() {
    let engine = EngineConfig {
        queue_size: 1,
        workers: 1,
        ..EngineConfig::default()
    };
    let s = service(fake().with_delay(Duration::from_millis(50)), engine);
    let tasks: Vec<_> = (0..8)
        .map(|_| {
            let s = s.clone();
            tokio::spawn(async move { send(&s, post("/v1/detect", cluster(), OCTETS)).await })
        })
        .collect();
    let mut ok = 0u64;
    let mut shed = 0u64;
    for t in tasks {
        let (status, v) = t.await.unwrap();
        match status {
            StatusCode::OK => ok += 1,
            StatusCode::SERVICE_UNAVAILABLE => {
                assert_eq!(v["kind"], "queue_full");
                shed += 1;
            }
            other => panic!("{other}: {v}"),
        }
    }
    assert!(ok >= 1 && shed >= 1, "ok {ok}, shed {shed}");
    assert_eq!(ok + shed, 8);
    assert_eq!((count(&s, "ok"), count(&s, "queue_full")), (ok, shed));
}

/// Every operation of `/openapi.json`, against the real router: each is served (neither the
/// fallback's 404 nor a 405) and answers one of its documented statuses, and every other
/// method on a documented path is refused with 405.
#[tokio::test]
async fn every_documented_operation_is_served_and_no_undocumented_method() {
    let s = service(fake(), EngineConfig::default());
    let get = |uri: &str| Request::get(uri).body(Body::empty()).unwrap();
    let (status, doc) = send(&s, get("/openapi.json")).await;
    assert_eq!(status, StatusCode::OK);
    let (status, unrouted) = send(&s, get("/no/such/route")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 15, "{paths:?}");
    for (path, item) in paths {
        let uri = path.replace("{name}", "nope");
        for method in ["get", "post", "put", "delete", "patch"] {
            let req = Request::builder()
                .method(method.to_uppercase().as_str())
                .uri(&uri)
                .header(header::CONTENT_TYPE, OCTETS)
                .body(Body::from(cluster()))
                .unwrap();
            let (status, v) = send(&s, req).await;
            let what = format!("{method} {path}: {status} {v}");
            match item.get(method) {
                Some(op) => {
                    assert_ne!(status, StatusCode::METHOD_NOT_ALLOWED, "{what}");
                    assert!(status != StatusCode::NOT_FOUND || v != unrouted, "{what}");
                    let documented = &op["responses"][status.as_str()];
                    assert!(documented.is_object(), "{what}: status not documented");
                }
                None => assert_eq!(status, StatusCode::METHOD_NOT_ALLOWED, "{what}"),
            }
        }
    }
}
