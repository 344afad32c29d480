//! The pure logic of `cyolo loadtest`: the open-loop schedule of one sensor, the
//! measurement window of the closed loop, and the stepping of `--find-capacity`.
//!
//! Open loop: sensor `i` of `n` sends frame `k` at `offset_i + k / rate` after the run's
//! start, whatever the server does; `offset_i = i / (n · rate)` spreads the sensors evenly
//! over one period (real sensors are not phase-locked, and sending all at the same instant
//! would measure a burst, not a rate). Frame `k` is measured when its *intended* time lies
//! after the warm-up; its latency is counted from that intended time, so a late send (a busy
//! client, a full in-flight window) adds to the latency instead of hiding it (no
//! coordinated omission).

use std::time::Duration;

/// When one sensor's frames are due, relative to the run's start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Schedule {
    period_ns: u64,
    offset_ns: u64,
    warmup_ns: u64,
    total_ns: u64,
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl Schedule {
    /// Sensor `sensor` of `sensors` at `rate_hz` (> 0), `warmup` not recorded, then
    /// `duration` recorded.
    pub(super) fn new(
        rate_hz: f64,
        warmup: Duration,
        duration: Duration,
        sensor: usize,
        sensors: usize,
    ) -> Schedule {
        let period_ns = ((1e9 / rate_hz).round() as u64).max(1);
        Schedule {
            period_ns,
            offset_ns: stagger(period_ns, sensor, sensors),
            warmup_ns: ns(warmup),
            total_ns: ns(warmup).saturating_add(ns(duration)),
        }
    }

    /// Frames due within warm-up + duration.
    pub(super) fn ticks(&self) -> u64 {
        self.total_ns
            .saturating_sub(self.offset_ns)
            .div_ceil(self.period_ns)
    }

    /// When frame `k` is due, after the run's start.
    pub(super) fn due(&self, k: u64) -> Duration {
        Duration::from_nanos(
            self.offset_ns
                .saturating_add(k.saturating_mul(self.period_ns)),
        )
    }

    /// Whether frame `k` falls in the recorded window (its intended time after the warm-up).
    pub(super) fn measured(&self, k: u64) -> bool {
        let t = ns(self.due(k));
        t >= self.warmup_ns && t < self.total_ns
    }
}

/// Sensor `sensor`'s offset into the period when `sensors` share it evenly.
pub(super) fn stagger(period_ns: u64, sensor: usize, sensors: usize) -> u64 {
    let n = sensors.max(1) as u128;
    (u128::from(period_ns) * (sensor as u128 % n) / n) as u64
}

/// The closed loop's recorded window: a frame sent at `sent` (after the run's start) counts
/// when it was sent after the warm-up and before the end.
pub(super) fn in_window(sent: Duration, warmup: Duration, duration: Duration) -> bool {
    sent >= warmup && sent < warmup + duration
}

/// Whether a run held: something was answered, its p99 is within the budget and at most
/// `max_drop_fraction` of the offered frames were dropped.
pub(super) fn holds(
    answered: u64,
    p99_ms: f64,
    drop_fraction: f64,
    p99_budget_ms: f64,
    max_drop_fraction: f64,
) -> bool {
    answered > 0 && p99_ms <= p99_budget_ms && drop_fraction <= max_drop_fraction
}

/// `--find-capacity`: N = 1, 2, 3, ... until a run does not hold (or `max` held); the
/// answer is the largest N that held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct CapacitySearch {
    max: usize,
    next: Option<usize>,
    best: Option<usize>,
}

impl CapacitySearch {
    /// A search over 1..=`max` sensors.
    pub(super) fn new(max: usize) -> CapacitySearch {
        CapacitySearch {
            max,
            next: (max >= 1).then_some(1),
            best: None,
        }
    }

    /// The sensor count to run next; `None` when the search is over.
    pub(super) fn next(&self) -> Option<usize> {
        self.next
    }

    /// The result of the run with `sensors`.
    pub(super) fn record(&mut self, sensors: usize, held: bool) {
        if held {
            self.best = Some(self.best.map_or(sensors, |b| b.max(sensors)));
            self.next = (sensors < self.max).then_some(sensors + 1);
        } else {
            self.next = None;
        }
    }

    /// The largest sensor count that held, if any.
    pub(super) fn best(&self) -> Option<usize> {
        self.best
    }

