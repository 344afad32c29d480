//! TLS on both ports (issue 13, item 6) against real clients: reqwest over rustls for
//! HTTPS (`/v1/detect` on a real frame, the WebSocket-free routes) and tonic's TLS
//! channel for gRPC, with a self-signed certificate made for the test. A client that
//! does not trust the certificate, or speaks plain HTTP to the TLS port, gets no answer
//! and the server goes on serving. A certificate reload (what SIGHUP runs) serves the
//! renewed certificate on both ports without a restart; a broken file changes nothing.
//! A refusal answered before the body is read (401, 413) reaches a raw client that writes
//! its whole request before it reads, over TLS and plain HTTP (issue 26, item 7).

mod common;

use common::hostile::{RawResponse, SOON, cycled, post_head, read_response};
use common::{Server, Setup, frame, request};
use complex_yolo::auth::{KeySet, hash_key};
use complex_yolo::grpc::{GrpcConfig, pb};
use complex_yolo::http::HttpConfig;
use complex_yolo::tls::{TlsFiles, TlsIdentity};
use pb::detector_client::DetectorClient;
use rustls::pki_types::pem::PemObject;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, BufReader};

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

/// A raw TLS connection to `addr` trusting only `ca`, as `localhost`.
async fn tls_connect(
    ca: &str,
    addr: SocketAddr,
) -> tokio_rustls::client::TlsStream<tokio::net::TcpStream> {
    let mut roots = rustls::RootCertStore::empty();
    roots
        .add(rustls::pki_types::CertificateDer::from_pem_slice(ca.as_bytes()).unwrap())
        .unwrap();
    // ring, as the server's (deprecated by rustls for lacking post-quantum key exchange).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    tokio_rustls::TlsConnector::from(Arc::new(config))
        .connect(name, tcp)
        .await
        .expect("TLS handshake")
}

/// What a client that sends first (Python `requests`, most embedded HTTP stacks) sees:
/// writes `head` and all of `body`, and only then reads the answer. `Err` says where it
/// failed.
async fn send_first<S: AsyncRead + AsyncWrite + Unpin>(
    mut stream: S,
    head: &str,
    body: &[u8],
) -> Result<RawResponse, String> {
    let sent = async {
        stream.write_all(head.as_bytes()).await?;
        stream.write_all(body).await?;
        stream.flush().await
    };
    tokio::time::timeout(SOON, sent)
        .await
        .map_err(|_| "the body was not taken in time".to_string())?
        .map_err(|e| format!("sending the body failed: {e}"))?;
    let mut rd = BufReader::new(stream);
    tokio::time::timeout(SOON, read_response(&mut rd))
        .await
        .map_err(|_| "no answer in time".to_string())?
        .map_err(|e| format!("reading the answer failed: {e}"))?
        .ok_or_else(|| "the connection closed without an answer".to_string())
}

