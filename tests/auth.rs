//! API keys end to end (`cyolo serve --api-key-file`): the served stack over the
//! deterministic fake backend with a key file read from disk, real HTTP, WebSocket and tonic
//! clients; what needs a key, what stays open, 401 / 403 / UNAUTHENTICATED, and the
//! per-client counters.

mod common;

use axum::body::Body;
use common::{Server, Setup, client, expect_error, frame, json, metrics_text};
use complex_yolo::auth::{KeySet, hash_key};
use complex_yolo::engine::WorkerBackend;
use complex_yolo::engine::fake::{self, FakeBackend};
use complex_yolo::grpc::pb;
use complex_yolo::http::HttpConfig;
use complex_yolo::service::{Service, ServiceConfig};
use pb::detector_client::DetectorClient;
use serde_json::Value;
use std::sync::Arc;
use std::time::Duration;
use tonic::Code;
use tower::ServiceExt;

/// The `ingest` client's key (role detect).
const DETECT_KEY: &str = "ingest-7f3a9c1e5b2d4f60";
/// The `ops` client's key (role admin).
const ADMIN_KEY: &str = "ops-0c8e2a4b6d1f3e57";

/// The clients, as an operator writes them: digests from `hash_key`, YAML on disk.
fn keys(dir: &tempfile::TempDir) -> Arc<KeySet> {
    let path = dir.path().join("keys.yaml");
    let text = format!(
        "# who may call the detector\nkeys:\n  - name: ingest\n    role: detect\n    sha256: {}\n  \
         - name: ops\n    role: admin\n    sha256: {}\n",
        hash_key(DETECT_KEY),
        hash_key(ADMIN_KEY)
    );
    std::fs::write(&path, text).unwrap();
    Arc::new(KeySet::load(&path).expect("the key file loads"))
}

fn setup(keys: Arc<KeySet>, protect_metrics: bool) -> Setup {
    Setup {
        auth: Some(keys),
        http: HttpConfig {
            protect_metrics,
            ..HttpConfig::default()
        },
        sensors: vec!["pole=udp://127.0.0.1:0,type=hdl-32e".parse().unwrap()],
        ..Setup::fake()
    }
}

/// Checks a refusal: status, the JSON error body of `kind`, and the challenge on 401.
async fn refused(r: reqwest::Response, status: u16, kind: &str) {
    assert_eq!(r.status().as_u16(), status, "{}", r.url());
    let challenge = r
        .headers()
        .get("www-authenticate")
        .map(|v| v.to_str().unwrap().to_string());
    if status == 401 {
        assert!(
            challenge
                .as_deref()
                .is_some_and(|c| c.starts_with("Bearer")),
            "{challenge:?}"
        );
    } else {
        assert_eq!(challenge, None);
    }
    expect_error(r, status, kind).await;
}

/// The value of the series `cyolo_auth_requests_total{client, outcome, transport}`.
fn auth_count(text: &str, client: &str, transport: &str, outcome: &str) -> Option<u64> {
    let series = format!(
        "cyolo_auth_requests_total{{client=\"{client}\",outcome=\"{outcome}\",transport=\"{transport}\"}} "
    );
    text.lines()
        .find_map(|l| l.strip_prefix(series.as_str())?.parse().ok())
}

