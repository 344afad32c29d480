//! The runs of a load test: for each run of the profile (or each step of the capacity
//! search) a freshly built service on loopback ports, its sensors driven over their
//! transport, the run's figures; the bare inference rate measured on the first run's engine
//! before its traffic starts; and the [`Report`] of them all.

use super::drive;
use super::error::{BoxError, LoadtestError};
use super::grpc::StreamSensor;
use super::http;
use super::report::{Bare, Capacity, Report, RunFigures};
use super::schedule::{CapacitySearch, Schedule, holds};
use super::settings::{Mode, Plan, Settings, Transport, WARMUP_WAIT};
use super::stats::{Outcome, Recorder};
use super::udp;
use crate::bev::BevEncoder;
use crate::engine::Engine;
use crate::grpc::GrpcConfig;
use crate::pipeline::PipelineConfig;
use crate::pointcloud;
use crate::service::{Service, ServiceConfig};
use bytes::Bytes;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;

/// Time for every sensor task to start before the first frame is due.
const LEAD: Duration = Duration::from_millis(100);

/// Builds the served stack of one run from the model file and the run's service config
/// (what `cyolo serve` builds), warmed up.
pub type BuildService<'a> = dyn FnMut(&Path, ServiceConfig) -> Result<Service, BoxError> + 'a;

/// Runs of one frame's BEV tensor on the served engine at `batch` (the UDP sensors' views
/// a rotation: 2 with `cover=surround`, the frame in every slot), one after another, for
/// `span` (at least 3 runs).
async fn bare_inference(
    engine: &Engine,
    frame: &[u8],
    batch: usize,
    span: Duration,
) -> Result<Bare, LoadtestError> {
    let spec = &engine.meta().bev;
    let points = pointcloud::parse(frame, usize::MAX)
        .map_err(|e| LoadtestError::step("the first frame", e))?;
    let mut encoder = BevEncoder::new(spec);
    let mut input = encoder.tensor(batch);
    let views: Vec<&[crate::pointcloud::Point]> = vec![&points.points; batch];
    encoder.encode_batch(&views, &mut input);
    let (mut runs, mut inference) = (0u64, Duration::ZERO);
    let t = Instant::now();
    while t.elapsed() < span || runs < 3 {
        let out = engine
            .submit(input)
            .map_err(|r| LoadtestError::step("bare inference", r.error))?
            .await
            .map_err(|e| LoadtestError::step("bare inference answer", e))?;
        out.result
            .map_err(|e| LoadtestError::step("bare inference", e))?;
        input = out.input;
        inference += out.inference;
        runs += 1;
    }
    Ok(Bare {
        runs,
        batch,
        frames_per_s: runs as f64 / t.elapsed().as_secs_f64(),
        mean_inference_ms: inference.as_secs_f64() * 1e3 / runs as f64,
    })
}

/// The frames' share of one run.
struct Load<'a> {
    settings: &'a Settings,
    /// Views a rotation of the UDP sensors (1 without them): the bare figure's batch.
    views: usize,
    frames: Arc<Vec<Bytes>>,
    capture: Option<Arc<udp::Capture>>,
}

/// HTTP sensors, open or closed loop.
async fn drive_http(
    load: &Load<'_>,
    mode: Mode,
    n: usize,
    addr: SocketAddr,
) -> Result<Recorder, LoadtestError> {
    let s = load.settings;
    let url: Arc<str> = format!("http://{addr}/v1/detect").into();
    let start = Instant::now() + LEAD;
    let mut tasks = Vec::with_capacity(n);
    for i in 0..n {
        let client = http::client(s.client_timeout(), s.max_in_flight)?;
        let target = http::Target {
            url: url.clone(),
            sensor: format!("s{i}").into(),
        };
        let send = move |body: Bytes| http::post(client.clone(), target.clone(), body);
        tasks.push(spawn_sensor(load, mode, i, n, start, send));
    }
    let mut record = Recorder::new();
    for t in tasks {
        record.merge(&t.await.map_err(|e| LoadtestError::step("sensor task", e))?);
    }
    Ok(record)
}

/// Sensor `i` of `n`, sending through `send` from `start`, open or closed loop as asked.
fn spawn_sensor<F, Fut>(
    load: &Load<'_>,
    mode: Mode,
    i: usize,
    n: usize,
    start: Instant,
    send: F,
) -> tokio::task::JoinHandle<Recorder>
where
    F: Fn(Bytes) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Outcome> + Send + 'static,
{
    let s = load.settings;
    let frames = load.frames.clone();
    let (rate, max, warmup, duration) = (s.rate, s.max_in_flight, s.warmup(), s.duration());
    tokio::spawn(async move {
        match mode {
            Mode::Open => {
                let sched = Schedule::new(rate, warmup, duration, i, n);
                drive::open_loop(start, sched, max, frames, i, send).await
            }
            Mode::Closed => drive::closed_loop(start, warmup, duration, frames, i, send).await,
        }
    })
}

