//! gRPC sensors of `cyolo loadtest`: one `DetectStream` per sensor, each on its own
//! connection, with the generated tonic client.
//!
//! A stream answers its frames in order, so a sensor keeps one FIFO of waiting frames: a
//! send puts the request on the stream and a waiter at the back of the FIFO, and the task
//! reading the answers hands each answer to the front waiter. A refused frame is answered
//! in-band (`error.kind`) and the stream goes on; a stream that breaks fails its waiters.

use super::error::LoadtestError;
use super::stats::{DropCause, Outcome, Stages};
use crate::grpc::{self, pb};
use bytes::Bytes;
use std::collections::VecDeque;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};
use tokio_stream::StreamExt;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

struct Inner {
    /// The request side of the stream; `None` once closed.
    requests: Option<mpsc::Sender<pb::DetectRequest>>,
    /// The frames sent and not yet answered, oldest first.
    waiting: VecDeque<oneshot::Sender<Outcome>>,
}

/// One sensor's open `DetectStream`.
#[derive(Clone)]
pub(super) struct StreamSensor {
    inner: Arc<Mutex<Inner>>,
    sensor: Arc<str>,
    timeout: Duration,
}

impl StreamSensor {
    /// Connects to `addr` and opens the stream; `capacity` frames may wait to be read by the
    /// transport (the open loop's in-flight bound), `timeout` is the client's per frame.
    /// Returns the sensor and the task that reads the answers.
    pub(super) async fn open(
        addr: SocketAddr,
        sensor: &str,
        capacity: usize,
        timeout: Duration,
    ) -> Result<(StreamSensor, tokio::task::JoinHandle<()>), LoadtestError> {
        let mut client = pb::detector_client::DetectorClient::connect(format!("http://{addr}"))
            .await
            .map_err(|e| LoadtestError::step("gRPC client", e))?
            .max_decoding_message_size(grpc::DEFAULT_MAX_MESSAGE_BYTES);
        let (tx, rx) = mpsc::channel(capacity.max(1));
        let mut answers = client
            .detect_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .map_err(|e| LoadtestError::step("opening DetectStream", e))?
            .into_inner();
        let inner = Arc::new(Mutex::new(Inner {
            requests: Some(tx),
            waiting: VecDeque::new(),
        }));
        let reader = {
            let inner = inner.clone();
            tokio::spawn(async move {
                while let Some(answer) = answers.next().await {
                    let outcome = match answer {
                        Ok(r) => outcome_of(&r),
                        Err(status) => {
                            tracing::warn!(code = ?status.code(), message = status.message(), "DetectStream broke");
                            let cause = cause_of(status.code());
                            let mut g = lock(&inner);
                            g.requests = None;
                            for w in g.waiting.drain(..) {
                                let _ = w.send(Outcome::Dropped(cause));
                            }
                            return;
                        }
                    };
                    let waiter = lock(&inner).waiting.pop_front();
                    if let Some(w) = waiter {
                        // A waiter that timed out is gone; its answer is not counted.
                        let _ = w.send(outcome);
                    }
                }
                // The stream ended: whoever still waits gets no answer.
                let mut g = lock(&inner);
                g.requests = None;
                g.waiting.clear();
            })
        };
        Ok((
            StreamSensor {
                inner,
                sensor: sensor.into(),
                timeout,
            },
            reader,
        ))
    }

    /// Puts one frame on the stream now; the future resolves to its outcome.
    pub(super) fn send(&self, body: Bytes) -> impl Future<Output = Outcome> + Send + use<> {
        let (tx, rx) = oneshot::channel();
        let request = pb::DetectRequest {
            points: body,
            sensor_id: self.sensor.to_string(),
            ..Default::default()
        };
        let queued = {
            let mut g = lock(&self.inner);
            let sent = g
                .requests
                .as_ref()
                .is_some_and(|r| r.try_send(request).is_ok());
            if sent {
                g.waiting.push_back(tx);
            }
            sent
        };
        let timeout = self.timeout;
        async move {
            if !queued {
                return Outcome::Dropped(DropCause::Other);
            }
            match tokio::time::timeout(timeout, rx).await {
                Ok(Ok(outcome)) => outcome,
                Ok(Err(_)) => Outcome::Dropped(DropCause::Other),
                Err(_) => Outcome::Dropped(DropCause::Timeout),
            }
        }
    }

    /// Ends the request side: the server answers what it took and ends the stream.
    pub(super) fn close(&self) {
        lock(&self.inner).requests = None;
    }
}

/// The outcome of one stream answer.
fn outcome_of(r: &pb::DetectResponse) -> Outcome {
    match &r.error {
        Some(e) => Outcome::Dropped(DropCause::from_kind(&e.kind)),
        None => Outcome::Answered(
            r.timings_ms
                .as_ref()
                .map(|t| Stages {
                    queue: t.queue,
                    inference: t.inference,
                    total: t.total,
                })
                .unwrap_or_default(),
        ),
    }
}

/// The drop cause of a gRPC status.
fn cause_of(code: tonic::Code) -> DropCause {
    match code {
        tonic::Code::ResourceExhausted => DropCause::QueueFull,
        tonic::Code::DeadlineExceeded => DropCause::Timeout,
        _ => DropCause::Other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_and_refusals_are_told_apart() {
        let ok = pb::DetectResponse {
            timings_ms: Some(pb::TimingsMs {
                queue: 2.0,
                inference: 17.0,
                total: 21.0,
                ..Default::default()
            }),
            ..Default::default()
        };
        assert_eq!(
            outcome_of(&ok),
            Outcome::Answered(Stages {
                queue: 2.0,
                inference: 17.0,
                total: 21.0
            })
        );
        let refused = |kind: &str| pb::DetectResponse {
            error: Some(pb::FrameError {
                kind: kind.into(),
                message: "m".into(),
                code: 8,
            }),
            ..Default::default()
        };
        assert_eq!(
            outcome_of(&refused("queue_full")),
            Outcome::Dropped(DropCause::QueueFull)
        );
        assert_eq!(
            outcome_of(&refused("timeout")),
            Outcome::Dropped(DropCause::Timeout)
        );
        assert_eq!(
            outcome_of(&refused("bad_frame")),
            Outcome::Dropped(DropCause::Other)
        );
        assert_eq!(
            cause_of(tonic::Code::ResourceExhausted),
            DropCause::QueueFull
        );
        assert_eq!(cause_of(tonic::Code::DeadlineExceeded), DropCause::Timeout);
        assert_eq!(cause_of(tonic::Code::Unavailable), DropCause::Other);
    }
}
