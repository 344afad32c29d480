//! Helpers of the hostile-input tests (`tests/hostile.rs`, `tests/hostile_clients.rs`):
//! raw frames, checked answers, frame counters, a liveness check, and a hand-written
//! HTTP/1.1 reader for raw-socket clients.

use super::{Server, client, frame, json, post_frame};
use complex_yolo::metrics::Metrics;
use complex_yolo::pointcloud::Point;
use serde_json::Value;
use std::time::Duration;
use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncReadExt};

/// Generous bound for anything that must happen "soon" on a busy 2-core machine.
pub const SOON: Duration = Duration::from_secs(60);

/// Points as a raw little-endian frame.
pub fn raw(points: &[Point]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| [p.x, p.y, p.z, p.r])
        .flat_map(f32::to_le_bytes)
        .collect()
}

/// The points of a raw frame.
pub fn points(bytes: &[u8]) -> Vec<Point> {
    bytes
        .chunks_exact(16)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap());
            Point::new(f(0), f(4), f(8), f(12))
        })
        .collect()
}

/// `n` points cycled from KITTI frame 1.
pub fn cycled(n: usize) -> Vec<u8> {
    frame(1).into_iter().cycle().take(n * 16).collect()
}

/// Asserts a JSON error answer of `status` and `kind`; returns its message.
pub async fn expect_error(r: reqwest::Response, status: u16, kind: &str) -> String {
    let v = super::expect_error(r, status, kind).await;
    v["error"].as_str().unwrap_or_default().to_string()
}

/// A 200 detection answer as JSON, checked for sane numbers.
pub async fn expect_ok(r: reqwest::Response) -> Value {
    let status = r.status();
    let v = json(r).await;
    assert_eq!(status, 200, "{v}");
    for d in v["detections"].as_array().expect("detections") {
        for k in ["score", "x", "y", "z", "l", "w", "h", "yaw"] {
            let x = d[k].as_f64().unwrap_or(f64::NAN);
            assert!(x.is_finite(), "{k} is not a finite number in {d}");
        }
        let score = d["score"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&score), "{d}");
    }
    v
}

/// `cyolo_frames_total{transport="http", outcome}`, 0 if absent.
pub fn frames_total(metrics: &Metrics, transport: &str, outcome: &str) -> u64 {
    let want = format!("cyolo_frames_total{{outcome=\"{outcome}\",transport=\"{transport}\"}} ");
    metrics
        .render()
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix(want.as_str())?.parse().ok())
        .unwrap_or(0)
}

/// The server still answers a real frame and `/healthz`.
pub async fn assert_alive(s: &Server) {
    let c = client();
    let bytes = frame(0);
    let v = expect_ok(post_frame(&c, s, "", bytes.clone()).await).await;
    assert_eq!(v["counts"]["points_in"], bytes.len() / 16);
    let r = c.get(s.url("/healthz")).send().await.expect("healthz");
    assert_eq!(r.status(), 200);
}

/// One HTTP/1.1 answer read off a raw socket.
#[derive(Debug)]
pub struct RawResponse {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl RawResponse {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }
}

/// Reads one answer (`Content-Length` or chunked body); `None` at a clean EOF before it.
pub async fn read_response<R: AsyncBufRead + Unpin>(
    r: &mut R,
) -> std::io::Result<Option<RawResponse>> {
    let mut line = String::new();
    if r.read_line(&mut line).await? == 0 {
        return Ok(None);
    }
    let status = line
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not a status line: {line:?}"));
    let mut headers = Vec::new();
    loop {
        line.clear();
        r.read_line(&mut line).await?;
        let l = line.trim_end();
        if l.is_empty() {
            break;
        }
        let (k, v) = l.split_once(':').expect("header line");
        headers.push((k.trim().to_string(), v.trim().to_string()));
    }
    let mut resp = RawResponse {
        status,
        headers,
        body: Vec::new(),
    };
    if let Some(n) = resp.header("content-length") {
        let mut body = vec![0; n.parse().unwrap()];
        r.read_exact(&mut body).await?;
        resp.body = body;
    } else if resp
        .header("transfer-encoding")
        .is_some_and(|t| t.contains("chunked"))
    {
        loop {
            line.clear();
            r.read_line(&mut line).await?;
            let n = usize::from_str_radix(line.trim(), 16).expect("chunk size");
            let mut chunk = vec![0; n + 2];
            r.read_exact(&mut chunk).await?;
            if n == 0 {
                break;
            }
            resp.body.extend_from_slice(&chunk[..n]);
        }
    }
    Ok(Some(resp))
}

/// The next answer on `rd`: panics with `what` when none comes within [`SOON`], and when
/// the connection fails or closes first.
pub async fn next_answer<R: AsyncBufRead + Unpin>(rd: &mut R, what: &str) -> RawResponse {
    tokio::time::timeout(SOON, read_response(rd))
        .await
        .unwrap_or_else(|_| panic!("{what}: no answer within {SOON:?}"))
        .expect("read")
        .expect("an answer")
}

/// Request head of a frame POST with `content_length`.
pub fn post_head(path: &str, content_length: usize) -> String {
    format!(
        "POST {path} HTTP/1.1\r\nHost: localhost\r\n\
         Content-Type: application/octet-stream\r\nContent-Length: {content_length}\r\n\r\n"
    )
}
