//! `cyolo loadtest`: the served stack (what `cyolo serve` builds,
//! [`super::serve::build_service`]) in process on loopback ports, driven by N simulated
//! sensors for D seconds over HTTP, gRPC or UDP, open or closed loop; latency
//! percentiles from an HDR histogram, drops by cause, the server's own stage timings, and
//! the bare inference rate measured back to back in the same process before the run.
//! A [`Profile`] names a set of runs: one as the flags say, or `serving` (HTTP with one
//! client, HTTP with N, gRPC with N streams, all closed loop): every end-to-end figure of
//! the project comes from here, with one client per transport and one recorder.
//!
//! * [`schedule`]: the open-loop schedule, the recorded window, the capacity search;
//! * [`stats`]: per-sensor records (histogram, drops by cause, stage sums);
//! * [`drive`]: open and closed loop over any transport;
//! * [`http`], [`grpc`], [`udp`]: the transports;
//! * [`report`]: the figures, Markdown and JSON.
//!
//! Bounded: at most [`MAX_DURATION_S`] s a run, [`MAX_SENSORS`] sensors, and a capacity
//! search of at most [`MAX_SEARCH_S`] s in all; traffic goes to 127.0.0.1 only.

mod drive;
mod grpc;
mod http;
mod report;
mod schedule;
pub(super) mod stats;
mod udp;

use super::{DEFAULT_MODEL, EngineArgs, serve};
use anyhow::{Context, bail};
use bytes::Bytes;
use clap::ValueEnum;
use complex_yolo::bev::BevEncoder;
use complex_yolo::engine::Engine;
use complex_yolo::grpc::GrpcConfig;
use complex_yolo::pipeline::PipelineConfig;
use complex_yolo::pointcloud;
use complex_yolo::service::ServiceConfig;
use report::{Bare, Capacity, Report, RunFigures};
use schedule::{CapacitySearch, Schedule, holds};
use stats::Recorder;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;

/// Longest recorded window of one run, s.
pub const MAX_DURATION_S: f64 = 600.0;
/// Most simulated sensors.
pub const MAX_SENSORS: usize = 256;
/// Longest `--find-capacity` search in all (every step's warm-up + duration), s.
pub const MAX_SEARCH_S: f64 = 3600.0;
/// The capture the UDP sensors replay by default.
pub const DEFAULT_PCAP: &str = "../shared/data/velodyne/hdl32_example.pcap";
/// Longest wait for the served engine's warm-up.
const WARMUP_WAIT: Duration = Duration::from_secs(300);
/// Time for every sensor task to start before the first frame is due.
const LEAD: Duration = Duration::from_millis(100);
/// Client-side slack over the server's `--request-timeout-ms`.
const CLIENT_SLACK: Duration = Duration::from_secs(5);

/// How the simulated sensors reach the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// `POST /v1/detect`, one HTTP client per sensor.
    Http,
    /// One gRPC `DetectStream` per sensor.
    Grpc,
    /// Live Velodyne sensors: a real capture replayed into each sensor's UDP port.
    Udp,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Http => "http",
            Transport::Grpc => "grpc",
            Transport::Udp => "udp",
        }
    }
}

/// When a sensor sends its next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Every 1/rate s on a fixed schedule, whatever the answers (latency from the
    /// intended send time).
    Open,
    /// As soon as the previous frame is answered.
    Closed,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Open => "open",
            Mode::Closed => "closed",
        }
    }
}

/// A named set of runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Profile {
    /// One run as --transport, --mode and --sensors say (or the --find-capacity search).
    Single,
    /// Served traffic end to end, closed loop, in three runs: HTTP with one client, HTTP with
    /// --sensors clients, gRPC with --sensors DetectStreams (overrides --transport and --mode).
    Serving,
}

/// One run of a profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Plan {
    transport: Transport,
    mode: Mode,
    sensors: usize,
}

