//! HTTP sensors of `cyolo loadtest`: `POST /v1/detect` of raw KITTI frames with reqwest,
//! one client (one keep-alive connection pool) per sensor.
//!
//! HTTP/1.1 does not multiplex, so in the open loop each frame in flight holds one of the
//! sensor's connections (at most `--max-in-flight`, reused); in the closed loop a sensor uses
//! exactly one. The latency is until the answer's last byte.

use super::error::LoadtestError;
use super::stats::{DropCause, Outcome, Stages};
use bytes::Bytes;
use serde::Deserialize;
use std::sync::Arc;
use std::time::Duration;

/// One sensor's HTTP client: its own connections, the client-side `timeout` per frame.
pub(super) fn client(
    timeout: Duration,
    max_in_flight: usize,
) -> Result<reqwest::Client, LoadtestError> {
    reqwest::Client::builder()
        .timeout(timeout)
        .pool_max_idle_per_host(max_in_flight.max(1))
        .build()
        .map_err(|e| LoadtestError::step("HTTP client", e))
}

/// Where and as whom a sensor posts.
#[derive(Debug, Clone)]
pub(super) struct Target {
    /// `http://127.0.0.1:PORT/v1/detect`.
    pub(super) url: Arc<str>,
    /// The sensor's name, sent as `x-sensor-id`.
    pub(super) sensor: Arc<str>,
}

/// Posts one frame and waits for the whole answer.
pub(super) async fn post(client: reqwest::Client, target: Target, body: Bytes) -> Outcome {
    let sent = client
        .post(&*target.url)
        .header("content-type", "application/octet-stream")
        .header("x-sensor-id", &*target.sensor)
        .body(body)
        .send()
        .await;
    let answer = match sent {
        Ok(r) => {
            let status = r.status().as_u16();
            r.bytes().await.map(|b| (status, b))
        }
        Err(e) => Err(e),
    };
    match answer {
        Ok((status, body)) => classify(status, &body),
        Err(e) if e.is_timeout() => Outcome::Dropped(DropCause::Timeout),
        Err(e) => {
            tracing::debug!(error = %e, "request failed");
            Outcome::Dropped(DropCause::Other)
        }
    }
}

/// The outcome of an answer with HTTP `status` and `body`: 200 with its `timings_ms`, or a
/// refusal by its error `kind` (`{"error", "kind"}`; by the status when the body has none).
pub(super) fn classify(status: u16, body: &[u8]) -> Outcome {
    #[derive(Deserialize)]
    struct Answer {
        timings_ms: Stages,
    }
    #[derive(Deserialize)]
    struct Refusal {
        kind: String,
    }
    if status == 200 {
        return match serde_json::from_slice::<Answer>(body) {
            Ok(a) => Outcome::Answered(a.timings_ms),
            Err(e) => {
                tracing::debug!(error = %e, "200 without timings");
                Outcome::Dropped(DropCause::Other)
            }
        };
    }
    let cause = match serde_json::from_slice::<Refusal>(body) {
        Ok(r) => DropCause::from_kind(&r.kind),
        Err(_) => match status {
            503 => DropCause::QueueFull,
            504 => DropCause::Timeout,
            _ => DropCause::Other,
        },
    };
    Outcome::Dropped(cause)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_and_refusals_are_told_apart() {
        let ok = br#"{"model_name":"m","timings_ms":{"parse":0.1,"bev":0.5,"queue":1.5,
            "inference":18.0,"decode":0.1,"total":20.5},"detections":[]}"#;
        assert_eq!(
            classify(200, ok),
            Outcome::Answered(Stages {
                queue: 1.5,
                inference: 18.0,
                total: 20.5
            })
        );
        let refusal = |kind: &str| format!(r#"{{"error":"x","kind":"{kind}"}}"#).into_bytes();
        let drop = |c| Outcome::Dropped(c);
        assert_eq!(
            classify(503, &refusal("queue_full")),
            drop(DropCause::QueueFull)
        );
        assert_eq!(classify(504, &refusal("timeout")), drop(DropCause::Timeout));
        assert_eq!(
            classify(503, &refusal("unavailable")),
            drop(DropCause::Other)
        );
        assert_eq!(classify(413, &refusal("too_large")), drop(DropCause::Other));
        // No JSON body: the status decides.
        assert_eq!(classify(503, b""), drop(DropCause::QueueFull));
        assert_eq!(classify(504, b"gateway"), drop(DropCause::Timeout));
        assert_eq!(classify(500, b""), drop(DropCause::Other));
        assert_eq!(classify(200, b"not json"), drop(DropCause::Other));
    }
}
