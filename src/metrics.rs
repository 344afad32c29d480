//! Prometheus metrics of the detection service, in their own [`Registry`].
//!
//! Names follow the Prometheus naming guide: one prefix (`cyolo_`), base units
//! (seconds), `_total` counters, explicit histogram buckets.
//!
//! | metric | type | labels |
//! |---|---|---|
//! | `cyolo_stage_duration_seconds` | histogram | `stage` (parse, bev, queue, inference, decode, total) |
//! | `cyolo_sensor_stage_duration_seconds` | histogram | `stage` (socket, slot, track, answered): a sensor's frames around the pipeline |
//! | `cyolo_request_duration_seconds` | histogram | `transport` |
//! | `cyolo_frames_total` | counter | `transport`, `outcome` (`ok` or an error kind) |
//! | `cyolo_points_total` | counter | |
//! | `cyolo_points_dropped_total` | counter | |
//! | `cyolo_detections_total` | counter | `class` |
//! | `cyolo_errors_total` | counter | `kind` |
//! | `cyolo_queue_depth` | gauge | |
//! | `cyolo_grpc_streams` | gauge | open gRPC `DetectStream` calls |
//! | `cyolo_frames_per_second` | gauge | answered frames over the last [`FPS_WINDOW`] |
//! | `cyolo_batch_size` | histogram | |
//! | `cyolo_model_info` | gauge (= 1) | `name`, `version`, `device`, `trained` (the model in service) |
//! | `cyolo_model_reloads_total` | counter | `outcome` (`ok`, `refused`) |
//! | `cyolo_model_loaded_timestamp_seconds` | gauge | when the model in service was put in |
//! | `cyolo_auth_requests_total` | counter | `client` (`-`: no or unknown key), `transport`, `outcome` (`ok`, `unauthorized`, `forbidden`); only with API keys |

use crate::auth::{Client, Denial, KeySet, UNKNOWN_CLIENT};
use crate::pipeline::{
    ErrorKind, FrameOutput, IntoEnumIterator, OutcomeSink, PipelineError, STAGES, SensorStage,
    Transport,
};
use prometheus::{
    Encoder, Gauge, Histogram, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge,
    IntGaugeVec, Opts, Registry, TextEncoder,
};
use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The metric name prefix.
pub const PREFIX: &str = "cyolo";
/// The window `cyolo_frames_per_second` averages over.
pub const FPS_WINDOW: Duration = Duration::from_secs(10);
/// Buckets of the duration histograms, seconds (0.1 ms … 2 s).
pub const DURATION_BUCKETS: [f64; 16] = [
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0,
    1.5, 2.0,
];
/// Buckets of `cyolo_batch_size`.
pub const BATCH_BUCKETS: [f64; 8] = [1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 16.0, 32.0];
/// The `Content-Type` of [`Metrics::render`].
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// A metric could not be created or encoded.
#[derive(Debug, thiserror::Error)]
#[error("metrics: {0}")]
pub struct MetricsError(#[from] prometheus::Error);

/// The service's metrics.
pub struct Metrics {
    registry: Registry,
    stage: HistogramVec,
    sensor_stage: HistogramVec,
    request: HistogramVec,
    frames: IntCounterVec,
    points: IntCounter,
    dropped: IntCounter,
    detections: IntCounterVec,
    errors: IntCounterVec,
    queue_depth: IntGauge,
    streams: IntGauge,
    fps: Gauge,
    batch: Histogram,
    model_info: IntGaugeVec,
    reloads: IntCounterVec,
    loaded_at: Gauge,
    auth: IntCounterVec,
    answered: Mutex<VecDeque<Instant>>,
    /// Frames answered / refused since start, every transport (for the drain log line).
    totals: [AtomicU64; 2],
    started: Instant,
}

impl std::fmt::Debug for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Metrics").finish_non_exhaustive()
    }
}

fn name(n: &str) -> String {
    format!("{PREFIX}_{n}")
}

