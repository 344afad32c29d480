//! UDP sensors of `cyolo loadtest`: the service runs N live HDL-32E sensors on loopback
//! ports (`s0=udp://127.0.0.1:0,type=hdl-32e`, ...), each fed by its own socket replaying a
//! real capture ([`Replay`]), looped, at `--rate` rotations per second.
//!
//! The capture is trimmed to whole rotations (from just after its first cut to its last, as
//! the sensor's own assembler cuts them), so every loop hands the sensor complete rotations
//! and the Velodyne timestamps never jump inside one. A UDP sensor is open loop by nature:
//! the server keeps one rotation waiting per sensor and a newer one replaces it
//! (`superseded`).
//!
//! Latency is the server's own `timings_ms.total` of each published answer: from the
//! rotation's last packet arriving (sent a loopback hop earlier) to the answer, read from
//! [`SensorState::subscribe`]. The recorded rotations are those assembled after the
//! warm-up and before the end (by sequence number); each is answered, superseded, or
//! refused by the pipeline (its cause from `cyolo_frames_total{transport="udp"}`).

use super::error::LoadtestError;
use super::schedule::stagger;
use super::stats::{DropCause, Recorder, Stages};
use crate::metrics::Metrics;
use crate::sensor::{Replay, SensorFrame, SensorHub, SensorSpec, SensorState};
use crate::velodyne::{Decoder, DecoderConfig, RotationAssembler};
use std::net::SocketAddr;
use std::ops::Range;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::{broadcast, watch};
use tokio::time::Instant;

/// The sensor model of the replayed capture.
pub(super) const SENSOR_TYPE: &str = "hdl-32e";
/// Longest wait for the service to bind the sensors' ports.
const BIND_WAIT: Duration = Duration::from_secs(10);

/// The spec of loopback sensor `i`, with `keys` (`--sensor-keys`: more spec keys, comma
/// separated, such as `cover=surround,background=learn`) after its own.
pub(super) fn spec(i: usize, keys: &str) -> Result<SensorSpec, LoadtestError> {
    let mut text = format!("s{i}=udp://127.0.0.1:0,type={SENSOR_TYPE}");
    if !keys.trim().is_empty() {
        text.push(',');
        text.push_str(keys.trim());
    }
    text.parse::<SensorSpec>()
        .map_err(|e| LoadtestError::Setting(format!("--sensor-keys: {e}")))
}

/// A capture ready to loop: whole rotations only.
#[derive(Debug, Clone)]
pub(super) struct Capture {
    /// The trimmed replay.
    pub(super) replay: Replay,
    /// Whole rotations in one loop.
    pub(super) rotations: usize,
    /// Rotations per second at the recorded pace.
    pub(super) rotation_hz: f64,
}

/// The packets of whole rotations: given each packet's offset (ns) and the indices of the
/// packets that completed a rotation, the range from just after the first such packet to
/// the last one, its number of rotations and their rate; `None` without two cuts.
pub(super) fn whole_rotations(
    offsets_ns: &[u64],
    ends: &[usize],
) -> Option<(Range<usize>, usize, f64)> {
    let (&first, &last) = (ends.first()?, ends.last()?);
    let rotations = ends.len() - 1;
    if rotations == 0 || last >= offsets_ns.len() {
        return None;
    }
    let span_s = offsets_ns[last].saturating_sub(offsets_ns[first]) as f64 / 1e9;
    (span_s > 0.0).then(|| (first + 1..last + 1, rotations, rotations as f64 / span_s))
}

/// Reads `path` and trims it to the whole rotations `spec`'s sensor would cut.
pub(super) fn load_capture(path: &Path, spec: &SensorSpec) -> Result<Capture, LoadtestError> {
    let replay = Replay::from_pcap(path, 0)
        .map_err(|e| LoadtestError::step(format!("capture {}", path.display()), e))?;
    let decoder =
        Decoder::new(spec.sensor_type, DecoderConfig::default()).map_err(LoadtestError::other)?;
    let mut assembler = RotationAssembler::new(spec.rotation());
    let mut ends = Vec::new();
    for (i, (_, payload)) in replay.packets().iter().enumerate() {
        if let Ok(p) = decoder.decode_bytes(payload)
            && assembler.push(p).is_some()
        {
            ends.push(i);
        }
    }
    let offsets: Vec<u64> = replay.packets().iter().map(|(t, _)| *t).collect();
    let Some((range, rotations, rotation_hz)) = whole_rotations(&offsets, &ends) else {
        return Err(LoadtestError::Input(format!(
            "{} holds fewer than two {} rotation cuts; it cannot be looped",
            path.display(),
            spec.sensor_type
        )));
    };
    let t0 = offsets[range.start];
    let packets = replay.packets()[range]
        .iter()
        .map(|(t, p)| (t - t0, p.clone()))
        .collect();
    Ok(Capture {
        replay: Replay::from_packets(packets),
        rotations,
        rotation_hz,
    })
}

