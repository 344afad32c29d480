//! The ONNX Runtime backend: finding and loading the runtime library once per process,
//! reading and preparing a model file once ([`ModelFile`]), and one session per worker
//! ([`OnnxModel`]).
//!
//! The model file is self-describing: [`OnnxModel::from_file`] reads the `complex_yolo`
//! entry of its `metadata_props` ([`crate::model::ModelMeta`]) and checks it against
//! the session's real inputs and outputs, so a model whose metadata is missing or
//! inconsistent is refused with an error naming what is wrong.
//!
//! GPU (cuda builds): the CUDA provider, optionally behind TensorRT (FP32 / FP16 / INT8
//! engines cached on disk, [`GpuConfig`]), and CUDA I/O binding (`binding.rs`: the BEV
//! uploaded once and the heads read back once a frame, from pinned host buffers). A
//! provider that cannot be registered falls back to the CPU with one log line (`auto`,
//! and TensorRT whatever the device). Built and linted in CI; not yet measured on a GPU.

#[cfg(feature = "cuda")]
use super::TrtPrecision;
use super::backend::{self, Backend, BackendInfo};
use super::{Device, EngineConfig, EngineError, GpuConfig, HeadOutput};
use crate::model::{INPUT_NAME, METADATA_KEY, MetaError, ModelMeta};
use crate::onnx::{self, Dim, TensorInfo};
use ndarray::{ArrayView4, Axis, Ix4};
use ort::session::Session;
use ort::value::{TensorRef, ValueType};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// The ONNX Runtime version this build targets (`ort` 2.0.0-rc.15, C API 31).
pub const ORT_VERSION: &str = "1.31";
/// Environment variables consulted, in order, for the runtime library path.
pub const ORT_LIB_ENV: [&str; 2] = ["CYOLO_ORT_LIB", "ORT_DYLIB_PATH"];

/// Loads the sessions of `config`'s workers for the model at `path`: the first decides the
/// device, which decides how many ([`EngineConfig::worker_count`]). The file is read and
/// prepared once ([`ModelFile`]), so every worker runs the same bytes even when the file
/// is replaced while they load.
pub fn load_sessions(path: &Path, config: &EngineConfig) -> Result<Vec<OnnxModel>, EngineError> {
    let file = ModelFile::read(path)?;
    let first = OnnxModel::from_file(&file, config)?;
    let n = config.worker_count(first.device());
    let mut sessions = vec![first];
    for _ in 1..n {
        sessions.push(OnnxModel::from_file(&file, config)?);
    }
    Ok(sessions)
}

static RUNTIME: OnceLock<(PathBuf, ort::environment::Environment)> = OnceLock::new();
static RUNTIME_INIT: Mutex<()> = Mutex::new(());

/// The runtime library candidates, in the order [`init_runtime`] tries them.
pub fn runtime_candidates(explicit: Option<&Path>) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(p) = explicit {
        out.push(p.to_path_buf());
        return out;
    }
    for var in ORT_LIB_ENV {
        if let Some(v) = std::env::var_os(var).filter(|v| !v.is_empty()) {
            out.push(PathBuf::from(v));
        }
    }
    let lib = "libonnxruntime.so";
    out.push(Path::new("third_party/onnxruntime").join(lib));
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        out.push(dir.join("../lib").join(lib));
        out.push(dir.join("../../third_party/onnxruntime").join(lib));
    }
    out
}

/// The first existing [`runtime_candidates`] entry, canonicalised, without loading it.
pub fn locate_runtime(explicit: Option<&Path>) -> Result<PathBuf, EngineError> {
    let candidates = runtime_candidates(explicit);
    let Some(path) = candidates.iter().find(|p| p.is_file()) else {
        return Err(EngineError::RuntimeNotFound {
            tried: candidates
                .iter()
                .map(|p| format!("`{}`", p.display()))
                .collect::<Vec<_>>()
                .join(", "),
        });
    };
    Ok(std::fs::canonicalize(path).unwrap_or_else(|_| path.clone()))
}

