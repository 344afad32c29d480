//! Burn [`ComplexYolo`] → ONNX model file (opset 18) with the `complex_yolo` metadata,
//! and checkpoints (`model.bpk` burnpack + `config.json` [+ `provenance.json`] in a
//! directory).
//!
//! The graph: every Conv → BatchNorm is one `Conv` with the batch norm folded in
//! (`W' = W·γ/√(var+ε)`, `b' = (b − mean)·γ/√(var+ε) + β`), then the network's
//! activation: a native `Mish`, or `LeakyRelu` (alpha 0.1) or `Relu`;
//! `MaxPool`, `Split` (sizes as the second input), `Concat`, `GlobalAveragePool`,
//! `Sigmoid`, `Mul`, `Add`; the BNCA batch norm as `Mul`/`Add` with per-channel constants;
//! the ×2 upsample as `Resize` (nearest, asymmetric, floor). Input `bev`
//! `[batch, 3, rows, cols]`, outputs `out_s8`, `out_s16` `[batch, A·(7+C), h, w]`.

use super::net::{
    Activation, Bnca, ComplexYolo, ConvBnAct, Csp, Dca, HEAD_OUTPUTS, LEAKY_SLOPE, NetConfig,
    NetError,
};
use crate::model::{INPUT_NAME, METADATA_KEY, MetaError, ModelMeta, Provenance};
use crate::onnx::{
    self, Dim, GraphBuilder, ModelInfo, OnnxError, attr_float, attr_int, attr_ints, attr_string,
    proto::ModelProto,
};
use burn::config::Config;
use burn::module::Module;
use burn::nn::BatchNorm;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Weights file inside a checkpoint directory.
pub const CHECKPOINT_WEIGHTS: &str = "model.bpk";
/// Network config inside a checkpoint directory.
pub const CHECKPOINT_CONFIG: &str = "config.json";
/// Optional provenance inside a checkpoint directory.
pub const CHECKPOINT_PROVENANCE: &str = "provenance.json";