/// Arguments of `cyolo loadtest`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// single: one run as the flags say; serving: HTTP with 1 client, HTTP with --sensors
    /// clients and gRPC with --sensors streams, closed loop.
    #[arg(long, env = "CYOLO_LOADTEST_PROFILE", value_enum, default_value_t = Profile::Single)]
    pub profile: Profile,
    /// How the sensors send: http (POST /v1/detect), grpc (a DetectStream each) or udp
    /// (live Velodyne sensors fed by a replayed capture).
    #[arg(long, env = "CYOLO_LOADTEST_TRANSPORT", value_enum, default_value_t = Transport::Http)]
    pub transport: Transport,
    /// open: a frame every 1/rate s regardless of answers; closed: the next frame when the
    /// previous one is answered (UDP sensors are always open loop).
    #[arg(long, env = "CYOLO_LOADTEST_MODE", value_enum, default_value_t = Mode::Open)]
    pub mode: Mode,
    /// Simulated sensors (at most 256).
    #[arg(long, env = "CYOLO_LOADTEST_SENSORS", default_value_t = 1)]
    pub sensors: usize,
    /// Frames per second of each sensor in the open loop (UDP: rotations per second; the
    /// capture is replayed at rate / its recorded rotation rate).
    #[arg(long, env = "CYOLO_LOADTEST_RATE", default_value_t = 10.0)]
    pub rate: f64,
    /// Recorded seconds of each run (at most 600).
    #[arg(long, env = "CYOLO_LOADTEST_DURATION_S", default_value_t = 10.0)]
    pub duration_s: f64,
    /// Seconds of load before the recorded window (not recorded).
    #[arg(long, env = "CYOLO_LOADTEST_WARMUP_S", default_value_t = 2.0)]
    pub warmup_s: f64,
    /// Open loop: frames a sensor may have unanswered; a frame due beyond that is not sent
    /// and counts as a `client_backlog` drop.
    #[arg(long, env = "CYOLO_LOADTEST_MAX_IN_FLIGHT", default_value_t = 8)]
    pub max_in_flight: usize,
    /// Directory of KITTI .bin frames sent by HTTP and gRPC sensors (round robin, each
    /// sensor from its own offset) and used for the bare inference figure.
    #[arg(long, env = "CYOLO_LOADTEST_FRAMES", default_value = super::bench::DEFAULT_FRAMES)]
    pub frames: PathBuf,
    /// The HDL-32E capture UDP sensors replay, looped.
    #[arg(long, env = "CYOLO_LOADTEST_PCAP", default_value = DEFAULT_PCAP)]
    pub pcap: PathBuf,
    /// Open loop: run 1, 2, 3, ... sensors (each for the duration) until p99 exceeds
    /// --p99-budget-ms or drops exceed --max-drop-percent; report the largest that held.
    #[arg(long, env = "CYOLO_LOADTEST_FIND_CAPACITY")]
    pub find_capacity: bool,
    /// --find-capacity: the p99 latency a run must stay within, ms.
    #[arg(long, env = "CYOLO_LOADTEST_P99_BUDGET_MS", default_value_t = 100.0)]
    pub p99_budget_ms: f64,
    /// --find-capacity: the share of offered frames a run may drop, %.
    #[arg(long, env = "CYOLO_LOADTEST_MAX_DROP_PERCENT", default_value_t = 1.0)]
    pub max_drop_percent: f64,
    /// --find-capacity: the largest sensor count tried.
    #[arg(long, env = "CYOLO_LOADTEST_MAX_SENSORS", default_value_t = 64)]
    pub max_sensors: usize,
    /// Seconds of bare back-to-back inference measured before the first run.
    #[arg(long, env = "CYOLO_LOADTEST_BARE_S", default_value_t = 2.0)]
    pub bare_s: f64,
    /// The server's per-frame timeout, ms (`timeout` drops; the client waits 5 s longer).
    #[arg(
        long,
        env = "CYOLO_LOADTEST_REQUEST_TIMEOUT_MS",
        default_value_t = 10_000
    )]
    pub request_timeout_ms: u64,
    /// Frames of one gRPC DetectStream the server keeps in flight.
    #[arg(long, env = "CYOLO_LOADTEST_GRPC_STREAM_WINDOW", default_value_t = complex_yolo::grpc::DEFAULT_STREAM_WINDOW)]
    pub grpc_stream_window: usize,
    /// Also write the figures here as JSON.
    #[arg(long, env = "CYOLO_LOADTEST_JSON")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
}