/// gRPC sensors, one stream each, open or closed loop.
async fn drive_grpc(
    load: &Load<'_>,
    mode: Mode,
    n: usize,
    addr: SocketAddr,
) -> Result<Recorder, LoadtestError> {
    let s = load.settings;
    let mut streams = Vec::with_capacity(n);
    for i in 0..n {
        streams.push(
            StreamSensor::open(addr, &format!("s{i}"), s.max_in_flight, s.client_timeout()).await?,
        );
    }
    let start = Instant::now() + LEAD;
    let mut tasks = Vec::with_capacity(n);
    for (i, (sensor, _)) in streams.iter().enumerate() {
        let s = sensor.clone();
        let send = move |body: Bytes| s.send(body);
        tasks.push(spawn_sensor(load, mode, i, n, start, send));
    }
    let mut record = Recorder::new();
    for t in tasks {
        record.merge(&t.await.map_err(|e| LoadtestError::step("sensor task", e))?);
    }
    // Every frame has its outcome: end the streams, let the readers go.
    for (sensor, reader) in streams {
        sensor.close();
        if tokio::time::timeout(Duration::from_secs(5), reader)
            .await
            .is_err()
        {
            tracing::warn!("a DetectStream did not end within 5 s after closing");
        }
    }
    Ok(record)
}

/// One run of `plan` on a freshly built service; with `measure_bare`, the bare inference
/// figure first.
fn run_once(
    load: &Load<'_>,
    rt: &tokio::runtime::Runtime,
    build: &mut BuildService<'_>,
    progress: &mut dyn FnMut(&str),
    plan: Plan,
    measure_bare: bool,
) -> Result<(Recorder, Option<Bare>, Arc<Engine>), LoadtestError> {
    let s = load.settings;
    let n = plan.sensors;
    let sensors = match plan.transport {
        Transport::Udp => (0..n)
            .map(|i| udp::spec(i, &s.sensor_keys))
            .collect::<Result<Vec<_>, LoadtestError>>()?,
        _ => Vec::new(),
    };
    let config = ServiceConfig {
        sensors,
        pipeline: PipelineConfig {
            timeout: Duration::from_millis(s.request_timeout_ms),
            ..PipelineConfig::default()
        },
        grpc: GrpcConfig {
            stream_window: s.grpc_stream_window,
            ..GrpcConfig::default()
        },
        ..ServiceConfig::default()
    };
    let service = build(&s.model, config).map_err(LoadtestError::Other)?;
    if !service.engine().is_ready() {
        return Err(LoadtestError::Stalled(format!(
            "the served engine did not warm up within {WARMUP_WAIT:?}"
        )));
    }
    let engine = service.engine().clone();
    let hub = service.sensors().clone();
    let metrics = service.metrics().clone();
    rt.block_on(async {
        let bare = if measure_bare {
            progress(&format!(
                "bare inference back to back for {} s ...",
                s.bare_s
            ));
            let span = Duration::from_secs_f64(s.bare_s);
            let batch = load.views;
            Some(bare_inference(&engine, &load.frames[0], batch, span).await?)
        } else {
            None
        };
        // What `cyolo serve` runs, on loopback ports.
        let bind = || tokio::net::TcpListener::bind("127.0.0.1:0");
        let (http_l, grpc_l) = (bind().await?, bind().await?);
        let (http_addr, grpc_addr) = (http_l.local_addr()?, grpc_l.local_addr()?);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(service.serve(http_l, Some(grpc_l), async {
            let _ = stopped.await;
        }));
        let record = match plan.transport {
            Transport::Http => drive_http(load, plan.mode, n, http_addr).await,
            Transport::Grpc => drive_grpc(load, plan.mode, n, grpc_addr).await,
            Transport::Udp => match load.capture.clone() {
                Some(capture) => {
                    let plan = udp::UdpPlan {
                        capture,
                        rate_hz: s.rate,
                        warmup: s.warmup(),
                        duration: s.duration(),
                        drain: s.client_timeout(),
                    };
                    udp::drive(&hub, &metrics, &plan).await
                }
                None => Err(LoadtestError::Input("no capture loaded".into())),
            },
        };
        let _ = stop.send(());
        server
            .await
            .map_err(|e| LoadtestError::step("server task", e))?
            .map_err(LoadtestError::other)?;
        Ok((record?, bare))
    })
    .map(|(r, b)| (r, b, engine))
}

