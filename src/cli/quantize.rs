//! `cyolo quantize`: a float model → an INT8 QDQ model (see [`complex_yolo::onnx::quantize`]),
//! its activation ranges observed on BEV frames of real and simulated data sets
//! (`--calib`), its `complex_yolo` metadata kept with a `quantization` entry added.
//!
//! After writing it loads the INT8 model with the engine, as the server would, and
//! prints how far its heads are from the float model's on the first calibration frame.
//! `--profile DIR` then runs both models under ONNX Runtime's profiler and says which
//! kernels ran: integer ones (8-bit outputs) and float ones, by operator.

mod calib;
mod profile;

use super::{DEFAULT_MODEL, RuntimeArgs};
use anyhow::{Context, bail};
use complex_yolo::model::{METADATA_KEY, ModelMeta, Precision, Quantization};
use complex_yolo::onnx::calibrate::{DEFAULT_PERCENTILE, Method};
use complex_yolo::onnx::quantize::{self, ActType, Keep, Settings};
use std::path::PathBuf;

/// Arguments of `cyolo quantize`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The float ONNX model with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Where to write the INT8 model.
    #[arg(long, env = "CYOLO_QUANTIZE_OUT")]
    pub out: PathBuf,
    /// Calibration data: KITTI-format folders (velodyne/ of .bin frames), each
    /// `DIR[,split=SPLIT][,frames=N]`: SPLIT a file of frame ids or the name of one under
    /// ImageSets/ (training frames only: never the frames you evaluate on), N frames
    /// taken evenly spaced (default --frames). Repeat the flag for several; in the
    /// environment separate them with `;`.
    #[arg(
        long,
        env = "CYOLO_QUANTIZE_CALIB",
        value_delimiter = ';',
        required = true
    )]
    pub calib: Vec<String>,
    /// Frames taken from each --calib folder that names no `frames=` (0: all).
    #[arg(long, env = "CYOLO_QUANTIZE_FRAMES", default_value_t = 32)]
    pub frames: usize,
    /// Activation range rule: `minmax` (the extremes seen), `percentile` (each tail
    /// clipped at --percentile) or `entropy` (each side clipped at the least
    /// Kullback–Leibler divergence, TensorRT's rule; measured broken on the shipped model,
    /// AP 0: see docs/figures.md, INT8).
    #[arg(long, env = "CYOLO_QUANTIZE_CALIBRATION", value_enum, default_value_t = Calibration::Percentile)]
    pub calibration: Calibration,
    /// The percentile of `--calibration percentile`, in (50, 100].
    #[arg(long, env = "CYOLO_QUANTIZE_PERCENTILE", default_value_t = DEFAULT_PERCENTILE)]
    pub percentile: f64,
    /// Layers kept in float32, comma separated: `first` (the convolution on the BEV
    /// input), `heads` (the layers writing the model's outputs), or `none`.
    #[arg(
        long,
        env = "CYOLO_QUANTIZE_KEEP_FP32",
        value_enum,
        value_delimiter = ',',
        default_value = "none"
    )]
    pub keep_fp32: Vec<KeepLayer>,
    /// Activation type: `int8` (S8S8 with the int8 weights) or `uint8` (U8S8).
    #[arg(long, env = "CYOLO_QUANTIZE_ACTIVATIONS", value_enum, default_value_t = Activations::Int8)]
    pub activations: Activations,
    /// Quantize weights to 7 bits ([−63, 63]): avoids the saturation of the U8S8 integer
    /// kernels on AVX2 processors without VNNI.
    #[arg(long, env = "CYOLO_QUANTIZE_REDUCE_RANGE")]
    pub reduce_range: bool,
    /// Also run the float and the INT8 model under ONNX Runtime's profiler on the
    /// calibration frames, write the profiles and each optimised graph into DIR, and
    /// print which kernels ran by operator (integer or float).
    #[arg(long, env = "CYOLO_QUANTIZE_PROFILE")]
    pub profile: Option<PathBuf>,
    #[command(flatten)]
    pub engine: RuntimeArgs,
}

/// `--calibration`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Calibration {
    /// The extremes seen.
    Minmax,
    /// Each tail clipped at --percentile.
    Percentile,
    /// Least Kullback–Leibler divergence.
    Entropy,
}

/// One `--keep-fp32` entry.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeepLayer {
    /// The convolution on the BEV input.
    First,
    /// The layers writing the model's outputs.
    Heads,
    /// Nothing kept.
    None,
}

/// `--activations`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activations {
    /// Signed 8-bit.
    Int8,
    /// Unsigned 8-bit.
    Uint8,
}

