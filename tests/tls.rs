//! TLS on both ports (issue 13, item 6) against real clients: reqwest over rustls for
//! HTTPS (`/v1/detect` on a real frame, the WebSocket-free routes) and tonic's TLS
//! channel for gRPC, with a self-signed certificate made for the test. A client that
//! does not trust the certificate, or speaks plain HTTP to the TLS port, gets no answer
//! and the server goes on serving. A certificate reload (what SIGHUP runs) serves the
//! renewed certificate on both ports without a restart; a broken file changes nothing.

mod common;

use common::{Server, Setup, frame, request};
use complex_yolo::grpc::{GrpcConfig, pb};
use complex_yolo::http::HttpConfig;
use complex_yolo::tls::{TlsFiles, TlsIdentity};
use pb::detector_client::DetectorClient;
use std::net::SocketAddr;
use std::time::Duration;

/// Writes a new self-signed certificate for `localhost` and its key into `dir`; returns
/// the files and the certificate's PEM (to trust it).
fn write_certificate(dir: &std::path::Path) -> (TlsFiles, String) {
    let generated = rcgen::generate_simple_self_signed(vec!["localhost".into()]).unwrap();
    let files = TlsFiles {
        cert: dir.join("cert.pem"),
        key: dir.join("key.pem"),
    };
    std::fs::write(&files.cert, generated.cert.pem()).unwrap();
    std::fs::write(&files.key, generated.signing_key.serialize_pem()).unwrap();
    (files, generated.cert.pem())
}

/// A self-signed certificate for `localhost`: its identity and its PEM (to trust it).
fn identity(dir: &std::path::Path) -> (TlsIdentity, String) {
    let (files, pem) = write_certificate(dir);
    (files.load().unwrap(), pem)
}

/// The served stack over `base` with `tls` on both ports.
async fn tls_server(tls: &TlsIdentity, base: Setup) -> Server {
    Server::start(Setup {
        http: HttpConfig {
            tls: Some(tls.clone()),
            ..HttpConfig::default()
        },
        grpc: GrpcConfig {
            tls: Some(tls.clone()),
            ..GrpcConfig::default()
        },
        ..base
    })
    .await
}

/// A gRPC health check over TLS trusting only `ca`: whether the server answered.
async fn grpc_answers(ca: &str, addr: SocketAddr) -> bool {
    let Ok(channel) =
        tonic::transport::Channel::from_shared(format!("https://localhost:{}", addr.port()))
            .unwrap()
            .tls_config(
                tonic::transport::ClientTlsConfig::new()
                    .ca_certificate(tonic::transport::Certificate::from_pem(ca))
                    .domain_name("localhost"),
            )
    else {
        return false;
    };
    let Ok(channel) = channel
        .connect_timeout(Duration::from_secs(10))
        .connect()
        .await
    else {
        return false;
    };
    tonic_health::pb::health_client::HealthClient::new(channel)
        .check(tonic_health::pb::HealthCheckRequest::default())
        .await
        .is_ok()
}

/// An HTTPS `/healthz` trusting only `ca` on a new connection: whether it answered 200.
async fn https_answers(ca: &str, addr: SocketAddr) -> bool {
    let url = format!("https://localhost:{}/healthz", addr.port());
    https_client(Some(ca), addr)
        .get(url)
        .send()
        .await
        .is_ok_and(|r| r.status() == 200)
}

