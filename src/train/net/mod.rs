//! The Complex-YOLOv1 network (thesis ch. 3) in Burn: CSP backbone with max-pooling
//! between stages, DCA on the stride-8 features, BNCA on the stride-16 features, and two
//! YOLO heads (`out_s8`, `out_s16`), all with Conv → BatchNorm → activation (CBA: Mish as in
//! the thesis, or LeakyReLU / ReLU for integer kernels; [`NetConfig::activation`]).
//!
//! | stage | block | output |
//! |-------|-------|--------|
//! | stem | CBA3×3 s2 `3 → c1` | `[B, c1, R/2, C/2]` |
//! | down | CBA3×3 s2 `c1 → c2`, Csp | `[B, 3c2/2, R/4, C/4]` |
//! | P8 | maxpool2, CBA3×3 `→ c3`, Csp, Dca | `[B, 3c3/2, R/8, C/8]` |
//! | P16 | maxpool2, CBA3×3 `→ c4`, Csp, Bnca | `[B, 3c4/2, R/16, C/16]` |
//! | head16 | CBA3×3 `→ c4`, Conv1×1 | `[B, A·(7+K), R/16, C/16]` |
//! | head8 | CBA1×1 P16 `→ c3/2`, nearest ×2, concat P8, CBA3×3 `→ c3`, Conv1×1 | `[B, A·(7+K), R/8, C/8]` |
//!
//! `(c1, c2, c3, c4) = (16, 32, 64, 128) · width`, rounded to multiples of 8.

pub mod attention;
pub mod blocks;

pub use attention::{Bnca, Dca, global_avg_pool};
pub use blocks::{Activation, ConvBnAct, Csp, LEAKY_SLOPE, conv, mish};

use crate::model::{
    Anchor, BOX_FIELDS, BevSpec, ClassSpec, HeadSpec, ModelMeta, Provenance, Region,
    SCHEMA_VERSION, Thresholds,
};
use blocks::conv_macs;
use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::BatchNorm;
use burn::nn::conv::Conv2d;
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::tensor::{Device, Distribution, Tensor};

/// Head output names in [`ComplexYolo::forward`] order.
pub const HEAD_OUTPUTS: [&str; 2] = ["out_s8", "out_s16"];
/// Head strides in [`ComplexYolo::forward`] order.
pub const HEAD_STRIDES: [usize; 2] = [8, 16];

/// The thesis BEV region: x ∈ [0, 40], y ∈ [−40, 40], z ∈ [−2, 1.25] metres.
pub fn thesis_region() -> Region {
    Region::THESIS
}

/// The shipped anchors (w, l metres): stride-8 head first, then stride 16.
pub fn default_anchors() -> Vec<Vec<[f32; 2]>> {
    vec![
        vec![[0.66, 0.84], [0.60, 1.76], [1.63, 3.88]],
        vec![[1.63, 3.88], [1.9, 4.8], [0.6, 1.76]],
    ]
}

/// What is wrong with a [`NetConfig`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NetError {
    /// The configuration cannot build a network.
    #[error("invalid network config: {0}")]
    Invalid(String),
}

/// Network configuration (saved as `config.json` beside a checkpoint).
#[derive(Config, Debug)]
pub struct NetConfig {
    /// BEV grid rows (along x); a multiple of 16.
    pub rows: usize,
    /// BEV grid columns (along y); a multiple of 16.
    pub cols: usize,
    /// Number of classes (the first ones of [`ClassSpec::kitti`]).
    #[config(default = 3)]
    pub num_classes: usize,
    /// Anchors `[w, l]` in metres, one list per head: stride 8 first, then stride 16.
    #[config(default = "default_anchors()")]
    pub anchors: Vec<Vec<[f32; 2]>>,
    /// Channel multiplier.
    #[config(default = 1.0)]
    pub width: f32,
    /// BEV region.
    #[config(default = "thesis_region()")]
    pub region: Region,
    /// Model name written to the metadata.
    #[config(default = "String::from(\"complex-yolo-v1\")")]
    pub name: String,
    /// The activation of every Conv → BatchNorm block (not a weight: a checkpoint's
    /// weights load into a network of any activation). Missing in older configs: Mish.
    #[config(default = "Activation::Mish")]
    pub activation: Activation,
}

