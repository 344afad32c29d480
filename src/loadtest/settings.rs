//! What a load test is asked to do: the transport, the loop, the sensors and their rate,
//! the recorded window, the profile's runs, the `--find-capacity` budget, and the bounds
//! every setting is checked against before anything starts.
//!
//! The settings mirror `cyolo loadtest`'s flags one for one, and [`Settings::check`]'s
//! refusals name each setting by its flag. The three enums derive `clap::ValueEnum` so the
//! command takes them as flag values as they are.

use super::error::LoadtestError;
use std::path::PathBuf;
use std::time::Duration;

/// Longest recorded window of one run, s.
pub const MAX_DURATION_S: f64 = 600.0;
/// Most simulated sensors.
pub const MAX_SENSORS: usize = 256;
/// Longest `--find-capacity` search in all (every step's warm-up + duration), s.
pub const MAX_SEARCH_S: f64 = 3600.0;
/// The capture the UDP sensors replay by default.
pub const DEFAULT_PCAP: &str = "../shared/data/velodyne/hdl32_example.pcap";
/// Longest wait for the served engine's warm-up.
pub const WARMUP_WAIT: Duration = Duration::from_secs(300);
/// Client-side slack over the server's `--request-timeout-ms`.
const CLIENT_SLACK: Duration = Duration::from_secs(5);

/// How the simulated sensors reach the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// `POST /v1/detect`, one HTTP client per sensor.
    Http,
    /// One gRPC `DetectStream` per sensor.
    Grpc,
    /// Live Velodyne sensors: a real capture replayed into each sensor's UDP port.
    Udp,
}

impl Transport {
    /// `http`, `grpc` or `udp`.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Http => "http",
            Transport::Grpc => "grpc",
            Transport::Udp => "udp",
        }
    }
}

/// When a sensor sends its next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Every 1/rate s on a fixed schedule, whatever the answers (latency from the
    /// intended send time).
    Open,
    /// As soon as the previous frame is answered.
    Closed,
}

impl Mode {
    /// `open` or `closed`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Open => "open",
            Mode::Closed => "closed",
        }
    }
}

/// A named set of runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    /// One run as --transport, --mode and --sensors say (or the --find-capacity search).
    Single,
    /// Served traffic end to end, closed loop, in three runs: HTTP with one client, HTTP with
    /// --sensors clients, gRPC with --sensors DetectStreams (overrides --transport and --mode).
    Serving,
}

/// One run of a profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// How its sensors send.
    pub transport: Transport,
    /// Open or closed loop.
    pub mode: Mode,
    /// How many sensors.
    pub sensors: usize,
}

/// Everything one load test is asked to do (the flags of `cyolo loadtest`).
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The model file the service serves (named in the report).
    pub model: PathBuf,
    /// The set of runs.
    pub profile: Profile,
    /// The transport of a `single` run.
    pub transport: Transport,
    /// The loop of a `single` run.
    pub mode: Mode,
    /// Sensors of a run (`serving`: of its second and third runs).
    pub sensors: usize,
    /// Open loop: frames per second of each sensor (UDP: rotations per second).
    pub rate: f64,
    /// Recorded seconds of each run.
    pub duration_s: f64,
    /// Seconds of load before the recorded window.
    pub warmup_s: f64,
    /// Open loop: frames a sensor may have unanswered.
    pub max_in_flight: usize,
    /// The HDL-32E capture UDP sensors replay, looped.
    pub pcap: PathBuf,
    /// More sensor spec keys for every UDP sensor (`cover=surround,background=learn`).
    pub sensor_keys: String,
    /// Step the sensors 1, 2, 3, ... until a run misses the budget below.
    pub find_capacity: bool,
    /// The p99 latency a search's run must stay within, ms.
    pub p99_budget_ms: f64,
    /// The share of offered frames a search's run may drop, %.
    pub max_drop_percent: f64,
    /// The largest sensor count a search tries.
    pub max_sensors: usize,
    /// Seconds of bare back-to-back inference measured before the first run.
    pub bare_s: f64,
    /// The server's per-frame timeout, ms (the client waits 5 s longer).
    pub request_timeout_ms: u64,
    /// Frames of one gRPC `DetectStream` the server keeps in flight.
    pub grpc_stream_window: usize,
}

