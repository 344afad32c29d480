//! `cyolo bench`: the stage micro-benchmarks, one run on one machine on real frames, each
//! figure next to the bare ONNX Runtime inference time measured in the same run.
//!
//! 1. BEV encoding at the model's grid and at the thesis grid (512 × 1024): the scalar
//!    reference, the fast encoder, a plain `fill(0.0)` of the output tensor (the memset
//!    floor), the fast encoder's own floor (reading the frame, writing the cells it must
//!    write), and the numpy lexsort encoder (`--numpy`, in a Python child process on the
//!    same frames); p50 over `--repeat` rounds of every frame. This is the one place BEV
//!    encoding is timed.
//! 2. Bare inference: [`OnnxModel::run`] of one session at batch 1 (p50 and p99 over
//!    `--iterations`) and at batch 4 (p50 run, per frame).
//! 3. Decode + NMS ([`erpn::postprocess`]) on the real outputs of step 2.
//!    With `--int8 MODEL` (a `cyolo quantize` output), FP32 against INT8 before it: the
//!    two models' runs interleaved, p50 each at batch 1 and 4.
//! 4. Cover: one rotation end to end through the [`Detector`](complex_yolo::pipeline::Detector)
//!    with `cover=front` and with `cover=surround` (two views in one batch), alternating,
//!    p50 each over `--iterations` rotations, and their ratio (the target is ≤ 2.2×).
//!
//! Served traffic (HTTP, gRPC, UDP, end to end) is `cyolo loadtest`'s; every quantile here
//! comes from its HDR recorder ([`complex_yolo::loadtest::Recorder`]). Figures go to stdout
//! as a Markdown table, and with `--json` to a file.

mod cover;
mod int8;
mod numpy;
mod report;
mod stages;

use cover::{CoverFigures, bench_cover};
use numpy::bench_numpy;

use stages::{
    BevFigures, DecodeFigures, InferenceFigures, bench_bev, bench_decode, bench_inference,
};

use super::{DEFAULT_MODEL, RuntimeArgs};
use anyhow::{Context, bail};
use complex_yolo::bev;
use complex_yolo::engine::OnnxModel;
use complex_yolo::loadtest::Recorder;
use complex_yolo::pointcloud::{self, Point};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The frames `--frames` reads by default (the repository's KITTI sample).
pub const DEFAULT_FRAMES: &str = "../shared/data/kitti/training/velodyne";
/// Batch size of the batched inference figure.
const BATCH: usize = 4;

/// Arguments of `cyolo bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Directory of KITTI .bin frames (every `*.bin` in it, sorted by name).
    #[arg(long, env = "CYOLO_BENCH_FRAMES", default_value = DEFAULT_FRAMES)]
    pub frames: PathBuf,
    /// Rounds over all frames for the BEV and decode timings (the p50 is reported).
    #[arg(long, env = "CYOLO_BENCH_REPEAT", default_value_t = 20)]
    pub repeat: usize,
    /// Bare inference runs at batch 1 (batch 4 runs a quarter as many, at least 3), and
    /// rotations timed per cover (front and surround).
    #[arg(long, env = "CYOLO_BENCH_ITERATIONS", default_value_t = 50)]
    pub iterations: usize,
    /// Python interpreter with numpy for the BEV baseline, the numpy lexsort encoder
    /// (`scripts/bev_numpy.py`, built in), timed in the same run; `none` skips it.
    #[arg(long, env = "CYOLO_BENCH_NUMPY", default_value = "python3")]
    pub numpy: String,
    /// An INT8 form of --model (`cyolo quantize`): timed against it, runs interleaved.
    #[arg(long, env = "CYOLO_BENCH_INT8")]
    pub int8: Option<PathBuf>,
    /// Also write the figures here as JSON.
    #[arg(long, env = "CYOLO_BENCH_JSON")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub engine: RuntimeArgs,
}

/// One benchmark frame.
struct BenchFrame {
    path: PathBuf,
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
    frames: usize,
    mean_points: f64,
    bev: Vec<BevFigures>,
    inference: InferenceFigures,
    decode: DecodeFigures,
    cover: CoverFigures,
    int8: Option<int8::Int8Figures>,
}

/// The p50 of `timings`, ms.
fn p50(timings: &Recorder) -> f64 {
    timings.latency().p50_ms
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
                path: p.clone(),
                points,
            })
        })
        .collect()
}

/// Runs `cyolo bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.repeat == 0 || args.iterations == 0 {
        bail!("--repeat and --iterations must be at least 1");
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
    let mut bev = vec![
        bench_bev("model", &meta.bev, &frames, args.repeat),
        bench_bev("thesis", &bev::thesis_spec(), &frames, args.repeat),
    ];
    if args.numpy != "none" {
        let paths: Vec<&Path> = frames.iter().map(|f| f.path.as_path()).collect();
        for b in &mut bev {
            eprintln!("BEV numpy baseline, {} grid ...", b.grid);
            match bench_numpy(&args.numpy, &b.spec, &paths, &frames, args.repeat) {
                Ok(n) => b.numpy = Some(n),
                Err(e) => {
                    eprintln!("numpy baseline not measured: {e}");
                    b.numpy_error = Some(e);
                }
            }
        }
    }
    eprintln!("bare inference: {} runs ...", args.iterations);
    let (inference, heads) = bench_inference(&model, &frames, args.iterations)?;
    let device = model.device().to_string();
    let int8 = match &args.int8 {
        Some(path) => {
            eprintln!("FP32 against INT8: {} runs each ...", args.iterations);
            let q = OnnxModel::load(path, &config)?;
            Some(int8::bench_int8(&model, &q, &frames, args.iterations)?)
        }
        None => None,
    };
    drop(model);
    eprintln!("decode + NMS ...");
    let decode = bench_decode(&meta, &heads, args.repeat);
    eprintln!(
        "cover: front and surround, {} rotations each ...",
        args.iterations
    );
    let cover = bench_cover(&args.model, &config, &frames, args.iterations)?;

    let figures = Figures {
        model: args.model.display().to_string(),
        model_name: format!("{} {}", meta.name, meta.version),
        device,
        cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        intra_threads: config.intra_threads,
        frames: frames.len(),
        mean_points,
        bev,
        inference,
        decode,
        cover,
        int8,
    };
    out!("{}", report::table(&figures))?;
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&figures)?;
        std::fs::write(p, text + "\n").with_context(|| format!("cannot write {}", p.display()))?;
        outln!("\nwrote {}", p.display())?;
    }
    Ok(())
}
