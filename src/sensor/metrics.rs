//! The sensors' Prometheus series, read from their counters at scrape time (one
//! source of truth: what `/v1/sensors` shows is what `/metrics` shows). Frames that reach
//! the pipeline are also in the pipeline's own series under `transport="udp"`.

use super::hub::SensorHub;
use prometheus::core::{Collector, Desc};
use prometheus::proto::MetricFamily;
use prometheus::{GaugeVec, IntCounterVec, Opts};
use std::sync::Mutex;
use std::sync::atomic::Ordering;

/// A [`Collector`] of every sensor's counters, labelled `sensor`.
pub struct SensorCollector {
    hub: SensorHub,
    packets: IntCounterVec,
    bad_packets: IntCounterVec,
    lost_packets: IntCounterVec,
    frames: IntCounterVec,
    dropped: IntCounterVec,
    fps: GaugeVec,
    /// Serialises scrapes, which bring the counters up to date.
    sync: Mutex<()>,
}

impl std::fmt::Debug for SensorCollector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SensorCollector").finish_non_exhaustive()
    }
}

impl SensorCollector {
    /// The series of `hub`'s sensors, every label value present from the start at 0.
    pub fn new(hub: SensorHub) -> prometheus::Result<Self> {
        let counter = |n: &str, help: &str, labels: &[&str]| {
            IntCounterVec::new(Opts::new(format!("cyolo_sensor_{n}"), help), labels)
        };
        let c = SensorCollector {
            packets: counter("packets_total", "UDP datagrams received.", &["sensor"])?,
            bad_packets: counter(
                "bad_packets_total",
                "Datagrams that were not data packets of the configured model.",
                &["sensor"],
            )?,
            lost_packets: counter(
                "packets_lost_total",
                "Data packets missing in azimuth gaps (estimated).",
                &["sensor"],
            )?,
            frames: counter(
                "frames_total",
                "Rotations assembled from the packets.",
                &["sensor"],
            )?,
            dropped: counter(
                "frames_dropped_total",
                "Rotations not answered: superseded by a newer one before the detector \
                 took them, or refused by the pipeline.",
                &["sensor", "reason"],
            )?,
            fps: GaugeVec::new(
                Opts::new(
                    "cyolo_sensor_frames_per_second",
                    "Rotations assembled per second over the last 5 seconds.",
                ),
                &["sensor"],
            )?,
            hub,
            sync: Mutex::new(()),
        };
        c.update();
        Ok(c)
    }

    fn update(&self) {
        let _guard = self.sync.lock().unwrap_or_else(|e| e.into_inner());
        for s in self.hub.sensors() {
            let name = s.name();
            let n = &s.counters;
            let set = |vec: &IntCounterVec, labels: &[&str], value: u64| {
                let c = vec.with_label_values(labels);
                c.inc_by(value.saturating_sub(c.get()));
            };
            set(&self.packets, &[name], n.packets.load(Ordering::Relaxed));
            set(
                &self.bad_packets,
                &[name],
                n.bad_packets.load(Ordering::Relaxed),
            );
            set(
                &self.lost_packets,
                &[name],
                n.lost_packets.load(Ordering::Relaxed),
            );
            set(&self.frames, &[name], n.frames.load(Ordering::Relaxed));
            set(
                &self.dropped,
                &[name, "superseded"],
                n.superseded.load(Ordering::Relaxed),
            );
            set(
                &self.dropped,
                &[name, "refused"],
                n.refused.load(Ordering::Relaxed),
            );
            self.fps
                .with_label_values(&[name])
                .set(s.frames_per_second());
        }
    }

    fn parts(&self) -> [&dyn Collector; 6] {
        [
            &self.packets,
            &self.bad_packets,
            &self.lost_packets,
            &self.frames,
            &self.dropped,
            &self.fps,
        ]
    }
}

impl Collector for SensorCollector {
    fn desc(&self) -> Vec<&Desc> {
        self.parts().into_iter().flat_map(|c| c.desc()).collect()
    }

    fn collect(&self) -> Vec<MetricFamily> {
        self.update();
        self.parts().into_iter().flat_map(|c| c.collect()).collect()
    }
}
