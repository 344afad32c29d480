//! One subscriber's stream of a sensor's answers (WebSocket, gRPC `Subscribe`): it reads
//! the sensor's broadcast on its own and skips the oldest answers when it falls behind.

use super::frame::SensorFrame;
use super::hub::SensorState;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::sync::{broadcast, watch};

/// What a [`Subscription`] yields next.
#[derive(Debug)]
pub enum Next {
    /// An answer, and how many this subscriber skipped before it (it read too slowly).
    Frame(Arc<SensorFrame>, u64),
    /// The sensor answered its last rotation.
    SensorStopped,
    /// The stop signal turned true.
    Stopped,
}

/// One subscriber (WebSocket, gRPC `Subscribe`) of a sensor's answers: it reads the
/// sensor's broadcast on its own, and one that falls behind skips the oldest answers
/// (counted in [`SensorCounters::subscriber_skips`](super::hub::SensorCounters::subscriber_skips)) instead of holding the sensor back.
#[derive(Debug)]
pub struct Subscription {
    rx: broadcast::Receiver<Arc<SensorFrame>>,
    finished: watch::Receiver<bool>,
    sensor: Arc<SensorState>,
    skipped: u64,
}

impl SensorState {
    /// One subscriber's stream of this sensor's answers from now on (see
    /// [`Subscription`]).
    pub fn subscription(self: &Arc<Self>) -> Subscription {
        Subscription::new(self)
    }
}

impl Subscription {
    /// A subscription to `sensor`'s answers from now on.
    pub fn new(sensor: &Arc<SensorState>) -> Self {
        Subscription {
            rx: sensor.subscribe(),
            finished: sensor.finished(),
            sensor: sensor.clone(),
            skipped: 0,
        }
    }

    /// The next answer, or why there is none. Cancel-safe: a call dropped before it
    /// returns loses nothing (skips stay counted for the next answer).
    pub async fn next(&mut self, stop: &mut watch::Receiver<bool>) -> Next {
        loop {
            tokio::select! {
                biased;
                r = self.rx.recv() => match r {
                    Ok(frame) => return Next::Frame(frame, std::mem::take(&mut self.skipped)),
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        self.skipped += n;
                        self.sensor
                            .counters
                            .subscriber_skips
                            .fetch_add(n, Ordering::Relaxed);
                    }
                    Err(broadcast::error::RecvError::Closed) => return Next::SensorStopped,
                },
                _ = stop.wait_for(|s| *s) => return Next::Stopped,
                _ = self.finished.wait_for(|s| *s) => return Next::SensorStopped,
            }
        }
    }
}