    /// Whether the search stopped at its upper bound still holding (the capacity may be
    /// higher).
    pub(super) fn hit_max(&self) -> bool {
        self.next.is_none() && self.best == Some(self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    #[test]
    fn one_sensor_at_10_hz_sends_every_100_ms_and_measures_after_the_warm_up() {
        let s = Schedule::new(10.0, 2 * S, 10 * S, 0, 1);
        assert_eq!(s.ticks(), 120);
        assert_eq!(s.due(0), Duration::ZERO);
        assert_eq!(s.due(1), Duration::from_millis(100));
        assert_eq!(s.due(119), Duration::from_millis(11_900));
        let measured: Vec<u64> = (0..s.ticks()).filter(|&k| s.measured(k)).collect();
        assert_eq!(measured.len(), 100);
        assert_eq!((measured[0], measured[99]), (20, 119));
        assert!(!s.measured(120));
    }

    #[test]
    fn the_schedule_does_not_drift() {
        // 3 Hz has no exact ns period; frame k is still due at k/3 s (within rounding).
        let s = Schedule::new(3.0, Duration::ZERO, 100 * S, 0, 1);
        assert!((300..=301).contains(&s.ticks()), "{}", s.ticks());
        let late = s.due(299).as_secs_f64() - 299.0 / 3.0;
        assert!(late.abs() < 1e-6, "{late}");
    }

    #[test]
    fn sensors_are_spread_over_one_period() {
        let period = 100_000_000;
        assert_eq!(stagger(period, 0, 4), 0);
        assert_eq!(stagger(period, 1, 4), 25_000_000);
        assert_eq!(stagger(period, 3, 4), 75_000_000);
        assert_eq!(stagger(period, 0, 0), 0);
        let s = Schedule::new(10.0, 2 * S, 10 * S, 1, 2);
        assert_eq!(s.due(0), Duration::from_millis(50));
        // Every sensor is offered the same number of measured frames.
        for i in 0..4 {
            let s = Schedule::new(10.0, 2 * S, 10 * S, i, 4);
            assert_eq!((0..s.ticks()).filter(|&k| s.measured(k)).count(), 100);
            assert!(s.due(s.ticks() - 1) < 12 * S);
        }
    }

    #[test]
    fn a_short_run_still_has_frames() {
        let s = Schedule::new(10.0, Duration::ZERO, Duration::from_millis(250), 0, 1);
        assert_eq!(s.ticks(), 3);
        assert!((0..3).all(|k| s.measured(k)));
        let s = Schedule::new(1000.0, Duration::ZERO, Duration::from_millis(10), 0, 1);
        assert_eq!(s.ticks(), 10);
    }

    #[test]
    fn closed_loop_window() {
        assert!(!in_window(S, 2 * S, 10 * S));
        assert!(in_window(2 * S, 2 * S, 10 * S));
        assert!(in_window(11 * S, 2 * S, 10 * S));
        assert!(!in_window(12 * S, 2 * S, 10 * S));
    }

    #[test]
    fn a_run_holds_within_budget_and_drops() {
        assert!(holds(100, 80.0, 0.0, 100.0, 0.01));
        assert!(holds(100, 100.0, 0.01, 100.0, 0.01));
        assert!(!holds(100, 100.1, 0.0, 100.0, 0.01));
        assert!(!holds(100, 50.0, 0.02, 100.0, 0.01));
        assert!(!holds(0, 0.0, 0.0, 100.0, 0.01));
    }

    #[test]
    fn capacity_search_steps_until_a_run_fails() {
        let mut c = CapacitySearch::new(10);
        let mut ran = Vec::new();
        while let Some(n) = c.next() {
            ran.push(n);
            c.record(n, n <= 4);
        }
        assert_eq!(ran, [1, 2, 3, 4, 5]);
        assert_eq!(c.best(), Some(4));
        assert!(!c.hit_max());

        let mut c = CapacitySearch::new(3);
        while let Some(n) = c.next() {
            c.record(n, true);
        }
        assert_eq!(c.best(), Some(3));
        assert!(c.hit_max());

        let mut c = CapacitySearch::new(5);
        c.record(c.next().unwrap(), false);
        assert_eq!((c.next(), c.best()), (None, None));
        assert!(!c.hit_max());
        assert_eq!(CapacitySearch::new(0).next(), None);
    }
}
