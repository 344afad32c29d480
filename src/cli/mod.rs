//! The `cyolo` command line: `serve`, `detect`, `bev`, `bench`, `loadtest`, `info`, `synth`,
//! `decode`, `replay`, `demo`, `ground`, `background`, `eval`, `track-eval`, `track-pool`,
//! `render`, `hash-key`, `quantize`, and with the `train` feature `export`, `average` and `train`.
//!
//! Every flag has an environment variable (`CYOLO_...`), shown in `--help`. What a command
//! prints goes through [`out`]'s `outln!`: a reader that closes stdout early ends the
//! command quietly, exit 0.

#[macro_use]
mod out;
#[cfg(feature = "train")]
mod average;
mod background;
mod bench;
mod bev;
mod decode;
mod demo;
mod detect;
mod eval;
#[cfg(feature = "train")]
mod export;
mod ground;
mod hash_key;
mod info;
mod loadtest;
mod mqtt;
mod quantize;
mod render;
mod replay;
mod serve;
mod synth;
mod threshold;
mod track_eval;
mod track_eval_roadside;
mod track_pool;
mod train;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use complex_yolo::engine::{Device, EngineConfig, GpuConfig, TrtPrecision};
use complex_yolo::model::ModelMeta;
pub use out::closed_stdout;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The model file used when `--model` is not given: under the working directory, else
/// where [`default_model`] finds it (next to the executable, or in the checkout).
pub const DEFAULT_MODEL: &str = "models/complex-yolo-v1.onnx";

/// Where an installed or built `cyolo` at `exe` keeps the shipped model, in the order
/// [`default_model`] tries them: `<exe dir>/../share/complex-yolo/models/` (an install
/// under a prefix), `<exe dir>/../models/` (the container image's `/opt/cyolo`),
/// `<exe dir>/models/`, and `<exe dir>/../../models/` (the checkout, from
/// `target/{debug,release}/`).
pub fn default_model_candidates(exe: &Path) -> Vec<PathBuf> {
    let Some(dir) = exe.parent() else {
        return Vec::new();
    };
    let file = Path::new(DEFAULT_MODEL)
        .file_name()
        .unwrap_or(DEFAULT_MODEL.as_ref());
    [
        "../share/complex-yolo/models",
        "../models",
        "models",
        "../../models",
    ]
    .iter()
    .map(|sub| dir.join(sub).join(file))
    .collect()
}

/// The first of [`default_model_candidates`] of `exe` that is a file.
pub fn default_model_near(exe: &Path) -> Option<PathBuf> {
    default_model_candidates(exe)
        .into_iter()
        .find(|p| p.is_file())
}

/// The shipped model: [`DEFAULT_MODEL`] under the working directory when it is there, else
/// next to this executable ([`default_model_near`]), else in the checkout this binary was
/// built from (wherever its target directory is), else [`DEFAULT_MODEL`] (whose absence
/// the command then reports).
pub fn default_model() -> PathBuf {
    let here = PathBuf::from(DEFAULT_MODEL);
    if here.is_file() {
        return here;
    }
    let checkout = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL);
    std::env::current_exe()
        .ok()
        .and_then(|exe| default_model_near(&exe))
        .or_else(|| checkout.is_file().then_some(checkout))
        .unwrap_or(here)
}

/// Real-time 3D object detection on LiDAR point clouds (Complex YOLOv1).
#[derive(Parser, Debug)]
#[command(
    name = "cyolo",
    version,
    about,
    propagate_version = true,
    after_help = "A reader that closes stdout early (`cyolo info MODEL | head -1`) ends a \
                  command quietly, exit status 0."
)]
struct Cli {
    /// Log output: `pretty` for people, `json` for log collectors (filter with RUST_LOG).
    #[arg(long, env = "CYOLO_LOG_FORMAT", value_enum, default_value_t = LogFormat::Pretty, global = true)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LogFormat {
    /// Human-readable lines.
    Pretty,
    /// One JSON object a line.
    Json,
}

