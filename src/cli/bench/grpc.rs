//! Step 5 of `cyolo bench`: one gRPC `DetectStream` (the way a sensor sends) against the
//! in-process gRPC server of the served stack, `--requests` frames pushed as fast as
//! the stream window lets them; per-frame latency from hand-over to answer.

use super::http::{HttpPhase, phase};
use anyhow::{Context, bail};
use complex_yolo::grpc::{self, pb};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio_stream::StreamExt;

/// One stream of `requests` frames (cycling through `bodies`) with `window` in flight.
pub(super) async fn bench_stream(
    addr: std::net::SocketAddr,
    bodies: Vec<bytes::Bytes>,
    requests: usize,
    window: usize,
) -> anyhow::Result<HttpPhase> {
    let mut client = pb::detector_client::DetectorClient::connect(format!("http://{addr}"))
        .await
        .context("gRPC client")?
        .max_decoding_message_size(grpc::DEFAULT_MAX_MESSAGE_BYTES);

    let t = Instant::now();
    let sent = Arc::new(Mutex::new(Vec::with_capacity(requests)));
    let (tx, rx) = tokio::sync::mpsc::channel(window.max(1));
    let feeder = {
        let sent = sent.clone();
        tokio::spawn(async move {
            for i in 0..requests {
                let req = pb::DetectRequest {
                    points: bodies[i % bodies.len()].clone(),
                    ..Default::default()
                };
                sent.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(Instant::now());
                if tx.send(req).await.is_err() {
                    break;
                }
            }
        })
    };
    let mut answers = client
        .detect_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .context("opening DetectStream")?
        .into_inner();
    let mut lat = Vec::with_capacity(requests);
    while let Some(r) = answers.next().await {
        let r = r.context("DetectStream")?;
        let at = sent
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(r.sequence as usize)
            .copied();
        match (&r.error, at) {
            (None, Some(at)) => lat.push(super::ms(at.elapsed())),
            (Some(e), _) => tracing::warn!(kind = %e.kind, message = %e.message, "frame refused"),
            (None, None) => bail!("answer {} has no request", r.sequence),
        }
    }
    let wall = t.elapsed();
    feeder.await.context("feeder task")?;
    Ok(phase(1, requests, &lat, wall))
}
