//! The one recorder of the measuring tools: what `cyolo loadtest` records per sensor, and
//! what `cyolo bench` records per stage. Every offered frame is either answered (its
//! latency into an HDR histogram, in ns at 3 significant digits, and the server's own stage
//! timings summed) or dropped, with its cause counted. Every quantile either tool reports
//! comes from [`Recorder::latency`].
//!
//! `cyolo bench` (in the binary) uses the [`Recorder`] for its stage timings, so these
//! types are public.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Largest latency the histogram holds, ns (one hour; larger ones saturate).
const MAX_LATENCY_NS: u64 = 3_600_000_000_000;
/// Significant digits of the histogram.
const SIGNIFICANT_DIGITS: u8 = 3;

/// Why an offered frame got no answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropCause {
    /// The server's inference queue was full: HTTP 503 `queue_full`, gRPC
    /// `RESOURCE_EXHAUSTED` / in-band `queue_full`.
    QueueFull,
    /// Not answered in time: HTTP 504, gRPC `DEADLINE_EXCEEDED`, or the client's own timeout.
    Timeout,
    /// Any other refusal or a transport failure.
    Other,
    /// Open loop: the sensor already had `--max-in-flight` frames unanswered when the frame
    /// was due, so it was not sent (the schedule never waits).
    ClientBacklog,
    /// UDP: the rotation was replaced in the sensor's one-frame slot by a newer one.
    Superseded,
}

impl DropCause {
    /// The cause of a refusal the server named by its error kind (`pipeline::ErrorKind`).
    pub fn from_kind(kind: &str) -> DropCause {
        match kind {
            "queue_full" => DropCause::QueueFull,
            "timeout" => DropCause::Timeout,
            _ => DropCause::Other,
        }
    }
}

/// The server's own stage timings of one answer, ms (the `timings_ms` of every transport).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Stages {
    /// Waiting in the engine queue (and for the batch to fill).
    pub queue: f64,
    /// The ONNX Runtime run of the frame's batch.
    pub inference: f64,
    /// Arrival (HTTP / gRPC: the request; UDP: the rotation's last packet) to answer.
    pub total: f64,
}

/// How one offered frame ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// Answered, with the server's stage timings.
    Answered(Stages),
    /// Not answered.
    Dropped(DropCause),
}

/// Dropped frames by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Drops {
    /// The server's queue was full.
    pub queue_full: u64,
    /// Not answered in time.
    pub timeout: u64,
    /// Any other refusal or transport failure.
    pub other: u64,
    /// Not sent: the sensor's in-flight window was full.
    pub client_backlog: u64,
    /// UDP: replaced by a newer rotation before it ran.
    pub superseded: u64,
}

impl Drops {
    /// Counts one drop.
    pub fn add(&mut self, cause: DropCause) {
        self.add_n(cause, 1);
    }

    /// Counts `n` drops of one cause.
    pub fn add_n(&mut self, cause: DropCause, n: u64) {
        let c = match cause {
            DropCause::QueueFull => &mut self.queue_full,
            DropCause::Timeout => &mut self.timeout,
            DropCause::Other => &mut self.other,
            DropCause::ClientBacklog => &mut self.client_backlog,
            DropCause::Superseded => &mut self.superseded,
        };
        *c += n;
    }

    /// All drops.
    pub fn total(&self) -> u64 {
        self.queue_full + self.timeout + self.other + self.client_backlog + self.superseded
    }

    fn merge(&mut self, o: &Drops) {
        self.queue_full += o.queue_full;
        self.timeout += o.timeout;
        self.other += o.other;
        self.client_backlog += o.client_backlog;
        self.superseded += o.superseded;
    }
}

/// Latency percentiles, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Median.
    pub p50_ms: f64,
    /// 90th percentile.
    pub p90_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
    /// Mean.
    pub mean_ms: f64,
}

/// The p50 / p90 / p99 / max / mean of a histogram of ns, in ms; zeros when empty.
pub fn summarize(h: &Histogram<u64>) -> Latency {
    if h.is_empty() {
        return Latency::default();
    }
    let ms = |ns: u64| ns as f64 / 1e6;
    Latency {
        p50_ms: ms(h.value_at_quantile(0.50)),
        p90_ms: ms(h.value_at_quantile(0.90)),
        p99_ms: ms(h.value_at_quantile(0.99)),
        max_ms: ms(h.max()),
        mean_ms: h.mean() / 1e6,
    }
}

/// One sensor's (or, merged, one run's) record of its measured frames.
#[derive(Debug, Clone)]
pub struct Recorder {
    latency_ns: Histogram<u64>,
    offered: u64,
    drops: Drops,
    stage_sum: Stages,
}

impl Default for Recorder {
    fn default() -> Self {
        Recorder::new()
    }
}

impl Recorder {
    /// An empty record.
    pub fn new() -> Recorder {
        Recorder {
            latency_ns: Histogram::new_with_bounds(1, MAX_LATENCY_NS, SIGNIFICANT_DIGITS)
                .expect("valid histogram bounds"),
            offered: 0,
            drops: Drops::default(),
            stage_sum: Stages::default(),
        }
    }

    /// One offered frame's outcome, answered after `latency`.
    pub fn record(&mut self, outcome: Outcome, latency: Duration) {
        match outcome {
            Outcome::Answered(s) => self.answered(latency, s),
            Outcome::Dropped(cause) => self.dropped(cause),
        }
    }

