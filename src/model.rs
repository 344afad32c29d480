//! The model-file contract: the `complex_yolo` JSON stored in an ONNX file's
//! `metadata_props`, as typed config, with validation.
//!
//! Everything the server needs to turn points into a tensor (BEV region and grid)
//! and a tensor into boxes (heads, anchors, classes, thresholds) lives here, so a new
//! model is served with no code change.
//!
//! Conventions (see `README.md`, "Conventions"):
//! - BEV cell of a LiDAR point: `row = floor((x_max - x) / res_x)`,
//!   `col = floor((y_max - y) / res_y)`; row 0 is farthest ahead, column 0 far left.
//! - Head output `[batch, A * (7 + C), rows / stride, cols / stride]`; for anchor `a`
//!   the channels `a * (7 + C) + k` are, by `k`: 0 `t_x` (along columns), 1 `t_y`
//!   (along rows), 2 `t_w`, 3 `t_l`, 4 `t_im`, 5 `t_re`, 6 objectness, 7.. class logits.
//! - Anchors are `w × l` in metres; `l` lies along the heading, `w` across it.
//!
//! The document's checks, on its own and against the model's tensors, are in `check`.

mod check;

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The `metadata_props` key that holds the JSON.
pub const METADATA_KEY: &str = "complex_yolo";
/// The schema version this build reads and writes.
pub const SCHEMA_VERSION: u32 = 1;
/// The name of the network's one input.
pub const INPUT_NAME: &str = "bev";
/// The BEV channel order every model of this schema uses.
pub const CHANNELS: [&str; 3] = ["height", "intensity", "density"];
/// Bound on the BEV grid a model may declare: fewer than 16 Mi cells (rows × cols).
pub const MAX_CELLS: usize = 1 << 24;
/// Values per anchor before the class logits: t_x, t_y, t_w, t_l, t_im, t_re, conf.
pub const BOX_FIELDS: usize = 7;

/// What is wrong with a model's metadata, or between it and the model's tensors.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MetaError {
    /// The model file has no `complex_yolo` metadata entry.
    #[error("model has no `{METADATA_KEY}` entry in its ONNX metadata_props")]
    Missing,
    /// The entry is not valid JSON of this schema.
    #[error("`{METADATA_KEY}` metadata is not valid JSON for schema {SCHEMA_VERSION}: {0}")]
    Json(String),
    /// The entry parses but contradicts itself (e.g. an empty grid).
    #[error("`{METADATA_KEY}` metadata is inconsistent: {0}")]
    Invalid(String),
    /// The model's tensors do not have the names or shapes the entry declares.
    #[error("model tensors do not match its metadata: {0}")]
    Mismatch(String),
}

/// The whole `complex_yolo` metadata document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ModelMeta {
    /// Schema version, [`SCHEMA_VERSION`].
    pub schema: u32,
    /// Model name, e.g. `complex-yolo-v1-cpu`.
    pub name: String,
    /// Model version string.
    pub version: String,
    /// BEV region, grid and channel order.
    pub bev: BevSpec,
    /// Classes in logit order.
    pub classes: Vec<ClassSpec>,
    /// Output heads, one ONNX output each.
    pub heads: Vec<HeadSpec>,
    /// Default post-processing thresholds.
    pub defaults: Thresholds,
    /// Where the weights came from.
    pub provenance: Provenance,
    /// How the network was quantized; absent for a float32 network (and in every file
    /// written before INT8 models existed). See [`ModelMeta::precision`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantization: Option<Quantization>,
}

/// The numeric precision of a model's network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Float32 weights and activations.
    #[default]
    Fp32,
    /// INT8 weights and activations (QDQ), some operators possibly left in float32.
    Int8,
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Precision::Fp32 => "fp32",
            Precision::Int8 => "int8",
        })
    }
}

/// How a network was quantized (`cyolo quantize`): written into the quantized file's
/// metadata, the float model's other entries kept as they were.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Quantization {
    /// `int8`.
    pub precision: Precision,
    /// `qdq`: QuantizeLinear / DequantizeLinear pairs around the operators.
    pub format: String,
    /// Activation range rule: `minmax`, `percentile 99.99` or `entropy`.
    pub calibration: String,
    /// The calibration frames, e.g. `kitti 12 (kitti-real-train.txt) + synth 32 (train)`.
    pub calibration_data: String,
    /// Activation type: `int8` or `uint8`.
    pub activations: String,
    /// Weight quantization, e.g. `int8 symmetric per output channel`.
    pub weights: String,
    /// Weights in 7 bits (for integer kernels without VNNI).
    #[serde(default)]
    pub reduce_range: bool,
    /// Layers kept in float32 by choice (`first`, `heads`).
    #[serde(default)]
    pub fp32_layers: Vec<String>,
    /// Nodes left in float32 by operator (no integer kernel, or kept).
    #[serde(default)]
    pub float_nodes: BTreeMap<String, usize>,
    /// The float model it was made from (its name and version, or its file).
    #[serde(default)]
    pub source: String,
}

