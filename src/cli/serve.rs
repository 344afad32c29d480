//! `cyolo serve`: the detection service over HTTP and, with `--grpc-addr`, gRPC.

use super::{DEFAULT_MODEL, EngineArgs};
use anyhow::Context;
use complex_yolo::auth::KeySet;
use complex_yolo::grpc::{self, GrpcConfig};
use complex_yolo::http::{self, HttpConfig};
use complex_yolo::kitti::Calib;
use complex_yolo::pipeline::PipelineConfig;
use complex_yolo::sensor::shard::{Shard, ShardArg, ShardConfig};
use complex_yolo::sensor::{self, SensorSpec};
use complex_yolo::service::{Service, ServiceConfig};
use complex_yolo::tls::{TlsFiles, TlsIdentity};
use complex_yolo::track::TrackerConfig;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// Arguments of `cyolo serve`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// HTTP listen address.
    #[arg(long, env = "CYOLO_HTTP_ADDR", default_value = "0.0.0.0:8080")]
    pub http_addr: SocketAddr,
    /// Admin listen address, meant for loopback (suggested: `127.0.0.1:8081`): serves
    /// `/v1/admin/*` (model reload, key list) alone, and the HTTP port then refuses them
    /// (403). Without it the admin routes are served only with --api-key-file (admin
    /// role), else off (403). With --api-key-file they need the admin key here too; with
    /// TLS it speaks HTTPS.
    #[arg(long, env = "CYOLO_ADMIN_ADDR")]
    pub admin_addr: Option<SocketAddr>,
    /// gRPC listen address (`complex_yolo.v1.Detector`, health, reflection); none: no gRPC.
    #[arg(long, env = "CYOLO_GRPC_ADDR")]
    pub grpc_addr: Option<SocketAddr>,
    /// Largest gRPC request message, bytes (the transport answers OUT_OF_RANGE above).
    #[arg(long, env = "CYOLO_GRPC_MAX_MESSAGE_BYTES", default_value_t = grpc::DEFAULT_MAX_MESSAGE_BYTES)]
    pub grpc_max_message_bytes: usize,
    /// Frames of one gRPC DetectStream in flight at once (answered in order).
    #[arg(long, env = "CYOLO_GRPC_STREAM_WINDOW", default_value_t = grpc::DEFAULT_STREAM_WINDOW)]
    pub grpc_stream_window: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Frames with more points are refused with 413.
    #[arg(long, env = "CYOLO_MAX_POINTS", default_value_t = 400_000)]
    pub max_points: usize,
    /// Largest request body, bytes; larger bodies get 413.
    #[arg(long, env = "CYOLO_BODY_LIMIT", default_value_t = http::DEFAULT_BODY_LIMIT)]
    pub body_limit: usize,
    /// A frame body that sends no bytes for this many milliseconds is refused (400
    /// `bad_frame`) and its connection closed (bounds slow or stalled uploads).
    #[arg(long, env = "CYOLO_BODY_TIMEOUT_MS", default_value_t = http::DEFAULT_BODY_TIMEOUT.as_millis() as u64)]
    pub body_timeout_ms: u64,
    /// A connection that has not sent a whole request head (request line and headers)
    /// this many milliseconds after it opened or after its previous request is closed
    /// (slow-loris clients, idle keep-alive connections).
    #[arg(long, env = "CYOLO_HEADER_TIMEOUT_MS", default_value_t = http::DEFAULT_HEADER_TIMEOUT.as_millis() as u64)]
    pub header_timeout_ms: u64,
    /// Serve HTTPS and gRPC over TLS with this certificate chain (PEM, leaf first);
    /// needs --tls-key. SIGHUP reads both files again (a renewed certificate serves new
    /// connections; a bad file is logged and the old one keeps serving).
    #[arg(long, env = "CYOLO_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM: PKCS#8, PKCS#1 or SEC1).
    #[arg(long, env = "CYOLO_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// A frame not answered within this many milliseconds gets 504.
    #[arg(long, env = "CYOLO_REQUEST_TIMEOUT_MS", default_value_t = 10_000)]
    pub request_timeout_ms: u64,
    /// KITTI calib file for `?format=kitti` answers (default: the typical KITTI calibration).
    #[arg(long, env = "CYOLO_CALIB")]
    pub calib: Option<PathBuf>,
    /// Wait at most this many seconds for the warm-up before serving (0: serve at once;
    /// /readyz answers 503 until warm).
    #[arg(long, env = "CYOLO_WARMUP_WAIT_S", default_value_t = 0)]
    pub warmup_wait_s: u64,
    /// A live Velodyne feeding the pipeline over UDP, repeatable:
    /// `NAME=udp://HOST:PORT,type=hdl-32e|vlp-16|vlp-32c|hdl-64e[,pose=x,y,z,roll,pitch,yaw]`
    /// `[,cut=DEG][,calibration=YAML][,cover=front|surround][,background=learn|off]`
    /// `[,bg_bins=N][,bg_learn_rotations=N][,bg_absorb_s=S][,bg_release_s=S][,bg_margin_m=M]`
    /// `[,static_fraction=F][,static_still_s=S][,static_still_m=M][,cluster_min_points=N]`
    /// `[,cluster_walk_max_mps=V][,cluster_cycle_max_mps=V][,cluster_cycle_max_h_m=M]`
    /// `[,static_vru=drop|keep|pedestrians]`
    /// `[,cluster_move_m=M][,parked_cars=on|off][,car_structure_top_m=M][,car_structure_width_m=M]`
    /// `[,blind_coast_s=S][,static_hold_s=S][,speed_classes=all|cluster][,cluster_confirms=on|off]`
    /// `[,cluster_association=any|class][,track_min_hits=N][,track_max_misses=N]`
    /// `[,track_high_score_car=S][,track_high_score_pedestrian=S][,track_high_score_cyclist=S][,shard=INDEX]` (pose in metres and degrees, sensor →
    /// detector frame; `cyolo ground` proposes one; `cover=surround` also runs the points
    /// turned by 180° in the same batch, for a sensor that sees all around;
    /// `background=learn` learns a fixed sensor's static scene and adds clusters of what
    /// is not background, see docs/roadside.md; `shard=INDEX` pins the sensor to that
    /// instance of `--shard`, overriding the hash). In the env var, separate sensors with `;`.
    #[arg(long = "sensor", env = "CYOLO_SENSORS", value_delimiter = ';')]
    pub sensors: Vec<SensorSpec>,
    /// YAML file of sensors (`sensors:` then a list of `name`, `url`, `type`, `pose`,
    /// `cut_azimuth`, `calibration`, `cover`, `background` and its `bg_*`,
    /// `static_*`, `cluster_*` keys, `shard`), added to those of `--sensor`.
    #[arg(long, env = "CYOLO_SENSOR_CONFIG")]
    pub sensor_config: Option<PathBuf>,
    /// Serve only this instance's share of the sensors (of --sensor and --sensor-config,
    /// the whole site's): `INDEX/COUNT` (e.g. `1/3`) takes the sensors that rendezvous
    /// hashing of their names assigns to instance INDEX of COUNT (a sensor's `shard=N`
    /// key pins it to instance N instead, N < COUNT); `auto` takes INDEX from
    /// the host name's trailing `-N` (a Kubernetes StatefulSet pod, `cyolo-2`) and COUNT
    /// from --shard-count. The others are not bound; /v1/sensors lists where they are
    /// served, and their zones are checked but not counted here. Default: every sensor.
    #[arg(long, env = "CYOLO_SHARD")]
    pub shard: Option<ShardArg>,
    /// With `--shard auto`: the number of instances (the StatefulSet's replicas).
    #[arg(long, env = "CYOLO_SHARD_COUNT")]
    pub shard_count: Option<u32>,
    /// With --shard: the base URL of instance `{index}`, listed by /v1/sensors beside
    /// each sensor served elsewhere (e.g. `http://cyolo-{index}.cyolo:8080`).
    #[arg(long, env = "CYOLO_SHARD_PEER_URL", requires = "shard")]
    pub shard_peer_url: Option<String>,
    /// YAML file of counting zones (polygons and lines per sensor, see the README), checked
    /// every 2 s and reloaded when it changes; a broken new version is refused and the
    /// zones in force stay.
    #[arg(long, env = "CYOLO_ZONES")]
    pub zones: Option<PathBuf>,
    /// A sensor that sends no packet for this many seconds is silent: logged once (and
    /// once when it sends again), `silent` in /v1/sensors and /readyz, `cyolo_sensor_silent`
    /// 1.
    #[arg(long, env = "CYOLO_SENSOR_SILENT_AFTER_S", default_value_t = 3.0)]
    pub sensor_silent_after_s: f64,
    /// Directory where sensors with `background=learn` keep their learned background
    /// (`NAME.background`): loaded at start (a file of another sensor model or bin count
    /// is refused with a warning and learning starts fresh), saved every
    /// --background-save-interval-s and at shutdown. Default: not kept.
    #[arg(long, env = "CYOLO_BACKGROUND_STATE_DIR")]
    pub background_state_dir: Option<PathBuf>,
    /// Seconds between two saves of the background state (with --background-state-dir).
    #[arg(long, env = "CYOLO_BACKGROUND_SAVE_INTERVAL_S", default_value_t = 60.0)]
    pub background_save_interval_s: f64,
    /// Tracker (every sensor and gRPC stream): matched frames before a track is reported
    /// (a sensor's `track_min_hits` key overrides it for that sensor).
    #[arg(long, env = "CYOLO_TRACK_MIN_HITS", default_value_t = TrackerConfig::default().min_hits)]
    pub track_min_hits: u32,
    /// Tracker: frames without a match that end a track (a sensor's `track_max_misses`
    /// key overrides it for that sensor).
    #[arg(long, env = "CYOLO_TRACK_MAX_MISSES", default_value_t = TrackerConfig::default().max_misses)]
    pub track_max_misses: u32,
    /// Tracker: score from which a detection may start a track.
    #[arg(long, env = "CYOLO_TRACK_HIGH_SCORE", default_value_t = TrackerConfig::default().high_score)]
    pub track_high_score: f32,
    /// Tracker: score from which a detection may extend a track (never start one); the
    /// server asks the model for detections down to this score on tracked frames.
    #[arg(long, env = "CYOLO_TRACK_LOW_SCORE", default_value_t = TrackerConfig::default().low_score)]
    pub track_low_score: f32,
    /// API keys (YAML, or plain text `NAME ROLE SHA256` a line; digests from `cyolo
    /// hash-key`): HTTP and gRPC requests then need `Authorization: Bearer KEY` or
    /// `x-api-key`. Health, readiness, the viewer's files and /metrics stay open.
    #[arg(long, env = "CYOLO_API_KEY_FILE")]
    pub api_key_file: Option<PathBuf>,
    /// With --api-key-file: /metrics needs a key too.
    #[arg(long, env = "CYOLO_PROTECT_METRICS")]
    pub protect_metrics: bool,
    #[command(flatten)]
    pub mqtt: super::mqtt::MqttArgs,
    /// Serve the deterministic fake backend instead of --model: no ONNX Runtime and no
    /// model file; it "sees" one car at the centroid of each frame's points on a 64 × 128
    /// BEV grid. For measuring transport and publishing (scripts/scale.py), never a site.
    #[arg(long, env = "CYOLO_FAKE_BACKEND")]
    pub fake_backend: bool,
}