impl Settings {
    /// Refuses unbounded or meaningless settings.
    pub fn check(&self) -> Result<(), LoadtestError> {
        let finite = |v: f64| v.is_finite();
        let refuse = |why: String| Err(LoadtestError::Setting(why));
        if !self.sensor_keys.trim().is_empty() {
            super::udp::spec(0, &self.sensor_keys)?;
        }
        if !(1..=MAX_SENSORS).contains(&self.sensors) {
            return refuse(format!(
                "--sensors must be 1..={MAX_SENSORS}, got {}",
                self.sensors
            ));
        }
        if !(finite(self.duration_s) && self.duration_s > 0.0 && self.duration_s <= MAX_DURATION_S)
        {
            return refuse(format!(
                "--duration-s must be > 0 and at most {MAX_DURATION_S} s, got {}",
                self.duration_s
            ));
        }
        if !(finite(self.warmup_s) && (0.0..=MAX_DURATION_S).contains(&self.warmup_s)) {
            return refuse(format!(
                "--warmup-s must be 0..={MAX_DURATION_S} s, got {}",
                self.warmup_s
            ));
        }
        if !(finite(self.rate) && self.rate > 0.0 && self.rate <= 1000.0) {
            return refuse(format!(
                "--rate must be > 0 and at most 1000 Hz, got {}",
                self.rate
            ));
        }
        if !(1..=1024).contains(&self.max_in_flight) {
            return refuse(format!(
                "--max-in-flight must be 1..=1024, got {}",
                self.max_in_flight
            ));
        }
        if !(finite(self.bare_s) && self.bare_s > 0.0 && self.bare_s <= 60.0) {
            return refuse(format!(
                "--bare-s must be > 0 and at most 60 s, got {}",
                self.bare_s
            ));
        }
        if self.request_timeout_ms == 0 || self.grpc_stream_window == 0 {
            return refuse(
                "--request-timeout-ms and --grpc-stream-window must be at least 1".into(),
            );
        }
        if self.transport == Transport::Udp && self.mode == Mode::Closed {
            return refuse(
                "UDP sensors are open loop (a Velodyne does not wait for answers): use --mode open"
                    .into(),
            );
        }
        if self.find_capacity {
            self.check_search()?;
        }
        Ok(())
    }

    /// The `--find-capacity` settings.
    fn check_search(&self) -> Result<(), LoadtestError> {
        let refuse = |why: String| Err(LoadtestError::Setting(why));
        if self.profile != Profile::Single {
            return refuse("--find-capacity searches one transport: use --profile single".into());
        }
        if self.mode != Mode::Open {
            return refuse("--find-capacity needs --mode open (a rate to hold)".into());
        }
        if !(1..=MAX_SENSORS).contains(&self.max_sensors) {
            return refuse(format!(
                "--max-sensors must be 1..={MAX_SENSORS}, got {}",
                self.max_sensors
            ));
        }
        if !(self.p99_budget_ms.is_finite() && self.p99_budget_ms > 0.0) {
            return refuse(format!(
                "--p99-budget-ms must be > 0, got {}",
                self.p99_budget_ms
            ));
        }
        if !(self.max_drop_percent.is_finite() && (0.0..=100.0).contains(&self.max_drop_percent)) {
            return refuse(format!(
                "--max-drop-percent must be 0..=100, got {}",
                self.max_drop_percent
            ));
        }
        let worst = self.max_sensors as f64 * (self.warmup_s + self.duration_s);
        if worst > MAX_SEARCH_S {
            return refuse(format!(
                "--find-capacity could run {worst:.0} s (--max-sensors {} × (warm-up + \
                 duration)); at most {MAX_SEARCH_S} s: lower --max-sensors or --duration-s",
                self.max_sensors
            ));
        }
        Ok(())
    }

    /// The runs of the profile (a `--find-capacity` search steps the sensors of the one run).
    pub fn plans(&self) -> Vec<Plan> {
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

    pub(super) fn warmup(&self) -> Duration {
        Duration::from_secs_f64(self.warmup_s)
    }

    pub(super) fn duration(&self) -> Duration {
        Duration::from_secs_f64(self.duration_s)
    }

    pub(super) fn client_timeout(&self) -> Duration {
        Duration::from_millis(self.request_timeout_ms) + CLIENT_SLACK
    }
}