/// The BEV region Ω (LiDAR frame, metres) and grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Region {
    /// Nearest x (forward), metres.
    pub x_min: f32,
    /// Farthest x, metres.
    pub x_max: f32,
    /// Rightmost y (y points left), metres.
    pub y_min: f32,
    /// Leftmost y, metres.
    pub y_max: f32,
    /// Lowest z kept (height channel 0 here), metres.
    pub z_min: f32,
    /// Highest z kept (height channel 1 here), metres.
    pub z_max: f32,
}

impl Region {
    /// The thesis's region: x ∈ [0, 40], y ∈ [−40, 40], z ∈ [−2, 1.25] m.
    pub const THESIS: Region = Region {
        x_min: 0.0,
        x_max: 40.0,
        y_min: -40.0,
        y_max: 40.0,
        z_min: -2.0,
        z_max: 1.25,
    };
    /// The Complex-YOLOv4-style region: x ∈ [0, 50], y ∈ [−25, 25], z ∈ [−2.73, 1.27] m.
    pub const V4: Region = Region {
        x_min: 0.0,
        x_max: 50.0,
        y_min: -25.0,
        y_max: 25.0,
        z_min: -2.73,
        z_max: 1.27,
    };

    /// Whether the ground-plane point `(x, y)` (LiDAR frame) lies inside the region's x/y
    /// bounds: `x_min ≤ x < x_max` and `y_min < y ≤ y_max`, the half-open intervals of the
    /// BEV grid's cells (the rule the trainer's targets use).
    pub fn contains_xy(&self, x: f32, y: f32) -> bool {
        x >= self.x_min && x < self.x_max && y > self.y_min && y <= self.y_max
    }
}

/// BEV encoding parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BevSpec {
    /// The region the grid covers.
    pub region: Region,
    /// Grid rows (along x, forward).
    pub rows: usize,
    /// Grid columns (along y, left to right).
    pub cols: usize,
    /// Channel order, [`CHANNELS`].
    pub channels: Vec<String>,
}

impl BevSpec {
    /// A spec over `region` with a `rows × cols` grid and the standard channel order.
    pub fn new(region: Region, rows: usize, cols: usize) -> Self {
        BevSpec {
            region,
            rows,
            cols,
            channels: CHANNELS.iter().map(|s| s.to_string()).collect(),
        }
    }
    /// Metres per row (along x), computed in f32 as DESIGN.md specifies.
    pub fn res_x(&self) -> f32 {
        (self.region.x_max - self.region.x_min) / self.rows as f32
    }
    /// Metres per column (along y).
    pub fn res_y(&self) -> f32 {
        (self.region.y_max - self.region.y_min) / self.cols as f32
    }
    /// Continuous BEV pixel coordinates `(u, v)` of a LiDAR point: `u` along columns
    /// (`(y_max - y) / res_y`), `v` along rows (`(x_max - x) / res_x`). The cell of a
    /// point is `(floor(v), floor(u))`.
    pub fn to_pixel(&self, x: f32, y: f32) -> (f32, f32) {
        (
            (self.region.y_max - y) / self.res_y(),
            (self.region.x_max - x) / self.res_x(),
        )
    }
    /// The LiDAR `(x, y)` of continuous pixel coordinates `(u, v)`; inverse of [`Self::to_pixel`].
    pub fn from_pixel(&self, u: f32, v: f32) -> (f32, f32) {
        (
            self.region.x_max - v * self.res_x(),
            self.region.y_max - u * self.res_y(),
        )
    }
    /// Elements of one `[3, rows, cols]` frame tensor.
    pub fn frame_len(&self) -> usize {
        3 * self.rows * self.cols
    }
}

/// One class: its name and the fixed height and box-centre z used to lift BEV boxes to 3D.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ClassSpec {
    /// Class name, as in KITTI labels (`Car`, `Pedestrian`, `Cyclist`).
    pub name: String,
    /// Box height, metres.
    pub height: f32,
    /// Box centre z in the LiDAR frame, metres.
    pub z_center: f32,
    /// The class's own serving threshold (minimum score), chosen on validation frames by
    /// the rule in the model card; absent: [`Thresholds::score`] applies. A request that
    /// names a score (`?score=`) overrides every class's ([`Thresholds::per_class`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f32>,
}

