//! The served stack, assembled from one config: engine workers, the metrics registry,
//! the pipeline that records every frame's outcome into it, and the HTTP and gRPC
//! servers (and an admin listener, [`Service::serve_with_admin`]) and live sensors over
//! that pipeline. `cyolo serve`, `cyolo bench` and the integration tests
//! all run this, so the tests run what `serve` runs.

use crate::auth::KeySet;
use crate::engine::{BatchObserver, Engine, EngineConfig, EngineError, WorkerBackend};
use crate::grpc::{self, GrpcConfig, GrpcError};
use crate::http::{self, AppState, HttpConfig, Scope};
use crate::metrics::{Metrics, MetricsError};
use crate::pipeline::{Pipeline, PipelineConfig};
use crate::publish::{MqttConfig, PublishError, PublishMetrics, Publisher, PublisherHealth};
use crate::reload::{ReloadError, ReloadReport, Reloader};
use crate::sensor::shard::{Shard, ShardConfig, instance_epoch};
use crate::sensor::{IngestError, RunningSensors, SensorCollector, SensorHub, SensorSpec};
use crate::track::TrackerConfig;
use crate::zone::{ContextFn, SensorCoverage, ZoneConfig, ZoneContext, ZoneError};
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;

/// Everything that configures the service.
#[derive(Debug, Clone, Default)]
pub struct ServiceConfig {
    /// Device, workers, queue and batching.
    pub engine: EngineConfig,
    /// Point limit and per-frame timeout.
    pub pipeline: PipelineConfig,
    /// Body limit and KITTI answers.
    pub http: HttpConfig,
    /// Message limit and stream window.
    pub grpc: GrpcConfig,
    /// Live sensors whose UDP packets feed the pipeline (`cyolo serve --sensor`).
    pub sensors: Vec<SensorSpec>,
    /// The tracker of every sensor and gRPC stream.
    pub tracker: TrackerConfig,
    /// The sensors' counting zones (`cyolo serve --zones`), reloaded when the file changes.
    pub zones: Option<PathBuf>,
    /// A sensor without a packet for this long is silent (`cyolo serve
    /// --sensor-silent-after-s`); `None`: [`crate::sensor::DEFAULT_SILENT_AFTER`].
    pub sensor_silent_after: Option<Duration>,
    /// Where sensors with `background=learn` keep their background state, and how often
    /// they save it (`cyolo serve --background-state-dir`); `None`: not kept.
    pub background_state: Option<crate::sensor::StateFile>,
    /// API keys every HTTP and gRPC request needs (`cyolo serve --api-key-file`); `None`:
    /// no keys, everything open.
    pub auth: Option<Arc<KeySet>>,
    /// Publish every sensor's answers to this MQTT broker (`cyolo serve --mqtt-url`).
    pub mqtt: Option<MqttConfig>,
    /// This instance's shard of the site's sensors (`cyolo serve --shard`): `sensors` are
    /// those it serves; the others are listed by `/v1/sensors` and their zones checked.
    pub shard: Option<ShardConfig>,
}