impl Metrics {
    /// Creates and registers every metric in a fresh registry.
    pub fn new() -> Result<Metrics, MetricsError> {
        let registry = Registry::new();
        let hist = |n: &str, help: &str, buckets: &[f64], labels: &[&str]| {
            HistogramVec::new(
                HistogramOpts::new(name(n), help).buckets(buckets.to_vec()),
                labels,
            )
        };
        let stage = hist(
            "stage_duration_seconds",
            "Time spent in each pipeline stage per frame.",
            &DURATION_BUCKETS,
            &["stage"],
        )?;
        let sensor_stage = hist(
            "sensor_stage_duration_seconds",
            "A sensor's frames (UDP rotations, frames pushed with a sensor's name) around the \
             pipeline, from arrival (a rotation's last packet): slot, until its turn at the \
             sensor's tracker; track, the tracker and zones; answered, until the answer went \
             to the sensor's subscribers.",
            &DURATION_BUCKETS,
            &["stage"],
        )?;
        let request = hist(
            "request_duration_seconds",
            "Time from request arrival to response, by transport.",
            &DURATION_BUCKETS,
            &["transport"],
        )?;
        let frames = IntCounterVec::new(
            Opts::new(
                name("frames_total"),
                "Frames received, by transport and outcome.",
            ),
            &["transport", "outcome"],
        )?;
        let points = IntCounter::new(name("points_total"), "Points received in answered frames.")?;
        let dropped = IntCounter::new(
            name("points_dropped_total"),
            "Non-finite points dropped from answered frames.",
        )?;
        let detections = IntCounterVec::new(
            Opts::new(name("detections_total"), "Detections returned, by class."),
            &["class"],
        )?;
        let errors = IntCounterVec::new(
            Opts::new(name("errors_total"), "Requests that failed, by error kind."),
            &["kind"],
        )?;
        let queue_depth = IntGauge::new(name("queue_depth"), "Frames waiting for inference.")?;
        let streams = IntGauge::new(name("grpc_streams"), "Open gRPC DetectStream calls.")?;
        let fps = Gauge::new(
            name("frames_per_second"),
            "Frames answered per second over the last 10 seconds.",
        )?;
        let batch = Histogram::with_opts(
            HistogramOpts::new(name("batch_size"), "Frames per inference batch.")
                .buckets(BATCH_BUCKETS.to_vec()),
        )?;
        let model_info = IntGaugeVec::new(
            Opts::new(name("model_info"), "The served model (value is always 1)."),
            &["name", "version", "device", "trained"],
        )?;
        let reloads = IntCounterVec::new(
            Opts::new(
                name("model_reloads_total"),
                "Model reloads (POST /v1/admin/reload, SIGHUP), by outcome.",
            ),
            &["outcome"],
        )?;
        let loaded_at = Gauge::new(
            name("model_loaded_timestamp_seconds"),
            "Unix time at which the model in service was put in service.",
        )?;
        for outcome in ["ok", "refused"] {
            reloads.with_label_values(&[outcome]);
        }
        registry.register(Box::new(reloads.clone()))?;
        registry.register(Box::new(loaded_at.clone()))?;
        let auth = IntCounterVec::new(
            Opts::new(
                name("auth_requests_total"),
                "Requests checked against the API keys, by client, transport and outcome.",
            ),
            &["client", "transport", "outcome"],
        )?;
        registry.register(Box::new(auth.clone()))?;
        registry.register(Box::new(stage.clone()))?;
        registry.register(Box::new(sensor_stage.clone()))?;
        registry.register(Box::new(request.clone()))?;
        registry.register(Box::new(frames.clone()))?;
        registry.register(Box::new(points.clone()))?;
        registry.register(Box::new(dropped.clone()))?;
        registry.register(Box::new(detections.clone()))?;
        registry.register(Box::new(errors.clone()))?;
        registry.register(Box::new(queue_depth.clone()))?;
        registry.register(Box::new(streams.clone()))?;
        registry.register(Box::new(fps.clone()))?;
        registry.register(Box::new(batch.clone()))?;
        registry.register(Box::new(model_info.clone()))?;
        // Every series with a known label value exists from the start at zero, so
        // dashboards and alerts read 0 rather than "no data" before the first frame or error.
        for s in STAGES {
            stage.with_label_values(&[s]);
        }
        for s in SensorStage::iter() {
            sensor_stage.with_label_values(&[s.as_str()]);
        }
        for t in Transport::ALL {
            request.with_label_values(&[t.as_str()]);
            frames.with_label_values(&[t.as_str(), "ok"]);
            for kind in ErrorKind::iter() {
                frames.with_label_values(&[t.as_str(), kind.as_str()]);
            }
        }
        for kind in ErrorKind::iter() {
            errors.with_label_values(&[kind.as_str()]);
        }
        Ok(Metrics {
            registry,
            stage,
            sensor_stage,
            request,
            frames,
            points,
            dropped,
            detections,
            errors,
            queue_depth,
            streams,
            fps,
            batch,
            model_info,
            reloads,
            loaded_at,
            auth,
            answered: Mutex::new(VecDeque::new()),
            totals: [AtomicU64::new(0), AtomicU64::new(0)],
            started: Instant::now(),
        })
    }

