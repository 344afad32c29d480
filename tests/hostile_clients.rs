//! Broken clients against the served stack of `cyolo serve` (over the deterministic fake
//! backend, real pipeline and sockets). Raw-socket clients (hand-written HTTP/1.1 over `tokio::net::TcpStream`)
//! play the clients no HTTP library would be: bodies cut short, stalled bodies and
//! headers, pipelined requests read slowly, invalid header bytes. Each gets its precise
//! answer, or is dropped after its timeout, and the server goes on answering good frames
//! and `/healthz`. Other hostile inputs are in `tests/hostile.rs`.

mod common;

use common::hostile::*;
use common::{Server, Setup, frame};
use complex_yolo::http::HttpConfig;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

// ---------------------------------------------------------------- broken clients

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_cut_short_is_not_a_frame() {
    let s = Server::start(Setup::fake()).await;
    let ok_before = frames_total(&s.metrics, "http", "ok");
    for close_write_only in [false, true] {
        let mut stream = TcpStream::connect(s.addr).await.unwrap();
        stream
            .write_all(post_head("/v1/detect", 1_000_000).as_bytes())
            .await
            .unwrap();
        stream.write_all(&cycled(100)[..100]).await.unwrap();
        if close_write_only {
            // Half-close: the server sees the end of the body, then may answer.
            stream.shutdown().await.unwrap();
            let mut rd = BufReader::new(stream);
            let answer = tokio::time::timeout(SOON, read_response(&mut rd))
                .await
                .expect("the server answers or closes");
            // Either closed without an answer, or refused as a bad frame.
            if let Ok(Some(r)) = answer {
                assert_eq!(r.status, 400, "{r:?}");
                assert_eq!(r.json()["kind"], "bad_frame");
            }
        } else {
            drop(stream);
        }
    }
    // Whatever the server made of them (refused as `bad_frame`, or dropped with the
    // connection), no frame was answered and it goes on serving.
    assert_alive(&s).await;
    assert_eq!(frames_total(&s.metrics, "http", "ok"), ok_before + 1);
    assert!(frames_total(&s.metrics, "http", "bad_frame") <= 2);
    s.stop().await;
}

/// Body read timeout of the stalled-client tests.
const BODY_TIMEOUT: Duration = Duration::from_millis(300);