/// `cyolo_frames_total` of `transport="udp"` by outcome, from the Prometheus text.
pub(super) fn udp_outcomes(text: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix("cyolo_frames_total{") else {
            continue;
        };
        let Some((labels, value)) = rest.split_once('}') else {
            continue;
        };
        let mut outcome = None;
        let mut udp = false;
        for pair in labels.split(',') {
            match pair.split_once('=') {
                Some(("transport", v)) => udp = v.trim_matches('"') == "udp",
                Some(("outcome", v)) => outcome = Some(v.trim_matches('"').to_string()),
                _ => {}
            }
        }
        if let (true, Some(o), Ok(n)) = (udp, outcome, value.trim().parse::<f64>()) {
            out.push((o, n as u64));
        }
    }
    out
}

/// The counters of every sensor and the UDP outcomes, at one moment.
#[derive(Debug, Clone, Default)]
struct Snapshot {
    /// Rotations assembled, per sensor (= the next sequence number).
    frames: Vec<u64>,
    superseded: u64,
    outcomes: Vec<(String, u64)>,
}

fn snapshot(sensors: &[Arc<SensorState>], metrics: &Metrics) -> Snapshot {
    Snapshot {
        frames: sensors
            .iter()
            .map(|s| s.counters.frames.load(Ordering::Relaxed))
            .collect(),
        superseded: sensors
            .iter()
            .map(|s| s.counters.superseded.load(Ordering::Relaxed))
            .sum(),
        outcomes: metrics
            .render()
            .map(|t| udp_outcomes(&t))
            .unwrap_or_default(),
    }
}

/// Whether every rotation assembled so far is answered, superseded or refused.
fn settled(sensors: &[Arc<SensorState>]) -> bool {
    sensors.iter().all(|s| {
        let c = &s.counters;
        let done = c.detected.load(Ordering::Relaxed)
            + c.superseded.load(Ordering::Relaxed)
            + c.refused.load(Ordering::Relaxed);
        done >= c.frames.load(Ordering::Relaxed)
    })
}

/// One answered rotation as a subscriber saw it.
struct Answer {
    sequence: u64,
    stages: Stages,
}

/// Collects a sensor's answers until `stop` turns true.
async fn collect(
    mut rx: broadcast::Receiver<Arc<SensorFrame>>,
    mut stop: watch::Receiver<bool>,
) -> (Vec<Answer>, u64) {
    let (mut answers, mut lagged) = (Vec::new(), 0);
    loop {
        tokio::select! {
            r = rx.recv() => match r {
                Ok(f) => answers.push(Answer {
                    sequence: f.sequence,
                    stages: Stages {
                        queue: f.timings_ms.queue,
                        inference: f.timings_ms.inference,
                        total: f.timings_ms.total,
                    },
                }),
                Err(broadcast::error::RecvError::Lagged(n)) => lagged += n,
                Err(broadcast::error::RecvError::Closed) => break,
            },
            _ = stop.wait_for(|s| *s) => break,
        }
    }
    (answers, lagged)
}

/// What one UDP run needs.
pub(super) struct UdpPlan {
    pub(super) capture: Arc<Capture>,
    pub(super) rate_hz: f64,
    pub(super) warmup: Duration,
    pub(super) duration: Duration,
    /// How long to wait after the end for the last rotations' answers.
    pub(super) drain: Duration,
}