impl NetConfig {
    /// The shipped CPU configuration: 256 × 512 grid, width 1.0, 3 anchors per head.
    pub fn cpu_default() -> Self {
        NetConfig::new(256, 512)
    }

    /// `(c1, c2, c3, c4)`: `(16, 32, 64, 128) · width` rounded to multiples of 8 (≥ 8).
    pub fn channels(&self) -> [usize; 4] {
        [16.0f32, 32.0, 64.0, 128.0].map(|c| (((c * self.width) / 8.0).round() as usize).max(1) * 8)
    }

    /// `""` for Mish (the thesis's, so the shipped model's description is unchanged),
    /// else `", LeakyReLU 0.1"` / `", ReLU"` for the model's architecture line.
    pub fn activation_note(&self) -> String {
        match self.activation {
            Activation::Mish => String::new(),
            Activation::Leaky => format!(", LeakyReLU {LEAKY_SLOPE}"),
            Activation::Relu => ", ReLU".into(),
        }
    }

    /// Output channels of head `i` (`A · (7 + K)`).
    pub fn head_channels(&self, i: usize) -> usize {
        self.anchors[i].len() * (BOX_FIELDS + self.num_classes)
    }

    /// Checks that the configuration builds a network.
    pub fn validate(&self) -> Result<(), NetError> {
        let bad = |m: String| Err(NetError::Invalid(m));
        if self.rows == 0
            || self.cols == 0
            || !self.rows.is_multiple_of(16)
            || !self.cols.is_multiple_of(16)
        {
            return bad(format!(
                "grid {}x{} must be positive multiples of 16",
                self.rows, self.cols
            ));
        }
        if !(self.width.is_finite() && self.width > 0.0 && self.width <= 16.0) {
            return bad(format!("width {} must lie in (0, 16]", self.width));
        }
        if self.num_classes == 0 {
            return bad("num_classes must be positive".into());
        }
        if self.anchors.len() != 2 || self.anchors.iter().any(|a| a.is_empty()) {
            return bad("anchors needs two non-empty lists (stride 8, stride 16)".into());
        }
        Ok(())
    }

    /// Builds a randomly initialised network (seed the device first for reproducibility).
    ///
    /// # Panics
    /// If the configuration is invalid; call [`Self::validate`] first.
    pub fn init(&self, device: &Device) -> ComplexYolo {
        if let Err(e) = self.validate() {
            panic!("{e}");
        }
        let [c1, c2, c3, c4] = self.channels();
        let (p8, p16) = (3 * c3 / 2, 3 * c4 / 2);
        let a = self.activation;
        ComplexYolo {
            stem: ConvBnAct::new(3, c1, 3, 2, a, device),
            down: ConvBnAct::new(c1, c2, 3, 2, a, device),
            csp1: Csp::new(c2, a, device),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            conv8: ConvBnAct::new(3 * c2 / 2, c3, 3, 1, a, device),
            csp8: Csp::new(c3, a, device),
            dca: Dca::new(p8, a, device),
            conv16: ConvBnAct::new(p8, c4, 3, 1, a, device),
            csp16: Csp::new(c4, a, device),
            bnca: Bnca::new(p16, device),
            head16: Head16 {
                conv: ConvBnAct::new(p16, c4, 3, 1, a, device),
                out: conv(c4, self.head_channels(1), 1, 1, true, device),
            },
            head8: Head8 {
                reduce: ConvBnAct::new(p16, c3 / 2, 1, 1, a, device),
                conv: ConvBnAct::new(c3 / 2 + p8, c3, 3, 1, a, device),
                out: conv(c3, self.head_channels(0), 1, 1, true, device),
            },
        }
    }

