//! The two ways a simulated HTTP or gRPC sensor sends its frames, over any transport given
//! as a `send` function (called when a frame goes out, its future resolving to the frame's
//! outcome):
//!
//! * open loop: on the sensor's [`Schedule`] whatever the server does, latency from the
//!   intended send time, at most `max_in_flight` frames unanswered (a frame due beyond that
//!   is counted as a `client_backlog` drop and the schedule goes on);
//! * closed loop: the next frame as soon as the previous one is answered (or refused),
//!   latency from the actual send.

use super::schedule::{Schedule, in_window};
use super::stats::{DropCause, Outcome, Recorder};
use bytes::Bytes;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Semaphore;
use tokio::time::Instant;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Sends frame `k` (`frames[(first + k) % len]`) at `start + schedule.due(k)`, never
/// waiting for answers; returns once every sent frame has its outcome.
pub(super) async fn open_loop<F, Fut>(
    start: Instant,
    schedule: Schedule,
    max_in_flight: usize,
    frames: Arc<Vec<Bytes>>,
    first: usize,
    send: F,
) -> Recorder
where
    F: Fn(Bytes) -> Fut,
    Fut: Future<Output = Outcome> + Send + 'static,
{
    let record = Arc::new(Mutex::new(Recorder::new()));
    let slots = Arc::new(Semaphore::new(max_in_flight.max(1)));
    let mut tasks = tokio::task::JoinSet::new();
    for k in 0..schedule.ticks() {
        let due = start + schedule.due(k);
        tokio::time::sleep_until(due).await;
        let measured = schedule.measured(k);
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            if measured {
                lock(&record).dropped(DropCause::ClientBacklog);
            }
            continue;
        };
        let answer = send(frames[(first + k as usize) % frames.len()].clone());
        let record = record.clone();
        tasks.spawn(async move {
            let outcome = answer.await;
            // From the intended time: a late send counts against the server, not for it.
            let latency = due.elapsed();
            drop(slot);
            if measured {
                lock(&record).record(outcome, latency);
            }
        });
        while tasks.try_join_next().is_some() {}
    }
    while tasks.join_next().await.is_some() {}
    lock(&record).clone()
}

/// Sends one frame after another from `start` until `warmup + duration` has passed, each
/// when the previous one's outcome is known; records those sent after the warm-up.
pub(super) async fn closed_loop<F, Fut>(
    start: Instant,
    warmup: Duration,
    duration: Duration,
    frames: Arc<Vec<Bytes>>,
    first: usize,
    send: F,
) -> Recorder
where
    F: Fn(Bytes) -> Fut,
    Fut: Future<Output = Outcome>,
{
    let mut record = Recorder::new();
    for k in first.. {
        let sent = Instant::now();
        let at = sent.saturating_duration_since(start);
        if at >= warmup + duration {
            break;
        }
        let outcome = send(frames[k % frames.len()].clone()).await;
        if in_window(at, warmup, duration) {
            record.record(outcome, sent.elapsed());
        }
    }
    record
}

#[cfg(test)]
mod tests {
    use super::super::stats::Stages;
    use super::*;

    fn frames() -> Arc<Vec<Bytes>> {
        Arc::new(vec![Bytes::from_static(b"a"), Bytes::from_static(b"b")])
    }

    #[tokio::test]
    async fn open_loop_keeps_its_schedule_and_counts_the_backlog() {
        // A server that takes 120 ms a frame, sent 20 frames/s with 2 in flight: the
        // schedule goes on, and about every third frame finds both slots taken.
        let sched = Schedule::new(20.0, Duration::ZERO, Duration::from_secs(1), 0, 1);
        let start = Instant::now();
        let r = open_loop(start, sched, 2, frames(), 0, |_| async {
            tokio::time::sleep(Duration::from_millis(120)).await;
            Outcome::Answered(Stages::default())
        })
        .await;
        assert_eq!(r.offered(), 20);
        let backlog = r.drops().client_backlog;
        assert!((3..=10).contains(&backlog), "{backlog}");
        assert_eq!(r.answered_count() + backlog, 20);
        // Latency from the intended time: at least the service time.
        assert!(r.latency().p50_ms >= 120.0, "{:?}", r.latency());
        // The run ends near its last due time plus one service time.
        assert!(
            start.elapsed() < Duration::from_millis(1600),
            "{:?}",
            start.elapsed()
        );
    }

    #[tokio::test]
    async fn open_loop_records_only_after_the_warm_up() {
        // 20 frames due, the 10 of the warm-up half second not counted; refusals are drops.
        let sched = Schedule::new(
            20.0,
            Duration::from_millis(500),
            Duration::from_millis(500),
            0,
            1,
        );
        let r = open_loop(Instant::now(), sched, 8, frames(), 1, |b| async move {
            assert!(b == "a" || b == "b");
            tokio::time::sleep(Duration::from_millis(5)).await;
            Outcome::Dropped(DropCause::QueueFull)
        })
        .await;
        assert_eq!((r.offered(), r.drops().queue_full), (10, 10));
    }

    #[tokio::test]
    async fn closed_loop_sends_when_answered() {
        let start = Instant::now();
        let r = closed_loop(
            start,
            Duration::from_millis(200),
            Duration::from_millis(500),
            frames(),
            0,
            |_| async {
                tokio::time::sleep(Duration::from_millis(50)).await;
                Outcome::Answered(Stages::default())
            },
        )
        .await;
        // Sends about every 50 ms; those sent from 200 to 700 ms are recorded.
        let n = r.answered_count();
        assert!((6..=10).contains(&n), "{n}");
        assert!(r.latency().p50_ms >= 50.0, "{:?}", r.latency());
        assert!(start.elapsed() < Duration::from_millis(1200));
    }
}