fn short_body_timeout() -> Setup {
    Setup {
        http: HttpConfig {
            body_timeout: BODY_TIMEOUT,
            ..HttpConfig::default()
        },
        ..Setup::fake()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_body_is_refused_after_the_body_timeout() {
    let s = Server::start(short_body_timeout()).await;
    // Stalled clients on both frame routes: headers and a few bytes, or headers only.
    let mut stalled = Vec::new();
    for (path, sent) in [("/v1/detect", 10), ("/v1/render", 0), ("/v1/detect", 0)] {
        let mut stream = TcpStream::connect(s.addr).await.unwrap();
        stream
            .write_all(post_head(path, 1000).as_bytes())
            .await
            .unwrap();
        stream.write_all(&vec![0u8; sent]).await.unwrap();
        stalled.push((Instant::now(), stream));
    }
    // Others are served meanwhile.
    assert_alive(&s).await;
    for (sent_at, stream) in stalled {
        let mut rd = BufReader::new(stream);
        let r = next_answer(&mut rd, "a stalled body is not waited for forever").await;
        assert!(
            sent_at.elapsed() >= BODY_TIMEOUT,
            "answered before the timeout"
        );
        assert_eq!(r.status, 400, "{r:?}");
        let v = r.json();
        assert_eq!(v["kind"], "bad_frame", "{v}");
        assert!(v["error"].as_str().unwrap().contains("timeout"), "{v}");
        // And the connection is closed: its body is abandoned.
        let mut rest = Vec::new();
        let n = tokio::time::timeout(SOON, rd.read_to_end(&mut rest))
            .await
            .expect("the connection is closed");
        assert!(n.is_err() || rest.is_empty(), "{rest:?}");
    }
    assert_eq!(frames_total(&s.metrics, "http", "bad_frame"), 3);
    // A body that keeps coming is not cut by the timeout, however long the whole takes:
    // the timeout is between chunks (sent here every BODY_TIMEOUT / 5).
    let bytes = frame(0);
    let mut stream = TcpStream::connect(s.addr).await.unwrap();
    stream
        .write_all(post_head("/v1/detect", bytes.len()).as_bytes())
        .await
        .unwrap();
    let started = Instant::now();
    for chunk in bytes.chunks(bytes.len() / 16 + 1) {
        stream.write_all(chunk).await.unwrap();
        stream.flush().await.unwrap();
        tokio::time::sleep(BODY_TIMEOUT / 5).await;
    }
    assert!(started.elapsed() > BODY_TIMEOUT * 2);
    let mut rd = BufReader::new(stream);
    let r = next_answer(&mut rd, "answered").await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.json()["counts"]["points_in"], bytes.len() / 16);
    assert_alive(&s).await;
    s.stop().await;
}

/// Header read timeout of the slow-loris test.
const HEADER_TIMEOUT: Duration = Duration::from_millis(400);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_headers_are_dropped_after_the_header_timeout() {
    let s = Server::start(Setup {
        http: HttpConfig {
            header_timeout: HEADER_TIMEOUT,
            ..HttpConfig::default()
        },
        ..Setup::fake()
    })
    .await;
    // Half a request head, one byte, nothing at all (slow-loris clients), and a
    // keep-alive connection that goes idle after one request.
    let mut stalled = Vec::new();
    // Each instant is taken before the server can start its timer (at the accept, or
    // at the end of the previous answer), so a close comes at least the timeout after it.
    for part in [&b"POST /v1/detect HTTP/1.1\r\nHost: local"[..], b"G", b""] {
        let opened = Instant::now();
        let mut stream = TcpStream::connect(s.addr).await.unwrap();
        stream.write_all(part).await.unwrap();
        stalled.push((opened, stream));
    }
    let mut idle = BufReader::new(TcpStream::connect(s.addr).await.unwrap());
    let asked = Instant::now();
    idle.get_mut()
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: local\r\n\r\n")
        .await
        .unwrap();
    let r = read_response(&mut idle).await.unwrap().expect("an answer");
    assert_eq!(r.status, 200);
    stalled.push((asked, idle.into_inner()));
    // Others are served meanwhile.
    assert_alive(&s).await;
    // Each is closed once the timeout has passed, without an answer.
    for (opened, mut stream) in stalled {
        let mut rest = Vec::new();
        let read = tokio::time::timeout(SOON, stream.read_to_end(&mut rest))
            .await
            .expect("a stalled head is not waited for forever");
        assert!(
            opened.elapsed() >= HEADER_TIMEOUT,
            "closed before the timeout"
        );
        assert!(
            read.is_err() || rest.is_empty() || rest.starts_with(b"HTTP/1.1 408"),
            "{rest:?}"
        );
    }
    // A head that arrives slowly but within the timeout is served.
    let mut stream = TcpStream::connect(s.addr).await.unwrap();
    let head = b"GET /healthz HTTP/1.1\r\nHost: local\r\n\r\n";
    for chunk in head.chunks(head.len() / 4 + 1) {
        stream.write_all(chunk).await.unwrap();
        tokio::time::sleep(HEADER_TIMEOUT / 8).await;
    }
    let mut rd = BufReader::new(stream);
    let r = next_answer(&mut rd, "answered").await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_alive(&s).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_reader_delays_only_itself() {
    let s = Server::start(Setup::fake()).await;
    // 20 pipelined requests for the largest static answers and a real frame's PNG,
    // with a small receive buffer, not read at first.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let stream = socket.connect(s.addr).await.unwrap();
    let (rd, mut wr) = stream.into_split();
    let writer = tokio::spawn(async move {
        for i in 0..20 {
            if i % 5 == 4 {
                let body = frame(0);
                wr.write_all(post_head("/v1/render", body.len()).as_bytes())
                    .await?;
                wr.write_all(&body).await?;
            } else {
                let path = if i % 2 == 0 {
                    "/viewer.js"
                } else {
                    "/openapi.json"
                };
                wr.write_all(format!("GET {path} HTTP/1.1\r\nHost: localhost\r\n\r\n").as_bytes())
                    .await?;
            }
        }
        std::io::Result::Ok(wr)
    });
    tokio::time::sleep(Duration::from_millis(500)).await;
    // Meanwhile, others are served.
    assert_alive(&s).await;
    // Now read, slowly: small reads with pauses.
    let mut rd = BufReader::with_capacity(1024, rd);
    let mut statuses = Vec::new();
    for _ in 0..20 {
        let r = next_answer(&mut rd, "answered").await;
        assert!(!r.body.is_empty());
        statuses.push(r.status);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(statuses, vec![200; 20]);
    let wr = writer.await.unwrap().expect("all requests written");
    drop(wr);
    // 4 renders and one frame of `assert_alive`.
    assert_eq!(frames_total(&s.metrics, "http", "ok"), 4 + 1);
    assert_alive(&s).await;
    s.stop().await;
}