/// Why an export or checkpoint operation failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Reading or writing the ONNX file failed.
    #[error(transparent)]
    Onnx(#[from] OnnxError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file in the checkpoint is malformed.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The burnpack weights could not be saved or loaded.
    #[error("{path}: {message}")]
    Record {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The network config is invalid.
    #[error(transparent)]
    Net(#[from] NetError),
    /// The metadata is invalid or does not match the graph.
    #[error(transparent)]
    Meta(#[from] MetaError),
    /// A weight tensor could not be read.
    #[error("cannot read weight {name}: {message}")]
    Tensor {
        /// The weight.
        name: String,
        /// What is wrong.
        message: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Values of a tensor as `f32`.
pub fn tensor_values<const D: usize>(t: Tensor<D>, name: &str) -> Result<Vec<f32>, ExportError> {
    t.into_data()
        .try_into_vec_as::<f32>()
        .map_err(|e| ExportError::Tensor {
            name: name.to_string(),
            message: format!("{e:?}"),
        })
}

/// Per-channel `(scale, shift)` of a batch norm in inference mode:
/// `scale = γ/√(var+ε)`, `shift = β − mean·scale`.
pub fn batch_norm_affine(bn: &BatchNorm, name: &str) -> Result<(Vec<f32>, Vec<f32>), ExportError> {
    let gamma = tensor_values(bn.gamma.val(), &format!("{name}.gamma"))?;
    let beta = tensor_values(bn.beta.val(), &format!("{name}.beta"))?;
    let mean = tensor_values(bn.running_mean.value(), &format!("{name}.running_mean"))?;
    let var = tensor_values(bn.running_var.value(), &format!("{name}.running_var"))?;
    let eps = bn.epsilon;
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(&g, &v)| (g as f64 / (v as f64 + eps).sqrt()) as f32)
        .collect();
    let shift = beta
        .iter()
        .zip(&mean)
        .zip(&scale)
        .map(|((&b, &m), &s)| b - m * s)
        .collect();
    Ok((scale, shift))
}

/// A convolution with its batch norm folded in.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldedConv {
    /// `W'`, row-major `[cout, cin, kh, kw]`.
    pub weight: Vec<f32>,
    /// `b'`, `[cout]`.
    pub bias: Vec<f32>,
    /// `[cout, cin, kh, kw]`.
    pub dims: [usize; 4],
}

/// A convolution's weights with an optional batch norm folded in.
pub fn fold_conv(
    conv: &Conv2d,
    bn: Option<&BatchNorm>,
    name: &str,
) -> Result<FoldedConv, ExportError> {
    let dims = conv.weight.dims();
    let mut w = tensor_values(conv.weight.val(), &format!("{name}.weight"))?;
    let mut b = match &conv.bias {
        Some(b) => tensor_values(b.val(), &format!("{name}.bias"))?,
        None => vec![0.0; dims[0]],
    };
    if let Some(bn) = bn {
        let (scale, shift) = batch_norm_affine(bn, name)?;
        let per_out = dims[1] * dims[2] * dims[3];
        for (o, chunk) in w.chunks_mut(per_out).enumerate() {
            chunk.iter_mut().for_each(|v| *v *= scale[o]);
            b[o] = b[o] * scale[o] + shift[o];
        }
    }
    Ok(FoldedConv {
        weight: w,
        bias: b,
        dims,
    })
}

struct Emitter {
    g: GraphBuilder,
}

impl Emitter {
    fn conv(
        &mut self,
        conv: &Conv2d,
        bn: Option<&BatchNorm>,
        x: &str,
        name: &str,
        out: Option<&str>,
    ) -> Result<String, ExportError> {
        let FoldedConv {
            weight: w,
            bias: b,
            dims: [co, ci, kh, kw],
        } = fold_conv(conv, bn, name)?;
        let wn = self.g.initializer_f32(
            &format!("{name}.weight"),
            &[co as i64, ci as i64, kh as i64, kw as i64],
            &w,
        );
        let bn_ = self
            .g
            .initializer_f32(&format!("{name}.bias"), &[co as i64], &b);
        let (s, p) = (conv.stride[0] as i64, (kh / 2) as i64);
        let attrs = vec![
            attr_ints("kernel_shape", &[kh as i64, kw as i64]),
            attr_ints("strides", &[s, s]),
            attr_ints("pads", &[p, p, p, p]),
            attr_ints("dilations", &[1, 1]),
            attr_int("group", 1),
        ];
        Ok(match out {
            Some(o) => {
                self.g.node("Conv", &[x, &wn, &bn_], &[o], attrs);
                o.to_string()
            }
            None => self.g.op("Conv", &[x, &wn, &bn_], attrs),
        })
    }

    fn cba(&mut self, m: &ConvBnAct, x: &str, name: &str) -> Result<String, ExportError> {
        let y = self.conv(&m.conv, Some(&m.bn), x, name, None)?;
        let attrs = match m.act {
            Activation::Leaky => vec![attr_float("alpha", LEAKY_SLOPE)],
            Activation::Mish | Activation::Relu => vec![],
        };
        Ok(self.g.op(m.act.onnx_op(), &[&y], attrs))
    }

    fn csp(&mut self, m: &Csp, x: &str, name: &str) -> Result<String, ExportError> {
        let h = (m.in_channels() / 2) as i64;
        let split = self
            .g
            .initializer_i64(&format!("{name}.split"), &[2], &[h, h]);
        let (a, b) = (self.g.fresh("split"), self.g.fresh("split"));
        self.g
            .node("Split", &[x, &split], &[&a, &b], vec![attr_int("axis", 1)]);
        let b1 = self.cba(&m.conv1, &b, &format!("{name}.conv1"))?;
        let b2 = self.cba(&m.conv2, &b1, &format!("{name}.conv2"))?;
        let cat = self.g.op("Concat", &[&b2, &b1], vec![attr_int("axis", 1)]);
        let t = self.cba(&m.fuse, &cat, &format!("{name}.fuse"))?;
        Ok(self.g.op("Concat", &[&a, &t], vec![attr_int("axis", 1)]))
    }

    fn dca(&mut self, m: &Dca, x: &str, name: &str) -> Result<String, ExportError> {
        let g = self.g.op("GlobalAveragePool", &[x], vec![]);
        let s = self.cba(&m.spatial, x, &format!("{name}.spatial"))?;
        let s = self.conv(&m.point, None, &s, &format!("{name}.point"), None)?;
        let sum = self.g.op("Add", &[&g, &s], vec![]);
        let att = self.g.op("Sigmoid", &[&sum], vec![]);
        let y = self.g.op("Mul", &[x, &att], vec![]);
        Ok(self.g.op("Add", &[&y, x], vec![]))
    }

    fn bnca(&mut self, m: &Bnca, x: &str, name: &str) -> Result<String, ExportError> {
        let (scale, shift) = batch_norm_affine(&m.bn, &format!("{name}.bn"))?;
        let c = scale.len() as i64;
        let sc = self
            .g
            .initializer_f32(&format!("{name}.bn.scale"), &[1, c, 1, 1], &scale);
        let sh = self
            .g
            .initializer_f32(&format!("{name}.bn.shift"), &[1, c, 1, 1], &shift);
        let g = self.g.op("GlobalAveragePool", &[x], vec![]);
        let xg = self.g.op("Mul", &[x, &g], vec![]);
        let s = self.g.op("Sigmoid", &[&xg], vec![]);
        let s = self.g.op("Mul", &[&s, &sc], vec![]);
        let s = self.g.op("Add", &[&s, &sh], vec![]);
        Ok(self.g.op("Mul", &[x, &s], vec![]))
    }

    fn maxpool(&mut self, x: &str) -> String {
        self.g.op(
            "MaxPool",
            &[x],
            vec![
                attr_ints("kernel_shape", &[2, 2]),
                attr_ints("strides", &[2, 2]),
            ],
        )
    }
}

/// Builds the ONNX graph of `model` (config `cfg`); `provenance` goes into the metadata
/// (an empty `architecture` is filled in with the width and parameter count).
pub fn to_onnx(
    model: &ComplexYolo,
    cfg: &NetConfig,
    provenance: Provenance,
) -> Result<(ModelProto, ModelMeta), ExportError> {
    cfg.validate()?;
    if model.stem.act != cfg.activation {
        return Err(NetError::Invalid(format!(
            "the network's activation is {} but its config says {}",
            model.stem.act, cfg.activation
        ))
        .into());
    }
    let mut provenance = provenance;
    if provenance.architecture.is_empty() {
        let [c1, c2, c3, c4] = cfg.channels();
        provenance.architecture = format!(
            "Complex-YOLOv1 CSP/DCA/BNCA, width {}, channels {c1}/{c2}/{c3}/{c4}{}, {} trainable parameters",
            cfg.width,
            cfg.activation_note(),
            model.num_trainable_params()
        );
    }
    let meta = cfg.meta(provenance);
    meta.validate()?;

    let mut e = Emitter {
        g: GraphBuilder::new(&cfg.name),
    };
    let batch = || Dim::Param("batch".into());
    e.g.input(
        INPUT_NAME,
        &[
            batch(),
            Dim::Fixed(3),
            Dim::Fixed(cfg.rows as i64),
            Dim::Fixed(cfg.cols as i64),
        ],
    );
    let x = e.cba(&model.stem, INPUT_NAME, "stem")?;
    let x = e.cba(&model.down, &x, "down")?;
    let x = e.csp(&model.csp1, &x, "csp1")?;
    let x = e.maxpool(&x);
    let x = e.cba(&model.conv8, &x, "conv8")?;
    let x = e.csp(&model.csp8, &x, "csp8")?;
    let p8 = e.dca(&model.dca, &x, "dca")?;
    let x = e.maxpool(&p8);
    let x = e.cba(&model.conv16, &x, "conv16")?;
    let x = e.csp(&model.csp16, &x, "csp16")?;
    let p16 = e.bnca(&model.bnca, &x, "bnca")?;

    let h = e.cba(&model.head16.conv, &p16, "head16.conv")?;
    e.conv(
        &model.head16.out,
        None,
        &h,
        "head16.out",
        Some(HEAD_OUTPUTS[1]),
    )?;

    let r = e.cba(&model.head8.reduce, &p16, "head8.reduce")?;
    let scales =
        e.g.initializer_f32("head8.upsample.scales", &[4], &[1.0, 1.0, 2.0, 2.0]);
    let up = e.g.op(
        "Resize",
        &[&r, "", &scales],
        vec![
            attr_string("mode", "nearest"),
            attr_string("coordinate_transformation_mode", "asymmetric"),
            attr_string("nearest_mode", "floor"),
        ],
    );
    let cat = e.g.op("Concat", &[&up, &p8], vec![attr_int("axis", 1)]);
    let h = e.cba(&model.head8.conv, &cat, "head8.conv")?;
    e.conv(
        &model.head8.out,
        None,
        &h,
        "head8.out",
        Some(HEAD_OUTPUTS[0]),
    )?;

    for (i, head) in meta.heads.iter().enumerate() {
        e.g.output(
            &head.output,
            &[
                batch(),
                Dim::Fixed(cfg.head_channels(i) as i64),
                Dim::Fixed((cfg.rows / head.stride) as i64),
                Dim::Fixed((cfg.cols / head.stride) as i64),
            ],
        );
    }
    let json = meta.to_json();
    let proto = onnx::model(
        e.g.build(),
        "complex-yolo",
        env!("CARGO_PKG_VERSION"),
        &[(METADATA_KEY, &json)],
    );
    let info = ModelInfo::from_proto(&proto)?;
    meta.check_io(&info.input_shapes(), &info.output_shapes())?;
    Ok((proto, meta))
}

/// Writes `model` as an ONNX file at `path`; returns the metadata written.
pub fn export_onnx(
    model: &ComplexYolo,
    cfg: &NetConfig,
    provenance: Provenance,
    path: impl AsRef<Path>,
) -> Result<ModelMeta, ExportError> {
    let path = path.as_ref();
    let (proto, meta) = to_onnx(model, cfg, provenance)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    onnx::write_model(&proto, path)?;
    Ok(meta)
}

/// Saves a checkpoint directory: `model.bpk`, `config.json` and, when given,
/// `provenance.json`.
pub fn save_checkpoint(
    model: &ComplexYolo,
    cfg: &NetConfig,
    provenance: Option<&Provenance>,
    dir: impl AsRef<Path>,
) -> Result<(), ExportError> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let weights = dir.join(CHECKPOINT_WEIGHTS);
    model
        .clone()
        .save_file(&weights)
        .map_err(|e| ExportError::Record {
            path: weights.clone(),
            message: e.to_string(),
        })?;
    let config = dir.join(CHECKPOINT_CONFIG);
    cfg.save(&config).map_err(io_err(&config))?;
    if let Some(p) = provenance {
        let path = dir.join(CHECKPOINT_PROVENANCE);
        let json = serde_json::to_string_pretty(p).map_err(|e| ExportError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&path, json).map_err(io_err(&path))?;
    }
    Ok(())
}

/// Loads a checkpoint directory onto `device`: the network, its config and the stored
/// provenance (if any).
pub fn load_checkpoint(
    dir: impl AsRef<Path>,
    device: &Device,
) -> Result<(ComplexYolo, NetConfig, Option<Provenance>), ExportError> {
    load_checkpoint_as(dir, device, None)
}

/// [`load_checkpoint`], with the network built with `activation` instead of the stored
/// one when given (the weights are the same; the returned config says `activation`): to
/// fine-tune a Mish checkpoint as a LeakyReLU network.
pub fn load_checkpoint_as(
    dir: impl AsRef<Path>,
    device: &Device,
    activation: Option<Activation>,
) -> Result<(ComplexYolo, NetConfig, Option<Provenance>), ExportError> {
    let dir = dir.as_ref();
    let mut cfg = read_checkpoint_config(dir)?;
    if let Some(a) = activation {
        cfg.activation = a;
    }
    let weights = dir.join(CHECKPOINT_WEIGHTS);
    if !weights.is_file() {
        return Err(ExportError::Io {
            path: weights,
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        });
    }
    let model = cfg
        .init(device)
        .try_load_file(&weights)
        .map_err(|e| ExportError::Record {
            path: weights.clone(),
            message: e.to_string(),
        })?;
    let path = dir.join(CHECKPOINT_PROVENANCE);
    let provenance = if path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        Some(serde_json::from_str(&text).map_err(|e| ExportError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?)
    } else {
        None
    };
    Ok((model.valid(), cfg, provenance))
}

/// The network config of the checkpoint directory `dir` (its `config.json`), validated.
pub fn read_checkpoint_config(dir: impl AsRef<Path>) -> Result<NetConfig, ExportError> {
    let config = dir.as_ref().join(CHECKPOINT_CONFIG);
    let text = std::fs::read_to_string(&config).map_err(io_err(&config))?;
    let cfg: NetConfig = serde_json::from_str(&text).map_err(|e| ExportError::Json {
        path: config.clone(),
        message: e.to_string(),
    })?;
    cfg.validate()?;
    Ok(cfg)
}

/// Fields that replace the checkpoint's stored provenance on export (`None` keeps it).
#[derive(Debug, Clone, Default)]
pub struct ProvenanceOverrides {
    /// Whether the weights are trained.
    pub trained: Option<bool>,
    /// Training data description.
    pub data: Option<String>,
    /// Epochs trained.
    pub epochs: Option<u32>,
    /// Seed.
    pub seed: Option<u64>,
    /// Git revision.
    pub git_revision: Option<String>,
    /// Measured AP entries, merged over the stored ones.
    pub ap: BTreeMap<String, f32>,
}

impl ProvenanceOverrides {
    /// Applies the overrides to `p`.
    pub fn apply(&self, mut p: Provenance) -> Provenance {
        if let Some(v) = self.trained {
            p.trained = v;
        }
        if let Some(v) = &self.data {
            p.data = v.clone();
        }
        if let Some(v) = self.epochs {
            p.epochs = v;
        }
        if self.seed.is_some() {
            p.seed = self.seed;
        }
        if let Some(v) = &self.git_revision {
            p.git_revision = v.clone();
        }
        p.ap.extend(self.ap.iter().map(|(k, v)| (k.clone(), *v)));
        p
    }
}

/// Exports the checkpoint in `dir` to the ONNX file `out`, with the checkpoint's stored
/// provenance (default: untrained, data unknown) updated by `overrides`; a missing
/// `created` time is set to now.
pub fn export_checkpoint(
    dir: impl AsRef<Path>,
    out: impl AsRef<Path>,
    overrides: &ProvenanceOverrides,
) -> Result<ModelMeta, ExportError> {
    let device = Device::flex();
    let (model, cfg, stored) = load_checkpoint(dir, &device)?;
    let base = stored.unwrap_or_else(|| Provenance {
        data: "unknown".into(),
        ..Default::default()
    });
    let mut provenance = overrides.apply(base);
    if provenance.created.is_empty() {
        provenance.created = now_iso8601();
    }
    export_onnx(&model, &cfg, provenance, out)
}

/// The current UTC time as `YYYY-MM-DDTHH:MM:SSZ` (whole seconds).
pub fn now_iso8601() -> String {
    iso8601(jiff::Timestamp::now().as_second())
}

/// Unix seconds as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian, UTC); seconds outside
/// jiff's range (years −9999 to 9999) are clamped to it.
pub fn iso8601(secs: i64) -> String {
    let secs = secs.clamp(
        jiff::Timestamp::MIN.as_second(),
        jiff::Timestamp::MAX.as_second(),
    );
    jiff::Timestamp::from_second(secs)
        .unwrap_or(jiff::Timestamp::UNIX_EPOCH)
        .strftime("%Y-%m-%dT%H:%M:%SZ")
        .to_string()
}

#[cfg(test)]
#[path = "export_tests.rs"]
mod tests;
