//! The inference seam and the engine behind it: what a network must do ([`Backend`]), the
//! settings and errors of inference, and the worker pool that serves frames ([`Engine`]).
//!
//! The product's backend is ONNX Runtime ([`OnnxModel`], in `ort.rs`: finding and loading
//! the runtime library, one session per model file); [`fake::FakeBackend`] is a
//! deterministic one for tests, and the trainer wraps its Burn network in another.
//!
//! The [`Engine`] owns dedicated std threads, each with its own session, fed by a
//! bounded queue: a full queue is reported at once ([`EngineError::QueueFull`]), jobs
//! are micro-batched (up to `max_batch` frames, waiting at most `batch_wait` for the
//! batch to fill), and every accepted job is answered through its oneshot channel. A job
//! may hold several frames (the views of one rotation, `cover=surround`): they always run
//! in one batch, and count towards `max_batch`.

pub mod backend;
#[cfg(feature = "cuda")]
mod binding;
pub mod fake;
mod ort;
mod pool;
#[cfg(test)]
pub(crate) mod testmodel;

pub use self::ort::{
    ModelFile, ORT_LIB_ENV, ORT_VERSION, OnnxModel, Prepared, environment, init_runtime,
    load_sessions, locate_runtime, prepare_model, runtime_candidates, session_builder,
};
pub use backend::{Backend, BackendInfo};
pub use pool::{BatchObserver, BatchStats, Engine, JobOutput, Refused, WorkerBackend};

use crate::erpn::HeadView;
use crate::model::MetaError;
use ndarray::{Array4, Axis};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Duration;

/// What can go wrong loading the runtime, a model, or running inference.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// No candidate path for the runtime library exists.
    #[error(
        "ONNX Runtime {ORT_VERSION} library not found (tried {tried}); set CYOLO_ORT_LIB or pass --ort-lib"
    )]
    RuntimeNotFound {
        /// The candidate paths, comma separated.
        tried: String,
    },
    /// The runtime library exists but could not be loaded.
    #[error("cannot load ONNX Runtime from `{path}` (expected version {ORT_VERSION}): {message}")]
    Runtime {
        /// The library path.
        path: PathBuf,
        /// Why loading failed.
        message: String,
    },
    /// ONNX Runtime could not open or parse the model file.
    #[error("cannot load model `{path}`: {message}")]
    Model {
        /// The model path.
        path: PathBuf,
        /// ONNX Runtime's reason.
        message: String,
    },
    /// The model's `complex_yolo` metadata is missing, invalid or inconsistent with its tensors.
    #[error("model `{path}` refused: {source}")]
    Meta {
        /// The model path.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: MetaError,
    },
    /// The requested device is not available.
    #[error("device: {0}")]
    Device(String),
    /// The input handed to [`OnnxModel::run`] does not fit the model.
    #[error("bad input: {0}")]
    Input(String),
    /// ONNX Runtime failed while running the graph.
    #[error("inference failed: {0}")]
    Inference(String),
    /// The job queue is full; retry later.
    #[error("inference queue is full")]
    QueueFull,
    /// The worker pool has stopped.
    #[error("inference workers have stopped")]
    Stopped,
}

/// Where inference runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Device {
    /// ONNX Runtime's CPU provider.
    Cpu,
    /// The CUDA provider (needs the `cuda` cargo feature and a GPU build of the runtime).
    Cuda,
    /// CUDA when it can be registered, otherwise CPU.
    #[default]
    Auto,
}

impl std::fmt::Display for Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Device::Cpu => "cpu",
            Device::Cuda => "cuda",
            Device::Auto => "auto",
        })
    }
}

impl std::str::FromStr for Device {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "cpu" => Ok(Device::Cpu),
            "cuda" | "gpu" => Ok(Device::Cuda),
            "auto" => Ok(Device::Auto),
            other => Err(format!(
                "unknown device `{other}` (expected cpu, cuda or auto)"
            )),
        }
    }
}

/// TensorRT's precision for the engines it builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrtPrecision {
    /// FP32 kernels only.
    Fp32,
    /// FP16 kernels where TensorRT finds them faster (the default).
    #[default]
    Fp16,
    /// INT8 (and FP16) kernels: for a QDQ model (explicit quantization, e.g. from
    /// `cyolo quantize`); a plain FP32 model would need a calibration table.
    Int8,
}

impl std::fmt::Display for TrtPrecision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TrtPrecision::Fp32 => "fp32",
            TrtPrecision::Fp16 => "fp16",
            TrtPrecision::Int8 => "int8",
        })
    }
}

