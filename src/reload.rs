//! Hot model reload: load the model file again, check it, warm it up, and put it in
//! service with no frame failing (`POST /v1/admin/reload`, SIGHUP).
//!
//! A reload loads the configured model file (replace it, ideally by an atomic rename,
//! then reload) into a new engine with the same settings: `OnnxModel::load` checks the
//! metadata against the graph's tensors, and every worker's warm-up run must succeed.
//! Only then does the pipeline take the new engine for every frame that starts from then
//! on; frames already running finish on the old one, which stops once the last of them
//! is answered. Anything that fails refuses the reload with its reason
//! ([`crate::pipeline::ErrorKind::ModelRejected`]) and the old model keeps serving.
//! Reloads run one at a time; `cyolo_model_reloads_total{outcome}` counts them and
//! `cyolo_model_info` names the model in service.

use crate::engine::{BatchObserver, Engine, EngineConfig, EngineError};
use crate::metrics::Metrics;
use crate::pipeline::{Pipeline, PipelineError, cause_chain};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Longest a reloaded model's warm-up may take before the reload is refused.
pub const WARM_UP_TIMEOUT: Duration = Duration::from_secs(120);

/// Why a reload was refused.
#[derive(Debug, thiserror::Error)]
pub enum ReloadError {
    /// The service runs backends that did not come from a file (tests' fake backend).
    #[error("this service was not started from a model file, so there is nothing to reload")]
    NoModelFile,
    /// The file could not be loaded, or its metadata does not match its tensors.
    #[error("cannot load {path}: {source}")]
    Load {
        /// The model file.
        path: PathBuf,
        /// Why.
        source: EngineError,
    },
    /// A worker's warm-up run failed or did not finish in time.
    #[error(
        "the warm-up run of {path} failed or took over {} s (see the log)",
        WARM_UP_TIMEOUT.as_secs()
    )]
    WarmUp {
        /// The model file.
        path: PathBuf,
    },
    /// The blocking load task died.
    #[error("reload task: {0}")]
    Task(#[from] tokio::task::JoinError),
}

impl From<ReloadError> for PipelineError {
    fn from(e: ReloadError) -> Self {
        match e {
            ReloadError::Task(_) => PipelineError::Internal(cause_chain(&e)),
            other => PipelineError::ModelRejected(format!(
                "model reload refused, the old model keeps serving: {}",
                cause_chain(&other)
            )),
        }
    }
}

/// What a successful reload put in service.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ReloadReport {
    /// The new model's name.
    pub name: String,
    /// The new model's version.
    pub version: String,
    /// Its file.
    pub path: String,
    /// The model it replaced.
    pub previous_name: String,
    /// The version it replaced.
    pub previous_version: String,
    /// Load, check and warm-up time, milliseconds.
    pub took_ms: f64,
}

/// Reloads the pipeline's model from its file. Cheap to share behind an `Arc`.
pub struct Reloader {
    pipeline: Arc<Pipeline>,
    metrics: Arc<Metrics>,
    source: Option<(PathBuf, EngineConfig)>,
    observer: Option<BatchObserver>,
    one_at_a_time: tokio::sync::Mutex<()>,
}

impl std::fmt::Debug for Reloader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reloader")
            .field("source", &self.source)
            .finish_non_exhaustive()
    }
}

impl Reloader {
    /// A reloader of `pipeline`'s model from `source` (the model file and the engine
    /// settings it was started with; `None`: refuses every reload). New engines report
    /// their batches to `observer`.
    pub fn new(
        pipeline: Arc<Pipeline>,
        metrics: Arc<Metrics>,
        source: Option<(PathBuf, EngineConfig)>,
        observer: Option<BatchObserver>,
    ) -> Reloader {
        Reloader {
            pipeline,
            metrics,
            source,
            observer,
            one_at_a_time: tokio::sync::Mutex::new(()),
        }
    }

    /// Loads, checks and warms up the model file, then puts it in service; logs and
    /// counts the outcome. A refused reload changes nothing.
    pub async fn reload(&self) -> Result<ReloadReport, ReloadError> {
        let _one = self.one_at_a_time.lock().await;
        let result = self.load_and_swap().await;
        self.metrics.record_reload(result.is_ok());
        match &result {
            Ok(r) => tracing::info!(
                name = %r.name, version = %r.version, previous = %r.previous_version,
                ms = r.took_ms, "model reloaded"
            ),
            Err(e) => tracing::warn!(
                error = %cause_chain(e),
                "model reload refused; the old model keeps serving"
            ),
        }
        result
    }

    async fn load_and_swap(&self) -> Result<ReloadReport, ReloadError> {
        let (path, config) = self.source.clone().ok_or(ReloadError::NoModelFile)?;
        let started = Instant::now();
        let observer = self.observer.clone();
        let engine = tokio::task::spawn_blocking(move || {
            let engine =
                Engine::start(&path, config, observer).map_err(|source| ReloadError::Load {
                    path: path.clone(),
                    source,
                })?;
            if !engine.wait_ready(WARM_UP_TIMEOUT) {
                engine.shutdown();
                return Err(ReloadError::WarmUp { path });
            }
            Ok(engine)
        })
        .await??;
        let engine = Arc::new(engine);
        self.metrics.set_model_in_service(&engine);
        let meta = engine.meta();
        let retired = self.pipeline.replace_engine(engine.clone());
        let report = ReloadReport {
            name: meta.name.clone(),
            version: meta.version.clone(),
            path: engine.path().display().to_string(),
            previous_name: retired.engine().meta().name.clone(),
            previous_version: retired.engine().meta().version.clone(),
            took_ms: started.elapsed().as_secs_f64() * 1e3,
        };
        // The old engine answers the frames that took it, then stops, off the runtime.
        let grace = self.pipeline.config().timeout + Duration::from_secs(1);
        tokio::task::spawn_blocking(move || {
            if !retired.drain(grace) {
                tracing::warn!("frames still held the replaced model after the grace period");
            }
        });
        Ok(report)
    }
}
