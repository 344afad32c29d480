//! The figures of `cyolo loadtest`: one row per run, the bare inference rate measured in
//! the same process, the capacity found, as a Markdown table on stdout and as JSON.

use super::stats::{Drops, Latency, Recorder, Stages};
use serde::Serialize;
use std::fmt::Write;

/// Bare inference back to back on the served engine, before the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Bare {
    /// Runs.
    pub runs: u64,
    /// Frames a run: 1, or the UDP sensors' views a rotation (`cover=surround`: 2).
    pub batch: usize,
    /// Runs per second, one after another (hand-over included).
    pub frames_per_s: f64,
    /// Mean time in ONNX Runtime per run, ms (the engine's own `inference` stage).
    pub mean_inference_ms: f64,
}

/// The figures of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunFigures {
    /// `http`, `grpc` or `udp`.
    pub transport: &'static str,
    /// `open` or `closed`.
    pub mode: &'static str,
    /// Simulated sensors.
    pub sensors: usize,
    /// Frames per second per sensor (`None`: closed loop, as fast as answered).
    pub rate_hz: Option<f64>,
    /// The recorded window, s.
    pub duration_s: f64,
    /// Frames due (open loop) or sent (closed loop) in the window; UDP: rotations assembled.
    pub offered: u64,
    /// Frames answered in the window.
    pub answered: u64,
    /// Answered frames per second over the window, all sensors.
    pub frames_per_s: f64,
    /// Latency percentiles of the answered frames.
    pub latency: Latency,
    /// Dropped frames by cause.
    pub drops: Drops,
    /// Dropped share of the offered frames, %.
    pub drop_percent: f64,
    /// The server's mean stage timings of the answered frames, ms.
    pub server_mean_ms: Stages,
    /// Mean server `inference` stage over the bare back-to-back mean.
    pub inference_vs_bare: f64,
    /// `--find-capacity`: whether the run held the budget.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held: Option<bool>,
}

impl RunFigures {
    /// The figures of `record` over a window of `duration_s`.
    pub(super) fn new(
        transport: &'static str,
        mode: &'static str,
        sensors: usize,
        rate_hz: Option<f64>,
        duration_s: f64,
        record: &Recorder,
        bare: &Bare,
    ) -> RunFigures {
        let server = record.mean_stages();
        RunFigures {
            transport,
            mode,
            sensors,
            rate_hz,
            duration_s,
            offered: record.offered(),
            answered: record.answered_count(),
            frames_per_s: if duration_s > 0.0 {
                record.answered_count() as f64 / duration_s
            } else {
                0.0
            },
            latency: record.latency(),
            drops: record.drops(),
            drop_percent: record.drop_fraction() * 100.0,
            server_mean_ms: server,
            inference_vs_bare: ratio(server.inference, bare.mean_inference_ms),
            held: None,
        }
    }
}

/// `a / b`, 0 when either is not positive.
fn ratio(a: f64, b: f64) -> f64 {
    if a > 0.0 && b > 0.0 { a / b } else { 0.0 }
}

/// What `--find-capacity` found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Capacity {
    /// The largest sensor count that held (`None`: not even one).
    pub sensors: Option<usize>,
    /// Frames per second of each sensor.
    pub rate_hz: f64,
    /// The p99 a run had to stay within, ms.
    pub p99_budget_ms: f64,
    /// The share of offered frames a run could drop, %.
    pub max_drop_percent: f64,
    /// The search's upper bound, and whether it still held there.
    pub max_sensors: usize,
    /// Whether the largest count tried still held (the capacity may be higher).
    pub hit_max: bool,
}

impl Capacity {
    /// The one-line answer, e.g. "4 sensors at 10 Hz within p99 100 ms".
    pub fn line(&self, transport: &str) -> String {
        let budget = format!(
            "at {} Hz within p99 {} ms and {}% drops ({transport}, open loop)",
            num(self.rate_hz),
            num(self.p99_budget_ms),
            num(self.max_drop_percent)
        );
        match self.sensors {
            None => format!("no sensor count held: not even 1 sensor {budget}"),
            Some(n) if self.hit_max => {
                format!("at least {n} sensors {budget} (the search stopped at --max-sensors)")
            }
            Some(1) => format!("1 sensor {budget}"),
            Some(n) => format!("{n} sensors {budget}"),
        }
    }
}

