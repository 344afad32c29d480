//! Live sensors: each configured Velodyne's UDP packets decoded into rotations, moved into
//! the detector's frame by its pose, and run through the same pipeline and queue as HTTP
//! and gRPC frames (`transport="udp"`), newest rotation first.
//!
//! * [`spec`]: one sensor's configuration ([`SensorSpec`]: `--sensor NAME=udp://…,type=…`
//!   or a YAML file);
//! * the pose and the ground plane are pure geometry, in [`crate::mount`];
//! * [`hub`]: every sensor's live state: counters, its one-rotation slot (newest wins),
//!   its tracker, latest detections and a broadcast to subscribers;
//! * [`answer`]: one frame of a sensor, whatever carried it (a UDP rotation, a frame
//!   pushed over HTTP or gRPC with the sensor's name and capture time), through the
//!   pipeline to the sensor's one tracker, zones and subscribers, in capture order;
//! * [`frame`]: a rotation waiting for the detector and its answer ([`SensorFrame`]);
//! * [`subscription`]: one subscriber's stream of a sensor's answers;
//! * [`status`]: what `GET /v1/sensors` says of a sensor;
//! * [`ingest`]: a sensor's receive thread and detect task;
//! * [`stamp`]: the kernel's receive time of each UDP datagram (`SO_TIMESTAMPNS`): a
//!   rotation arrives when its last packet reached the machine, not when it was read;
//! * [`learn`]: a fixed sensor's background model in the live path (`background=learn`),
//!   its state file across restarts;
//! * [`roadside`]: what the learned background adds to one rotation's detections: static
//!   marks and clusters of foreground points no network box explains;
//! * [`shard`]: which instance serves which sensor of the site (rendezvous hashing of the
//!   names, `--shard INDEX/COUNT`), and the instance epoch that keeps track IDs unique
//!   across restarts;
//! * [`silence`]: whether a sensor went silent (no packet for a few seconds);
//! * [`metrics`]: the sensors' Prometheus series;
//! * [`replay`]: a pcap capture's packets sent over UDP at their recorded pace.

pub mod answer;
pub mod frame;
pub mod hub;
pub mod ingest;
pub mod learn;
pub mod metrics;
pub mod replay;
pub mod roadside;
pub mod shard;
pub mod silence;
pub mod spec;
pub mod stamp;
pub mod status;
pub mod subscription;

pub use answer::{Answered, MAX_AHEAD_S, Pushed, push};
pub use hub::{
    BackgroundState, BackgroundStatus, CoveredRegion, FrameDetection, FrameStatus, SensorFrame,
    SensorHub, SensorState, SensorStatus,
};
pub use ingest::{BoundSensor, IngestError, SensorTasks};
pub use learn::{DEFAULT_SAVE_INTERVAL, StateFile};
pub use metrics::SensorCollector;
pub use replay::{Replay, ReplayError, ReplayStats};
pub use roadside::BackgroundMode;
pub use silence::{DEFAULT_SILENT_AFTER, Reception};
pub use spec::{SensorSpec, SpecError};
pub use subscription::{Next, Subscription};

use crate::pipeline::Pipeline;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Every sensor of a hub, bound and running.
#[derive(Debug)]
pub struct RunningSensors {
    stop: Arc<AtomicBool>,
    tasks: Vec<SensorTasks>,
}

impl RunningSensors {
    /// Binds every sensor of `hub` (all or none: the first failure is returned) and starts
    /// them on the current tokio runtime, feeding `pipeline`.
    pub fn start(hub: &SensorHub, pipeline: &Arc<Pipeline>) -> Result<Self, IngestError> {
        let bound = hub
            .sensors()
            .iter()
            .map(|s| BoundSensor::bind(s.clone()))
            .collect::<Result<Vec<_>, _>>()?;
        let stop = Arc::new(AtomicBool::new(false));
        let tasks = bound
            .into_iter()
            .map(|b| {
                if let Ok(addr) = b.local_addr() {
                    tracing::info!(sensor = b.name(), %addr, "sensor listening");
                    b.state().set_bound(addr);
                }
                b.run(pipeline.clone(), stop.clone())
            })
            .collect();
        Ok(RunningSensors { stop, tasks })
    }

    /// Stops receiving, answers the rotations already taken or pending, and waits.
    pub async fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.tasks {
            t.join().await;
        }
    }
}