impl Args {
    /// Refuses unbounded or meaningless settings.
    fn check(&self) -> anyhow::Result<()> {
        let finite = |v: f64| v.is_finite();
        if !(1..=MAX_SENSORS).contains(&self.sensors) {
            bail!("--sensors must be 1..={MAX_SENSORS}, got {}", self.sensors);
        }
        if !(finite(self.duration_s) && self.duration_s > 0.0 && self.duration_s <= MAX_DURATION_S)
        {
            bail!(
                "--duration-s must be > 0 and at most {MAX_DURATION_S} s, got {}",
                self.duration_s
            );
        }
        if !(finite(self.warmup_s) && (0.0..=MAX_DURATION_S).contains(&self.warmup_s)) {
            bail!(
                "--warmup-s must be 0..={MAX_DURATION_S} s, got {}",
                self.warmup_s
            );
        }
        if !(finite(self.rate) && self.rate > 0.0 && self.rate <= 1000.0) {
            bail!("--rate must be > 0 and at most 1000 Hz, got {}", self.rate);
        }
        if !(1..=1024).contains(&self.max_in_flight) {
            bail!(
                "--max-in-flight must be 1..=1024, got {}",
                self.max_in_flight
            );
        }
        if !(finite(self.bare_s) && self.bare_s > 0.0 && self.bare_s <= 60.0) {
            bail!("--bare-s must be > 0 and at most 60 s, got {}", self.bare_s);
        }
        if self.request_timeout_ms == 0 || self.grpc_stream_window == 0 {
            bail!("--request-timeout-ms and --grpc-stream-window must be at least 1");
        }
        if self.transport == Transport::Udp && self.mode == Mode::Closed {
            bail!(
                "UDP sensors are open loop (a Velodyne does not wait for answers): use --mode open"
            );
        }
        if self.find_capacity {
            if self.profile != Profile::Single {
                bail!("--find-capacity searches one transport: use --profile single");
            }
            if self.mode != Mode::Open {
                bail!("--find-capacity needs --mode open (a rate to hold)");
            }
            if !(1..=MAX_SENSORS).contains(&self.max_sensors) {
                bail!(
                    "--max-sensors must be 1..={MAX_SENSORS}, got {}",
                    self.max_sensors
                );
            }
            if !(finite(self.p99_budget_ms) && self.p99_budget_ms > 0.0) {
                bail!("--p99-budget-ms must be > 0, got {}", self.p99_budget_ms);
            }
            if !(finite(self.max_drop_percent) && (0.0..=100.0).contains(&self.max_drop_percent)) {
                bail!(
                    "--max-drop-percent must be 0..=100, got {}",
                    self.max_drop_percent
                );
            }
            let worst = self.max_sensors as f64 * (self.warmup_s + self.duration_s);
            if worst > MAX_SEARCH_S {
                bail!(
                    "--find-capacity could run {worst:.0} s (--max-sensors {} × (warm-up + \
                     duration)); at most {MAX_SEARCH_S} s: lower --max-sensors or --duration-s",
                    self.max_sensors
                );
            }
        }
        Ok(())
    }

    /// The runs of the profile (a `--find-capacity` search steps the sensors of the one run).
    fn plans(&self) -> Vec<Plan> {
        let plan = |transport, mode, sensors| Plan {
            transport,
            mode,
            sensors,
        };
        match self.profile {
            Profile::Single => vec![plan(self.transport, self.mode, self.sensors)],
            Profile::Serving => vec![
                plan(Transport::Http, Mode::Closed, 1),
                plan(Transport::Http, Mode::Closed, self.sensors),
                plan(Transport::Grpc, Mode::Closed, self.sensors),
            ],
        }
    }

    fn warmup(&self) -> Duration {
        Duration::from_secs_f64(self.warmup_s)
    }

    fn duration(&self) -> Duration {
        Duration::from_secs_f64(self.duration_s)
    }