/// Finds and loads the ONNX Runtime shared library once per process and returns its path.
///
/// Order: `explicit` (the `--ort-lib` flag), `CYOLO_ORT_LIB`, `ORT_DYLIB_PATH`,
/// `third_party/onnxruntime/libonnxruntime.so` under the current directory, then next to
/// the executable (`<exe>/../lib/`, `<exe>/../../third_party/onnxruntime/`). The first
/// candidate that exists is loaded; a missing or wrong library is an error naming the
/// path and the expected version, never a panic. Later calls return the loaded path.
pub fn init_runtime(explicit: Option<&Path>) -> Result<PathBuf, EngineError> {
    if let Some((path, _)) = RUNTIME.get() {
        return Ok(path.clone());
    }
    let _guard = RUNTIME_INIT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((path, _)) = RUNTIME.get() {
        return Ok(path.clone());
    }
    let path = locate_runtime(explicit)?;
    let runtime_err = |message: String| EngineError::Runtime {
        path: path.clone(),
        message,
    };
    let builder = ort::init_from(&path).map_err(|e| runtime_err(e.to_string()))?;
    let env = builder
        .with_name("cyolo")
        .build()
        .map_err(|e| runtime_err(e.to_string()))?;
    tracing::info!(path = %path.display(), "loaded ONNX Runtime");
    let _ = RUNTIME.set((path.clone(), env));
    Ok(path)
}

/// The process's ONNX Runtime environment, loading the runtime first (as
/// [`init_runtime`] with no explicit path) if nothing has yet: for tools that build
/// sessions of their own (`cyolo quantize`'s calibration and profiling).
pub fn environment() -> Result<&'static ort::environment::Environment, EngineError> {
    if RUNTIME.get().is_none() {
        init_runtime(None)?;
    }
    RUNTIME
        .get()
        .map(|(_, env)| env)
        .ok_or(EngineError::Stopped)
}

/// A session builder in `env` with the engine's CPU settings of `config` (its
/// `intra_threads` and `intra_spinning`), before any execution provider: what each of the
/// engine's sessions starts from, and the sessions tools build of their own
/// (`cyolo quantize`'s calibration and profiling).
pub fn session_builder(
    env: &ort::environment::Environment,
    config: &EngineConfig,
) -> ort::Result<ort::session::builder::SessionBuilder> {
    let mut builder = Session::builder(env)?;
    if config.intra_threads > 0 {
        builder = builder.with_intra_threads(config.intra_threads)?;
    }
    if !config.intra_spinning {
        builder = builder.with_intra_op_spinning(false)?;
    }
    Ok(builder)
}

/// One ONNX Runtime session of a Complex-YOLO model, with its validated metadata.
pub struct OnnxModel {
    session: Mutex<Slot>,
    info: BackendInfo,
}

/// A session and, on CUDA with I/O binding, its bound buffers.
struct Slot {
    session: Session,
    #[cfg(feature = "cuda")]
    io: Option<super::binding::CudaIo>,
}

impl std::fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxModel")
            .field("path", &self.info.path)
            .field("name", &self.info.meta.name)
            .field("device", &self.info.device)
            .finish_non_exhaustive()
    }
}

fn outlet_info(outlets: &[ort::value::Outlet]) -> Vec<TensorInfo> {
    outlets
        .iter()
        .map(|o| match o.dtype() {
            ValueType::Tensor {
                ty,
                shape,
                dimension_symbols,
            } => TensorInfo {
                name: o.name().to_string(),
                elem_type: onnx::data_type_name(
                    ort::sys::ONNXTensorElementDataType::from(*ty) as i32
                ),
                shape: Some(
                    shape
                        .iter()
                        .zip(dimension_symbols.iter())
                        .map(|(&d, sym)| match d {
                            d if d >= 0 => Dim::Fixed(d),
                            _ if !sym.is_empty() => Dim::Param(sym.clone()),
                            _ => Dim::Unknown,
                        })
                        .collect(),
                ),
            },
            other => TensorInfo {
                name: o.name().to_string(),
                elem_type: format!("{other:?}"),
                shape: None,
            },
        })
        .collect()
}

/// What ONNX Runtime gets for a model file's bytes ([`prepare_model`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Prepared {
    /// Rewritten bytes with every `ai.onnx` `Mish` node pointed at the fast, equal
    /// function of [`crate::onnx::functions`], and how many nodes that was.
    FastMish(Vec<u8>, usize),
    /// The bytes as they are: no `Mish`, or bytes that do not decode (for ONNX Runtime to
    /// refuse with its own reason).
    AsIs,
    /// Tensors kept in external files: the session loads from the file's path, so that
    /// they resolve next to it.
    External,
}