    /// The registry (to add more collectors).
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// Makes `cyolo_detections_total{class}` exist at zero for each of the model's classes.
    pub fn declare_classes<'a>(&self, classes: impl IntoIterator<Item = &'a str>) {
        for c in classes {
            self.detections.with_label_values(&[c]);
        }
    }

    /// Makes `cyolo_auth_requests_total` exist at zero for every client of `keys` (outcomes
    /// `ok` and `forbidden`) and for unknown callers (`client="-"`, `unauthorized`), on the
    /// HTTP and gRPC transports.
    pub fn declare_auth_clients(&self, keys: &KeySet) {
        let forbidden = ErrorKind::Forbidden.as_str();
        let unauthorized = ErrorKind::Unauthorized.as_str();
        for t in [Transport::Http, Transport::Grpc] {
            let t = t.as_str();
            for c in keys.clients() {
                self.auth.with_label_values(&[c.name(), t, "ok"]);
                self.auth.with_label_values(&[c.name(), t, forbidden]);
            }
            self.auth
                .with_label_values(&[UNKNOWN_CLIENT, t, unauthorized]);
        }
    }

    /// Counts one request checked against the API keys: let in (`ok`) or refused.
    pub fn record_auth(&self, transport: Transport, checked: &Result<&Client, Denial>) {
        let (client, outcome) = match checked {
            Ok(c) => (c.name(), "ok"),
            Err(d) => (d.client(), PipelineError::from(d.clone()).kind().as_str()),
        };
        self.auth
            .with_label_values(&[client, transport.as_str(), outcome])
            .inc();
    }

    /// Counts one model reload, put in service (`true`) or refused.
    pub fn record_reload(&self, ok: bool) {
        let outcome = if ok { "ok" } else { "refused" };
        self.reloads.with_label_values(&[outcome]).inc();
    }

    /// Names the model `engine` serves: `cyolo_model_info` and its classes'
    /// `cyolo_detections_total` series (at start and after every reload).
    pub fn set_model_in_service(&self, engine: &crate::engine::Engine) {
        let meta = engine.meta();
        self.set_model_info(
            &meta.name,
            &meta.version,
            &engine.device().to_string(),
            meta.provenance.trained,
        );
        self.declare_classes(meta.classes.iter().map(|c| c.name.as_str()));
    }

    /// Sets `cyolo_model_info{name,version,device,trained} = 1` (the only series) and
    /// `cyolo_model_loaded_timestamp_seconds` to now.
    pub fn set_model_info(&self, name: &str, version: &str, device: &str, trained: bool) {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        self.loaded_at.set(now.as_secs_f64());
        self.model_info.reset();
        self.model_info
            .with_label_values(&[
                name,
                version,
                device,
                if trained { "true" } else { "false" },
            ])
            .set(1);
    }

    /// Records an answered frame: stage timings, points, detections, outcome `ok`.
    pub fn record_frame(&self, transport: Transport, out: &FrameOutput, elapsed: Duration) {
        let transport = transport.as_str();
        for (stage, d) in out.timings.stages() {
            self.stage
                .with_label_values(&[stage])
                .observe(d.as_secs_f64());
        }
        self.request
            .with_label_values(&[transport])
            .observe(elapsed.as_secs_f64());
        self.frames.with_label_values(&[transport, "ok"]).inc();
        self.totals[0].fetch_add(1, Ordering::Relaxed);
        self.points.inc_by(out.counts.points_in as u64);
        self.dropped.inc_by(out.counts.points_dropped as u64);
        for d in &out.detections {
            self.detections.with_label_values(&[d.class.as_str()]).inc();
        }
        let now = Instant::now();
        let mut q = self.answered.lock().unwrap_or_else(|e| e.into_inner());
        q.push_back(now);
        self.update_fps(&mut q, now);
    }

    /// Records a failed request of error kind `kind`.
    pub fn record_error(&self, transport: Transport, kind: ErrorKind, elapsed: Duration) {
        let (transport, kind) = (transport.as_str(), kind.as_str());
        self.request
            .with_label_values(&[transport])
            .observe(elapsed.as_secs_f64());
        self.frames.with_label_values(&[transport, kind]).inc();
        self.errors.with_label_values(&[kind]).inc();
        self.totals[1].fetch_add(1, Ordering::Relaxed);
    }

    /// Observes one inference batch's size.
    pub fn observe_batch(&self, size: usize) {
        self.batch.observe(size as f64);
    }

    /// Sets the queue depth gauge.
    pub fn set_queue_depth(&self, depth: usize) {
        self.queue_depth.set(depth as i64);
    }

    /// Adds `delta` (+1 opened, −1 closed) to the open-stream gauge.
    pub fn add_streams(&self, delta: i64) {
        self.streams.add(delta);
    }

    /// Open gRPC streams, as of now.
    pub fn streams(&self) -> i64 {
        self.streams.get()
    }

    fn update_fps(&self, q: &mut VecDeque<Instant>, now: Instant) {
        while q
            .front()
            .is_some_and(|t| now.duration_since(*t) > FPS_WINDOW)
        {
            q.pop_front();
        }
        // Until the service has run a whole window, average over its lifetime.
        let span = now
            .duration_since(self.started)
            .min(FPS_WINDOW)
            .as_secs_f64();
        self.fps.set(if span > 0.0 {
            q.len() as f64 / span
        } else {
            0.0
        });
    }

    /// `(answered, refused)`: frames answered and refused since start, every transport
    /// (the sums of `cyolo_frames_total` over `outcome="ok"` and the error kinds).
    pub fn frame_totals(&self) -> (u64, u64) {
        (
            self.totals[0].load(Ordering::Relaxed),
            self.totals[1].load(Ordering::Relaxed),
        )
    }

    /// Frames per second over the window, as of now.
    pub fn frames_per_second(&self) -> f64 {
        let mut q = self.answered.lock().unwrap_or_else(|e| e.into_inner());
        self.update_fps(&mut q, Instant::now());
        self.fps.get()
    }

    /// The Prometheus text exposition of every metric ([`CONTENT_TYPE`]).
    pub fn render(&self) -> Result<String, MetricsError> {
        self.frames_per_second();
        let mut buf = Vec::new();
        TextEncoder::new().encode(&self.registry.gather(), &mut buf)?;
        Ok(String::from_utf8_lossy(&buf).into_owned())
    }
}