/// A number without trailing zeros (10, 0.5, 2.25).
fn num(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Everything one invocation measured.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The model file.
    pub model: String,
    /// The model's name and version from its metadata.
    pub model_name: String,
    /// The execution device the engine ran on.
    pub device: String,
    /// CPUs available to the process.
    pub cpus: usize,
    /// Inference workers of the engine.
    pub workers: usize,
    /// ONNX Runtime intra-op threads per session.
    pub intra_threads: usize,
    /// Largest batch the engine forms.
    pub max_batch: usize,
    /// The engine's queue bound.
    pub queue_size: usize,
    /// Open loop: frames a sensor may have unanswered.
    pub max_in_flight: usize,
    /// Frames of one gRPC `DetectStream` the server keeps in flight.
    pub stream_window: usize,
    /// `--sensor-keys` of the UDP sensors (empty: none).
    pub sensor_keys: String,
    /// Bare inference measured before the first run.
    pub bare: Bare,
    /// Every run, in order.
    pub runs: Vec<RunFigures>,
    /// `--find-capacity`: what the search found.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub capacity: Option<Capacity>,
}

fn f1(v: f64) -> String {
    format!("{v:.1}")
}

fn f2(v: f64) -> String {
    format!("{v:.2}")
}

/// The Markdown report.
pub fn table(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n## cyolo loadtest: {} on {} ({} CPUs), {} worker(s), intra-threads {}, max batch {}, \
         queue {}\n",
        r.model_name, r.device, r.cpus, r.workers, r.intra_threads, r.max_batch, r.queue_size
    );
    let _ = writeln!(
        s,
        "Bare inference back to back, same engine, same process: **{} frames/s** \
         (mean {} ms in ONNX Runtime, {} runs at batch {}).\n",
        f1(r.bare.frames_per_s),
        f2(r.bare.mean_inference_ms),
        r.bare.runs,
        r.bare.batch
    );
    if !r.sensor_keys.is_empty() {
        let _ = writeln!(s, "UDP sensors' extra keys: `{}`.\n", r.sensor_keys);
    }
    s.push_str(
        "| transport | mode | sensors | rate Hz | offered | answered | frames/s | p50 ms | \
         p90 ms | p99 ms | max ms | queue_full | timeout | errors | client_backlog | \
         superseded | server queue ms | server inference ms | server total ms | \
         inference × bare |\n",
    );
    s.push_str(
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\
         ---:|---:|---:|\n",
    );
    for f in &r.runs {
        let mark = match f.held {
            Some(true) => " ✓",
            Some(false) => " ✗",
            None => "",
        };
        let d = &f.drops;
        let _ = writeln!(
            s,
            "| {} | {} | {}{mark} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | \
             {} | {} | {} | {} | {} |",
            f.transport,
            f.mode,
            f.sensors,
            f.rate_hz.map_or("-".into(), num),
            f.offered,
            f.answered,
            f1(f.frames_per_s),
            f1(f.latency.p50_ms),
            f1(f.latency.p90_ms),
            f1(f.latency.p99_ms),
            f1(f.latency.max_ms),
            d.queue_full,
            d.timeout,
            d.other,
            d.client_backlog,
            d.superseded,
            f2(f.server_mean_ms.queue),
            f2(f.server_mean_ms.inference),
            f2(f.server_mean_ms.total),
            f2(f.inference_vs_bare),
        );
    }
    s.push_str(
        "\nLatency: open loop from each frame's intended send time, closed loop from its send, \
         to the answer's last byte; UDP: the server's own time from the rotation's last packet \
         to the published answer. \"server ...\" are the answers' own mean `timings_ms`; \
         \"inference × bare\" is the mean server inference stage over the bare back-to-back \
         mean above. Frames in flight per sensor at most ",
    );
    let _ = writeln!(
        s,
        "{} (open loop; gRPC stream window {}).",
        r.max_in_flight, r.stream_window
    );
    if let Some(c) = &r.capacity {
        let transport = r.runs.first().map_or("?", |f| f.transport);
        let _ = writeln!(s, "\n**{}**", c.line(transport));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn report() -> Report {
        let bare = Bare {
            runs: 100,
            batch: 1,
            frames_per_s: 50.0,
            mean_inference_ms: 18.0,
        };
        let mut rec = Recorder::new();
        for _ in 0..50 {
            rec.answered(
                Duration::from_millis(25),
                Stages {
                    queue: 1.0,
                    inference: 27.0,
                    total: 30.0,
                },
            );
        }
        rec.dropped(super::super::stats::DropCause::ClientBacklog);
        let mut run = RunFigures::new("http", "open", 1, Some(10.0), 5.0, &rec, &bare);
        run.held = Some(true);
        Report {
            model: "m.onnx".into(),
            model_name: "cyolo 1".into(),
            device: "cpu".into(),
            cpus: 2,
            workers: 1,
            intra_threads: 0,
            max_batch: 1,
            queue_size: 16,
            max_in_flight: 8,
            stream_window: 4,
            sensor_keys: "cover=surround".into(),
            bare,
            runs: vec![run],
            capacity: Some(Capacity {
                sensors: Some(1),
                rate_hz: 10.0,
                p99_budget_ms: 100.0,
                max_drop_percent: 1.0,
                max_sensors: 64,
                hit_max: false,
            }),
        }
    }

    #[test]
    fn a_run_row_carries_every_figure() {
        let r = report();
        let f = &r.runs[0];
        assert_eq!((f.offered, f.answered), (51, 50));
        assert!((f.frames_per_s - 10.0).abs() < 1e-9);
        assert!((f.inference_vs_bare - 1.5).abs() < 1e-9);
        assert!((f.drop_percent - 100.0 / 51.0).abs() < 1e-9);
        let t = table(&r);
        assert!(t.contains("**50.0 frames/s**"), "{t}");
        assert!(
            t.contains("at batch 1") && t.contains("extra keys: `cover=surround`"),
            "{t}"
        );
        assert!(
            t.contains("| http | open | 1 ✓ | 10 | 51 | 50 | 10.0 | 25.0 |"),
            "{t}"
        );
        assert!(
            t.contains("| 0 | 0 | 0 | 1 | 0 | 1.00 | 27.00 | 30.00 | 1.50 |"),
            "{t}"
        );
        assert!(
            t.contains("**1 sensor at 10 Hz within p99 100 ms and 1% drops (http, open loop)**"),
            "{t}"
        );
        // Every row has as many cells as the header.
        let cells = |l: &str| l.matches('|').count();
        let lines: Vec<&str> = t.lines().filter(|l| l.starts_with('|')).collect();
        assert!(lines.iter().all(|l| cells(l) == cells(lines[0])), "{t}");
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["runs"][0]["drops"]["client_backlog"], 1);
        assert_eq!(json["capacity"]["sensors"], 1);
    }

    #[test]
    fn capacity_lines() {
        let mut c = report().capacity.unwrap();
        c.sensors = Some(4);
        assert_eq!(
            c.line("grpc"),
            "4 sensors at 10 Hz within p99 100 ms and 1% drops (grpc, open loop)"
        );
        c.hit_max = true;
        assert!(c.line("grpc").starts_with("at least 4 sensors"));
        c.sensors = None;
        assert!(c.line("udp").starts_with("no sensor count held"));
        assert_eq!(
            (num(0.5), num(2.25), num(100.0)),
            ("0.5".into(), "2.25".into(), "100".into())
        );
        assert_eq!((ratio(3.0, 2.0), ratio(1.0, 0.0)), (1.5, 0.0));
    }
}
