//! Step 4 of `cyolo bench`: HTTP `/v1/detect` end to end against the served stack, one
//! client one frame after another, then concurrent clients sharing the frames.

use super::{REQUEST_TIMEOUT, mean, median, ms, quantile};
use anyhow::{Context, bail};
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Latencies of one HTTP phase.
#[derive(Debug, Clone, Serialize)]
pub(super) struct HttpPhase {
    pub(super) clients: usize,
    pub(super) requests: usize,
    /// Requests not answered 200 (left out of the latencies).
    pub(super) failed: usize,
    pub(super) p50_ms: f64,
    pub(super) p99_ms: f64,
    pub(super) mean_ms: f64,
    pub(super) frames_per_s: f64,
}

/// Posts one frame; the latency in ms, or `None` when not answered 200.
pub(super) async fn post(client: &reqwest::Client, url: &str, body: bytes::Bytes) -> Option<f64> {
    let t = Instant::now();
    let r = client
        .post(url)
        .header("content-type", "application/octet-stream")
        .body(body)
        .send()
        .await;
    match r {
        Ok(r) if r.status() == 200 => {
            // Read the whole answer: the latency is until the last byte.
            r.bytes().await.ok()?;
            Some(ms(t.elapsed()))
        }
        Ok(r) => {
            let status = r.status();
            let text = r.text().await.unwrap_or_default();
            tracing::warn!(%status, body = %text, "request refused");
            None
        }
        Err(e) => {
            tracing::warn!(error = %e, "request failed");
            None
        }
    }
}

pub(super) fn phase(clients: usize, requests: usize, lat: &[f64], wall: Duration) -> HttpPhase {
    HttpPhase {
        clients,
        requests,
        failed: requests - lat.len(),
        p50_ms: median(lat),
        p99_ms: quantile(lat, 0.99),
        mean_ms: mean(lat),
        frames_per_s: lat.len() as f64 / wall.as_secs_f64(),
    }
}

/// The sequential and the concurrent HTTP phases against a server on 127.0.0.1:0.
pub(super) async fn bench_http(
    addr: std::net::SocketAddr,
    bodies: Vec<bytes::Bytes>,
    requests: usize,
    clients: usize,
) -> anyhow::Result<(HttpPhase, HttpPhase)> {
    let client = reqwest::Client::builder()
        .timeout(REQUEST_TIMEOUT)
        .build()
        .context("HTTP client")?;
    let url = format!("http://{addr}/v1/detect");
    for b in &bodies {
        if post(&client, &url, b.clone()).await.is_none() {
            bail!("the in-process server does not answer frames (see the log)");
        }
    }

    let mut lat = Vec::with_capacity(requests);
    let t = Instant::now();
    for i in 0..requests {
        lat.extend(post(&client, &url, bodies[i % bodies.len()].clone()).await);
    }
    let sequential = phase(1, requests, &lat, t.elapsed());

    let next = Arc::new(AtomicUsize::new(0));
    let bodies = Arc::new(bodies);
    let t = Instant::now();
    let tasks: Vec<_> = (0..clients)
        .map(|_| {
            let (client, url, next, bodies) =
                (client.clone(), url.clone(), next.clone(), bodies.clone());
            tokio::spawn(async move {
                let mut lat = Vec::new();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= requests {
                        break lat;
                    }
                    lat.extend(post(&client, &url, bodies[i % bodies.len()].clone()).await);
                }
            })
        })
        .collect();
    let mut lat = Vec::with_capacity(requests);
    for task in tasks {
        lat.extend(task.await.context("client task")?);
    }
    let concurrent = phase(clients, requests, &lat, t.elapsed());
    Ok((sequential, concurrent))
}