/// Prepares a model file's `bytes` for ONNX Runtime. ONNX Runtime has no `Mish` kernel and
/// runs the definition's scalar `Softplus`, 60 % of the shipped network's time, so `Mish`
/// nodes are retargeted at the fast function ([`Prepared::FastMish`]).
pub fn prepare_model(bytes: &[u8]) -> Prepared {
    use prost::Message;
    const EXTERNAL: i32 = 1;
    let Ok(mut model) = crate::onnx::proto::ModelProto::decode(bytes) else {
        return Prepared::AsIs;
    };
    let external = model
        .graph
        .as_ref()
        .is_some_and(|g| g.initializer.iter().any(|t| t.data_location == EXTERNAL));
    if external {
        return Prepared::External;
    }
    match crate::onnx::functions::retarget_mish(&mut model) {
        0 => Prepared::AsIs,
        n => Prepared::FastMish(model.encode_to_vec(), n),
    }
}

/// The [`EngineError::Model`] for `path` with a given message.
fn model_error(path: &Path) -> impl Fn(String) -> EngineError + '_ {
    move |message| EngineError::Model {
        path: path.to_path_buf(),
        message,
    }
}

/// A model file read and prepared once, for any number of sessions.
#[derive(Debug, Clone)]
pub struct ModelFile {
    path: PathBuf,
    bytes: Vec<u8>,
    prepared: Prepared,
}

impl ModelFile {
    /// Reads and prepares the model at `path`.
    pub fn read(path: &Path) -> Result<ModelFile, EngineError> {
        let model_err = model_error(path);
        if !path.is_file() {
            return Err(model_err("no such file".into()));
        }
        let bytes = std::fs::read(path).map_err(|e| model_err(e.to_string()))?;
        let prepared = prepare_model(&bytes);
        Ok(ModelFile {
            path: path.to_path_buf(),
            bytes,
            prepared,
        })
    }

    /// How many `Mish` nodes run as the fast function.
    pub fn fast_mish(&self) -> usize {
        match self.prepared {
            Prepared::FastMish(_, n) => n,
            _ => 0,
        }
    }
}

impl OnnxModel {
    /// Loads `path` into a session on the configured device ([`ModelFile::read`], then
    /// [`OnnxModel::from_file`]).
    pub fn load(path: &Path, config: &EngineConfig) -> Result<OnnxModel, EngineError> {
        Self::from_file(&ModelFile::read(path)?, config)
    }