impl Args {
    /// The tracker settings of these arguments.
    fn tracker(&self) -> anyhow::Result<TrackerConfig> {
        let ok = |v: f32| v.is_finite() && (0.0..=1.0).contains(&v);
        if !ok(self.track_high_score) || !ok(self.track_low_score) {
            anyhow::bail!("--track-high-score and --track-low-score must be in [0, 1]");
        }
        if self.track_low_score > self.track_high_score {
            anyhow::bail!("--track-low-score must not exceed --track-high-score");
        }
        if self.track_min_hits == 0 || self.track_max_misses == 0 {
            anyhow::bail!("--track-min-hits and --track-max-misses must be at least 1");
        }
        Ok(TrackerConfig {
            min_hits: self.track_min_hits,
            max_misses: self.track_max_misses,
            high_score: self.track_high_score,
            low_score: self.track_low_score,
            ..TrackerConfig::default()
        })
    }
}

/// This host's name (`HOSTNAME`, else the kernel's), for `--shard auto`.
fn hostname() -> anyhow::Result<String> {
    if let Ok(h) = std::env::var("HOSTNAME")
        && !h.trim().is_empty()
    {
        return Ok(h);
    }
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .context("--shard auto: cannot read the host name (set HOSTNAME)")
}

/// Installs the SIGINT / SIGTERM handlers at once (so a signal during model loading is
/// not lost) and returns the future that resolves on the first of them. Needs a tokio
/// runtime context.
#[cfg(unix)]
fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = ()> + Send + 'static> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut int = signal(SignalKind::interrupt()).context("cannot install the SIGINT handler")?;
    let mut term = signal(SignalKind::terminate()).context("cannot install the SIGTERM handler")?;
    Ok(async move {
        tokio::select! {
            _ = int.recv() => tracing::info!("SIGINT: shutting down"),
            _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
        }
    })
}