    /// Class specs: the first `num_classes` KITTI classes, then generic `class{i}` ones.
    pub fn classes(&self) -> Vec<ClassSpec> {
        let kitti = ClassSpec::kitti();
        (0..self.num_classes)
            .map(|i| {
                kitti.get(i).cloned().unwrap_or_else(|| ClassSpec {
                    name: format!("class{i}"),
                    height: 1.5,
                    z_center: -crate::model::SENSOR_HEIGHT + 0.75,
                    score: None,
                })
            })
            .collect()
    }

    /// The `complex_yolo` metadata of a model built from this config (heads in
    /// [`ComplexYolo::forward`] order; score 0.5, NMS 0.3, at most 100 detections).
    /// An empty `provenance.architecture` is filled in from the config.
    pub fn meta(&self, provenance: Provenance) -> ModelMeta {
        let mut provenance = provenance;
        if provenance.architecture.is_empty() {
            let [c1, c2, c3, c4] = self.channels();
            provenance.architecture = format!(
                "Complex-YOLOv1 CSP/DCA/BNCA, width {}, channels {c1}/{c2}/{c3}/{c4}{}",
                self.width,
                self.activation_note()
            );
        }
        ModelMeta {
            schema: SCHEMA_VERSION,
            name: self.name.clone(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            bev: BevSpec::new(self.region, self.rows, self.cols),
            classes: self.classes(),
            heads: HEAD_OUTPUTS
                .iter()
                .zip(HEAD_STRIDES)
                .zip(&self.anchors)
                .map(|((output, stride), anchors)| HeadSpec {
                    output: output.to_string(),
                    stride,
                    anchors: anchors.iter().map(|&[w, l]| Anchor { w, l }).collect(),
                })
                .collect(),
            defaults: Thresholds {
                score: 0.5,
                nms_iou: 0.3,
                max_detections: 100,
                pre_nms_top_k: crate::model::DEFAULT_PRE_NMS_TOP_K,
                per_class: true,
            },
            provenance,
            quantization: None,
        }
    }
}

/// Nearest-neighbour ×2 upsampling by pure pixel repetition (reshape + expand):
/// `[B, C, H, W]` → `[B, C, 2H, 2W]`.
pub fn upsample2(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1])
        .expand([b, c, h, 2, w, 2])
        .reshape([b, c, 2 * h, 2 * w])
}

/// The stride-16 head: CBA3×3 then Conv1×1 (bias).
#[derive(Module, Debug)]
pub struct Head16 {
    /// `3c4/2 → c4`, 3×3.
    pub conv: ConvBnAct,
    /// `c4 → A·(7+K)`, 1×1 with bias.
    pub out: Conv2d,
}

impl Head16 {
    /// `[B, 3c4/2, h, w]` → `[B, A·(7+K), h, w]`.
    pub fn forward(&self, p16: Tensor<4>) -> Tensor<4> {
        self.out.forward(self.conv.forward(p16))
    }
}

/// The stride-8 head: CBA1×1 on P16, ×2 upsample, concat with P8, CBA3×3, Conv1×1 (bias).
#[derive(Module, Debug)]
pub struct Head8 {
    /// `3c4/2 → c3/2`, 1×1.
    pub reduce: ConvBnAct,
    /// `c3/2 + 3c3/2 → c3`, 3×3.
    pub conv: ConvBnAct,
    /// `c3 → A·(7+K)`, 1×1 with bias.
    pub out: Conv2d,
}

impl Head8 {
    /// P8 `[B, 3c3/2, 2h, 2w]`, P16 `[B, 3c4/2, h, w]` → `[B, A·(7+K), 2h, 2w]`.
    pub fn forward(&self, p8: Tensor<4>, p16: Tensor<4>) -> Tensor<4> {
        let up = upsample2(self.reduce.forward(p16));
        self.out
            .forward(self.conv.forward(Tensor::cat(vec![up, p8], 1)))
    }
}

