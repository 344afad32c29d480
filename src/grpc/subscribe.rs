//! `Subscribe`: a live sensor's answers as a server stream. Each subscriber reads the
//! sensor's broadcast on its own; one that falls behind skips the oldest answers (and
//! says how many in `skipped`) instead of holding the sensor back.

use super::{convert, pb};
use crate::sensor::Next;
use crate::sensor::SensorState;
use futures_util::Stream;
use std::pin::Pin;
use std::sync::Arc;
use tokio::sync::watch;
use tonic::Status;

/// The stream `Subscribe` answers.
pub type FrameStream = Pin<Box<dyn Stream<Item = Result<pb::SensorFrame, Status>> + Send>>;

/// `sensor`'s answers from the next one on, until the sensor stops or `stop` turns true.
pub fn frames(sensor: Arc<SensorState>, stop: watch::Receiver<bool>) -> FrameStream {
    let state = (sensor.subscription(), stop);
    Box::pin(futures_util::stream::unfold(
        state,
        |(mut sub, mut stop)| async move {
            match sub.next(&mut stop).await {
                Next::Frame(frame, skipped) => {
                    Some((Ok(convert::sensor_frame(&frame, skipped)), (sub, stop)))
                }
                Next::SensorStopped | Next::Stopped => None,
            }
        },
    ))
}