/// Reloads the model (as `POST /v1/admin/reload` does) and the TLS certificate on every
/// SIGHUP. Needs a tokio runtime context.
#[cfg(unix)]
fn reload_on_sighup(service: &Service, tls: Option<TlsIdentity>) -> anyhow::Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut hup = signal(SignalKind::hangup()).context("cannot install the SIGHUP handler")?;
    let service = service.clone();
    tokio::spawn(async move {
        while hup.recv().await.is_some() {
            tracing::info!("SIGHUP: reloading the model");
            // The reloader logs and counts the outcome.
            let _ = service.reload().await;
            if let Some(tls) = &tls {
                let cert = tls.files().cert.display().to_string();
                match tls.reload() {
                    Ok(()) => tracing::info!(%cert, "TLS certificate reloaded"),
                    Err(e) => tracing::warn!(
                        error = %e,
                        "TLS certificate reload refused; the old certificate keeps serving"
                    ),
                }
            }
        }
    });
    Ok(())
}

#[cfg(not(unix))]
fn reload_on_sighup(_service: &Service, _tls: Option<TlsIdentity>) -> anyhow::Result<()> {
    Ok(())
}

/// Resolves on Ctrl-C.
#[cfg(not(unix))]
fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = ()> + Send + 'static> {
    Ok(async {
        let _ = tokio::signal::ctrl_c().await;
        tracing::info!("Ctrl-C: shutting down");
    })
}