impl OutcomeSink for Metrics {
    fn record(
        &self,
        transport: Transport,
        outcome: Result<&FrameOutput, &PipelineError>,
        elapsed: Duration,
    ) {
        match outcome {
            Ok(out) => self.record_frame(transport, out, elapsed),
            Err(e) => self.record_error(transport, e.kind(), elapsed),
        }
    }

    fn record_sensor_stage(&self, stage: SensorStage, elapsed: Duration) {
        self.sensor_stage
            .with_label_values(&[stage.as_str()])
            .observe(elapsed.as_secs_f64());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::erpn::Detection3d;
    use crate::pipeline::{Counts, Timings};

    fn frame() -> FrameOutput {
        FrameOutput {
            detections: vec![Detection3d {
                class: "Car".into(),
                score: 0.9,
                box3d: crate::geometry::Box3d {
                    x: 10.0,
                    y: 1.0,
                    z: -1.0,
                    l: 3.9,
                    w: 1.6,
                    h: 1.5,
                    yaw: 0.1,
                },
            }],
            counts: Counts {
                points_in: 1000,
                points_dropped: 3,
                points_in_region: 500,
            },
            timings: Timings {
                parse: Duration::from_micros(50),
                bev: Duration::from_millis(1),
                queue: Duration::from_millis(2),
                inference: Duration::from_millis(30),
                decode: Duration::from_micros(300),
                total: Duration::from_millis(34),
            },
            batch_size: 1,
        }
    }

    #[test]
    fn renders_the_named_series() {
        let m = Metrics::new().unwrap();
        m.set_model_info("m", "1", "cpu", false);
        m.record_frame(Transport::Http, &frame(), Duration::from_millis(35));
        m.record_frame(Transport::Http, &frame(), Duration::from_millis(35));
        m.record_error(
            Transport::Http,
            ErrorKind::BadFrame,
            Duration::from_millis(1),
        );
        m.observe_batch(2);
        m.set_queue_depth(3);
        let text = m.render().unwrap();
        for want in [
            "cyolo_stage_duration_seconds_bucket{stage=\"inference\",le=\"0.05\"} 2",
            "cyolo_stage_duration_seconds_count{stage=\"parse\"} 2",
            "cyolo_request_duration_seconds_count{transport=\"http\"} 3",
            "cyolo_frames_total{outcome=\"ok\",transport=\"http\"} 2",
            "cyolo_frames_total{outcome=\"bad_frame\",transport=\"http\"} 1",
            "cyolo_points_total 2000",
            "cyolo_points_dropped_total 6",
            "cyolo_detections_total{class=\"Car\"} 2",
            "cyolo_errors_total{kind=\"bad_frame\"} 1",
            "cyolo_queue_depth 3",
            "cyolo_batch_size_count 1",
            "cyolo_model_info{device=\"cpu\",name=\"m\",trained=\"false\",version=\"1\"} 1",
            "cyolo_frames_per_second ",
            "le=\"0.0001\"",
            "le=\"2\"",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
        assert!(m.frames_per_second() > 0.0);
    }

    #[test]
    fn every_known_series_starts_at_zero() {
        let m = Metrics::new().unwrap();
        m.declare_classes(["Car", "Pedestrian"]);
        let text = m.render().unwrap();
        for t in Transport::ALL {
            let t = t.as_str();
            let ok = format!("cyolo_frames_total{{outcome=\"ok\",transport=\"{t}\"}} 0");
            assert!(text.contains(&ok), "missing {ok}");
            for kind in ErrorKind::iter() {
                let k = kind.as_str();
                let want = format!("cyolo_frames_total{{outcome=\"{k}\",transport=\"{t}\"}} 0");
                assert!(text.contains(&want), "missing {want}");
            }
        }
        for kind in ErrorKind::iter() {
            let want = format!("cyolo_errors_total{{kind=\"{}\"}} 0", kind.as_str());
            assert!(text.contains(&want), "missing {want}");
        }
        assert!(text.contains("cyolo_detections_total{class=\"Pedestrian\"} 0"));
        for stage in ["socket", "slot", "track", "answered"] {
            let want = format!("cyolo_sensor_stage_duration_seconds_count{{stage=\"{stage}\"}} 0");
            assert!(text.contains(&want), "missing {want}");
        }
    }

    #[test]
    fn a_sensor_frame_s_stages_land_in_their_own_buckets() {
        let m = Metrics::new().unwrap();
        m.record_sensor_stage(SensorStage::Slot, Duration::from_micros(200));
        m.record_sensor_stage(SensorStage::Track, Duration::from_millis(3));
        m.record_sensor_stage(SensorStage::Answered, Duration::from_millis(60));
        m.record_sensor_stage(SensorStage::Answered, Duration::from_millis(120));
        let text = m.render().unwrap();
        for want in [
            "cyolo_sensor_stage_duration_seconds_bucket{stage=\"slot\",le=\"0.00025\"} 1",
            "cyolo_sensor_stage_duration_seconds_bucket{stage=\"track\",le=\"0.0025\"} 0",
            "cyolo_sensor_stage_duration_seconds_bucket{stage=\"track\",le=\"0.005\"} 1",
            "cyolo_sensor_stage_duration_seconds_bucket{stage=\"answered\",le=\"0.1\"} 1",
            "cyolo_sensor_stage_duration_seconds_bucket{stage=\"answered\",le=\"0.25\"} 2",
            "cyolo_sensor_stage_duration_seconds_count{stage=\"answered\"} 2",
            "cyolo_sensor_stage_duration_seconds_sum{stage=\"answered\"} 0.18",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
        // The pipeline's own stages are not touched by a sensor's.
        assert!(text.contains("cyolo_stage_duration_seconds_count{stage=\"total\"} 0"));
    }

    #[test]
    fn auth_requests_are_counted_per_client() {
        use crate::auth::{Role, hash_key};
        let m = Metrics::new().unwrap();
        assert!(!m.render().unwrap().contains("cyolo_auth_requests_total"));
        let text = format!("ingest detect {}\n", hash_key("k1"));
        let keys = KeySet::parse(std::path::Path::new("k.txt"), &text).unwrap();
        m.declare_auth_clients(&keys);
        let text = m.render().unwrap();
        for t in ["http", "grpc"] {
            for (client, outcome) in [
                ("ingest", "ok"),
                ("ingest", "forbidden"),
                ("-", "unauthorized"),
            ] {
                let want = format!(
                    "cyolo_auth_requests_total{{client=\"{client}\",outcome=\"{outcome}\",transport=\"{t}\"}} 0"
                );
                assert!(text.contains(&want), "missing {want} in\n{text}");
            }
        }
        m.record_auth(Transport::Http, &keys.authorize(Some("k1"), Role::Detect));
        m.record_auth(Transport::Grpc, &keys.authorize(Some("k1"), Role::Admin));
        m.record_auth(Transport::Grpc, &keys.authorize(None, Role::Detect));
        m.record_auth(Transport::Grpc, &keys.authorize(Some("k2"), Role::Detect));
        let text = m.render().unwrap();
        for want in [
            "cyolo_auth_requests_total{client=\"ingest\",outcome=\"ok\",transport=\"http\"} 1",
            "cyolo_auth_requests_total{client=\"ingest\",outcome=\"forbidden\",transport=\"grpc\"} 1",
            "cyolo_auth_requests_total{client=\"-\",outcome=\"unauthorized\",transport=\"grpc\"} 2",
        ] {
            assert!(text.contains(want), "missing {want} in\n{text}");
        }
    }

    #[test]
    fn fps_forgets_old_frames() {
        let m = Metrics::new().unwrap();
        let mut q = VecDeque::from([Instant::now() - Duration::from_secs(30)]);
        m.update_fps(&mut q, Instant::now());
        assert!(q.is_empty());
        assert_eq!(m.fps.get(), 0.0);
    }
}