impl Args {
    fn method(&self) -> anyhow::Result<Method> {
        Ok(match self.calibration {
            Calibration::Minmax => Method::MinMax,
            Calibration::Entropy => Method::Entropy,
            Calibration::Percentile => {
                if !(self.percentile > 50.0 && self.percentile <= 100.0) {
                    bail!(
                        "--percentile must lie in (50, 100], got {}",
                        self.percentile
                    );
                }
                Method::Percentile(self.percentile)
            }
        })
    }

    fn settings(&self) -> Settings {
        Settings {
            activations: match self.activations {
                Activations::Int8 => ActType::Int8,
                Activations::Uint8 => ActType::Uint8,
            },
            reduce_range: self.reduce_range,
            keep: Keep {
                first: self.keep_fp32.contains(&KeepLayer::First),
                heads: self.keep_fp32.contains(&KeepLayer::Heads),
            },
        }
    }
}

/// Runs `cyolo quantize`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let method = args.method()?;
    let settings = args.settings();
    let model = complex_yolo::onnx::read_model(&args.model)
        .with_context(|| format!("reading model {}", args.model.display()))?;
    let info = complex_yolo::onnx::ModelInfo::from_proto(&model)
        .with_context(|| format!("reading model {}", args.model.display()))?;
    let json = info.metadata.get(METADATA_KEY).with_context(|| {
        format!(
            "{} has no `{METADATA_KEY}` metadata: quantize a model written by `cyolo export`",
            args.model.display()
        )
    })?;
    let mut meta = ModelMeta::from_json(json)
        .with_context(|| format!("the metadata of {}", args.model.display()))?;
    if meta.precision() != Precision::Fp32 {
        bail!("{} is already {}", args.model.display(), meta.precision());
    }
    let plan = quantize::plan(&model, &settings)
        .with_context(|| format!("cannot quantize {}", args.model.display()))?;
    let frames = calib::load_frames(&args.calib, args.frames, &meta.bev)?;
    eprintln!(
        "calibrating {} activations on {} frames ({}) ...",
        plan.tensors.len(),
        frames.frames.len(),
        frames.description
    );
    args.engine.init_runtime()?;
    let observed = calib::observe(&model, &plan.tensors, &frames.frames, &args.engine)?;
    let ranges = calib::ranges(&observed, method)?;
    let (mut quantized, summary) = quantize::quantize(&model, &plan, &ranges, &settings)
        .with_context(|| format!("cannot quantize {}", args.model.display()))?;
    let fp32_layers: Vec<String> = [
        (settings.keep.first, "first"),
        (settings.keep.heads, "heads"),
    ]
    .iter()
    .filter(|(on, _)| *on)
    .map(|(_, s)| s.to_string())
    .collect();
    meta.quantization = Some(Quantization {
        precision: Precision::Int8,
        format: "qdq".into(),
        calibration: method.to_string(),
        calibration_data: frames.description.clone(),
        activations: settings.activations.name().into(),
        weights: "int8 symmetric per output channel".into(),
        reduce_range: settings.reduce_range,
        fp32_layers,
        float_nodes: summary.float.clone(),
        source: format!("{} {}", meta.name, meta.version),
    });
    meta.validate()?;
    complex_yolo::onnx::set_metadata(&mut quantized, METADATA_KEY, &meta.to_json());
    complex_yolo::onnx::write_model(&quantized, &args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let ops = |m: &std::collections::BTreeMap<String, usize>| {
        m.iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    outln!(
        "wrote {} ({method}, {} activations{})",
        args.out.display(),
        settings.activations.name(),
        if settings.reduce_range {
            ", reduced-range weights"
        } else {
            ""
        }
    )?;
    outln!("quantized  {}", ops(&summary.quantized))?;
    outln!("float32    {}", ops(&summary.float))?;
    outln!(
        "Q/DQ pairs {}, Relu folded {}, kept in FP32 by choice: {}",
        summary.qdq_pairs,
        summary.folded_relus,
        if summary.kept.is_empty() {
            "none".to_string()
        } else {
            summary.kept.join(", ")
        }
    )?;
    let diffs = calib::compare(&args.model, &args.out, &frames.frames[0], &args.engine)
        .with_context(|| format!("loading the written model {}", args.out.display()))?;
    for (head, max, mean, range) in diffs {
        outln!(
            "head {head}: |int8 - fp32| max {max:.4}, mean {mean:.4} (fp32 values span {range:.2}) on the first frame"
        )?;
    }
    if let Some(dir) = &args.profile {
        profile::run(&args.model, &args.out, dir, &frames.frames, &args.engine)?;
    }
    Ok(())
}
