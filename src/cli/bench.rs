//! `cyolo bench`: one run on one machine that times every stage of the serving path
//! on real frames and sets each figure next to the bare ONNX Runtime inference time
//! measured in the same run.
//!
//! 1. BEV encoding at the model's grid and at the thesis grid (512 × 1024): the scalar
//!    reference, the fast encoder, and a plain `fill(0.0)` of the output tensor (the
//!    memset floor); median over `--repeat` rounds of every frame.
//! 2. Bare inference: [`OnnxModel::run`] of one session at batch 1 (median and p99 over
//!    `--iterations`) and at batch 4 (median run, per frame).
//! 3. Decode + NMS ([`erpn::postprocess`]) on the real outputs of step 2.
//! 4. HTTP end to end: the server `cyolo serve` builds ([`super::serve::build_service`]),
//!    in process on `127.0.0.1:0`; one client posting `--requests` frames one after
//!    another (p50 / p99), then `--clients` concurrent clients sharing `--requests`
//!    frames (frames/s, p50 / p99); the frames/s are compared with the 30 frames/s
//!    real-time target.
//! 5. gRPC: one `DetectStream` of `--requests` frames with `--stream-window` in flight
//!    ([`grpc::bench_stream`]), frames/s and p50 / p99 from hand-over to answer.
//!
//! Everything is bounded by the counts; the server stops when the run ends. Figures go
//! to stdout as a Markdown table, and with `--json` to a file.

mod grpc;
mod http;
mod report;
mod stages;

use http::{HttpPhase, bench_http};
use stages::{
    BevFigures, DecodeFigures, InferenceFigures, bench_bev, bench_decode, bench_inference,
};

use super::{DEFAULT_MODEL, EngineArgs, serve};
use anyhow::{Context, bail};
use complex_yolo::bev;
use complex_yolo::engine::OnnxModel;
use complex_yolo::grpc::GrpcConfig;
use complex_yolo::pointcloud::{self, Point};
use complex_yolo::service::ServiceConfig;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The real-time target, frames per second.
pub const TARGET_FPS: f64 = 30.0;
/// The frames `--frames` reads by default (the repository's KITTI sample).
pub const DEFAULT_FRAMES: &str = "../shared/data/kitti/training/velodyne";
/// Batch size of the batched inference figure.
const BATCH: usize = 4;
/// Longest wait for the served engine's warm-up.
const WARMUP_WAIT: Duration = Duration::from_secs(300);
/// Per-request client timeout.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(60);

/// Arguments of `cyolo bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_BENCH_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Directory of KITTI .bin frames (every `*.bin` in it, sorted by name).
    #[arg(long, env = "CYOLO_BENCH_FRAMES", default_value = DEFAULT_FRAMES)]
    pub frames: PathBuf,
    /// Rounds over all frames for the BEV and decode timings (the median is reported).
    #[arg(long, env = "CYOLO_BENCH_REPEAT", default_value_t = 20)]
    pub repeat: usize,
    /// Bare inference runs at batch 1 (batch 4 runs a quarter as many, at least 3).
    #[arg(long, env = "CYOLO_BENCH_ITERATIONS", default_value_t = 50)]
    pub iterations: usize,
    /// HTTP requests of the sequential phase, in all of the concurrent phase, and frames
    /// of the gRPC stream.
    #[arg(long, env = "CYOLO_BENCH_REQUESTS", default_value_t = 200)]
    pub requests: usize,
    /// Concurrent HTTP clients of the second phase.
    #[arg(long, env = "CYOLO_BENCH_CLIENTS", default_value_t = 4)]
    pub clients: usize,
    /// Frames in flight on the gRPC stream.
    #[arg(long, env = "CYOLO_BENCH_STREAM_WINDOW", default_value_t = complex_yolo::grpc::DEFAULT_STREAM_WINDOW)]
    pub stream_window: usize,
    /// Also write the figures here as JSON.
    #[arg(long, env = "CYOLO_BENCH_JSON")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
}

/// One benchmark frame.
struct BenchFrame {
    bytes: bytes::Bytes,
    points: Vec<Point>,
}

/// Everything one run measured.
#[derive(Debug, Clone, Serialize)]
struct Figures {
    model: String,
    model_name: String,
    device: String,
    cpus: usize,
    intra_threads: usize,
    workers: usize,
    max_batch: usize,
    frames: usize,
    mean_points: f64,
    bev: Vec<BevFigures>,
    inference: InferenceFigures,
    decode: DecodeFigures,
    http_sequential: HttpPhase,
    http_concurrent: HttpPhase,
    grpc_stream: HttpPhase,
    stream_window: usize,
    target_fps: f64,
    pipeline_fps: f64,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The `q` quantile (nearest rank) of `v`; 0 when empty.
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = (q * s.len() as f64).ceil() as usize;
    s[rank.clamp(1, s.len()) - 1]
}

fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The paths of every `*.bin` of `dir`, sorted by name (at least one).
pub(super) fn bin_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the frame directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("no .bin frames in {}", dir.display());
    }
    Ok(paths)
}

/// Every `*.bin` of `dir`, sorted by name.
fn load_frames(dir: &Path) -> anyhow::Result<Vec<BenchFrame>> {
    bin_files(dir)?
        .iter()
        .map(|p| {
            let bytes = std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
            let points = pointcloud::parse(&bytes, usize::MAX)
                .with_context(|| format!("frame {}", p.display()))?
                .points
                .into_owned();
            Ok(BenchFrame {
                bytes: bytes.into(),
                points,
            })
        })
        .collect()
}

/// Runs `cyolo bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.repeat == 0
        || args.iterations == 0
        || args.requests == 0
        || args.clients == 0
        || args.stream_window == 0
    {
        bail!(
            "--repeat, --iterations, --requests, --clients and --stream-window must be at least 1"
        );
    }
    let frames = load_frames(&args.frames)?;
    let mean_points = mean(
        &frames
            .iter()
            .map(|f| f.points.len() as f64)
            .collect::<Vec<_>>(),
    );
    args.engine.init_runtime()?;
    let config = args.engine.config();
    eprintln!("loading {} ...", args.model.display());
    let model = OnnxModel::load(&args.model, &config)?;
    let meta = model.meta().clone();

    eprintln!("BEV: {} frames x {} rounds ...", frames.len(), args.repeat);
    let bev = vec![
        bench_bev("model", &meta.bev, &frames, args.repeat),
        bench_bev("thesis", &bev::thesis_spec(), &frames, args.repeat),
    ];
    eprintln!("bare inference: {} runs ...", args.iterations);
    let (inference, heads) = bench_inference(&model, &frames, args.iterations)?;
    let device = model.device().to_string();
    drop(model);
    eprintln!("decode + NMS ...");
    let decode = bench_decode(&meta, &heads, args.repeat);

    eprintln!(
        "HTTP: {} sequential requests, then {} clients ...",
        args.requests, args.clients
    );
    let config = ServiceConfig {
        grpc: GrpcConfig {
            stream_window: args.stream_window,
            ..GrpcConfig::default()
        },
        ..ServiceConfig::default()
    };
    let service = serve::build_service(&args.model, &args.engine, config, WARMUP_WAIT)?;
    if !service.engine().is_ready() {
        bail!("the served engine did not warm up within {WARMUP_WAIT:?}");
    }
    let engine = service.engine().clone();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("cyolo-bench")
        .build()?;
    let bodies: Vec<bytes::Bytes> = frames.iter().map(|f| f.bytes.clone()).collect();
    let result = rt.block_on(async {
        // What `cyolo serve` runs, on loopback ports.
        let bind = || tokio::net::TcpListener::bind("127.0.0.1:0");
        let (http_l, grpc_l) = (bind().await?, bind().await?);
        let (http_addr, grpc_addr) = (http_l.local_addr()?, grpc_l.local_addr()?);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(service.serve(http_l, Some(grpc_l), async {
            let _ = stopped.await;
        }));
        let http = bench_http(http_addr, bodies.clone(), args.requests, args.clients).await?;
        eprintln!(
            "gRPC: one stream of {} frames, window {} ...",
            args.requests, args.stream_window
        );
        let stream =
            grpc::bench_stream(grpc_addr, bodies, args.requests, args.stream_window).await?;
        let _ = stop.send(());
        server.await.context("server task")??;
        anyhow::Ok((http, stream))
    });
    let ((http_sequential, http_concurrent), grpc_stream) = result?;

    let c = engine.config();
    let figures = Figures {
        model: args.model.display().to_string(),
        model_name: format!("{} {}", meta.name, meta.version),
        device,
        cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        intra_threads: c.intra_threads,
        workers: c.workers,
        max_batch: c.max_batch,
        frames: frames.len(),
        mean_points,
        bev,
        inference,
        decode,
        pipeline_fps: http_concurrent.frames_per_s,
        http_sequential,
        http_concurrent,
        grpc_stream,
        stream_window: args.stream_window,
        target_fps: TARGET_FPS,
    };
    print!("{}", report::table(&figures));
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&figures)?;
        std::fs::write(p, text + "\n").with_context(|| format!("cannot write {}", p.display()))?;
        println!("\nwrote {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile(&[7.0], 0.99), 7.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }
}