fn detect(c: &reqwest::Client, s: &Server) -> reqwest::RequestBuilder {
    c.post(s.url("/v1/detect"))
        .header("content-type", "application/octet-stream")
        .body(frame(0))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_requests_need_a_key_of_the_right_role() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(setup(keys(&dir), false)).await;
    let c = client();

    // Open without a key: health, readiness, the viewer, metrics.
    for path in [
        "/healthz",
        "/readyz",
        "/",
        "/viewer.js",
        "/viewer.css",
        "/metrics",
    ] {
        let r = c.get(s.url(path)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    let m = metrics_text(&c, &s).await;
    // Every configured client's series exist at zero from the start.
    for t in ["http", "grpc"] {
        for client in ["ingest", "ops"] {
            assert_eq!(
                auth_count(&m, client, t, "ok"),
                Some(0),
                "{client} {t}\n{m}"
            );
            assert_eq!(
                auth_count(&m, client, t, "forbidden"),
                Some(0),
                "{client} {t}"
            );
        }
        assert_eq!(auth_count(&m, "-", t, "unauthorized"), Some(0), "{t}");
    }

    // No key, a wrong key, a key one byte off: 401 with the challenge.
    refused(detect(&c, &s).send().await.unwrap(), 401, "unauthorized").await;
    let wrong = detect(&c, &s)
        .bearer_auth("not-a-key")
        .send()
        .await
        .unwrap();
    refused(wrong, 401, "unauthorized").await;
    let mut near = DETECT_KEY.to_string();
    near.pop();
    near.push('1');
    let near = detect(&c, &s)
        .header("x-api-key", near)
        .send()
        .await
        .unwrap();
    refused(near, 401, "unauthorized").await;
    let basic = detect(&c, &s)
        .basic_auth("ingest", Some(DETECT_KEY))
        .send()
        .await
        .unwrap();
    refused(basic, 401, "unauthorized").await;
    // Unknown routes are not told apart from known ones without a key.
    refused(
        c.get(s.url("/nope")).send().await.unwrap(),
        401,
        "unauthorized",
    )
    .await;

    // The detect key: detect (bearer or x-api-key), render, the read-only routes.
    let r = detect(&c, &s).bearer_auth(DETECT_KEY).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(json(r).await["detections"].is_array());
    let r = detect(&c, &s)
        .header("x-api-key", DETECT_KEY)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = c
        .post(s.url("/v1/render"))
        .bearer_auth(DETECT_KEY)
        .header("content-type", "application/octet-stream")
        .body(frame(1))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    for path in ["/v1/model", "/v1/sensors", "/openapi.json"] {
        let r = c
            .get(s.url(path))
            .bearer_auth(DETECT_KEY)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    let r = c
        .get(s.url("/nope"))
        .bearer_auth(DETECT_KEY)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    // `?key=` on GET /v1/sensors* only.
    let r = c
        .get(s.url(&format!("/v1/sensors?key={DETECT_KEY}")))
        .send()
        .await
        .unwrap();
    assert_eq!(json(r).await["sensors"][0]["name"], "pole");
    let r = c
        .get(s.url(&format!("/v1/model?key={DETECT_KEY}")))
        .send()
        .await
        .unwrap();
    refused(r, 401, "unauthorized").await;

    // The WebSocket stream takes the key as a query parameter.
    let ws = |q: &str| format!("ws://{}/v1/sensors/pole/stream{q}", s.addr);
    match tokio_tungstenite::connect_async(ws("")).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 401),
        other => panic!("expected 401, got {other:?}"),
    }
    let (socket, resp) =
        tokio_tungstenite::connect_async(ws(&format!("?points=10&key={DETECT_KEY}")))
            .await
            .expect("the stream opens with ?key=");
    assert_eq!(resp.status(), 101);
    drop(socket);

    // Admin-only routes: 403 for the detect key, the list for the admin key.
    let r = c
        .get(s.url("/v1/admin/keys"))
        .bearer_auth(DETECT_KEY)
        .send()
        .await
        .unwrap();
    refused(r, 403, "forbidden").await;
    refused(
        c.get(s.url("/v1/admin/keys")).send().await.unwrap(),
        401,
        "unauthorized",
    )
    .await;
    let r = c
        .get(s.url("/v1/admin/keys"))
        .bearer_auth(ADMIN_KEY)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let text = r.text().await.unwrap();
    assert!(
        !text.contains(&hash_key(DETECT_KEY)) && !text.contains(DETECT_KEY),
        "{text}"
    );
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["enabled"], true);
    assert_eq!(
        v["clients"],
        serde_json::json!([{ "name": "ingest", "role": "detect" }, { "name": "ops", "role": "admin" }])
    );
    // The admin key may call everything.
    let r = detect(&c, &s).bearer_auth(ADMIN_KEY).send().await.unwrap();
    assert_eq!(r.status(), 200);

    // Every checked request was counted once, under its client.
    let m = metrics_text(&c, &s).await;
    // detect ×2, render, model, sensors, openapi, /nope, ?key= sensors, WebSocket.
    assert_eq!(auth_count(&m, "ingest", "http", "ok"), Some(9), "{m}");
    assert_eq!(auth_count(&m, "ingest", "http", "forbidden"), Some(1));
    assert_eq!(auth_count(&m, "ops", "http", "ok"), Some(2));
    // no key, wrong, near, basic, /nope, ?key= on /v1/model, the WebSocket, admin.
    assert_eq!(auth_count(&m, "-", "http", "unauthorized"), Some(8));
    assert_eq!(auth_count(&m, "ingest", "grpc", "ok"), Some(0));
    // Refusals are no frames.
    assert!(m.contains("cyolo_frames_total{outcome=\"unauthorized\",transport=\"http\"} 0"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protected_metrics_need_a_key() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(setup(keys(&dir), true)).await;
    let c = client();
    refused(
        c.get(s.url("/metrics")).send().await.unwrap(),
        401,
        "unauthorized",
    )
    .await;
    for path in ["/healthz", "/readyz", "/"] {
        assert_eq!(
            c.get(s.url(path)).send().await.unwrap().status(),
            200,
            "{path}"
        );
    }
    let r = c
        .get(s.url("/metrics"))
        .bearer_auth(DETECT_KEY)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let m = r.text().await.unwrap();
    // This scrape is counted before it renders.
    assert_eq!(auth_count(&m, "ingest", "http", "ok"), Some(1), "{m}");
    assert_eq!(auth_count(&m, "-", "http", "unauthorized"), Some(1));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_calls_need_a_key_and_health_stays_open() {
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};

    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(setup(keys(&dir), false)).await;
    let channel = tonic::transport::Channel::from_shared(format!("http://{}", s.grpc_addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut c = DetectorClient::new(channel.clone());
    let request = || pb::DetectRequest {
        points: frame(0).into(),
        frame_id: "f1".into(),
        ..Default::default()
    };
    let with = |name: &'static str, value: String| {
        let mut r = tonic::Request::new(request());
        r.metadata_mut().insert(name, value.parse().unwrap());
        r
    };

    let e = c.detect(request()).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let e = c
        .detect(with("authorization", "Bearer nope".into()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let e = c.get_model(pb::GetModelRequest {}).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let e = c
        .subscribe(pb::SubscribeRequest {
            sensor: "pole".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);

    let r = c
        .detect(with("authorization", format!("Bearer {DETECT_KEY}")))
        .await
        .expect("the detect key is let in")
        .into_inner();
    assert_eq!(r.frame_id, "f1");
    let r = c
        .detect(with("x-api-key", ADMIN_KEY.into()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.frame_id, "f1");
    let mut model = tonic::Request::new(pb::GetModelRequest {});
    model
        .metadata_mut()
        .insert("x-api-key", DETECT_KEY.parse().unwrap());
    c.get_model(model).await.expect("GetModel with a key");

    // Health needs no key.
    let mut health = HealthClient::new(channel);
    health
        .check(HealthCheckRequest {
            service: String::new(),
        })
        .await
        .expect("health answers without a key");

    let m = s.metrics.render().unwrap();
    assert_eq!(auth_count(&m, "ingest", "grpc", "ok"), Some(2), "{m}");
    assert_eq!(auth_count(&m, "ops", "grpc", "ok"), Some(1));
    assert_eq!(auth_count(&m, "-", "grpc", "unauthorized"), Some(4));
    s.stop().await;
}

#[tokio::test]
async fn without_keys_nothing_changes() {
    let config = ServiceConfig::default();
    let backend = FakeBackend::new(fake::meta(64, 128, &[8, 16]));
    let s = Service::from_backends(vec![Box::new(backend) as WorkerBackend], config).unwrap();
    assert!(s.wait_ready(Duration::from_secs(10)));
    for path in ["/v1/model", "/metrics", "/v1/admin/keys"] {
        let req = axum::http::Request::get(path).body(Body::empty()).unwrap();
        let resp = s.router().oneshot(req).await.unwrap();
        let status = resp.status();
        let body = axum::body::to_bytes(resp.into_body(), 1 << 20)
            .await
            .unwrap();
        if path == "/v1/admin/keys" {
            // Safe by default: without keys (and without an admin listener) the admin
            // routes are off (tests/admin.rs).
            assert_eq!(status, 403, "{path}");
            let v: Value = serde_json::from_slice(&body).unwrap();
            assert_eq!(v["kind"], "forbidden", "{v}");
            continue;
        }
        assert_eq!(status, 200, "{path}");
        if path == "/metrics" {
            let text = String::from_utf8(body.to_vec()).unwrap();
            assert!(!text.contains("cyolo_auth_requests_total"), "{text}");
        }
    }
}

#[test]
fn a_bad_key_file_names_the_file_and_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("keys.txt");
    let text = format!(
        "ingest detect {}\nops admin {ADMIN_KEY}\n",
        hash_key(DETECT_KEY)
    );
    std::fs::write(&path, text).unwrap();
    let e = KeySet::load(&path).unwrap_err().to_string();
    assert!(e.contains(&path.display().to_string()), "{e}");
    assert!(e.contains("line 2"), "{e}");
    assert!(e.contains("cyolo hash-key"), "{e}");
}