/// An anchor: width (across the heading) and length (along it), metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Anchor {
    /// Width, metres.
    pub w: f32,
    /// Length, metres.
    pub l: f32,
}

/// One detection head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct HeadSpec {
    /// ONNX output name.
    pub output: String,
    /// BEV pixels per head cell.
    pub stride: usize,
    /// The head's anchors, in channel order.
    pub anchors: Vec<Anchor>,
}

impl HeadSpec {
    /// Output channels for `classes` classes.
    pub fn channels(&self, classes: usize) -> usize {
        self.anchors.len() * (BOX_FIELDS + classes)
    }
}

/// Post-processing defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Thresholds {
    /// Minimum score σ(conf)·p(class), for the classes without their own
    /// ([`ClassSpec::score`]).
    pub score: f32,
    /// Rotated-IoU above which NMS suppresses a box of the same class.
    pub nms_iou: f32,
    /// At most this many detections a frame.
    pub max_detections: usize,
    /// At most this many candidates, the best-scoring, enter NMS (bounds its quadratic
    /// work whatever `score` a request asks for). Absent in older model files: 500.
    #[serde(default = "default_pre_nms_top_k")]
    pub pre_nms_top_k: usize,
    /// Whether each class's own threshold ([`ClassSpec::score`]) applies where it has one:
    /// true for the model's defaults, false when a request names a score, which then holds
    /// for every class. Not part of the file's metadata (always true when read).
    #[serde(skip, default = "per_class_default")]
    pub per_class: bool,
}

fn per_class_default() -> bool {
    true
}

impl ModelMeta {
    /// The minimum score of class `k` under `params`: the class's own
    /// ([`ClassSpec::score`]) when `params.per_class` and it has one, else `params.score`.
    pub fn class_score(&self, k: usize, params: &Thresholds) -> f32 {
        match self.classes.get(k).and_then(|c| c.score) {
            Some(s) if params.per_class => s,
            _ => params.score,
        }
    }

    /// The lowest of the classes' default thresholds ([`Self::default_score`]): what a
    /// detection must reach to be answered for some class.
    pub fn min_default_score(&self) -> f32 {
        (0..self.classes.len())
            .map(|k| self.class_score(k, &self.defaults))
            .reduce(f32::min)
            .unwrap_or(self.defaults.score)
    }

    /// The model's default threshold of the class named `name` (case-insensitive):
    /// its own, else `defaults.score`.
    pub fn default_score(&self, name: &str) -> f32 {
        self.classes
            .iter()
            .position(|c| c.name.eq_ignore_ascii_case(name))
            .map_or(self.defaults.score, |k| self.class_score(k, &self.defaults))
    }
}

/// The candidates NMS looks at by default: ten times the most detections a KITTI frame
/// has, about 0.1 ms of NMS here where 7,680 candidates cost over 1 ms.
pub const DEFAULT_PRE_NMS_TOP_K: usize = 500;

fn default_pre_nms_top_k() -> usize {
    DEFAULT_PRE_NMS_TOP_K
}

/// Where the weights came from and how well they do.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Provenance {
    /// False for randomly initialised weights.
    pub trained: bool,
    /// Training data description (e.g. `synth seed=7 frames=4000`).
    pub data: String,
    /// Epochs trained.
    pub epochs: u32,
    /// Training seed, when known.
    pub seed: Option<u64>,
    /// Git revision the weights were exported at.
    pub git_revision: String,
    /// Architecture description (width, parameter count).
    #[serde(default)]
    pub architecture: String,
    /// Measured AP by metric name, e.g. `bev_ap50_moderate_r40/Car`.
    #[serde(default)]
    pub ap: BTreeMap<String, f32>,
    /// ISO-8601 creation time.
    #[serde(default)]
    pub created: String,
}

/// Shape of one tensor as ONNX reports it: `None` for a dynamic axis.
pub type Shape = Vec<Option<i64>>;

impl ModelMeta {
    /// Parses and validates the JSON of the `complex_yolo` entry.
    pub fn from_json(json: &str) -> Result<Self, MetaError> {
        let meta: ModelMeta =
            serde_json::from_str(json).map_err(|e| MetaError::Json(e.to_string()))?;
        meta.validate()?;
        Ok(meta)
    }

