//! `cyolo render`: a picture of one frame. The BEV map the network sees, with the
//! model's detections (`--model`, the shipped one by default, solid) and the ground truth (`--labels` with
//! `--calib`, dashed); with `--image` and `--calib` the camera view with the projected
//! 3D boxes goes above it.

use anyhow::Context;
use complex_yolo::engine::{Device, EngineConfig};
use complex_yolo::kitti::{self, Calib};
use complex_yolo::pipeline::Detector;
use complex_yolo::render::{self, RenderOptions};
use complex_yolo::{bev, pointcloud};
use std::path::PathBuf;

/// BEV grid to draw when no model gives one.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grid {
    /// 512 × 1024 over x ∈ [0, 40], y ∈ [−40, 40] (the thesis's).
    Thesis,
    /// 608 × 608 over x ∈ [0, 50], y ∈ [−25, 25] (Complex-YOLOv4 style).
    V4,
}

/// Arguments of `cyolo render`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The velodyne frame (KITTI .bin: float32 x, y, z, reflectance).
    pub frame: PathBuf,
    /// Output PNG.
    #[arg(long, env = "CYOLO_RENDER_OUT", default_value = "render.png")]
    pub out: PathBuf,
    /// ONNX model to run on the frame; its BEV grid is used for the picture.
    #[arg(long, env = "CYOLO_MODEL", default_value = super::DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Run no model: draw the points (and --labels) on the --grid only.
    #[arg(long, env = "CYOLO_RENDER_NO_MODEL")]
    pub no_model: bool,
    /// KITTI label file of the frame (ground truth, drawn dashed; needs --calib).
    #[arg(long, env = "CYOLO_RENDER_LABELS", requires = "calib")]
    pub labels: Option<PathBuf>,
    /// KITTI calibration file of the frame.
    #[arg(long, env = "CYOLO_RENDER_CALIB")]
    pub calib: Option<PathBuf>,
    /// Camera image (PNG) of the frame: drawn above the BEV map (needs --calib).
    #[arg(long, env = "CYOLO_RENDER_IMAGE", requires = "calib")]
    pub image: Option<PathBuf>,
    /// Score threshold for the model's detections (default: the model's).
    #[arg(long, env = "CYOLO_RENDER_SCORE")]
    pub score: Option<f32>,
    /// BEV grid with --no-model.
    #[arg(long, env = "CYOLO_RENDER_GRID", value_enum, default_value = "thesis")]
    pub grid: Grid,
    /// Output pixels per BEV cell.
    #[arg(long, env = "CYOLO_RENDER_SCALE", default_value_t = 1)]
    pub scale: u32,
    /// Inference device with --model: cpu, cuda or auto.
    #[arg(long, env = "CYOLO_RENDER_DEVICE", default_value = "auto")]
    pub device: Device,
}

/// Runs `cyolo render`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let points = pointcloud::read_bin(&args.frame)
        .with_context(|| format!("reading {}", args.frame.display()))?;
    let calib = args
        .calib
        .as_ref()
        .map(|p| Calib::load(p).with_context(|| format!("reading {}", p.display())))
        .transpose()?;
    let model = (!args.no_model).then_some(&args.model);
    let (spec, dets) = match model {
        Some(path) => {
            let config = EngineConfig {
                device: args.device,
                ..EngineConfig::default()
            };
            let mut det = Detector::load(path, &config)
                .with_context(|| format!("loading model {}", path.display()))?
                .with_min_score(args.score);
            let dets = det.detect(&points)?.detections;
            (det.meta().bev.clone(), dets)
        }
        None => (
            match args.grid {
                Grid::Thesis => bev::thesis_spec(),
                Grid::V4 => bev::v4_spec(),
            },
            Vec::new(),
        ),
    };
    let gt = match (&args.labels, &calib) {
        (Some(path), Some(calib)) => {
            let labels =
                kitti::load_labels(path).with_context(|| format!("reading {}", path.display()))?;
            render::gt_boxes(&labels, calib)
        }
        _ => Vec::new(),
    };
    let image = args
        .image
        .as_ref()
        .map(|p| std::fs::read(p).with_context(|| format!("reading {}", p.display())))
        .transpose()?;
    let camera = match (&image, &calib) {
        (Some(png), Some(calib)) => Some((png.as_slice(), calib)),
        _ => None,
    };
    let opts = RenderOptions {
        scale: args.scale.max(1),
        ..RenderOptions::default()
    };
    let png = render::render_frame_png(&points, &spec, &dets, &gt, camera, &opts)?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&args.out, &png).with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "wrote {} ({} detections, {} ground-truth boxes)",
        args.out.display(),
        dets.len(),
        gt.len()
    );
    Ok(())
}