/// Why the service could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The model or the runtime could not be loaded.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The metrics registry could not be built.
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    /// The HTTP server failed.
    #[error("HTTP server: {0}")]
    Http(#[from] std::io::Error),
    /// The gRPC server failed.
    #[error(transparent)]
    Grpc(#[from] GrpcError),
    /// A sensor could not start (its UDP address, its calibration).
    #[error(transparent)]
    Sensor(#[from] IngestError),
    /// The zone file could not be read or checked.
    #[error(transparent)]
    Zones(#[from] ZoneError),
    /// The sensor series could not be registered.
    #[error("sensor metrics: {0}")]
    SensorMetrics(#[from] prometheus::Error),
    /// The MQTT publisher could not be set up.
    #[error(transparent)]
    Publish(#[from] PublishError),
    /// A server task panicked or was cancelled.
    #[error("server task: {0}")]
    Task(#[from] tokio::task::JoinError),
}

/// What the zone file is checked against, at start and at each reload: the classes of
/// the model in service then, and `sensors` with the regions their detectors cover.
fn zone_context(pipeline: &Arc<Pipeline>, sensors: &[SensorSpec]) -> ContextFn {
    let (pipeline, sensors) = (pipeline.clone(), sensors.to_vec());
    Arc::new(move || {
        let meta = pipeline.meta();
        ZoneContext {
            classes: meta.class_names().into_iter().map(String::from).collect(),
            sensors: sensors
                .iter()
                .map(|s| SensorCoverage {
                    name: s.name.clone(),
                    regions: s.coverage(&meta.bev.region),
                })
                .collect(),
        }
    })
}

/// `cyolo_instance_start_time_seconds` (the instance epoch: a change is a restart, and
/// with it every tracker's state lost; `changes()` over it counts them) and
/// `cyolo_instance_shard{index,count}` 1.
pub fn register_instance(registry: &prometheus::Registry, shard: Shard) -> prometheus::Result<()> {
    let start = prometheus::Gauge::new(
        "cyolo_instance_start_time_seconds",
        "Unix time this instance started (its epoch, the prefix of track_uid); each \
         restart starts every tracker afresh.",
    )?;
    start.set(instance_epoch() as f64 / 1000.0);
    let info = prometheus::IntGaugeVec::new(
        prometheus::Opts::new(
            "cyolo_instance_shard",
            "This instance's shard of the site's sensors (value is always 1).",
        ),
        &["index", "count"],
    )?;
    info.with_label_values(&[&shard.index.to_string(), &shard.count.to_string()])
        .set(1);
    registry.register(Box::new(start))?;
    registry.register(Box::new(info))
}

/// The running stack (engine started, servers not yet listening).
#[derive(Debug, Clone)]
pub struct Service {
    pipeline: Arc<Pipeline>,
    metrics: Arc<Metrics>,
    state: AppState,
    grpc: GrpcConfig,
    sensors: SensorHub,
    tracker: TrackerConfig,
    zones: Arc<ZoneConfig>,
    auth: Option<Arc<KeySet>>,
    reloader: Arc<Reloader>,
    mqtt: Option<(MqttConfig, PublishMetrics)>,
}

impl Service {
    /// Loads the workers' ONNX Runtime sessions of `model` (the runtime must
    /// be initialised, [`crate::engine::init_runtime`]) and assembles the stack. The
    /// engine warms up in the background ([`Engine::is_ready`]).
    pub fn start(model: &Path, config: ServiceConfig) -> Result<Service, ServiceError> {
        let backends = crate::engine::load_sessions(model, &config.engine)?
            .into_iter()
            .map(|m| Box::new(m) as WorkerBackend)
            .collect();
        Service::assemble(backends, config, Some(model.to_path_buf()))
    }

    /// Assembles the stack over `backends`, one worker each (the deterministic fake in
    /// fast tests); such a service has no model file and refuses reloads.
    pub fn from_backends(
        backends: Vec<WorkerBackend>,
        config: ServiceConfig,
    ) -> Result<Service, ServiceError> {
        Service::assemble(backends, config, None)
    }

    /// The stack over one deterministic [`FakeBackend`](crate::engine::fake::FakeBackend)
    /// worker, frames bounded by `max_points` points and `max_message_bytes` bytes (the
    /// HTTP body and the gRPC message alike): what the fast router tests and the fuzz
    /// targets serve.
    pub fn over_fake(
        backend: crate::engine::fake::FakeBackend,
        engine: EngineConfig,
        max_points: usize,
        max_message_bytes: usize,
    ) -> Result<Service, ServiceError> {
        let config = ServiceConfig {
            engine,
            pipeline: PipelineConfig {
                max_points,
                ..PipelineConfig::default()
            },
            http: HttpConfig {
                body_limit: max_message_bytes,
                ..HttpConfig::default()
            },
            grpc: GrpcConfig {
                max_message_bytes,
                ..GrpcConfig::default()
            },
            ..ServiceConfig::default()
        };
        Service::from_backends(vec![Box::new(backend) as WorkerBackend], config)
    }

    fn assemble(
        backends: Vec<WorkerBackend>,
        config: ServiceConfig,
        model: Option<PathBuf>,
    ) -> Result<Service, ServiceError> {
        let metrics = Arc::new(Metrics::new()?);
        let m = metrics.clone();
        let observer: BatchObserver = Arc::new(move |b| m.observe_batch(b.size));
        let engine = Arc::new(Engine::from_backends(
            backends,
            config.engine.clone(),
            Some(observer.clone()),
        )?);
        let pipeline =
            Arc::new(Pipeline::new(engine, config.pipeline).with_outcomes(metrics.clone()));
        let reloader = Arc::new(Reloader::new(
            pipeline.clone(),
            metrics.clone(),
            model.map(|path| (path, config.engine.clone())),
            Some(observer),
        ));
        // Zones are checked against the whole site's sensors: a zone of a sensor served
        // elsewhere is no error here (it is counted where its sensor is served).
        let site: Vec<SensorSpec> = config
            .sensors
            .iter()
            .chain(config.shard.iter().flat_map(|s| s.elsewhere.iter()))
            .cloned()
            .collect();
        let zones = Arc::new(match &config.zones {
            Some(path) => ZoneConfig::load(path, zone_context(&pipeline, &site))?,
            None => ZoneConfig::default(),
        });
        let sensors = SensorHub::new(config.sensors, &config.tracker, zones.clone())
            .with_silent_after(
                config
                    .sensor_silent_after
                    .unwrap_or(crate::sensor::DEFAULT_SILENT_AFTER),
            )
            .with_state_file(config.background_state.clone())
            .with_served_elsewhere(
                config
                    .shard
                    .as_ref()
                    .map(ShardConfig::served_elsewhere)
                    .unwrap_or_default(),
            );
        if !sensors.is_empty() {
            metrics
                .registry()
                .register(Box::new(SensorCollector::new(sensors.clone())?))?;
        }
        if let Some(keys) = &config.auth {
            metrics.declare_auth_clients(keys);
        }
        let mqtt = match config.mqtt {
            Some(c) => Some((c, Publisher::metrics(metrics.registry(), &sensors)?)),
            None => None,
        };
        let state = AppState::new(pipeline.clone(), metrics.clone(), config.http)
            .with_sensors(sensors.clone())
            .with_auth(config.auth.clone())
            .with_reloader(reloader.clone())
            .with_shard(config.shard.map(Arc::new));
        register_instance(
            metrics.registry(),
            state.shard.as_ref().map(|s| s.shard).unwrap_or_default(),
        )?;
        Ok(Service {
            pipeline,
            metrics,
            state,
            grpc: config.grpc,
            sensors,
            tracker: config.tracker,
            zones,
            auth: config.auth,
            reloader,
            mqtt,
        })
    }

    /// Waits up to `timeout` for every worker's warm-up run (blocking); whether they
    /// finished.
    pub fn wait_ready(&self, timeout: Duration) -> bool {
        self.pipeline.engine().wait_ready(timeout)
    }

    /// The engine in service now.
    pub fn engine(&self) -> Arc<Engine> {
        self.pipeline.engine()
    }

    /// Reloads the model file ([`crate::reload`]): what `POST /v1/admin/reload` and
    /// SIGHUP do.
    pub async fn reload(&self) -> Result<ReloadReport, ReloadError> {
        self.reloader.reload().await
    }

    /// The pipeline every transport runs frames through.
    pub fn pipeline(&self) -> &Arc<Pipeline> {
        &self.pipeline
    }

    /// The metrics registry.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// The live sensors (their state once [`Service::serve`] started them).
    pub fn sensors(&self) -> &SensorHub {
        &self.sensors
    }

    /// The HTTP router (for `tower::ServiceExt::oneshot` tests).
    pub fn router(&self) -> axum::Router {
        http::router(self.state.clone())
    }

    /// Serves HTTP on `http`, gRPC on `grpc` when given, and every configured sensor's
    /// UDP address until `shutdown` resolves: one signal stops them all, each answers
    /// what it accepted, then the engine finishes its queue and its workers exit.
    pub async fn serve(
        self,
        http: TcpListener,
        grpc: Option<TcpListener>,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServiceError> {
        self.serve_with_admin(http, grpc, None, shutdown).await
    }

    /// [`Service::serve`], with the admin routes (`/v1/admin/*`) on `admin` alone when it
    /// is given (`cyolo serve --admin-addr`): the HTTP listener then refuses them. Without
    /// it the HTTP listener serves them only when API keys are configured
    /// ([`http::Scope`]).
    pub async fn serve_with_admin(
        self,
        http: TcpListener,
        grpc: Option<TcpListener>,
        admin: Option<TcpListener>,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServiceError> {
        let sensors = RunningSensors::start(&self.sensors, &self.pipeline)?;
        // The publisher subscribes before the first rotation can be answered.
        let publisher = self.mqtt.as_ref().map(|(config, metrics)| {
            let model = crate::publish::model_of(&self.pipeline);
            Publisher::start(config, &self.sensors, model, metrics.clone())
        });
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let stopped = {
            let stop_rx = stop_rx.clone();
            move || {
                let mut rx = stop_rx.clone();
                async move {
                    let _ = rx.wait_for(|s| *s).await;
                }
            }
        };
        let grpc = grpc.map(|listener| {
            tokio::spawn(grpc::serve(
                listener,
                self.pipeline.clone(),
                self.metrics.clone(),
                self.grpc.clone(),
                (self.sensors.clone(), self.tracker.clone()),
                self.auth.clone(),
                stopped(),
            ))
        });
        tokio::spawn(
            self.zones
                .clone()
                .watch(crate::zone::reload::RELOAD_INTERVAL, stop_rx.clone()),
        );
        tokio::spawn(async move {
            shutdown.await;
            let _ = stop_tx.send(true);
        });
        // WebSocket subscribers end on the same signal (the HTTP server waits for them).
        let mut state = self.state.clone().with_shutdown(stop_rx.clone());
        if let Some(p) = &publisher {
            state = state.with_mqtt(mqtt_probe(p.health()));
        }
        let (scope, admin) = match admin {
            Some(listener) => {
                let served = http::serve(listener, state.clone(), Scope::Admin, stopped());
                (Scope::AllButAdmin, Some(tokio::spawn(served)))
            }
            None => (Scope::All, None),
        };
        let served = http::serve(http, state, scope, stopped()).await;
        let served = match admin {
            Some(task) if served.is_err() => {
                task.abort();
                served
            }
            Some(task) => served.and(task.await.unwrap_or_else(|e| Err(std::io::Error::other(e)))),
            None => served,
        };
        sensors.stop().await;
        // After the sensors' last answers: the publisher sends what they gave, then goes.
        if let Some(p) = publisher {
            p.stop().await;
        }
        let grpc_served = match grpc {
            Some(task) => task.await.map_err(ServiceError::from).and_then(|r| Ok(r?)),
            None => Ok(()),
        };
        // Every accepted request has been answered; let the workers finish and exit.
        let engine = self.pipeline.engine();
        tokio::task::spawn_blocking(move || engine.shutdown()).await?;
        let (answered, refused) = self.metrics.frame_totals();
        tracing::info!(
            answered,
            refused,
            "drained: every accepted frame has its answer"
        );
        served?;
        grpc_served
    }
}

/// The publisher's health as `/readyz` shows it.
fn mqtt_probe(health: PublisherHealth) -> http::MqttProbe {
    http::MqttProbe(Arc::new(move || {
        let s = health.status();
        http::MqttReadiness {
            broker: s.broker,
            connected: s.connected,
            sensors: s
                .sensors
                .into_iter()
                .map(|(name, l)| {
                    let link = http::MqttLinkReadiness {
                        connected: l.connected,
                        last_error: l.last_error,
                    };
                    (name, link)
                })
                .collect(),
        }
    }))
}