/// Runs every run `settings` asks for, sending `frames` (HTTP and gRPC sensors, round
/// robin; the first also for the bare inference figure), each on a service from `build`;
/// `progress` gets a line as each run starts and ends (what `cyolo loadtest` writes to
/// stderr).
pub fn run(
    settings: &Settings,
    frames: Vec<Bytes>,
    build: &mut BuildService<'_>,
    progress: &mut dyn FnMut(&str),
) -> Result<Report, LoadtestError> {
    settings.check()?;
    if frames.is_empty() {
        return Err(LoadtestError::Input("no frames to send".into()));
    }
    let plans = settings.plans();
    let first_udp = udp::spec(0, &settings.sensor_keys)?;
    let capture = if plans.iter().any(|p| p.transport == Transport::Udp) {
        let c = udp::load_capture(&settings.pcap, &first_udp)?;
        progress(&format!(
            "capture {}: {} whole {} rotations a loop at {:.2} Hz; replayed at {:.3}× for {} Hz",
            settings.pcap.display(),
            c.rotations,
            udp::SENSOR_TYPE,
            c.rotation_hz,
            settings.rate / c.rotation_hz,
            settings.rate
        ));
        Some(Arc::new(c))
    } else {
        None
    };
    let load = Load {
        settings,
        views: if capture.is_some() {
            first_udp.cover.views().len()
        } else {
            1
        },
        frames: Arc::new(frames),
        capture,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("cyolo-loadtest")
        .build()?;
    let (mut bare, mut engine) = (None::<Bare>, None::<Arc<Engine>>);
    let mut runs = Vec::new();
    let mut one = |plan: Plan, runs: &mut Vec<RunFigures>| -> Result<RunFigures, LoadtestError> {
        let (transport, mode, n) = (plan.transport.name(), plan.mode.name(), plan.sensors);
        let rate = (plan.mode == Mode::Open).then_some(settings.rate);
        progress(&format!(
            "{transport} {mode} loop: {n} sensor(s){} for {} s after {} s of warm-up ...",
            rate.map_or(String::new(), |r| format!(" at {r} Hz")),
            settings.duration_s,
            settings.warmup_s
        ));
        let (record, b, e) = run_once(&load, &rt, build, progress, plan, bare.is_none())?;
        bare = bare.or(b);
        engine.get_or_insert(e);
        let fig = RunFigures::new(
            transport,
            mode,
            n,
            rate,
            settings.duration_s,
            &record,
            &bare.unwrap_or_default(),
        );
        progress(&format!(
            "  answered {} of {}, {:.1} frames/s, p99 {:.1} ms, drops {:.2}%",
            fig.answered, fig.offered, fig.frames_per_s, fig.latency.p99_ms, fig.drop_percent
        ));
        runs.push(fig.clone());
        Ok(fig)
    };
    let capacity = if settings.find_capacity {
        let mut search = CapacitySearch::new(settings.max_sensors);
        while let Some(n) = search.next() {
            let fig = one(
                Plan {
                    sensors: n,
                    ..plans[0]
                },
                &mut runs,
            )?;
            let held = holds(
                fig.answered,
                fig.latency.p99_ms,
                fig.drop_percent / 100.0,
                settings.p99_budget_ms,
                settings.max_drop_percent / 100.0,
            );
            if let Some(last) = runs.last_mut() {
                last.held = Some(held);
            }
            search.record(n, held);
        }
        Some(Capacity {
            sensors: search.best(),
            rate_hz: settings.rate,
            p99_budget_ms: settings.p99_budget_ms,
            max_drop_percent: settings.max_drop_percent,
            max_sensors: settings.max_sensors,
            hit_max: search.hit_max(),
        })
    } else {
        for plan in plans {
            one(plan, &mut runs)?;
        }
        None
    };
    let engine = engine.ok_or_else(|| LoadtestError::Input("no run".into()))?;
    let c = engine.config();
    Ok(Report {
        model: settings.model.display().to_string(),
        model_name: format!("{} {}", engine.meta().name, engine.meta().version),
        device: engine.device().to_string(),
        cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        workers: c.workers,
        intra_threads: c.intra_threads,
        max_batch: c.max_batch,
        queue_size: c.queue_size,
        max_in_flight: settings.max_in_flight,
        stream_window: settings.grpc_stream_window,
        sensor_keys: settings.sensor_keys.trim().to_string(),
        bare: bare.unwrap_or_default(),
        runs,
        capacity,
    })
}