impl std::str::FromStr for TrtPrecision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "fp32" => Ok(TrtPrecision::Fp32),
            "fp16" => Ok(TrtPrecision::Fp16),
            "int8" => Ok(TrtPrecision::Int8),
            other => Err(format!(
                "unknown TensorRT precision `{other}` (expected fp32, fp16 or int8)"
            )),
        }
    }
}

/// GPU settings (they apply when the device is `cuda` or `auto`, in a `cuda` build).
#[derive(Debug, Clone, PartialEq)]
pub struct GpuConfig {
    /// Put ONNX Runtime's TensorRT provider in front of CUDA (nodes TensorRT does not take
    /// run on CUDA); when it cannot be registered, the session runs on the CPU.
    pub tensorrt: bool,
    /// The precision of TensorRT's engines.
    pub trt_precision: TrtPrecision,
    /// Where TensorRT caches its built engines and timing data (`trt_engine_cache_enable`),
    /// so only the first session of a model and batch size pays for the build; `None`: no
    /// cache.
    pub trt_cache: Option<PathBuf>,
    /// Bind a CUDA session's BEV input and head outputs to pinned host buffers
    /// ([`OnnxModel::run`]): one upload and one read-back a frame.
    pub io_binding: bool,
}

impl Default for GpuConfig {
    fn default() -> Self {
        GpuConfig {
            tensorrt: false,
            trt_precision: TrtPrecision::Fp16,
            trt_cache: Some(PathBuf::from("trt-cache")),
            io_binding: true,
        }
    }
}

/// Inference settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EngineConfig {
    /// Requested device; [`OnnxModel::device`] tells which one is used.
    pub device: Device,
    /// Threads ONNX Runtime uses inside one operator, per session (0: its default, one
    /// per core).
    pub intra_threads: usize,
    /// Worker threads, each owning one session; 0 picks [`EngineConfig::worker_count`].
    pub workers: usize,
    /// Jobs that may wait in the queue before submissions are refused.
    pub queue_size: usize,
    /// Largest micro-batch, in frames: a worker stops collecting jobs once it holds this
    /// many frames (a multi-frame job may take the batch past it; it is never split).
    pub max_batch: usize,
    /// How long a worker waits for a batch to fill after its first job.
    pub batch_wait: Duration,
    /// Whether ONNX Runtime's intra-op threads spin between operators and runs (its
    /// default) instead of sleeping: faster back to back, CPU burnt between paced frames.
    pub intra_spinning: bool,
    /// TensorRT and CUDA I/O binding.
    pub gpu: GpuConfig,
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig {
            device: Device::Auto,
            intra_threads: 1,
            workers: 0,
            queue_size: 16,
            max_batch: 1,
            batch_wait: Duration::from_millis(2),
            intra_spinning: true,
            gpu: GpuConfig::default(),
        }
    }
}

impl EngineConfig {
    /// The workers to start for sessions on `device`: [`EngineConfig::workers`], or when
    /// that is 0, on CPU as many as the cores divided by the threads each session uses
    /// (at least 1), on CUDA one.
    ///
    /// One single-threaded session per core is the CPU default because it serves the most
    /// frames a second: on the 2-core machine, two single-threaded workers served 1.15–1.2×
    /// the frames of one worker with two intra-op threads (4 HTTP clients) and held 4–5
    /// sensors at 10 Hz within p99 100 ms against 3. One worker with all the threads has
    /// the lowest latency for a single client (about 12 ms a frame against 21 ms there):
    /// set `workers: 1, intra_threads: 0` for that (see the README's figures).
    pub fn worker_count(&self, device: Device) -> usize {
        if self.workers > 0 {
            return self.workers;
        }
        if device == Device::Cuda {
            return 1;
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let per_session = if self.intra_threads == 0 {
            cores
        } else {
            self.intra_threads
        };
        (cores / per_session).max(1)
    }
}

/// One head's raw output for the whole batch: `[batch, channels, h, w]`.
pub type HeadOutput = Array4<f32>;

/// The decoder's view of batch item `b` of one head, if the head holds it.
pub fn view(head: &HeadOutput, b: usize) -> Option<HeadView<'_>> {
    (b < head.len_of(Axis(0))).then(|| head.index_axis(Axis(0), b))
}

/// The decoder's views of batch item `b` of every head, if each head holds it.
pub fn views(heads: &[HeadOutput], b: usize) -> Option<Vec<HeadView<'_>>> {
    heads.iter().map(|h| view(h, b)).collect()
}

#[cfg(test)]
mod tests;