/// The whole network.
#[derive(Module, Debug)]
pub struct ComplexYolo {
    /// CBA3×3 s2, `3 → c1`.
    pub stem: ConvBnAct,
    /// CBA3×3 s2, `c1 → c2`.
    pub down: ConvBnAct,
    /// Csp(c2), `c2 → 3c2/2`.
    pub csp1: Csp,
    /// 2×2 max-pool, stride 2 (used twice).
    pub pool: MaxPool2d,
    /// CBA3×3, `3c2/2 → c3`.
    pub conv8: ConvBnAct,
    /// Csp(c3), `c3 → 3c3/2`.
    pub csp8: Csp,
    /// DCA on P8.
    pub dca: Dca,
    /// CBA3×3, `3c3/2 → c4`.
    pub conv16: ConvBnAct,
    /// Csp(c4), `c4 → 3c4/2`.
    pub csp16: Csp,
    /// BNCA on P16.
    pub bnca: Bnca,
    /// Stride-16 head.
    pub head16: Head16,
    /// Stride-8 head.
    pub head8: Head8,
}

impl ComplexYolo {
    /// Backbone: BEV `[B, 3, R, C]` → (P8 `[B, 3c3/2, R/8, C/8]`, P16 `[B, 3c4/2, R/16, C/16]`).
    pub fn features(&self, bev: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let x = self.stem.forward(bev);
        let x = self.csp1.forward(self.down.forward(x));
        let x = self.pool.forward(x);
        let p8 = self.dca.forward(self.csp8.forward(self.conv8.forward(x)));
        let x = self.pool.forward(p8.clone());
        let p16 = self
            .bnca
            .forward(self.csp16.forward(self.conv16.forward(x)));
        (p8, p16)
    }

    /// BEV `[B, 3, R, C]` → raw head outputs in metadata order:
    /// `[out_s8 [B, A8·(7+K), R/8, C/8], out_s16 [B, A16·(7+K), R/16, C/16]]`.
    pub fn forward(&self, bev: Tensor<4>) -> Vec<Tensor<4>> {
        let (p8, p16) = self.features(bev);
        let s16 = self.head16.forward(p16.clone());
        let s8 = self.head8.forward(p8, p16);
        vec![s8, s16]
    }

    /// Multiply-adds of all convolutions for a `rows × cols` input.
    pub fn macs(&self, rows: usize, cols: usize) -> u64 {
        let (h2, w2) = (rows / 2, cols / 2);
        let (h4, w4) = (rows / 4, cols / 4);
        let (h8, w8) = (rows / 8, cols / 8);
        let (h16, w16) = (rows / 16, cols / 16);
        self.stem.macs(rows, cols)
            + self.down.macs(h2, w2)
            + self.csp1.macs(h4, w4)
            + self.conv8.macs(h8, w8)
            + self.csp8.macs(h8, w8)
            + self.dca.macs(h8, w8)
            + self.conv16.macs(h16, w16)
            + self.csp16.macs(h16, w16)
            + self.head16.conv.macs(h16, w16)
            + conv_macs(&self.head16.out, h16, w16)
            + self.head8.reduce.macs(h16, w16)
            + self.head8.conv.macs(h8, w8)
            + conv_macs(&self.head8.out, h8, w8)
    }

    /// FLOPs of the convolutions (2 × multiply-adds) for a `rows × cols` input.
    pub fn flops(&self, rows: usize, cols: usize) -> u64 {
        2 * self.macs(rows, cols)
    }

    /// Trainable parameters: [`Module::num_params`] (which also counts the batch norms'
    /// running mean and variance) minus those running statistics.
    pub fn num_trainable_params(&self) -> usize {
        let running: usize = self
            .clone()
            .batch_norms_mut()
            .iter()
            .map(|bn| 2 * bn.gamma.dims()[0])
            .sum();
        self.num_params() - running
    }

