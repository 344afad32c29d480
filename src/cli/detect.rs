//! `cyolo detect`: one frame through the library's [`Detector`] (the encoder, decoder and
//! limits the server runs), printed as the JSON `POST /v1/detect` answers (same keys,
//! order and numbers; the file's stem as `frame_id`) or as KITTI label lines.

use super::{DEFAULT_MODEL, RuntimeArgs};
use anyhow::Context;
use complex_yolo::engine::EngineConfig;
use complex_yolo::erpn;
use complex_yolo::http::{DetectResponse, KITTI_IMAGE_SIZE};
use complex_yolo::kitti::Calib;
use complex_yolo::mount::{Cover, Pose};
use complex_yolo::pipeline::Detector;
use complex_yolo::pipeline::{Counts, DetectOptions, FrameOutput, PipelineError, Timings};
use complex_yolo::pointcloud;
use std::path::PathBuf;
use std::time::{Duration, Instant};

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
    /// The sensor's pose, as `pose=` of `cyolo serve --sensor` (`x,y,z,roll,pitch,yaw`,
    /// metres and degrees, or a row-major 4×4 matrix; `cyolo ground` prints it): the
    /// points are moved by it, as a live sensor's rotations are, so a live result
    /// reproduces offline.
    #[arg(long, env = "CYOLO_POSE", allow_hyphen_values = true)]
    pub pose: Option<Pose>,
    /// Frames with more points are refused.
    #[arg(long, env = "CYOLO_MAX_POINTS", default_value_t = 400_000)]
    pub max_points: usize,
    /// Views the network runs: `front` (the model's region ahead of the sensor) or
    /// `surround` (ahead and behind: the points turned by 180° as a second view in the same
    /// batch, the boxes turned back and merged across the seam x = 0).
    #[arg(long, env = "CYOLO_COVER", default_value_t = Cover::Front)]
    pub cover: Cover,
    #[command(flatten)]
    pub engine: RuntimeArgs,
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
    let opts = DetectOptions {
        score: args.score,
        nms_iou: args.nms,
        cover: args.cover,
    };
    let refused = |e: PipelineError| anyhow::anyhow!("{e} ({})", e.kind());
    opts.validate().map_err(refused)?;
    let start = Instant::now();
    let mut frame = pointcloud::parse(&bytes, args.max_points)
        .map_err(|e| refused(e.into()))
        .with_context(|| format!("frame {}", args.frame.display()))?;
    if let Some(pose) = &args.pose {
        pose.transform_points(frame.points.to_mut());
    }
    let parse = start.elapsed();
    let config = EngineConfig {
        workers: 1,
        ..args.engine.config()
    };
    let mut det = Detector::load(&args.model, &config)
        .with_context(|| format!("loading model {}", args.model.display()))?;
    let params = opts.params(det.meta());
    det = det.with_params(params).with_cover(opts.cover);
    let start = Instant::now();
    let d = det
        .detect(&frame.points)
        .with_context(|| format!("frame {}", args.frame.display()))?;
    let out = FrameOutput {
        detections: d.detections,
        counts: Counts {
            points_in: frame.points.len() + frame.dropped,
            points_dropped: frame.dropped,
            points_in_region: d.points_in_region,
        },
        timings: Timings {
            parse,
            bev: d.bev,
            queue: Duration::ZERO,
            inference: d.inference,
            decode: d.decode,
            total: parse + start.elapsed(),
        },
        batch_size: opts.cover.views().len(),
    };
    let device = det.backend().device();
    let meta = det.meta();
    let ms = out.timings.ms();
    match args.format {
        Format::Json => {
            // The answer of `POST /v1/detect`, the file's stem as the frame id.
            let frame_id = args
                .frame
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned());
            let doc = DetectResponse::new([frame_id, None, None], meta, &out);
            outln!("{}", serde_json::to_string_pretty(&doc)?)?;
            eprintln!("device {device}");
        }
        Format::Kitti => {
            out!(
                "{}",
                erpn::kitti_lines(&out.detections, &calib, KITTI_IMAGE_SIZE)
            )?;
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
    Ok(())
}