// Parsed once per run: the size of the largest variant (`serve`'s flags) costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
enum Command {
    /// Serve the detection API over HTTP (graceful shutdown on SIGTERM / Ctrl-C).
    Serve(serve::Args),
    /// Detect objects in one KITTI .bin frame and print them (JSON or KITTI labels).
    Detect(detect::Args),
    /// Encode frames to BEV tensors (raw little-endian f32 NCHW).
    Bev(bev::Args),
    /// Time the stages (BEV, bare inference, decode + NMS) on real frames in one run, each
    /// next to the bare ONNX Runtime inference time, as a Markdown table (served traffic:
    /// `loadtest`).
    Bench(bench::Args),
    /// Drive the served stack in process on loopback with N simulated sensors (HTTP, gRPC
    /// or UDP; open or closed loop) and report latency percentiles, drops by cause and
    /// server stage timings next to bare inference; `--profile serving` runs HTTP and gRPC
    /// end to end, `--find-capacity` finds how many sensors hold.
    Loadtest(loadtest::Args),
    /// Describe a model file: metadata, inputs and outputs, parameters, nodes.
    Info(info::Args),
    /// Write simulated LiDAR street scenes (HDL-64E, HDL-32E, VLP-32C, VLP-16) in KITTI format.
    Synth(synth::Args),
    /// Decode a Velodyne pcap capture into one KITTI .bin frame per rotation.
    Decode(decode::Args),
    /// Send a pcap capture's UDP packets to a socket at their recorded pace (or faster).
    Replay(replay::Args),
    /// Write the live-sensor demo: a simulated HDL-32E capture of street traffic and the
    /// zones that count on it, and print the commands that serve, replay and watch it.
    Demo(demo::Args),
    /// Estimate the ground plane a sensor sees (pcap or KITTI .bin) and propose its pose.
    Ground(ground::Args),
    /// Learn a fixed sensor's background from a pcap capture: per rotation the learned
    /// fraction and the background / foreground points, then the objects clustered from the
    /// last rotation's foreground.
    Background(background::Args),
    /// Evaluate detections with the KITTI metric (AP BEV / 3D, R11 / R40).
    Eval(eval::Args),
    /// Track KITTI tracking-layout sequences with the model and the tracker and score
    /// them (MOTA, MOTP, IDF1, ID switches, FP, FN, mostly tracked / lost).
    TrackEval(track_eval::Args),
    /// Pool several track-eval runs into one figure (counts summed, ratios of the sums),
    /// refusing runs scored differently.
    TrackPool(track_pool::Args),
    /// Choose each class's serving threshold on labelled frames by a declared rule (the
    /// lowest whose false positives a frame stay within a budget) and write it into a
    /// model file's metadata.
    Threshold(threshold::Args),
    /// Render frames and boxes to PNG.
    Render(render::Args),
    /// Quantize a float model to INT8 (QDQ: per-channel int8 weights, activation ranges
    /// calibrated on BEV frames of KITTI-format folders), keeping its metadata.
    Quantize(quantize::Args),
    /// Read an API key from stdin and print its SHA-256 hex digest, the `sha256` of
    /// `cyolo serve --api-key-file` (keys are never stored in clear).
    HashKey(hash_key::Args),
    /// Export a checkpoint or a random network to an ONNX model with metadata.
    #[cfg(feature = "train")]
    Export(export::Args),
    /// Average several checkpoints' weights into a new checkpoint (a "model soup").
    #[cfg(feature = "train")]
    Average(average::Args),
    /// Train Complex-YOLOv1 (needs the `train` feature).
    Train(train::Args),
}

/// ONNX Runtime flags of every command that runs the model: `detect`, `bench` and
/// `track-eval` (one session on the calling thread), and, in [`EngineArgs`], `serve` and
/// `loadtest`.
#[derive(clap::Args, Debug, Clone)]
pub struct RuntimeArgs {
    /// Execution device: cpu, cuda (needs the `cuda` build) or auto (CUDA when available).
    #[arg(long, env = "CYOLO_DEVICE", default_value = "auto")]
    pub device: Device,
    /// ONNX Runtime threads inside one operator, per session (0: ONNX Runtime's default,
    /// one per core).
    #[arg(long, env = "CYOLO_INTRA_THREADS", default_value_t = 1)]
    pub intra_threads: usize,
    /// Let ONNX Runtime's intra-op threads spin while idle (`true`, its default: lowest
    /// back-to-back latency) or sleep (`false`: no CPU burnt between paced sensor frames).
    #[arg(long, env = "CYOLO_INTRA_SPINNING", default_value_t = true, action = clap::ArgAction::Set)]
    pub intra_spinning: bool,
    /// ONNX Runtime 1.31 library (default: CYOLO_ORT_LIB, ORT_DYLIB_PATH,
    /// third_party/onnxruntime/libonnxruntime.so here or next to the executable).
    #[arg(long, env = "CYOLO_ORT_LIB")]
    pub ort_lib: Option<PathBuf>,
    /// Run through ONNX Runtime's TensorRT provider in front of CUDA (`cuda` build and
    /// device cuda or auto); when it cannot be registered, the CPU, with one log line.
    #[arg(long, env = "CYOLO_TENSORRT")]
    pub tensorrt: bool,
    /// TensorRT engine precision: fp32, fp16 or int8 (int8 for a QDQ model).
    #[arg(long, env = "CYOLO_TRT_PRECISION", default_value = "fp16")]
    pub trt_precision: TrtPrecision,
    /// Directory of TensorRT's engine and timing caches (one subdirectory per precision);
    /// empty: no cache, every session builds its engines.
    #[arg(
        long,
        env = "CYOLO_TRT_CACHE",
        default_value = "trt-cache",
        value_name = "DIR"
    )]
    pub trt_cache: String,
    /// On CUDA, bind the BEV input and the heads to pinned host buffers (one upload and one
    /// read-back a frame); `false`: plain `Session::run`.
    #[arg(long, env = "CYOLO_IO_BINDING", default_value_t = true, action = clap::ArgAction::Set)]
    pub io_binding: bool,
}