/// Builds what `cyolo serve` serves: loads ONNX Runtime, assembles the
/// [`Service`] on `model` with `config`, and waits at most `warmup_wait` for the
/// warm-up (`Duration::ZERO`: not at all). `cyolo bench` serves the same.
pub fn build_service(
    model: &Path,
    engine: &EngineArgs,
    mut config: ServiceConfig,
    warmup_wait: Duration,
) -> anyhow::Result<Service> {
    let lib = engine.init_runtime()?;
    tracing::info!(lib = %lib.display(), "ONNX Runtime");
    config.engine = engine.config();
    let service = Service::start(model, config)?;
    if !warmup_wait.is_zero() && !service.wait_ready(warmup_wait) {
        tracing::warn!("warm-up not finished; serving anyway (/readyz is 503 until it is)");
    }
    Ok(service)
}

/// Runs `cyolo serve`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("cyolo-http")
        .build()?;
    let shutdown = {
        let _guard = rt.enter();
        shutdown_signal()?
    };
    if args.grpc_stream_window == 0 {
        anyhow::bail!("--grpc-stream-window must be at least 1");
    }
    if args.body_timeout_ms == 0 {
        anyhow::bail!("--body-timeout-ms must be at least 1");
    }
    if args.header_timeout_ms == 0 {
        anyhow::bail!("--header-timeout-ms must be at least 1");
    }
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(
            TlsFiles {
                cert: cert.clone(),
                key: key.clone(),
            }
            .load()?,
        ),
        _ => None,
    };
    let calib = match &args.calib {
        Some(p) => Some(Calib::load(p).with_context(|| format!("calib {}", p.display()))?),
        None => None,
    };
    let mut sensors = args.sensors.clone();
    if let Some(path) = &args.sensor_config {
        sensors.extend(sensor::spec::read_config(path)?);
    }
    sensor::spec::check_unique(&sensors)?;
    let (sensors, shard) = match args.shard {
        None => (sensors, None),
        Some(arg) => {
            let shard = match arg {
                ShardArg::Fixed(s) => s,
                ShardArg::Auto => Shard::from_hostname(&hostname()?, args.shard_count)?,
            };
            let (here, config) = ShardConfig::split(sensors, shard, args.shard_peer_url.clone())?;
            tracing::info!(
                %shard,
                served = here.len(),
                elsewhere = config.elsewhere.len(),
                "shard of the site's sensors"
            );
            (here, Some(config))
        }
    };
    if args.protect_metrics && args.api_key_file.is_none() {
        anyhow::bail!("--protect-metrics needs --api-key-file");
    }
    let auth = match &args.api_key_file {
        Some(path) => {
            let keys = KeySet::load(path)?;
            tracing::info!(clients = keys.clients().len(), file = %path.display(), "API keys");
            Some(Arc::new(keys))
        }
        None => None,
    };
    let mqtt = args.mqtt.config()?;
    if mqtt.is_some() && sensors.is_empty() {
        tracing::warn!("--mqtt-url without a live sensor: nothing will be published");
    }
    let config = ServiceConfig {
        auth,
        mqtt,
        sensors,
        shard,
        tracker: args.tracker()?,
        zones: args.zones.clone(),
        background_state: match &args.background_state_dir {
            Some(dir) => Some(sensor::StateFile {
                dir: dir.clone(),
                every: Duration::try_from_secs_f64(args.background_save_interval_s)
                    .ok()
                    .filter(|d| !d.is_zero())
                    .context("--background-save-interval-s must be a positive number of seconds")?,
            }),
            None => None,
        },
        sensor_silent_after: Some(
            Duration::try_from_secs_f64(args.sensor_silent_after_s)
                .ok()
                .filter(|d| !d.is_zero())
                .context("--sensor-silent-after-s must be a positive number of seconds")?,
        ),
        pipeline: PipelineConfig {
            max_points: args.max_points,
            timeout: Duration::from_millis(args.request_timeout_ms),
        },
        http: HttpConfig {
            tls: tls.clone(),
            body_limit: args.body_limit,
            body_timeout: Duration::from_millis(args.body_timeout_ms),
            header_timeout: Duration::from_millis(args.header_timeout_ms),
            calib,
            protect_metrics: args.protect_metrics,
            ..HttpConfig::default()
        },
        grpc: GrpcConfig {
            max_message_bytes: args.grpc_max_message_bytes,
            stream_window: args.grpc_stream_window,
            tls: tls.clone(),
        },
        ..ServiceConfig::default()
    };
    let service = if args.fake_backend {
        use complex_yolo::engine::fake::{self, FakeBackend};
        tracing::warn!("--fake-backend: serving the fake detector, not a model");
        let backend = FakeBackend::new(fake::meta(64, 128, &[8, 16]));
        let config = ServiceConfig {
            engine: args.engine.config(),
            ..config
        };
        Service::from_backends(vec![Box::new(backend)], config)?
    } else {
        build_service(
            &args.model,
            &args.engine,
            config,
            Duration::from_secs(args.warmup_wait_s),
        )?
    };
    rt.block_on(async {
        reload_on_sighup(&service, tls)?;
        let http = tokio::net::TcpListener::bind(args.http_addr)
            .await
            .with_context(|| format!("HTTP: cannot listen on {} (--http-addr)", args.http_addr))?;
        let grpc = match args.grpc_addr {
            Some(addr) => Some(
                tokio::net::TcpListener::bind(addr)
                    .await
                    .with_context(|| format!("gRPC: cannot listen on {addr} (--grpc-addr)"))?,
            ),
            None => None,
        };
        let admin = match args.admin_addr {
            Some(addr) => Some(
                tokio::net::TcpListener::bind(addr)
                    .await
                    .with_context(|| format!("admin: cannot listen on {addr} (--admin-addr)"))?,
            ),
            None => None,
        };
        service
            .serve_with_admin(http, grpc, admin, shutdown)
            .await?;
        anyhow::Ok(())
    })?;
    tracing::info!("stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        serve: Args,
    }

    #[test]
    fn tls_flags_come_in_pairs() {
        assert!(Cli::try_parse_from(["serve", "--tls-cert", "c.pem"]).is_err());
        assert!(Cli::try_parse_from(["serve", "--tls-key", "k.pem"]).is_err());
        let a = Cli::try_parse_from(["serve", "--tls-cert", "c.pem", "--tls-key", "k.pem"])
            .unwrap()
            .serve;
        assert_eq!(a.tls_cert.as_deref(), Some(Path::new("c.pem")));
        assert_eq!(a.tls_key.as_deref(), Some(Path::new("k.pem")));
    }

    #[test]
    fn shard_flags() {
        let a = Cli::try_parse_from(["serve", "--shard", "1/3"])
            .unwrap()
            .serve;
        assert_eq!(a.shard, Some(ShardArg::Fixed(Shard::new(1, 3).unwrap())));
        let a = Cli::try_parse_from(["serve", "--shard", "auto", "--shard-count", "4"])
            .unwrap()
            .serve;
        assert_eq!((a.shard, a.shard_count), (Some(ShardArg::Auto), Some(4)));
        assert!(Cli::try_parse_from(["serve", "--shard", "3/3"]).is_err());
        // A peer URL means nothing without a shard.
        assert!(Cli::try_parse_from(["serve", "--shard-peer-url", "http://c-{index}"]).is_err());
    }

    #[test]
    fn body_timeout_flag() {
        let a = Cli::try_parse_from(["serve"]).unwrap().serve;
        assert_eq!(
            Duration::from_millis(a.body_timeout_ms),
            http::DEFAULT_BODY_TIMEOUT
        );
        let a = Cli::try_parse_from(["serve", "--body-timeout-ms", "250"])
            .unwrap()
            .serve;
        assert_eq!(a.body_timeout_ms, 250);
        let a = Cli::try_parse_from(["serve", "--header-timeout-ms", "750"])
            .unwrap()
            .serve;
        assert_eq!(a.header_timeout_ms, 750);
        assert_eq!(
            Cli::try_parse_from(["serve"])
                .unwrap()
                .serve
                .header_timeout_ms,
            http::DEFAULT_HEADER_TIMEOUT.as_millis() as u64
        );
    }
}
