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
    skipped: IntCounterVec,
    fps: GaugeVec,
    subscribers: GaugeVec,
    tracks: GaugeVec,
    silent: GaugeVec,
    quiet: GaugeVec,
    bg_learned: GaugeVec,
    bg_ready: GaugeVec,
    bg_rotations: GaugeVec,
    bg_age: GaugeVec,
    foreground: GaugeVec,
    clusters: IntCounterVec,
    zone_descs: Vec<Desc>,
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
        let gauge = |n: &str, help: &str| {
            GaugeVec::new(Opts::new(format!("cyolo_sensor_{n}"), help), &["sensor"])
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
                "Rotations assembled from the packets, and frames pushed for the sensor over \
                 HTTP and gRPC.",
                &["sensor"],
            )?,
            dropped: counter(
                "frames_dropped_total",
                "Rotations (and pushed frames) not answered: superseded by a newer one \
                 before the detector took them, or refused by the pipeline or as stale (not \
                 captured after the sensor's last tracked frame).",
                &["sensor", "reason"],
            )?,
            skipped: counter(
                "subscriber_skipped_total",
                "Answers WebSocket / gRPC subscribers skipped because they read too slowly \
                 (summed over subscribers).",
                &["sensor"],
            )?,
            fps: gauge(
                "frames_per_second",
                "Rotations assembled per second over the last 5 seconds.",
            )?,
            subscribers: gauge(
                "subscribers",
                "Open subscriptions (WebSocket streams and gRPC Subscribe calls).",
            )?,
            tracks: gauge(
                "tracks",
                "Confirmed tracks in the latest answered rotation.",
            )?,
            silent: gauge(
                "silent",
                "1 while the sensor sends no packet for longer than --sensor-silent-after-s \
                 (also before its first packet, once that time passed since the start), else 0.",
            )?,
            quiet: gauge(
                "last_packet_age_seconds",
                "Seconds since the sensor's last UDP datagram (since the start before the first).",
            )?,
            bg_learned: gauge(
                "background_learned_fraction",
                "background=learn: fraction of the background model's cells (laser x \
                 azimuth bin) learned, 0..1.",
            )?,
            bg_ready: gauge(
                "background_ready",
                "background=learn: 1 once at least half of the background model's cells are \
                 learned (GET /v1/sensors: state ready), 0 while learning.",
            )?,
            bg_rotations: gauge(
                "background_rotations",
                "background=learn: rotations the background model learned from (a loaded \
                 state's included).",
            )?,
            bg_age: gauge(
                "background_age_seconds",
                "background=learn: seconds between the first and the latest rotation the \
                 background model learned from (a loaded state's included).",
            )?,
            foreground: gauge(
                "foreground_fraction",
                "background=learn: fraction of the latest answered rotation's points that \
                 are foreground (closer than the learned background).",
            )?,
            clusters: counter(
                "cluster_objects_total",
                "background=learn: cluster objects answered (foreground points no network \
                 box explains), by the class their size gave them.",
                &["sensor", "class"],
            )?,
            hub,
            zone_descs: Vec::new(),
            sync: Mutex::new(()),
        };
        let mut c = c;
        c.zone_descs = c
            .zone_crossings()?
            .desc()
            .into_iter()
            .chain(c.zone_occupancy()?.desc())
            .chain(c.zone_reloads()?.desc())
            .cloned()
            .collect();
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
            set(
                &self.skipped,
                &[name],
                n.subscriber_skips.load(Ordering::Relaxed),
            );
            self.fps
                .with_label_values(&[name])
                .set(s.frames_per_second());
            let status = s.status();
            self.subscribers
                .with_label_values(&[name])
                .set(status.subscribers as f64);
            self.tracks
                .with_label_values(&[name])
                .set(status.last_tracks.unwrap_or(0) as f64);
            let silent = status.reception == super::Reception::Silent;
            self.silent
                .with_label_values(&[name])
                .set(if silent { 1.0 } else { 0.0 });
            self.quiet
                .with_label_values(&[name])
                .set(status.since_last_packet_s.unwrap_or(s.uptime_s()));
            if let Some(b) = status.background {
                let ready = b.state == super::BackgroundState::Ready;
                for (g, v) in [
                    (&self.bg_learned, b.learned_fraction),
                    (&self.bg_ready, if ready { 1.0 } else { 0.0 }),
                    (&self.bg_rotations, b.rotations as f64),
                    (&self.bg_age, b.age_s),
                    (&self.foreground, b.foreground_fraction),
                ] {
                    g.with_label_values(&[name]).set(v);
                }
                for (class, n) in s.cluster_counts() {
                    set(&self.clusters, &[name, &class], n);
                }
            }
        }
    }

    /// The zone series, rebuilt at each scrape from the counters (a zone that was
    /// redefined or removed by a reload starts again or disappears).
    fn zone_families(&self) -> Vec<MetricFamily> {
        let (Ok(crossings), Ok(occupancy)) = (self.zone_crossings(), self.zone_occupancy()) else {
            return Vec::new();
        };
        for s in self.hub.sensors() {
            for z in s.zone_statuses() {
                for (class, c) in &z.counts {
                    for (dir, v) in [("in", c.inward), ("out", c.outward)] {
                        crossings
                            .with_label_values(&[s.name(), &z.name, class, dir])
                            .inc_by(v);
                    }
                }
                for (class, n) in &z.occupancy {
                    occupancy
                        .with_label_values(&[s.name(), &z.name, class])
                        .set(*n as f64);
                }
            }
        }
        let mut out = crossings.collect();
        out.extend(occupancy.collect());
        if let (Some(s), Ok(reloads)) = (self.hub.sensors().first(), self.zone_reloads()) {
            let z = s.zone_config();
            reloads.with_label_values(&["ok"]).inc_by(z.reloads());
            reloads.with_label_values(&["refused"]).inc_by(z.failures());
            out.extend(reloads.collect());
        }
        out
    }

    fn zone_reloads(&self) -> prometheus::Result<IntCounterVec> {
        IntCounterVec::new(
            Opts::new(
                "cyolo_zone_reloads_total",
                "Zone file reloads since start: ok (new zones in force) or refused (the \
                 file did not read or check; the zones in force stayed).",
            ),
            &["outcome"],
        )
    }

    fn zone_crossings(&self) -> prometheus::Result<IntCounterVec> {
        IntCounterVec::new(
            Opts::new(
                "cyolo_zone_crossings_total",
                "Zone events by direction: a counting line crossed (in: right to left of \
                 its A -> B), a polygon entered (in) or left (out).",
            ),
            &["sensor", "zone", "class", "direction"],
        )
    }

    fn zone_occupancy(&self) -> prometheus::Result<GaugeVec> {
        GaugeVec::new(
            Opts::new(
                "cyolo_zone_occupancy",
                "Confirmed tracks inside a polygon zone now.",
            ),
            &["sensor", "zone", "class"],
        )
    }

    fn parts(&self) -> [&dyn Collector; 17] {
        [
            &self.packets,
            &self.bad_packets,
            &self.lost_packets,
            &self.frames,
            &self.dropped,
            &self.skipped,
            &self.fps,
            &self.subscribers,
            &self.tracks,
            &self.silent,
            &self.quiet,
            &self.bg_learned,
            &self.bg_ready,
            &self.bg_rotations,
            &self.bg_age,
            &self.foreground,
            &self.clusters,
        ]
    }
}

impl Collector for SensorCollector {
    fn desc(&self) -> Vec<&Desc> {
        let mut d: Vec<&Desc> = self.parts().into_iter().flat_map(|c| c.desc()).collect();
        d.extend(self.zone_descs.iter());
        d
    }

    fn collect(&self) -> Vec<MetricFamily> {
        self.update();
        let mut families: Vec<MetricFamily> =
            self.parts().into_iter().flat_map(|c| c.collect()).collect();
        families.extend(self.zone_families());
        families
    }
}