    /// One offered frame answered after `latency` with the server's stage timings `s`.
    pub fn answered(&mut self, latency: Duration, s: Stages) {
        self.offered += 1;
        let ns = u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX).max(1);
        self.latency_ns.saturating_record(ns);
        self.stage_sum.queue += s.queue;
        self.stage_sum.inference += s.inference;
        self.stage_sum.total += s.total;
    }

    /// One timed run of a stage (`cyolo bench`): answered after `d`, no server stages.
    pub fn timed(&mut self, d: Duration) {
        self.answered(d, Stages::default());
    }

    /// One offered frame not answered.
    pub fn dropped(&mut self, cause: DropCause) {
        self.offered += 1;
        self.drops.add(cause);
    }

    /// `n` frames offered outside this record (UDP rotations the server dropped) and their
    /// cause.
    pub fn dropped_n(&mut self, cause: DropCause, n: u64) {
        self.offered += n;
        self.drops.add_n(cause, n);
    }

    /// Adds another record (another sensor's).
    pub fn merge(&mut self, o: &Recorder) {
        self.latency_ns
            .add(&o.latency_ns)
            .expect("histograms of equal bounds");
        self.offered += o.offered;
        self.drops.merge(&o.drops);
        self.stage_sum.queue += o.stage_sum.queue;
        self.stage_sum.inference += o.stage_sum.inference;
        self.stage_sum.total += o.stage_sum.total;
    }

    /// Frames offered (answered or dropped).
    pub fn offered(&self) -> u64 {
        self.offered
    }

    /// Frames answered.
    pub fn answered_count(&self) -> u64 {
        self.latency_ns.len()
    }

    /// The drops by cause.
    pub fn drops(&self) -> Drops {
        self.drops
    }

    /// Dropped share of the offered frames, 0–1 (0 when nothing was offered).
    pub fn drop_fraction(&self) -> f64 {
        if self.offered == 0 {
            0.0
        } else {
            self.drops.total() as f64 / self.offered as f64
        }
    }

    /// The latency percentiles.
    pub fn latency(&self) -> Latency {
        summarize(&self.latency_ns)
    }

    /// The mean server stage timings of the answered frames, ms.
    pub fn mean_stages(&self) -> Stages {
        let n = self.answered_count();
        if n == 0 {
            return Stages::default();
        }
        let n = n as f64;
        Stages {
            queue: self.stage_sum.queue / n,
            inference: self.stage_sum.inference / n,
            total: self.stage_sum.total / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stages(inference: f64) -> Stages {
        Stages {
            queue: 1.0,
            inference,
            total: inference + 2.0,
        }
    }

    #[test]
    fn percentiles_come_from_the_histogram_within_its_precision() {
        let mut r = Recorder::new();
        for ms in 1..=100u64 {
            r.answered(Duration::from_millis(ms), stages(10.0));
        }
        let l = r.latency();
        // 3 significant digits: within 0.1 % of the exact nearest-rank values.
        let close = |got: f64, want: f64| (got - want).abs() <= want * 1e-3 + 1e-3;
        assert!(close(l.p50_ms, 50.0), "{l:?}");
        assert!(close(l.p90_ms, 90.0), "{l:?}");
        assert!(close(l.p99_ms, 99.0), "{l:?}");
        assert!(close(l.max_ms, 100.0), "{l:?}");
        assert!(close(l.mean_ms, 50.5), "{l:?}");
        assert_eq!(summarize(&Recorder::new().latency_ns), Latency::default());
    }

    #[test]
    fn drops_are_counted_by_cause_and_in_the_offered_frames() {
        let mut r = Recorder::new();
        r.answered(Duration::from_millis(5), stages(10.0));
        r.answered(Duration::from_millis(7), stages(20.0));
        r.record(Outcome::Dropped(DropCause::QueueFull), Duration::ZERO);
        r.dropped(DropCause::ClientBacklog);
        r.dropped(DropCause::from_kind("timeout"));
        r.dropped(DropCause::from_kind("internal"));
        r.dropped_n(DropCause::Superseded, 4);
        assert_eq!((r.offered(), r.answered_count()), (10, 2));
        let d = r.drops();
        assert_eq!(
            (
                d.queue_full,
                d.timeout,
                d.other,
                d.client_backlog,
                d.superseded
            ),
            (1, 1, 1, 1, 4)
        );
        assert_eq!(d.total(), 8);
        assert!((r.drop_fraction() - 0.8).abs() < 1e-12);
        let s = r.mean_stages();
        assert_eq!((s.queue, s.inference, s.total), (1.0, 15.0, 17.0));
        assert_eq!(DropCause::from_kind("queue_full"), DropCause::QueueFull);
        assert_eq!(Recorder::new().drop_fraction(), 0.0);
        assert_eq!(Recorder::new().mean_stages(), Stages::default());
    }

    #[test]
    fn merged_records_add_up() {
        let mut a = Recorder::new();
        let mut b = Recorder::new();
        a.answered(Duration::from_millis(10), stages(10.0));
        b.answered(Duration::from_millis(30), stages(30.0));
        b.dropped(DropCause::Timeout);
        a.merge(&b);
        assert_eq!((a.offered(), a.answered_count()), (3, 2));
        assert_eq!(a.drops().timeout, 1);
        assert_eq!(a.mean_stages().inference, 20.0);
        assert!((a.latency().max_ms - 30.0).abs() < 0.05);
        // A latency under 1 ns counts as 1 ns; one over an hour saturates.
        let mut c = Recorder::new();
        c.answered(Duration::ZERO, Stages::default());
        c.answered(Duration::from_secs(7200), Stages::default());
        assert_eq!(c.answered_count(), 2);
        assert!(c.latency().max_ms >= 3_599_000.0);
    }
}