    fn client_timeout(&self) -> Duration {
        Duration::from_millis(self.request_timeout_ms) + CLIENT_SLACK
    }
}

/// Every `*.bin` of `dir`, sorted by name.
fn load_frames(dir: &Path) -> anyhow::Result<Vec<Bytes>> {
    super::bench::bin_files(dir)?
        .iter()
        .map(|p| {
            std::fs::read(p)
                .map(Bytes::from)
                .with_context(|| format!("cannot read {}", p.display()))
        })
        .collect()
}

/// Batch-1 runs of one frame's BEV tensor on the served engine, one after another, for
/// `span` (at least 3 runs).
async fn bare_inference(engine: &Engine, frame: &[u8], span: Duration) -> anyhow::Result<Bare> {
    let spec = &engine.meta().bev;
    let points = pointcloud::parse(frame, usize::MAX).context("the first frame")?;
    let mut encoder = BevEncoder::new(spec);
    let mut input = encoder.tensor(1);
    encoder.encode(&points.points, &mut input);
    let (mut runs, mut inference) = (0u64, Duration::ZERO);
    let t = Instant::now();
    while t.elapsed() < span || runs < 3 {
        let out = engine
            .submit(input)
            .map_err(|r| r.error)
            .context("bare inference")?
            .await
            .context("bare inference answer")?;
        out.result.context("bare inference")?;
        input = out.input;
        inference += out.inference;
        runs += 1;
    }
    Ok(Bare {
        runs,
        frames_per_s: runs as f64 / t.elapsed().as_secs_f64(),
        mean_inference_ms: inference.as_secs_f64() * 1e3 / runs as f64,
    })
}

/// The frames' share of one run.
struct Load<'a> {
    args: &'a Args,
    frames: Arc<Vec<Bytes>>,
    capture: Option<Arc<udp::Capture>>,
}

