//! `cyolo loadtest`: the flags of the load test ([`complex_yolo::loadtest`]: the served
//! stack in process on loopback ports, driven by N simulated sensors over HTTP, gRPC or
//! UDP, open or closed loop), the frames it sends read from a directory, each run's service
//! built as `cyolo serve` builds it ([`super::serve::build_service`]), and the report
//! printed as a Markdown table (and with `--json` written as JSON).

use super::{DEFAULT_MODEL, EngineArgs, serve};
use anyhow::Context;
use bytes::Bytes;
use complex_yolo::loadtest::{self, DEFAULT_PCAP, Mode, Profile, Settings, Transport};
use std::path::{Path, PathBuf};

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
    /// More sensor spec keys for every UDP sensor, comma separated, as a `--sensor` of
    /// `cyolo serve` takes them (`cover=surround` runs both views a rotation;
    /// `background=learn` the roadside path); none by default.
    #[arg(long, env = "CYOLO_LOADTEST_SENSOR_KEYS", default_value = "")]
    pub sensor_keys: String,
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
    /// The load test these flags ask for.
    fn settings(&self) -> Settings {
        Settings {
            model: self.model.clone(),
            profile: self.profile,
            transport: self.transport,
            mode: self.mode,
            sensors: self.sensors,
            rate: self.rate,
            duration_s: self.duration_s,
            warmup_s: self.warmup_s,
            max_in_flight: self.max_in_flight,
            pcap: self.pcap.clone(),
            sensor_keys: self.sensor_keys.clone(),
            find_capacity: self.find_capacity,
            p99_budget_ms: self.p99_budget_ms,
            max_drop_percent: self.max_drop_percent,
            max_sensors: self.max_sensors,
            bare_s: self.bare_s,
            request_timeout_ms: self.request_timeout_ms,
            grpc_stream_window: self.grpc_stream_window,
        }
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

/// Runs `cyolo loadtest`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let settings = args.settings();
    settings.check()?;
    let frames = load_frames(&args.frames)?;
    let mut build = |model: &Path, config| {
        serve::build_service(model, &args.engine, config, loadtest::WARMUP_WAIT).map_err(Into::into)
    };
    let report = loadtest::run(&settings, frames, &mut build, &mut |line| {
        eprintln!("{line}")
    })?;
    out!("{}", loadtest::table(&report))?;
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, text + "\n").with_context(|| format!("cannot write {}", p.display()))?;
        outln!("\nwrote {}", p.display())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use complex_yolo::loadtest::Plan;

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
        a.settings().check().unwrap();
        let a = parse(&["--workers", "2", "--max-batch", "4", "--transport", "udp"]);
        assert_eq!((a.engine.workers, a.engine.max_batch), (2, 4));
        a.settings().check().unwrap();
    }

    #[test]
    fn unbounded_or_meaningless_runs_are_refused() {
        let refused = |extra: &[&str], says: &str| {
            let e = parse(extra).settings().check().unwrap_err().to_string();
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
            .settings()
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
        .settings()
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
        assert_eq!(
            a.settings().plans(),
            vec![plan(Transport::Udp, Mode::Open, 3)]
        );
        let a = parse(&["--profile", "serving", "--sensors", "4"]);
        a.settings().check().unwrap();
        assert_eq!(
            a.settings().plans(),
            vec![
                plan(Transport::Http, Mode::Closed, 1),
                plan(Transport::Http, Mode::Closed, 4),
                plan(Transport::Grpc, Mode::Closed, 4),
            ]
        );
    }
}