    /// A session for `file` on the configured device (loading the runtime first if
    /// [`init_runtime`] has not run; `Mish` runs as the fast function, see
    /// [`prepare_model`]); reads and validates its `complex_yolo` metadata and checks it
    /// against the session's inputs and outputs.
    pub fn from_file(file: &ModelFile, config: &EngineConfig) -> Result<OnnxModel, EngineError> {
        let env = environment()?;
        let path = file.path.as_path();
        let model_err = model_error(path);
        let fast_mish = file.fast_mish();
        let session_on = |device: Device| -> Result<(Session, Device, &'static str), EngineError> {
            let builder = session_builder(env, config).map_err(|e| model_err(e.to_string()))?;
            let (mut builder, used, provider) = register_device(builder, device, &config.gpu)?;
            let session = match &file.prepared {
                Prepared::FastMish(bytes, _) => builder.commit_from_memory(bytes),
                Prepared::AsIs => builder.commit_from_memory(&file.bytes),
                Prepared::External => builder.commit_from_file(path),
            }
            .map_err(|e| model_err(e.to_string()))?;
            Ok((session, used, provider))
        };
        if config.gpu.tensorrt && config.device == Device::Cpu {
            tracing::warn!("TensorRT asked for with device cpu: using the CPU provider");
        }
        let gpu_fallback =
            config.device == Device::Auto || (config.gpu.tensorrt && config.device == Device::Cuda);
        let (session, device, provider) = match session_on(config.device) {
            Ok(s) => s,
            // Auto tried CUDA first, and TensorRT falls back whatever the device (cuda
            // builds): whatever failed there is retried on the CPU.
            Err(gpu_err) if gpu_fallback && cfg!(feature = "cuda") => {
                let s = session_on(Device::Cpu)?;
                tracing::warn!(error = %gpu_err, "GPU session failed, using the CPU");
                s
            }
            Err(e) => return Err(e),
        };
        let inputs = outlet_info(session.inputs());
        let outputs = outlet_info(session.outputs());
        let meta_err = |source: MetaError| EngineError::Meta {
            path: path.to_path_buf(),
            source,
        };
        let json = session
            .metadata()
            .map_err(|e| model_err(e.to_string()))?
            .custom(METADATA_KEY)
            .ok_or_else(|| meta_err(MetaError::Missing))?;
        let meta = ModelMeta::from_json(&json).map_err(meta_err)?;
        let pairs = |t: &[TensorInfo]| {
            t.iter()
                .map(|t| (t.name.clone(), t.model_shape()))
                .collect::<Vec<_>>()
        };
        meta.check_io(&pairs(&inputs), &pairs(&outputs))
            .map_err(meta_err)?;
        tracing::info!(
            model = %path.display(), name = %meta.name, version = %meta.version,
            device = %device, requested = %config.device, provider, fast_mish, "model loaded"
        );
        #[cfg(feature = "cuda")]
        let io = (device == Device::Cuda && config.gpu.io_binding)
            .then(|| match super::binding::CudaIo::new(&session) {
                Ok(io) => Some(io),
                Err(e) => {
                    tracing::warn!(error = %e, "CUDA I/O binding unavailable, copying through Session::run");
                    None
                }
            })
            .flatten();
        Ok(OnnxModel {
            session: Mutex::new(Slot {
                session,
                #[cfg(feature = "cuda")]
                io,
            }),
            info: BackendInfo {
                meta,
                device,
                path: path.to_path_buf(),
                inputs,
                outputs,
            },
        })
    }

    /// The validated metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.info.meta
    }

    /// The device actually used (`Cpu` or `Cuda`, never `Auto`).
    pub fn device(&self) -> Device {
        self.info.device
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.info.path
    }

    /// The session's inputs.
    pub fn inputs(&self) -> &[TensorInfo] {
        &self.info.inputs
    }

    /// The session's outputs.
    pub fn outputs(&self) -> &[TensorInfo] {
        &self.info.outputs
    }

    /// Runs a float32 NCHW `[batch, 3, rows, cols]` batch (handed to ONNX Runtime without
    /// a copy; on CUDA with I/O binding, copied once into the bound pinned buffer). Returns
    /// one [`HeadOutput`] per head, in `meta().heads` order.
    pub fn run(&self, input: ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError> {
        let batch = backend::check_input(&self.info.meta, &input)?;
        let mut slot = self.session.lock().unwrap_or_else(|e| e.into_inner());
        #[cfg(feature = "cuda")]
        if let Some(mut io) = slot.io.take() {
            match io.run(&mut slot.session, &self.info.meta, input) {
                Ok(heads) => {
                    slot.io = Some(io);
                    return Ok(heads);
                }
                // The binding is dropped: this session copies through `Session::run` now.
                Err(e) => tracing::warn!(
                    error = %e,
                    "CUDA I/O binding failed, copying through Session::run from now on"
                ),
            }
        }
        let tensor =
            TensorRef::from_array_view(input).map_err(|e| EngineError::Input(e.to_string()))?;
        let outputs = slot
            .session
            .run(ort::inputs![INPUT_NAME => tensor])
            .map_err(|e| EngineError::Inference(e.to_string()))?;
        let mut heads = Vec::with_capacity(self.info.meta.heads.len());
        for head in &self.info.meta.heads {
            let value = outputs.get(&head.output).ok_or_else(|| {
                EngineError::Inference(format!("output `{}` missing", head.output))
            })?;
            let array = value
                .try_extract_array::<f32>()
                .map_err(|e| EngineError::Inference(format!("output `{}`: {e}", head.output)))?;
            let dims = array.shape().to_vec();
            let array = array.into_dimensionality::<Ix4>().map_err(|_| {
                EngineError::Inference(format!(
                    "output `{}` has shape {dims:?}, expected rank 4",
                    head.output
                ))
            })?;
            if array.len_of(Axis(0)) != batch {
                return Err(EngineError::Inference(format!(
                    "output `{}` has shape {dims:?} for batch {batch}",
                    head.output
                )));
            }
            heads.push(array.to_owned());
        }
        Ok(heads)
    }
}