impl RuntimeArgs {
    /// The engine configuration: these flags, and the defaults for workers and batching.
    pub fn config(&self) -> EngineConfig {
        EngineConfig {
            device: self.device,
            intra_threads: self.intra_threads,
            intra_spinning: self.intra_spinning,
            gpu: GpuConfig {
                tensorrt: self.tensorrt,
                trt_precision: self.trt_precision,
                trt_cache: (!self.trt_cache.is_empty()).then(|| PathBuf::from(&self.trt_cache)),
                io_binding: self.io_binding,
            },
            ..EngineConfig::default()
        }
    }

    /// Loads ONNX Runtime (from `--ort-lib` or the default places).
    pub fn init_runtime(&self) -> anyhow::Result<PathBuf> {
        Ok(complex_yolo::engine::init_runtime(self.ort_lib.as_deref())?)
    }
}

/// The served engine's flags (`serve`, `loadtest`): the runtime's, and the inference
/// workers, their queue and micro-batching.
#[derive(clap::Args, Debug, Clone)]
pub struct EngineArgs {
    #[command(flatten)]
    pub runtime: RuntimeArgs,
    /// Inference worker threads, each with its own session (0: on CPU one per core over
    /// --intra-threads, on CUDA one).
    #[arg(long, env = "CYOLO_WORKERS", default_value_t = 0)]
    pub workers: usize,
    /// Frames that may wait for inference; beyond this requests get 503 at once.
    #[arg(long, env = "CYOLO_QUEUE_SIZE", default_value_t = 16)]
    pub queue_size: usize,
    /// Largest micro-batch of frames run together.
    #[arg(long, env = "CYOLO_MAX_BATCH", default_value_t = 1)]
    pub max_batch: usize,
    /// How long a worker waits for a micro-batch to fill, milliseconds.
    #[arg(long, env = "CYOLO_BATCH_WAIT_MS", default_value_t = 2)]
    pub batch_wait_ms: u64,
}

impl EngineArgs {
    /// The engine configuration.
    pub fn config(&self) -> EngineConfig {
        EngineConfig {
            workers: self.workers,
            queue_size: self.queue_size,
            max_batch: self.max_batch,
            batch_wait: Duration::from_millis(self.batch_wait_ms),
            ..self.runtime.config()
        }
    }

    /// Loads ONNX Runtime (from `--ort-lib` or the default places).
    pub fn init_runtime(&self) -> anyhow::Result<PathBuf> {
        self.runtime.init_runtime()
    }
}

/// Reads a model's `complex_yolo` metadata without ONNX Runtime.
pub fn read_meta(path: &Path) -> anyhow::Result<ModelMeta> {
    let info = complex_yolo::onnx::ModelInfo::read(path)
        .with_context(|| format!("cannot read model {}", path.display()))?;
    let json = info
        .metadata
        .get(complex_yolo::model::METADATA_KEY)
        .ok_or(complex_yolo::model::MetaError::Missing)
        .with_context(|| format!("model {}", path.display()))?;
    ModelMeta::from_json(json).with_context(|| format!("model {}", path.display()))
}

fn init_logging(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // Colours only for a terminal: a file or a pipe gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Pretty => builder.try_init(),
        LogFormat::Json => builder.json().flatten_event(true).try_init(),
    };
}

/// A failed command's message, as anyhow prints it (`Error: ...`, then `Caused by:` and
/// the causes), but each cause once: one whose text the message above it already holds
/// (an error that prints its source, `cannot read X: No such file`) is left out.
pub fn report(e: &anyhow::Error) -> String {
    let mut kept: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if kept.last().is_some_and(|above| above.contains(&text)) {
            continue;
        }
        kept.push(text);
    }
    let mut out = format!("Error: {}", kept[0]);
    if kept.len() > 1 {
        out.push_str("\n\nCaused by:");
        for cause in &kept[1..] {
            out.push_str("\n    ");
            out.push_str(cause);
        }
    }
    out
}