    /// Serialises to the JSON stored in the model file.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("metadata serialises")
    }

    /// The network's precision: `int8` when quantized, else `fp32`.
    pub fn precision(&self) -> Precision {
        self.quantization
            .as_ref()
            .map_or(Precision::Fp32, |q| q.precision)
    }

    /// Class names in logit order.
    pub fn class_names(&self) -> Vec<&str> {
        self.classes.iter().map(|c| c.name.as_str()).collect()
    }
}

/// KITTI-average class sizes: `(name, height, width, length)` in metres. Box centres sit
/// on a road 1.73 m below the sensor (the HDL-64E's mounting height in KITTI).
pub const KITTI_CLASSES: [(&str, f32, f32, f32); 3] = [
    ("Car", 1.53, 1.63, 3.88),
    ("Pedestrian", 1.76, 0.66, 0.84),
    ("Cyclist", 1.74, 0.60, 1.76),
];

/// Sensor height above the road in KITTI, metres.
pub const SENSOR_HEIGHT: f32 = 1.73;

impl ClassSpec {
    /// The three KITTI classes with their average heights, resting on the road.
    pub fn kitti() -> Vec<ClassSpec> {
        KITTI_CLASSES
            .iter()
            .map(|&(name, h, _, _)| ClassSpec {
                name: name.into(),
                height: h,
                z_center: -SENSOR_HEIGHT + h / 2.0,
                score: None,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> ModelMeta {
        ModelMeta {
            schema: SCHEMA_VERSION,
            name: "test".into(),
            version: "0".into(),
            bev: BevSpec::new(Region::THESIS, 256, 512),
            classes: ClassSpec::kitti(),
            heads: vec![HeadSpec {
                output: "head16".into(),
                stride: 16,
                anchors: vec![Anchor { w: 1.6, l: 3.9 }, Anchor { w: 0.6, l: 0.8 }],
            }],
            defaults: Thresholds {
                score: 0.5,
                nms_iou: 0.3,
                max_detections: 100,
                pre_nms_top_k: DEFAULT_PRE_NMS_TOP_K,
                per_class: true,
            },
            provenance: Provenance::default(),
            quantization: None,
        }
    }

    #[test]
    fn precision_is_optional_and_round_trips() {
        let m = sample();
        assert_eq!(m.precision(), Precision::Fp32);
        let json = m.to_json();
        assert!(
            !json.contains("quantization"),
            "a float model writes none: {json}"
        );
        let mut q = m.clone();
        q.quantization = Some(Quantization {
            precision: Precision::Int8,
            format: "qdq".into(),
            calibration: "entropy".into(),
            calibration_data: "kitti 12".into(),
            activations: "int8".into(),
            weights: "int8 symmetric per output channel".into(),
            reduce_range: false,
            fp32_layers: vec!["heads".into()],
            float_nodes: [("Mish".to_string(), 17)].into(),
            source: "complex-yolo-v1 0.1.0".into(),
        });
        let back = ModelMeta::from_json(&q.to_json()).unwrap();
        assert_eq!(back, q);
        assert_eq!(back.precision(), Precision::Int8);
        assert!(q.to_json().contains(r#""precision":"int8""#));
        q.quantization.as_mut().unwrap().precision = Precision::Fp32;
        assert!(matches!(q.validate(), Err(MetaError::Invalid(s)) if s.contains("fp32")));
    }

    #[test]
    fn each_class_has_its_serving_score_unless_a_score_is_named() {
        let mut m = sample();
        assert_eq!(m.default_score("Car"), 0.5, "no own score: defaults.score");
        m.classes[0].score = Some(0.35);
        m.classes[1].score = Some(0.85);
        m.validate().unwrap();
        assert_eq!(m.default_score("car"), 0.35);
        assert_eq!(m.default_score("Pedestrian"), 0.85);
        assert_eq!(m.default_score("Cyclist"), 0.5);
        assert_eq!(m.default_score("Tram"), 0.5);
        assert_eq!(m.min_default_score(), 0.35);
        let named = Thresholds {
            score: 0.2,
            per_class: false,
            ..m.defaults
        };
        assert_eq!(
            m.class_score(1, &named),
            0.2,
            "a named score holds for every class"
        );
        // The field round-trips and is read as the per-class default.
        let back = ModelMeta::from_json(&m.to_json()).unwrap();
        assert_eq!(back.classes[1].score, Some(0.85));
        assert!(back.defaults.per_class);
        m.classes[2].score = Some(1.5);
        assert!(m.validate().is_err());
    }

    #[test]
    fn json_round_trip() {
        let m = sample();
        assert_eq!(ModelMeta::from_json(&m.to_json()).unwrap(), m);
    }
}