/// The key file of one detect client with `key`.
fn one_key(dir: &std::path::Path, key: &str) -> Arc<KeySet> {
    let path = dir.join("keys.yaml");
    let text = format!(
        "keys:\n  - name: ingest\n    role: detect\n    sha256: {}\n",
        hash_key(key)
    );
    std::fs::write(&path, text).unwrap();
    Arc::new(KeySet::load(&path).unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refusals_reach_a_client_that_sends_its_whole_body_first() {
    const KEY: &str = "ingest-5d1c7a9e3b2f4e68";
    let dir = tempfile::tempdir().unwrap();
    let (tls, ca) = identity(dir.path());
    let keys = one_key(dir.path(), KEY);
    let with_keys = Setup {
        auth: Some(keys),
        ..Setup::fake()
    };
    let https = tls_server(&tls, with_keys.clone()).await;
    let http = Server::start(with_keys).await;
    // A real 1.9 MB frame without a key (the case), and 9 MiB with one: more than
    // the 8 MiB body limit, answered once the limit is read.
    let big = frame(0);
    assert!(big.len() > 1_800_000);
    let too_big = cycled((9 << 20) / 16);
    let keyed = |len: usize| {
        post_head("/v1/detect", len).replace("\r\n\r\n", &format!("\r\nx-api-key: {KEY}\r\n\r\n"))
    };
    let cases = [
        (
            "no key",
            post_head("/v1/detect", big.len()),
            &big,
            401,
            "unauthorized",
        ),
        (
            "over the limit",
            keyed(too_big.len()),
            &too_big,
            413,
            "too_large",
        ),
    ];
    for (what, head, body, status, kind) in cases {
        for tls in [true, false] {
            let answer = match tls {
                true => send_first(tls_connect(&ca, https.addr).await, &head, body).await,
                false => {
                    let tcp = tokio::net::TcpStream::connect(http.addr).await.unwrap();
                    send_first(tcp, &head, body).await
                }
            };
            let answer = answer.unwrap_or_else(|e| panic!("{what} (TLS {tls}): {e}"));
            assert_eq!(answer.status, status, "{what} (TLS {tls})");
            assert_eq!(answer.json()["kind"], kind, "{what} (TLS {tls})");
        }
    }
    // The same request with its key is served, on the same terms.
    let ok = send_first(tls_connect(&ca, https.addr).await, &keyed(big.len()), &big).await;
    assert_eq!(ok.unwrap().status, 200);

    https.stop().await;
    http.stop().await;
}

/// Writes `chunk` every `pause` until a write fails: how long that took, or `None` if
/// the writes still went through after `within`.
async fn writes_until_refused(
    tcp: &mut tokio::net::TcpStream,
    chunk: &[u8],
    pause: Duration,
    within: Duration,
) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < within {
        if tcp.write_all(chunk).await.is_err() {
            return Some(start.elapsed());
        }
        tokio::time::sleep(pause).await;
    }
    None
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_body_is_read_for_a_bounded_time_and_size() {
    // 1 MiB of body at most, bytes 300 ms apart at most: the server discards a refused
    // body for 5 × 300 ms at most.
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(Setup {
        auth: Some(one_key(dir.path(), "ingest-5d1c7a9e3b2f4e68")),
        http: HttpConfig {
            body_limit: 1 << 20,
            body_timeout: Duration::from_millis(300),
            ..HttpConfig::default()
        },
        ..Setup::fake()
    })
    .await;
    let head = |len: usize| post_head("/v1/detect", len);
    let answered = |tcp: tokio::net::TcpStream| async {
        let mut rd = BufReader::new(tcp);
        let answer = tokio::time::timeout(SOON, read_response(&mut rd)).await;
        let answer = answer.unwrap().unwrap().expect("an answer");
        assert_eq!(answer.status, 401);
        rd.into_inner()
    };

    // Far more than the body limit: not all of it is read.
    let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(head(64 << 20).as_bytes()).await.unwrap();
    let sent = writes_until_refused(&mut tcp, &[0; 1 << 20], Duration::ZERO, SOON).await;
    assert!(sent.is_some(), "64 MiB of a refused body were read");

    // A pause longer than the body timeout ends the reading before the time limit would.
    let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(head(1000).as_bytes()).await.unwrap();
    let mut tcp = answered(tcp).await;
    tokio::time::sleep(Duration::from_millis(600)).await;
    let after_pause =
        writes_until_refused(&mut tcp, &[0; 10], Duration::from_millis(50), SOON).await;
    let after_pause = after_pause.expect("read on after a pause");
    assert!(after_pause < Duration::from_millis(600), "{after_pause:?}");

    // A body that trickles in is read for a bounded time in all.
    let mut tcp = tokio::net::TcpStream::connect(s.addr).await.unwrap();
    tcp.write_all(head(1000).as_bytes()).await.unwrap();
    let trickled = writes_until_refused(&mut tcp, &[0; 1], Duration::from_millis(100), SOON).await;
    let trickled = trickled.expect("a trickling body was read for a minute");
    assert!(trickled >= Duration::from_millis(1000), "{trickled:?}");
    s.stop().await;
}