/// An HTTPS client that trusts `ca` (or nothing but the system's when `None`) and finds
/// `localhost` at `addr`.
fn https_client(ca: Option<&str>, addr: SocketAddr) -> reqwest::Client {
    let mut b = reqwest::Client::builder()
        .https_only(true)
        .resolve("localhost", addr)
        .timeout(Duration::from_secs(30));
    if let Some(ca) = ca {
        b = b.add_root_certificate(reqwest::Certificate::from_pem(ca.as_bytes()).unwrap());
    }
    b.build().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn https_and_grpc_over_tls_answer_real_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (tls, ca) = identity(dir.path());
    let s = tls_server(&tls, Setup::default()).await;
    let url = |p: &str| format!("https://localhost:{}{p}", s.addr.port());

    // HTTPS: a real frame, answered with detections, several on one connection.
    let c = https_client(Some(&ca), s.addr);
    for i in 0..3 {
        let r = c
            .post(url("/v1/detect"))
            .header("content-type", "application/octet-stream")
            .body(frame(i))
            .send()
            .await
            .expect("HTTPS request");
        assert_eq!(r.status(), 200);
        let v: serde_json::Value = r.json().await.unwrap();
        assert_eq!(v["counts"]["points_in"], frame(i).len() / 16, "{v}");
        assert!(v["detections"].is_array(), "{v}");
    }
    let r = c.get(url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);

    // A client that does not trust the certificate gets no answer.
    let untrusting = https_client(None, s.addr);
    let err = untrusting.get(url("/healthz")).send().await.unwrap_err();
    assert!(err.is_connect() || err.is_request(), "{err:?}");
    // Nor does plain HTTP on the TLS port.
    let plain = reqwest::Client::new()
        .get(format!("http://{}/healthz", s.addr))
        .timeout(Duration::from_secs(30))
        .send()
        .await;
    assert!(
        plain.as_ref().map_or(true, |r| r.status() != 200),
        "plain HTTP was served on the TLS port: {plain:?}"
    );
    // And the server still serves.
    assert_eq!(c.get(url("/healthz")).send().await.unwrap().status(), 200);

    // gRPC over TLS with tonic's client.
    let channel =
        tonic::transport::Channel::from_shared(format!("https://localhost:{}", s.grpc_addr.port()))
            .unwrap()
            .tls_config(
                tonic::transport::ClientTlsConfig::new()
                    .ca_certificate(tonic::transport::Certificate::from_pem(&ca))
                    .domain_name("localhost"),
            )
            .unwrap();
    // (`localhost` may resolve to ::1 first; the connector then tries 127.0.0.1.)
    let channel = channel.connect().await.expect("gRPC TLS channel");
    let mut grpc = DetectorClient::new(channel);
    let answer = grpc
        .detect(request(frame(0), "tls"))
        .await
        .expect("gRPC Detect over TLS")
        .into_inner();
    assert_eq!(answer.frame_id, "tls");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reloaded_certificate_serves_both_ports_without_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let (tls, old) = identity(dir.path());
    // Certificates only (health checks): the deterministic fake backend, no model.
    let s = tls_server(&tls, Setup::fake()).await;
    assert!(https_answers(&old, s.addr).await);
    assert!(grpc_answers(&old, s.grpc_addr).await);
    // A connection opened before the reload keeps working after it.
    let kept = https_client(Some(&old), s.addr);
    let url = format!("https://localhost:{}/healthz", s.addr.port());
    assert_eq!(kept.get(&url).send().await.unwrap().status(), 200);

    // A renewed pair on disk is not served until the reload.
    let (_, new) = write_certificate(dir.path());
    assert!(!https_answers(&new, s.addr).await);
    tls.reload().expect("the renewed pair loads");
    assert!(
        https_answers(&new, s.addr).await,
        "HTTPS serves the renewed certificate"
    );
    assert!(
        grpc_answers(&new, s.grpc_addr).await,
        "gRPC serves the renewed certificate"
    );
    assert!(
        !https_answers(&old, s.addr).await,
        "the old certificate is gone"
    );
    assert!(!grpc_answers(&old, s.grpc_addr).await);
    assert_eq!(kept.get(&url).send().await.unwrap().status(), 200);

    // A broken file is refused and the renewed certificate keeps serving.
    std::fs::write(dir.path().join("key.pem"), "not a key").unwrap();
    assert!(tls.reload().is_err());
    assert!(https_answers(&new, s.addr).await);
    assert!(grpc_answers(&new, s.grpc_addr).await);
    s.stop().await;
}