impl Command {
    /// The model of a command that runs the shipped one unless told otherwise.
    fn model_mut(&mut self) -> Option<&mut PathBuf> {
        match self {
            Command::Serve(a) => Some(&mut a.model),
            Command::Detect(a) => Some(&mut a.model),
            Command::Bench(a) => Some(&mut a.model),
            Command::Loadtest(a) => Some(&mut a.model),
            Command::Info(a) => Some(&mut a.model),
            Command::TrackEval(a) => Some(&mut a.model),
            Command::Threshold(a) => Some(&mut a.model),
            Command::Render(a) => Some(&mut a.model),
            _ => None,
        }
    }
}

/// Parses the command line and runs the command.
pub fn main() -> anyhow::Result<()> {
    let mut cli = Cli::parse();
    init_logging(cli.log_format);
    // The default model path is the checkout's; an installed binary finds its own.
    if let Some(model) = cli
        .command
        .model_mut()
        .filter(|m| *m == Path::new(DEFAULT_MODEL))
    {
        *model = default_model();
    }
    match cli.command {
        Command::Serve(a) => serve::run(a),
        Command::Detect(a) => detect::run(a),
        Command::Bev(a) => bev::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Loadtest(a) => loadtest::run(a),
        Command::Info(a) => info::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Decode(a) => decode::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Ground(a) => ground::run(a),
        Command::Background(a) => background::run(a),
        Command::Eval(a) => eval::run(a),
        Command::TrackEval(a) => track_eval::run(a),
        Command::TrackPool(a) => track_pool::run(a),
        Command::Threshold(a) => threshold::run(a),
        Command::Render(a) => render::run(a),
        Command::Quantize(a) => quantize::run(a),
        Command::HashKey(a) => hash_key::run(a),
        #[cfg(feature = "train")]
        Command::Export(a) => export::run(a),
        #[cfg(feature = "train")]
        Command::Average(a) => average::run(a),
        Command::Train(a) => train::run(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;
    use complex_yolo::mount::Pose;

    #[test]
    fn command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn every_flag_has_an_env_var() {
        fn walk(cmd: &clap::Command, path: &str) {
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if arg.is_positional() || ["help", "version"].contains(&id) {
                    continue;
                }
                assert!(arg.get_env().is_some(), "{path} --{id} has no env var");
                assert!(arg.get_help().is_some(), "{path} --{id} has no help");
            }
            for sub in cmd.get_subcommands() {
                walk(sub, &format!("{path} {}", sub.get_name()));
            }
        }
        walk(&Cli::command(), "cyolo");
    }

    #[test]
    fn serve_defaults() {
        let cli = Cli::try_parse_from(["cyolo", "serve"]).unwrap();
        let Command::Serve(a) = cli.command else {
            panic!()
        };
        assert_eq!(a.http_addr.to_string(), "0.0.0.0:8080");
        assert_eq!(a.model, PathBuf::from(DEFAULT_MODEL));
        assert_eq!(a.engine.runtime.device, Device::Auto);
        assert_eq!(a.engine.runtime.config().gpu, GpuConfig::default());
        let cli = Cli::try_parse_from([
            "cyolo",
            "serve",
            "--tensorrt",
            "--trt-precision",
            "int8",
            "--trt-cache",
            "",
            "--io-binding",
            "false",
        ])
        .unwrap();
        let Command::Serve(a) = cli.command else {
            panic!()
        };
        let gpu = a.engine.runtime.config().gpu;
        assert!(gpu.tensorrt && !gpu.io_binding);
        assert_eq!(gpu.trt_precision, TrtPrecision::Int8);
        assert_eq!(gpu.trt_cache, None);
        assert!(Cli::try_parse_from(["cyolo", "serve", "--trt-precision", "int4"]).is_err());
    }

    #[test]
    fn every_command_with_a_model_defaults_to_the_shipped_one() {
        let model = |args: &[&str]| match Cli::try_parse_from(args).unwrap().command {
            Command::Detect(a) => a.model,
            Command::Render(a) => a.model,
            Command::Info(a) => a.model,
            Command::Threshold(a) => a.model,
            Command::TrackEval(a) => a.model,
            Command::Loadtest(a) => a.model,
            _ => unreachable!(),
        };
        for args in [
            &["cyolo", "detect", "f.bin"][..],
            &["cyolo", "render", "f.bin"],
            &["cyolo", "info"],
            &[
                "cyolo",
                "threshold",
                "--data",
                "d",
                "--split",
                "s",
                "--pred",
                "p",
            ],
            &["cyolo", "track-eval", "--data", "d"],
            &["cyolo", "loadtest"],
        ] {
            assert_eq!(model(args), PathBuf::from(DEFAULT_MODEL), "{args:?}");
        }
    }

    #[test]
    fn an_installed_binary_finds_the_shipped_model_next_to_itself() {
        let dir = tempfile::tempdir().unwrap();
        let exe = dir.path().join("bin/cyolo");
        std::fs::create_dir_all(dir.path().join("bin")).unwrap();
        assert_eq!(default_model_near(&exe), None);
        let name = "complex-yolo-v1.onnx";
        let last = dir.path().join("bin/../../models").join(name);
        assert_eq!(default_model_candidates(&exe).last(), Some(&last));
        // The container image's layout, then an install under a prefix, which comes first.
        for (sub, want) in [
            ("models", "bin/../models"),
            (
                "share/complex-yolo/models",
                "bin/../share/complex-yolo/models",
            ),
        ] {
            std::fs::create_dir_all(dir.path().join(sub)).unwrap();
            std::fs::write(dir.path().join(sub).join(name), b"onnx").unwrap();
            assert_eq!(
                default_model_near(&exe),
                Some(dir.path().join(want).join(name)),
                "{sub}"
            );
        }
        // From a checkout's target/debug, the checkout's models/.
        let checkout = dir.path().join("checkout");
        std::fs::create_dir_all(checkout.join("target/debug")).unwrap();
        std::fs::create_dir_all(checkout.join("models")).unwrap();
        std::fs::write(checkout.join("models").join(name), b"onnx").unwrap();
        let built = checkout.join("target/debug/cyolo");
        let want = checkout.join("target/debug/../../models").join(name);
        assert_eq!(default_model_near(&built), Some(want));
    }

    #[test]
    fn detect_and_decode_take_the_sensor_pose() {
        let want = Some("0,0,1.73,0,-2,0".parse::<Pose>().unwrap());
        let args = ["cyolo", "detect", "f.bin", "--pose", "0,0,1.73,0,-2,0"];
        let Command::Detect(a) = Cli::try_parse_from(args).unwrap().command else {
            panic!()
        };
        assert_eq!(a.pose, want);
        let args = [
            "cyolo",
            "decode",
            "c.pcap",
            "--sensor-type",
            "hdl-32e",
            "--out",
            "o",
            "--pose",
            "0,0,1.73,0,-2,0",
        ];
        let Command::Decode(a) = Cli::try_parse_from(args).unwrap().command else {
            panic!()
        };
        assert_eq!(a.pose, want);
        let bad = ["cyolo", "detect", "f.bin", "--pose", "0,0,1"];
        let e = Cli::try_parse_from(bad).unwrap_err().to_string();
        assert!(e.contains("--pose"), "{e}");
    }

    #[test]
    fn a_cause_the_message_already_holds_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(complex_yolo::pointcloud::FrameError::Io {
            path: "f.bin".into(),
            source: io,
        })
        .context("frame f.bin");
        assert_eq!(
            report(&e),
            "Error: frame f.bin\n\nCaused by:\n    cannot read frame file f.bin: No such file"
        );
        assert_eq!(report(&anyhow::anyhow!("alone")), "Error: alone");
    }

    #[test]
    fn bench_defaults() {
        let cli = Cli::try_parse_from(["cyolo", "bench", "--intra-threads", "2"]).unwrap();
        let Command::Bench(a) = cli.command else {
            panic!()
        };
        assert_eq!(a.model, PathBuf::from(DEFAULT_MODEL));
        assert_eq!(a.frames, PathBuf::from(bench::DEFAULT_FRAMES));
        assert_eq!((a.repeat, a.iterations), (20, 50));
        assert_eq!(a.engine.intra_threads, 2);
        assert!(a.json.is_none());
        // The serving flags would do nothing here, so bench, detect and track-eval refuse
        // them; serve and loadtest take them.
        for cmd in ["bench", "detect", "track-eval"] {
            let mut argv = vec!["cyolo", cmd, "--workers", "2"];
            if cmd == "detect" {
                argv.push("f.bin");
            }
            assert!(Cli::try_parse_from(&argv).is_err(), "{cmd} took --workers");
        }
        for cmd in ["serve", "loadtest"] {
            assert!(
                Cli::try_parse_from(["cyolo", cmd, "--workers", "2"]).is_ok(),
                "{cmd}"
            );
        }
    }
}