/// HTTP sensors, open or closed loop.
async fn drive_http(
    load: &Load<'_>,
    mode: Mode,
    n: usize,
    addr: SocketAddr,
) -> anyhow::Result<Recorder> {
    let a = load.args;
    let url: Arc<str> = format!("http://{addr}/v1/detect").into();
    let start = Instant::now() + LEAD;
    let mut tasks = Vec::with_capacity(n);
    for i in 0..n {
        let client = http::client(a.client_timeout(), a.max_in_flight)?;
        let target = http::Target {
            url: url.clone(),
            sensor: format!("s{i}").into(),
        };
        let send = move |body: Bytes| http::post(client.clone(), target.clone(), body);
        tasks.push(spawn_sensor(load, mode, i, n, start, send));
    }
    let mut record = Recorder::new();
    for t in tasks {
        record.merge(&t.await.context("sensor task")?);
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
    Fut: std::future::Future<Output = stats::Outcome> + Send + 'static,
{
    let a = load.args;
    let frames = load.frames.clone();
    let (rate, max, warmup, duration) = (a.rate, a.max_in_flight, a.warmup(), a.duration());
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
) -> anyhow::Result<Recorder> {
    let a = load.args;
    let mut streams = Vec::with_capacity(n);
    for i in 0..n {
        streams.push(
            grpc::StreamSensor::open(addr, &format!("s{i}"), a.max_in_flight, a.client_timeout())
                .await?,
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
        record.merge(&t.await.context("sensor task")?);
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
    plan: Plan,
    measure_bare: bool,
) -> anyhow::Result<(Recorder, Option<Bare>, Arc<Engine>)> {
    let a = load.args;
    let n = plan.sensors;
    let sensors = match plan.transport {
        Transport::Udp => (0..n).map(udp::spec).collect::<anyhow::Result<Vec<_>>>()?,
        _ => Vec::new(),
    };
    let config = ServiceConfig {
        sensors,
        pipeline: PipelineConfig {
            timeout: Duration::from_millis(a.request_timeout_ms),
            ..PipelineConfig::default()
        },
        grpc: GrpcConfig {
            stream_window: a.grpc_stream_window,
            ..GrpcConfig::default()
        },
        ..ServiceConfig::default()
    };
    let service = serve::build_service(&a.model, &a.engine, config, WARMUP_WAIT)?;
    if !service.engine().is_ready() {
        bail!("the served engine did not warm up within {WARMUP_WAIT:?}");
    }
    let engine = service.engine().clone();
    let hub = service.sensors().clone();
    let metrics = service.metrics().clone();
    rt.block_on(async {
        let bare = if measure_bare {
            eprintln!("bare inference back to back for {} s ...", a.bare_s);
            let span = Duration::from_secs_f64(a.bare_s);
            Some(bare_inference(&engine, &load.frames[0], span).await?)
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
            Transport::Udp => {
                let plan = udp::UdpPlan {
                    capture: load.capture.clone().context("no capture loaded")?,
                    rate_hz: a.rate,
                    warmup: a.warmup(),
                    duration: a.duration(),
                    drain: a.client_timeout(),
                };
                udp::drive(&hub, &metrics, &plan).await
            }
        };
        let _ = stop.send(());
        server.await.context("server task")??;
        anyhow::Ok((record?, bare))
    })
    .map(|(r, b)| (r, b, engine))
}

/// Runs `cyolo loadtest`.
pub fn run(args: Args) -> anyhow::Result<()> {
    args.check()?;
    let frames = Arc::new(load_frames(&args.frames)?);
    let plans = args.plans();
    let capture = if plans.iter().any(|p| p.transport == Transport::Udp) {
        {
            let c = udp::load_capture(&args.pcap, &udp::spec(0)?)?;
            eprintln!(
                "capture {}: {} whole {} rotations a loop at {:.2} Hz; replayed at {:.3}× for {} Hz",
                args.pcap.display(),
                c.rotations,
                udp::SENSOR_TYPE,
                c.rotation_hz,
                args.rate / c.rotation_hz,
                args.rate
            );
            Some(Arc::new(c))
        }
    } else {
        None
    };
    let load = Load {
        args: &args,
        frames,
        capture,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("cyolo-loadtest")
        .build()?;
    let (mut bare, mut engine) = (None::<Bare>, None::<Arc<Engine>>);
    let mut runs = Vec::new();
    let mut one = |plan: Plan, runs: &mut Vec<RunFigures>| -> anyhow::Result<RunFigures> {
        let (transport, mode, n) = (plan.transport.name(), plan.mode.name(), plan.sensors);
        let rate = (plan.mode == Mode::Open).then_some(args.rate);
        eprintln!(
            "{transport} {mode} loop: {n} sensor(s){} for {} s after {} s of warm-up ...",
            rate.map_or(String::new(), |r| format!(" at {r} Hz")),
            args.duration_s,
            args.warmup_s
        );
        let (record, b, e) = run_once(&load, &rt, plan, bare.is_none())?;
        bare = bare.or(b);
        engine.get_or_insert(e);
        let fig = RunFigures::new(
            transport,
            mode,
            n,
            rate,
            args.duration_s,
            &record,
            &bare.unwrap_or_default(),
        );
        eprintln!(
            "  answered {} of {}, {:.1} frames/s, p99 {:.1} ms, drops {:.2}%",
            fig.answered, fig.offered, fig.frames_per_s, fig.latency.p99_ms, fig.drop_percent
        );
        runs.push(fig.clone());
        Ok(fig)
    };
    let capacity = if args.find_capacity {
        let mut search = CapacitySearch::new(args.max_sensors);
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
                args.p99_budget_ms,
                args.max_drop_percent / 100.0,
            );
            if let Some(last) = runs.last_mut() {
                last.held = Some(held);
            }
            search.record(n, held);
        }
        Some(Capacity {
            sensors: search.best(),
            rate_hz: args.rate,
            p99_budget_ms: args.p99_budget_ms,
            max_drop_percent: args.max_drop_percent,
            max_sensors: args.max_sensors,
            hit_max: search.hit_max(),
        })
    } else {
        for plan in plans {
            one(plan, &mut runs)?;
        }
        None
    };
    let engine = engine.context("no run")?;
    let c = engine.config();
    let report = Report {
        model: args.model.display().to_string(),
        model_name: format!("{} {}", engine.meta().name, engine.meta().version),
        device: engine.device().to_string(),
        cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        workers: c.workers,
        intra_threads: c.intra_threads,
        max_batch: c.max_batch,
        queue_size: c.queue_size,
        max_in_flight: args.max_in_flight,
        stream_window: args.grpc_stream_window,
        bare: bare.unwrap_or_default(),
        runs,
        capacity,
    };
    print!("{}", report::table(&report));
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, text + "\n").with_context(|| format!("cannot write {}", p.display()))?;
        println!("\nwrote {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(extra: &[&str]) -> Args {
        let argv = std::iter::once("loadtest").chain(extra.iter().copied());
        Cli::try_parse_from(argv).unwrap().args
    }

    #[test]
    fn defaults() {
        let a = parse(&[]);
        assert_eq!((a.transport, a.mode), (Transport::Http, Mode::Open));
        assert_eq!(a.profile, Profile::Single);
        assert_eq!(
            (a.sensors, a.rate, a.duration_s, a.warmup_s),
            (1, 10.0, 10.0, 2.0)
        );
        assert_eq!(
            (a.max_in_flight, a.p99_budget_ms, a.max_drop_percent),
            (8, 100.0, 1.0)
        );
        assert_eq!(a.frames, PathBuf::from(super::super::bench::DEFAULT_FRAMES));
        assert_eq!(a.pcap, PathBuf::from(DEFAULT_PCAP));
        assert!(!a.find_capacity && a.json.is_none());
        a.check().unwrap();
        let a = parse(&["--workers", "2", "--max-batch", "4", "--transport", "udp"]);
        assert_eq!((a.engine.workers, a.engine.max_batch), (2, 4));
        a.check().unwrap();
    }

    #[test]
    fn unbounded_or_meaningless_runs_are_refused() {
        let refused = |extra: &[&str], says: &str| {
            let e = parse(extra).check().unwrap_err().to_string();
            assert!(e.contains(says), "{extra:?}: {e}");
        };
        refused(&["--duration-s", "601"], "--duration-s");
        refused(&["--duration-s", "0"], "--duration-s");
        refused(&["--sensors", "257"], "--sensors");
        refused(&["--sensors", "0"], "--sensors");
        refused(&["--rate", "0"], "--rate");
        refused(&["--warmup-s=-1"], "--warmup-s");
        refused(&["--max-in-flight", "0"], "--max-in-flight");
        refused(&["--transport", "udp", "--mode", "closed"], "open loop");
        refused(&["--find-capacity", "--mode", "closed"], "--mode open");
        refused(
            &["--find-capacity", "--max-sensors", "300"],
            "--max-sensors",
        );
        refused(
            &[
                "--find-capacity",
                "--max-sensors",
                "200",
                "--duration-s",
                "60",
            ],
            "at most 3600 s",
        );
        refused(&["--find-capacity", "--max-drop-percent", "101"], "drop");
        refused(
            &["--find-capacity", "--profile", "serving"],
            "--profile single",
        );
        parse(&["--find-capacity", "--duration-s", "5"])
            .check()
            .unwrap();
        parse(&[
            "--mode",
            "closed",
            "--sensors",
            "256",
            "--duration-s",
            "600",
        ])
        .check()
        .unwrap();
    }

    #[test]
    fn profiles_name_their_runs() {
        let a = parse(&["--sensors", "3", "--transport", "udp"]);
        let plan = |transport, mode, sensors| Plan {
            transport,
            mode,
            sensors,
        };
        assert_eq!(a.plans(), vec![plan(Transport::Udp, Mode::Open, 3)]);
        let a = parse(&["--profile", "serving", "--sensors", "4"]);
        a.check().unwrap();
        assert_eq!(
            a.plans(),
            vec![
                plan(Transport::Http, Mode::Closed, 1),
                plan(Transport::Http, Mode::Closed, 4),
                plan(Transport::Grpc, Mode::Closed, 4),
            ]
        );
    }
}