impl Backend for OnnxModel {
    fn info(&self) -> &BackendInfo {
        &self.info
    }

    fn run(&mut self, input: ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError> {
        OnnxModel::run(self, input)
    }
}

/// Registers the execution provider(s) for `device`; returns the builder, the device used
/// and the provider's name (`CPU`, `CUDA`, `TensorRT`). TensorRT (`gpu.tensorrt`, cuda
/// builds) goes in front of CUDA, which runs the nodes TensorRT does not take; when it
/// cannot be registered the error is returned, for [`OnnxModel::from_file`] to retry on
/// the CPU.
fn register_device(
    builder: ort::session::builder::SessionBuilder,
    device: Device,
    gpu: &GpuConfig,
) -> Result<(ort::session::builder::SessionBuilder, Device, &'static str), EngineError> {
    match device {
        Device::Cpu => Ok((builder, Device::Cpu, "CPU")),
        #[cfg(feature = "cuda")]
        Device::Cuda | Device::Auto if gpu.tensorrt => {
            let cuda = ort::ep::CUDA::default().build().error_on_failure();
            match builder.with_execution_providers([tensorrt(gpu), cuda]) {
                Ok(b) => Ok((b, Device::Cuda, "TensorRT")),
                Err(e) => Err(EngineError::Device(format!(
                    "TensorRT provider could not be registered: {e}"
                ))),
            }
        }
        #[cfg(feature = "cuda")]
        Device::Cuda | Device::Auto => {
            let cuda = ort::ep::CUDA::default().build().error_on_failure();
            match builder.with_execution_providers([cuda]) {
                Ok(b) => Ok((b, Device::Cuda, "CUDA")),
                Err(e) if device == Device::Auto => {
                    tracing::warn!(error = %e, "CUDA provider unavailable, falling back to CPU");
                    Ok((e.recover(), Device::Cpu, "CPU"))
                }
                Err(e) => Err(EngineError::Device(format!(
                    "CUDA provider could not be registered: {e}"
                ))),
            }
        }
        #[cfg(not(feature = "cuda"))]
        Device::Cuda => Err(EngineError::Device(
            "this build has no CUDA support (rebuild with `--features cuda`)".into(),
        )),
        #[cfg(not(feature = "cuda"))]
        Device::Auto => {
            if gpu.tensorrt {
                tracing::warn!(
                    "built without the `cuda` feature: no TensorRT, using the CPU provider"
                );
            } else {
                tracing::info!("built without the `cuda` feature: using the CPU provider");
            }
            Ok((builder, Device::Cpu, "CPU"))
        }
    }
}

/// The TensorRT provider for `gpu`: FP16 kernels unless `fp32`, INT8 too for `int8`, and
/// its engines and timing data cached under `trt_cache/<precision>` (created if missing;
/// if it cannot be, engines are built afresh by every session, which is logged).
#[cfg(feature = "cuda")]
fn tensorrt(gpu: &GpuConfig) -> ort::ep::ExecutionProviderDispatch {
    let p = gpu.trt_precision;
    let mut trt = ort::ep::TensorRT::default()
        .with_fp16(p != TrtPrecision::Fp32)
        .with_int8(p == TrtPrecision::Int8);
    if let Some(root) = &gpu.trt_cache {
        // One directory per precision: an engine built for one is never loaded for another.
        let dir = root.join(p.to_string());
        match std::fs::create_dir_all(&dir) {
            Ok(()) => {
                let d = dir.display().to_string();
                trt = trt
                    .with_engine_cache(true)
                    .with_engine_cache_path(&d)
                    .with_timing_cache(true)
                    .with_timing_cache_path(&d);
            }
            Err(e) => tracing::warn!(
                dir = %dir.display(), error = %e,
                "TensorRT engine cache unusable: every session builds its engines"
            ),
        }
    }
    trt.build().error_on_failure()
}