    /// Every batch norm, in a fixed order.
    pub fn batch_norms_mut(&mut self) -> Vec<&mut BatchNorm> {
        let mut v = Vec::new();
        self.stem.batch_norms(&mut v);
        self.down.batch_norms(&mut v);
        self.csp1.batch_norms(&mut v);
        self.conv8.batch_norms(&mut v);
        self.csp8.batch_norms(&mut v);
        self.dca.batch_norms(&mut v);
        self.conv16.batch_norms(&mut v);
        self.csp16.batch_norms(&mut v);
        self.bnca.batch_norms(&mut v);
        self.head16.conv.batch_norms(&mut v);
        self.head8.reduce.batch_norms(&mut v);
        self.head8.conv.batch_norms(&mut v);
        v
    }

    /// Gives every batch norm a random affine part (γ ∈ [0.5, 1.5), β ∈ [−0.2, 0.2)) and
    /// sets its running statistics to the batch statistics of `bev` (one train-mode pass
    /// with momentum 1), so that a random network has realistic activations and
    /// non-trivial batch norms to fold. Returns a model on `bev`'s (plain) device.
    pub fn randomize_batch_norms(self, bev: Tensor<4>, seed: u64) -> Self {
        let device = bev.device();
        device.seed(seed);
        let mut model = self;
        let mut momenta = Vec::new();
        for bn in model.batch_norms_mut() {
            let [c] = bn.gamma.dims();
            bn.gamma = Param::from_tensor(Tensor::random(
                [c],
                Distribution::Uniform(0.5, 1.5),
                &device,
            ));
            bn.beta = Param::from_tensor(Tensor::random(
                [c],
                Distribution::Uniform(-0.2, 0.2),
                &device,
            ));
            momenta.push(bn.momentum);
            bn.momentum = 1.0;
        }
        let ad = device.clone().autodiff();
        let model_ad = model.fork(&ad).train();
        let _ = model_ad.forward(bev.to_device(&ad));
        let mut model = model_ad.valid();
        for (bn, m) in model.batch_norms_mut().into_iter().zip(momenta) {
            bn.momentum = m;
        }
        model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `num_params()` of the shipped CPU config (see `models/README.md`), including the
    /// 2 × 1,128 batch-norm running statistics.
    pub const CPU_DEFAULT_PARAMS: usize = 593_701;
    /// Trainable parameters of the shipped CPU config.
    pub const CPU_DEFAULT_TRAINABLE: usize = 591_445;
    /// Convolution FLOPs (2 × multiply-adds) of the shipped CPU config at 256 × 512.
    pub const CPU_DEFAULT_FLOPS: u64 = 1_238_728_704;

    #[test]
    fn channels_round_to_eight() {
        assert_eq!(NetConfig::cpu_default().channels(), [16, 32, 64, 128]);
        assert_eq!(
            NetConfig::new(64, 64).with_width(0.5).channels(),
            [8, 16, 32, 64]
        );
        assert_eq!(
            NetConfig::new(64, 64).with_width(0.25).channels(),
            [8, 8, 16, 32]
        );
    }

    #[test]
    fn full_network_shapes() {
        let d = Device::flex();
        let cfg = NetConfig::new(64, 128);
        let m = cfg.init(&d);
        let out = m.forward(Tensor::zeros([2, 3, 64, 128], &d));
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].dims(), [2, 30, 8, 16]);
        assert_eq!(out[1].dims(), [2, 30, 4, 8]);
        let (p8, p16) = m.features(Tensor::zeros([1, 3, 64, 128], &d));
        assert_eq!(p8.dims(), [1, 96, 8, 16]);
        assert_eq!(p16.dims(), [1, 192, 4, 8]);
        // Heads may have different anchor counts and class counts.
        let cfg = NetConfig::new(32, 32)
            .with_num_classes(1)
            .with_anchors(vec![vec![[1.0, 1.0]], vec![[1.0, 2.0], [2.0, 1.0]]])
            .with_width(0.5);
        let out = cfg.init(&d).forward(Tensor::zeros([1, 3, 32, 32], &d));
        assert_eq!(out[0].dims(), [1, 8, 4, 4]);
        assert_eq!(out[1].dims(), [1, 16, 2, 2]);
    }

    #[test]
    fn upsample_repeats_pixels() {
        let d = Device::flex();
        let x = Tensor::<1>::from_floats([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &d).reshape([1, 1, 2, 3]);
        let y = upsample2(x);
        assert_eq!(y.dims(), [1, 1, 4, 6]);
        let v = y.into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(
            v,
            vec![
                1., 1., 2., 2., 3., 3., 1., 1., 2., 2., 3., 3., 4., 4., 5., 5., 6., 6., 4., 4., 5.,
                5., 6., 6.
            ]
        );
    }

    #[test]
    fn parameter_count_and_flops() {
        let d = Device::flex();
        let cfg = NetConfig::cpu_default();
        let m = cfg.init(&d);
        let flops = m.flops(cfg.rows, cfg.cols);
        assert_eq!(m.num_params(), CPU_DEFAULT_PARAMS);
        assert_eq!(m.num_trainable_params(), CPU_DEFAULT_TRAINABLE);
        assert_eq!(flops, CPU_DEFAULT_FLOPS);
        // The stem alone: 3·16·9 multiply-adds at each of 128 × 256 output cells.
        assert_eq!(m.stem.macs(256, 512), 3 * 16 * 9 * 128 * 256);
    }

    #[test]
    fn meta_is_valid_and_matches_outputs() {
        let cfg = NetConfig::cpu_default();
        let meta = cfg.meta(Provenance::default());
        meta.validate().unwrap();
        assert_eq!(meta.heads[0].output, "out_s8");
        assert_eq!(meta.heads[0].stride, 8);
        assert_eq!(meta.heads[1].stride, 16);
        assert_eq!(
            meta.heads[0].channels(meta.classes.len()),
            cfg.head_channels(0)
        );
        assert_eq!(meta.class_names(), ["Car", "Pedestrian", "Cyclist"]);
        assert!(meta.provenance.architecture.contains("width 1"));
        assert!(NetConfig::new(100, 64).validate().is_err());
        assert!(
            NetConfig::new(64, 64)
                .with_anchors(vec![vec![]])
                .validate()
                .is_err()
        );
    }

    #[test]
    fn config_json_round_trip() {
        let cfg = NetConfig::new(64, 128).with_width(0.5);
        let back: NetConfig =
            burn::config::Config::load_binary(burn::config::config_to_json(&cfg).as_bytes())
                .unwrap();
        assert_eq!(back.channels(), cfg.channels());
        assert_eq!(back.anchors, cfg.anchors);
        assert_eq!(back.region, cfg.region);
        assert_eq!(back.activation, Activation::Mish);
        let cfg = cfg.with_activation(Activation::Leaky);
        let json = burn::config::config_to_json(&cfg);
        assert!(json.contains("\"activation\": \"leaky\""), "{json}");
        let back: NetConfig = burn::config::Config::load_binary(json.as_bytes()).unwrap();
        assert_eq!(back.activation, Activation::Leaky);
    }

    #[test]
    fn config_without_activation_is_mish() {
        // The shipped checkpoint's config.json predates the setting.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/complex-yolo-v1.ckpt/config.json"
        );
        let text = std::fs::read_to_string(path).unwrap();
        assert!(!text.contains("activation"));
        let cfg: NetConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(cfg.activation, Activation::Mish);
        assert_eq!((cfg.rows, cfg.cols), (256, 512));
        let m = cfg
            .clone()
            .with_activation(Activation::Relu)
            .init(&Device::flex());
        assert_eq!(m.stem.act, Activation::Relu);
        assert_eq!(m.head8.conv.act, Activation::Relu);
        assert!(
            cfg.meta(Provenance::default())
                .provenance
                .architecture
                .ends_with("128")
        );
    }
}
