//! `cyolo detect`: one frame through the same pipeline the server runs, printed as JSON
//! (with counts and per-stage timings) or as KITTI label lines.

use super::{DEFAULT_MODEL, EngineArgs};
use anyhow::Context;
use complex_yolo::engine::{Engine, EngineConfig};
use complex_yolo::erpn;
use complex_yolo::http::KITTI_IMAGE_SIZE;
use complex_yolo::kitti::Calib;
use complex_yolo::pipeline::{DetectOptions, Pipeline, PipelineConfig};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Output format of `cyolo detect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Detections, counts and stage timings as JSON.
    Json,
    /// KITTI label lines with scores (camera frame of --calib, or the typical KITTI calib).
    Kitti,
}

/// Arguments of `cyolo detect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI .bin frame (little-endian f32 x, y, z, reflectance).
    pub frame: PathBuf,
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// KITTI calib file for `--format kitti` (default: the typical KITTI calibration).
    #[arg(long, env = "CYOLO_CALIB")]
    pub calib: Option<PathBuf>,
    /// Output format.
    #[arg(long, env = "CYOLO_FORMAT", value_enum, default_value_t = Format::Json)]
    pub format: Format,
    /// Minimum score in [0, 1] (default: the model's).
    #[arg(long, env = "CYOLO_SCORE")]
    pub score: Option<f32>,
    /// NMS rotated-IoU threshold in [0, 1] (default: the model's).
    #[arg(long, env = "CYOLO_NMS")]
    pub nms: Option<f32>,
    /// Frames with more points are refused.
    #[arg(long, env = "CYOLO_MAX_POINTS", default_value_t = 400_000)]
    pub max_points: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
}

/// Runs `cyolo detect`.
pub fn run(args: Args) -> anyhow::Result<()> {
    args.engine.init_runtime()?;
    let calib = match &args.calib {
        Some(p) => Calib::load(p).with_context(|| format!("calib {}", p.display()))?,
        None => Calib::typical(),
    };
    let bytes = std::fs::read(&args.frame)
        .with_context(|| format!("cannot read frame {}", args.frame.display()))?;
    let config = EngineConfig {
        workers: 1,
        ..args.engine.config()
    };
    let engine = Arc::new(Engine::start(&args.model, config, None)?);
    if !engine.wait_ready(Duration::from_secs(120)) {
        anyhow::bail!("the model did not finish its warm-up run (see the log)");
    }
    let pipeline = Pipeline::new(
        engine.clone(),
        PipelineConfig {
            max_points: args.max_points,
            ..PipelineConfig::default()
        },
    );
    let opts = DetectOptions {
        score: args.score,
        nms_iou: args.nms,
    };
    let out = pipeline
        .detect_blocking(&bytes, opts)
        .map_err(|e| anyhow::anyhow!("{} ({})", e, e.kind()))
        .with_context(|| format!("frame {}", args.frame.display()))?;
    let meta = pipeline.meta();
    let ms = out.timings.ms();
    match args.format {
        Format::Json => {
            let doc = serde_json::json!({
                "frame": args.frame.display().to_string(),
                "model": { "name": meta.name, "version": meta.version },
                "device": engine.device(),
                "counts": out.counts,
                "timings_ms": ms,
                "detections": out.detections,
            });
            println!("{}", serde_json::to_string_pretty(&doc)?);
        }
        Format::Kitti => {
            print!(
                "{}",
                erpn::kitti_lines(&out.detections, &calib, KITTI_IMAGE_SIZE)
            );
            eprintln!(
                "{} detections; ms: parse {:.3} bev {:.3} queue {:.3} inference {:.3} decode {:.3} total {:.3}",
                out.detections.len(),
                ms.parse,
                ms.bev,
                ms.queue,
                ms.inference,
                ms.decode,
                ms.total
            );
        }
    }
    engine.shutdown();
    Ok(())
}