/// Waits for the service to bind every sensor, replays the capture into each for
/// warm-up + duration, and records the rotations assembled in the recorded window.
pub(super) async fn drive(
    hub: &SensorHub,
    metrics: &Metrics,
    plan: &UdpPlan,
) -> Result<Recorder, LoadtestError> {
    let sensors = hub.sensors().to_vec();
    let bind_deadline = Instant::now() + BIND_WAIT;
    let targets: Vec<SocketAddr> = loop {
        if let Some(t) = sensors
            .iter()
            .map(|s| s.bound())
            .collect::<Option<Vec<_>>>()
        {
            break t;
        }
        if Instant::now() >= bind_deadline {
            return Err(LoadtestError::Stalled(format!(
                "the service did not bind the sensors' UDP ports within {BIND_WAIT:?}"
            )));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let speed = plan.rate_hz / plan.capture.rotation_hz;
    let period_ns = (1e9 / plan.rate_hz).round() as u64;
    let (stop_tx, stop_rx) = watch::channel(false);
    let collectors: Vec<_> = sensors
        .iter()
        .map(|s| tokio::spawn(collect(s.subscribe(), stop_rx.clone())))
        .collect();
    let start = Instant::now();
    let end = start + plan.warmup + plan.duration;
    let n = sensors.len();
    let replayers: Vec<_> = targets
        .into_iter()
        .enumerate()
        .map(|(i, to)| {
            let capture = plan.capture.clone();
            tokio::spawn(async move {
                let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await?;
                tokio::time::sleep_until(start + Duration::from_nanos(stagger(period_ns, i, n)))
                    .await;
                while Instant::now() < end {
                    capture
                        .replay
                        .send(&socket, to, speed, |_| Instant::now() >= end)
                        .await
                        .map_err(LoadtestError::other)?;
                }
                Ok::<(), LoadtestError>(())
            })
        })
        .collect();
    tokio::time::sleep_until(start + plan.warmup).await;
    let before = snapshot(&sensors, metrics);
    for r in replayers {
        r.await
            .map_err(|e| LoadtestError::step("replay task", e))??;
    }
    // The recorded rotations: assembled after the warm-up, before the replay ended.
    let windows: Vec<Range<u64>> = sensors
        .iter()
        .zip(&before.frames)
        .map(|(s, &b)| b..s.counters.frames.load(Ordering::Relaxed))
        .collect();
    let drain_deadline = Instant::now() + plan.drain;
    while !settled(&sensors) && Instant::now() < drain_deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let after = snapshot(&sensors, metrics);
    let _ = stop_tx.send(true);

    let mut record = Recorder::new();
    let mut lagged = 0;
    for (i, c) in collectors.into_iter().enumerate() {
        let (answers, l) = c
            .await
            .map_err(|e| LoadtestError::step("collector task", e))?;
        lagged += l;
        for a in answers.iter().filter(|a| windows[i].contains(&a.sequence)) {
            record.answered(Duration::from_secs_f64(a.stages.total / 1e3), a.stages);
        }
    }
    if lagged > 0 {
        tracing::warn!(
            lagged,
            "the collector missed answers (counted as other drops)"
        );
    }
    record.dropped_n(
        DropCause::Superseded,
        after.superseded.saturating_sub(before.superseded),
    );
    for (outcome, n) in &after.outcomes {
        let was = before
            .outcomes
            .iter()
            .find(|(o, _)| o == outcome)
            .map_or(0, |(_, n)| *n);
        if outcome != "ok" {
            record.dropped_n(DropCause::from_kind(outcome), n.saturating_sub(was));
        }
    }
    // Rotations of the window not seen answered nor counted as dropped (a lagging
    // collector, a boundary rotation) count as other drops.
    let assembled: u64 = windows.iter().map(|w| w.end.saturating_sub(w.start)).sum();
    record.dropped_n(DropCause::Other, assembled.saturating_sub(record.offered()));
    Ok(record)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_rotations_run_from_after_the_first_cut_to_the_last() {
        // 10 packets 10 ms apart, rotations completed by packets 1, 5 and 9.
        let offsets: Vec<u64> = (0..10).map(|i| i * 10_000_000).collect();
        let (range, rotations, hz) = whole_rotations(&offsets, &[1, 5, 9]).unwrap();
        assert_eq!((range, rotations), (2..10, 2));
        assert!((hz - 2.0 / 0.08).abs() < 1e-9, "{hz}");
        assert!(whole_rotations(&offsets, &[3]).is_none());
        assert!(whole_rotations(&offsets, &[]).is_none());
        assert!(whole_rotations(&offsets, &[1, 12]).is_none());
        assert!(whole_rotations(&[0, 0, 0], &[0, 2]).is_none());
    }

    #[test]
    fn the_real_capture_loops_whole_rotations_at_its_spin_rate() {
        let path = Path::new(super::super::settings::DEFAULT_PCAP);
        if !path.exists() {
            eprintln!("skipped: no {}", path.display());
            return;
        }
        let c = load_capture(path, &spec(0, "").unwrap()).unwrap();
        assert!(c.rotations >= 2, "{}", c.rotations);
        // The shared HDL-32E capture spins at ~700 rpm: 85 ms a rotation.
        assert!((11.0..12.5).contains(&c.rotation_hz), "{}", c.rotation_hz);
        assert!(c.replay.len() > 100);
        assert_eq!(c.replay.packets()[0].0, 0);
    }

    #[test]
    fn udp_outcomes_are_read_from_the_exposition() {
        let text = "# HELP cyolo_frames_total Frames\n\
            cyolo_frames_total{outcome=\"ok\",transport=\"http\"} 7\n\
            cyolo_frames_total{outcome=\"ok\",transport=\"udp\"} 12\n\
            cyolo_frames_total{outcome=\"queue_full\",transport=\"udp\"} 3\n\
            cyolo_frames_totally{outcome=\"ok\",transport=\"udp\"} 99\n\
            cyolo_points_total 5\n";
        assert_eq!(
            udp_outcomes(text),
            [("ok".to_string(), 12), ("queue_full".to_string(), 3)]
        );
        assert!(udp_outcomes("").is_empty());
        let s = spec(3, "").unwrap();
        assert_eq!((s.name.as_str(), s.url.port()), ("s3", 0));
        let s = spec(1, " cover=surround,background=learn ").unwrap();
        assert_eq!(s.cover, crate::mount::Cover::Surround);
        assert!(s.roadside().unwrap().is_some());
        let e = spec(0, "cover=sideways").unwrap_err().to_string();
        assert!(e.contains("--sensor-keys") && e.contains("cover"), "{e}");
    }
}
