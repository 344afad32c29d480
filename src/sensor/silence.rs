//! Whether a sensor has gone silent: no datagram for longer than its threshold
//! (`cyolo serve --sensor-silent-after-s`, 3 s by default) since its last one, or since
//! the sensor was set up when none came yet. The receive thread records every datagram
//! and looks at the clock when none comes; each change (silent, sending again) is
//! reported once, for one log line each way.

use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The default threshold: a Velodyne sends hundreds of packets a second, so a few
/// seconds without one is a cable, a switch or a sensor, not a hiccup.
pub const DEFAULT_SILENT_AFTER: Duration = Duration::from_secs(3);

/// What a sensor's packets look like now (`GET /v1/sensors`, `/readyz`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Reception {
    /// No packet yet, and the threshold has not passed since the sensor was set up.
    Waiting,
    /// A packet within the threshold.
    Receiving,
    /// No packet for longer than the threshold.
    Silent,
}

impl Reception {
    /// `waiting`, `receiving` or `silent`.
    pub fn as_str(self) -> &'static str {
        match self {
            Reception::Waiting => "waiting",
            Reception::Receiving => "receiving",
            Reception::Silent => "silent",
        }
    }
}

/// A change [`Silence`] reports once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// No packet for `for_` (longer than the threshold); `ever`: whether one came before.
    WentSilent {
        /// Time since the last packet (or since set-up).
        for_: Duration,
        /// Whether any packet came before.
        ever: bool,
    },
    /// A packet after being silent for `after`.
    Recovered {
        /// How long the silence lasted.
        after: Duration,
    },
}

/// One sensor's last-packet clock and silent flag.
#[derive(Debug)]
pub struct Silence {
    epoch: Instant,
    /// Nanoseconds after `epoch` of the last packet, plus one; 0: none yet.
    last: AtomicU64,
    after_ms: AtomicU64,
    flagged: AtomicBool,
}

impl Silence {
    /// A clock started at `epoch` (the sensor's set-up), silent after
    /// [`DEFAULT_SILENT_AFTER`].
    pub fn new(epoch: Instant) -> Self {
        Silence {
            epoch,
            last: AtomicU64::new(0),
            after_ms: AtomicU64::new(DEFAULT_SILENT_AFTER.as_millis() as u64),
            flagged: AtomicBool::new(false),
        }
    }

    /// Sets the threshold.
    pub fn set_after(&self, after: Duration) {
        self.after_ms
            .store(after.as_millis() as u64, Ordering::Relaxed);
    }

    /// The threshold.
    pub fn after(&self) -> Duration {
        Duration::from_millis(self.after_ms.load(Ordering::Relaxed))
    }

    fn since_epoch(&self, t: Instant) -> u64 {
        t.saturating_duration_since(self.epoch).as_nanos() as u64
    }

    /// Time since the last packet at `now`; `None` before the first.
    pub fn since_last(&self, now: Instant) -> Option<Duration> {
        match self.last.load(Ordering::Relaxed) {
            0 => None,
            n => Some(Duration::from_nanos(
                self.since_epoch(now).saturating_sub(n - 1),
            )),
        }
    }

    /// What the packets look like at `now`.
    pub fn reception(&self, now: Instant) -> Reception {
        let quiet = self
            .since_last(now)
            .unwrap_or_else(|| now.saturating_duration_since(self.epoch));
        if quiet > self.after() {
            Reception::Silent
        } else if self.last.load(Ordering::Relaxed) == 0 {
            Reception::Waiting
        } else {
            Reception::Receiving
        }
    }

    /// Records a packet at `now`; [`Change::Recovered`] when the sensor was reported
    /// silent.
    pub fn packet(&self, now: Instant) -> Option<Change> {
        let before = self.since_last(now);
        self.last
            .store(self.since_epoch(now) + 1, Ordering::Relaxed);
        self.flagged.swap(false, Ordering::Relaxed).then(|| {
            let after = before.unwrap_or_else(|| now.saturating_duration_since(self.epoch));
            Change::Recovered { after }
        })
    }

    /// Looks at the clock at `now` (no packet came): [`Change::WentSilent`] the first time
    /// the threshold has passed.
    pub fn poll(&self, now: Instant) -> Option<Change> {
        if self.reception(now) != Reception::Silent || self.flagged.swap(true, Ordering::Relaxed) {
            return None;
        }
        let ever = self.since_last(now);
        Some(Change::WentSilent {
            for_: ever.unwrap_or_else(|| now.saturating_duration_since(self.epoch)),
            ever: ever.is_some(),
        })
    }

    /// Logs a change for `sensor`: a warning when it went silent, an info line when it
    /// sends again.
    pub fn log(sensor: &str, change: Change) {
        match change {
            Change::WentSilent { for_, ever } => tracing::warn!(
                sensor,
                silent_s = for_.as_secs_f64(),
                "sensor silent: {}",
                if ever {
                    "no packet since"
                } else {
                    "no packet yet since start"
                }
            ),
            Change::Recovered { after } => {
                tracing::info!(sensor, silent_s = after.as_secs_f64(), "sensor sends again")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silence_is_reported_once_each_way() {
        let t0 = Instant::now();
        let s = Silence::new(t0);
        s.set_after(Duration::from_secs(3));
        let at = |secs: f64| t0 + Duration::from_secs_f64(secs);
        // Nothing yet, within the threshold: waiting, nothing to say.
        assert_eq!(s.reception(at(1.0)), Reception::Waiting);
        assert_eq!(s.poll(at(1.0)), None);
        assert_eq!(s.since_last(at(1.0)), None);
        // Never a packet, past the threshold: silent, said once.
        assert_eq!(s.reception(at(3.5)), Reception::Silent);
        assert!(matches!(
            s.poll(at(3.5)),
            Some(Change::WentSilent { ever: false, .. })
        ));
        assert_eq!(s.poll(at(4.0)), None, "once");
        // The first packet recovers it.
        assert!(matches!(
            s.packet(at(5.0)),
            Some(Change::Recovered { after }) if after == Duration::from_secs(5)
        ));
        assert_eq!(s.reception(at(5.5)), Reception::Receiving);
        assert_eq!(s.packet(at(6.0)), None, "not silent: nothing to say");
        assert_eq!(s.poll(at(8.9)), None);
        let quiet = s.since_last(at(8.0)).unwrap().as_secs_f64();
        assert!((quiet - 2.0).abs() < 1e-6, "{quiet}");
        // Silent again after a packet: the time since that packet.
        match s.poll(at(9.5)) {
            Some(Change::WentSilent { for_, ever: true }) => {
                assert!((for_.as_secs_f64() - 3.5).abs() < 1e-6)
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(s.poll(at(20.0)), None);
        assert_eq!(s.reception(at(20.0)), Reception::Silent);
        assert!(
            matches!(s.packet(at(21.0)), Some(Change::Recovered { after }) if after == Duration::from_secs(15))
        );
        // Another threshold applies at once.
        s.set_after(Duration::from_millis(500));
        assert_eq!(s.reception(at(21.6)), Reception::Silent);
    }
}
