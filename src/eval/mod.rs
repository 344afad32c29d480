//! Evaluation: the official KITTI object metric (2D / BEV / 3D, AP|R11 and AP|R40,
//! easy / moderate / hard), the thesis's tables and PR-curve pictures.
//!
//! - [`kitti_ap`]: the metric itself, after the devkit's `evaluate_object.cpp`, over the
//!   objects and frames of `objects.rs` (their overlaps computed once; re-exported by
//!   [`kitti_ap`]).
//! - [`data`]: ground truth and predictions from a KITTI-format directory, or from a
//!   detector run on every velodyne frame (timed, for the FPS column).
//! - [`evaluate`]: every class × metric × difficulty × IoU set, plus precision, recall
//!   and F1 at the model's default score threshold (the thesis's Table 4.1) and false
//!   positives per frame at that threshold ([`fp`]), in one serialisable [`EvalReport`].
//! - [`operating`]: the operating point: precision, recall, F1 and false positives at each
//!   class's serving threshold, over the whole set, by distance band and by heading.
//! - [`filter`]: which objects count (BEV region, camera field of view).
//! - [`sampled`]: AP with recall points from the curve itself, for small sets.
//! - [`bootstrap`]: frame-bootstrap intervals of that AP and of the false positives per
//!   frame, so a figure on a few frames comes with how far it could move.
//! - [`tables`]: the report as Markdown (and the Table 4.2-style comparison) and JSON.
//! - [`plot`]: precision–recall curves as PNG, one curve per difficulty.
//!
//! Filters: by default every labelled object counts, as in the devkit. With
//! [`EvalConfig::region`] (e.g. the model's BEV region) ground truth and detections whose
//! LiDAR-frame centre lies outside it are ignored, the devkit's way of ignoring objects
//! that fail the difficulty filter (see [`kitti_ap`]): AP inside the detection range, as
//! Complex-YOLO-style evaluations report it. With [`EvalConfig::fov`] [`Fov::Camera`]
//! those outside the camera image's field of view are ignored too: real KITTI is labelled
//! only there. Both need the frames' calibration ([`Frame::from_labels_calib`],
//! [`Frame::with_camera_fov`], which [`data`]'s loaders use); see [`filter`].
//!
//! IoU sets: `official` (Car 0.7, Pedestrian 0.5, Cyclist 0.5, in every metric) and
//! `iou50` (0.5 for every class).

pub mod bootstrap;
pub mod data;
pub mod filter;
pub mod fp;
pub mod kitti_ap;
mod objects;
pub mod operating;
pub mod plot;
pub mod sampled;
pub mod tables;

pub use filter::Fov;
pub use fp::FpRow;

pub use kitti_ap::{
    Curve, Difficulty, DontCarePolicy, Frame, Metric, Object, PreparedFrame, Query,
};

use crate::model::Region;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What can go wrong loading or writing evaluation data.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A KITTI label, calibration or dataset file is missing or malformed.
    #[error(transparent)]
    Kitti(#[from] crate::kitti::KittiError),
    /// A prediction line has no score (16th field).
    #[error("{path}: line {line} has no score (predictions need 16 fields)")]
    MissingScore {
        /// The prediction file.
        path: PathBuf,
        /// 1-based line number among the objects.
        line: usize,
    },
    /// A point cloud could not be read.
    #[error("{path}: {message}")]
    Points {
        /// The velodyne file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The detector failed on a frame.
    #[error("detector failed on frame {id}: {message}")]
    Detector {
        /// Frame id.
        id: String,
        /// The detector's error.
        message: String,
    },
    /// The dataset has no frames.
    #[error("no frames to evaluate")]
    Empty,
}

/// Which minimum overlaps to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IouSet {
    /// KITTI's: Car 0.7, Pedestrian 0.5, Cyclist 0.5 (0.5 for any other class).
    Official,
    /// 0.5 for every class.
    Iou50,
}

impl IouSet {
    /// Both sets.
    pub const ALL: [IouSet; 2] = [IouSet::Official, IouSet::Iou50];

    /// The minimum overlap for `class`.
    pub fn min_overlap(self, class: &str) -> f64 {
        match self {
            IouSet::Official if class.eq_ignore_ascii_case("Car") => 0.7,
            _ => 0.5,
        }
    }
    /// `official` or `iou50`.
    pub fn name(self) -> &'static str {
        match self {
            IouSet::Official => "official",
            IouSet::Iou50 => "iou50",
        }
    }
}

/// Evaluation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// Classes to evaluate (KITTI names).
    pub classes: Vec<String>,
    /// DontCare handling.
    pub dontcare: DontCarePolicy,
    /// Score threshold of the precision / recall / F1 table (the model's default).
    pub score_threshold: f32,
    /// Per-class serving thresholds (the model's `defaults.class_scores`); a class not
    /// named uses [`Self::score_threshold`]. See [`Self::threshold`].
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub class_thresholds: BTreeMap<String, f32>,
    /// Evaluate only inside this region (LiDAR frame, x/y bounds): objects whose centre
    /// lies outside are ignored. `None` (the default): every labelled object counts, the
    /// official metric.
    #[serde(default)]
    pub region: Option<Region>,
    /// [`Fov::Camera`]: evaluate only inside the camera's field of view as well (objects
    /// whose centre lies outside it are ignored, see [`filter`]). Default [`Fov::All`].
    #[serde(default)]
    pub fov: Fov,
    /// Frame draws of the bootstrap intervals ([`bootstrap`]); 0, the default, computes
    /// none.
    #[serde(default)]
    pub bootstrap: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            classes: ["Car", "Pedestrian", "Cyclist"].map(String::from).to_vec(),
            dontcare: DontCarePolicy::Devkit,
            score_threshold: 0.5,
            class_thresholds: BTreeMap::new(),
            region: None,
            fov: Fov::All,
            bootstrap: 0,
        }
    }
}

impl EvalConfig {
    /// The score threshold of `class`: its own, else [`Self::score_threshold`].
    pub fn threshold(&self, class: &str) -> f32 {
        self.class_thresholds
            .iter()
            .find(|(c, _)| c.eq_ignore_ascii_case(class))
            .map_or(self.score_threshold, |(_, &t)| t)
    }
}

/// One AP result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApEntry {
    /// Class name.
    pub class: String,
    /// Overlap kind.
    pub metric: Metric,
    /// IoU set.
    pub iou_set: IouSet,
    /// The minimum overlap used.
    pub min_overlap: f64,
    /// Difficulty.
    pub difficulty: Difficulty,
    /// The curve and its APs.
    #[serde(flatten)]
    pub curve: Curve,
}

/// Recall-sampled BEV AP at IoU 0.5 for one class and difficulty, percent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampledAp {
    /// Class name.
    pub class: String,
    /// Difficulty.
    pub difficulty: Difficulty,
    /// AP over recall `i/40`, `i = 1..=40`; `None` without ground truth that counts.
    pub ap_r40: Option<f64>,
    /// AP over recall `0, 0.1, …, 1`.
    pub ap_r11: Option<f64>,
    /// Frame-bootstrap interval of `ap_r40` ([`bootstrap::sampled_ap_interval`]), when
    /// [`EvalConfig::bootstrap`] asked for one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval_r40: Option<bootstrap::Interval>,
}

/// One row of the precision / recall / F1 table (Table 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrfRow {
    /// Class name.
    pub class: String,
    /// Difficulty.
    pub difficulty: Difficulty,
    /// Overlap kind (BEV).
    pub metric: Metric,
    /// Minimum overlap (0.5).
    pub min_overlap: f64,
    /// Detections scoring below this were dropped.
    pub score_threshold: f32,
    /// True positives.
    pub tp: usize,
    /// False positives.
    pub fp: usize,
    /// False negatives.
    pub fn_: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
    /// Harmonic mean of precision and recall.
    pub f1: f64,
    /// AP|R11 (percent) at the same metric, overlap and difficulty, all scores.
    pub ap_r11: Option<f64>,
    /// AP|R40 (percent).
    pub ap_r40: Option<f64>,
}

/// How the detections were produced, for the comparison table.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RunInfo {
    /// Model (file or name) or prediction directory.
    pub model: String,
    /// Frames run through the detector (0 for a prediction directory).
    pub frames: usize,
    /// Frames per second over the run (BEV + inference + decode), `None` when not timed.
    pub fps: Option<f64>,
    /// Mean milliseconds a frame.
    pub mean_ms: Option<f64>,
}

/// Everything one evaluation produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Frames evaluated.
    pub frames: usize,
    /// Settings.
    pub config: EvalConfig,
    /// Whether the 2D image metric (and AOS) was computed.
    pub has_2d: bool,
    /// Every class × metric × IoU set × difficulty.
    pub entries: Vec<ApEntry>,
    /// Table 4.1: BEV, IoU 0.5, at the score threshold, per class and difficulty.
    pub table41: Vec<PrfRow>,
    /// False positives per frame at the score threshold, per class and in total
    /// ([`fp::fp_per_frame`]); empty in reports written before it existed.
    #[serde(default)]
    pub fp_per_frame: Vec<FpRow>,
    /// BEV AP at IoU 0.5 with the recall points sampled from the curve itself
    /// ([`sampled::sampled_ap`]), per class and difficulty: the AP to read on small sets,
    /// where the devkit's threshold sampling caps it. Empty in older reports.
    #[serde(default)]
    pub sampled: Vec<SampledAp>,
    /// The operating point ([`operating::rows`]): per class and slice (all, distance
    /// bands, headings) at the class's serving threshold. Empty in older reports.
    #[serde(default)]
    pub operating: Vec<operating::OpRow>,
    /// Where the detections came from.
    pub run: RunInfo,
}

impl EvalReport {
    /// The recall-sampled BEV AP@0.5 of one class and difficulty.
    pub fn sampled(&self, class: &str, difficulty: Difficulty) -> Option<&SampledAp> {
        self.sampled
            .iter()
            .find(|r| r.class.eq_ignore_ascii_case(class) && r.difficulty == difficulty)
    }

    /// The operating-point row of one class and slice ([`operating::Slice::name`]).
    pub fn operating(&self, class: &str, slice: &str) -> Option<&operating::OpRow> {
        self.operating
            .iter()
            .find(|r| r.class.eq_ignore_ascii_case(class) && r.slice == slice)
    }

    /// The entry for one class, metric, IoU set and difficulty.
    pub fn entry(
        &self,
        class: &str,
        metric: Metric,
        iou_set: IouSet,
        difficulty: Difficulty,
    ) -> Option<&ApEntry> {
        self.entries.iter().find(|e| {
            e.class.eq_ignore_ascii_case(class)
                && e.metric == metric
                && e.iou_set == iou_set
                && e.difficulty == difficulty
        })
    }

    /// AP|R40 (percent) of one entry, if present and defined.
    pub fn ap_r40(&self, class: &str, metric: Metric, iou: IouSet, d: Difficulty) -> Option<f64> {
        self.entry(class, metric, iou, d)
            .and_then(|e| e.curve.ap_r40)
    }

    /// False positives per frame of `class` (or [`fp::ALL_CLASSES`]), if reported.
    pub fn fp_per_frame(&self, class: &str) -> Option<&FpRow> {
        self.fp_per_frame
            .iter()
            .find(|r| r.class.eq_ignore_ascii_case(class))
    }

    /// AP|R11 (percent) of one entry, if present and defined.
    pub fn ap_r11(&self, class: &str, metric: Metric, iou: IouSet, d: Difficulty) -> Option<f64> {
        self.entry(class, metric, iou, d)
            .and_then(|e| e.curve.ap_r11)
    }
}

/// Whether any detection carries a usable 2D image box.
fn detections_have_2d(frames: &[Frame]) -> bool {
    frames
        .iter()
        .flat_map(|f| &f.det)
        .any(|d| d.bbox[2] > d.bbox[0] && d.bbox[3] > d.bbox[1])
}

/// Runs the whole evaluation over `frames`.
pub fn evaluate(frames: Vec<Frame>, config: &EvalConfig, run: RunInfo) -> EvalReport {
    let has_2d = detections_have_2d(&frames);
    let aos = has_2d
        && frames
            .iter()
            .flat_map(|f| &f.det)
            .all(|d| d.alpha.is_finite() && d.alpha != -10.0);
    let n = frames.len();
    let region = config.region.as_ref();
    let prepared: Vec<PreparedFrame> = frames
        .into_iter()
        .map(|f| PreparedFrame::with_filters(f, region, config.fov))
        .collect();
    let metrics: Vec<Metric> = Metric::ALL
        .into_iter()
        .filter(|m| has_2d || *m != Metric::Image)
        .collect();
    let mut entries = Vec::new();
    for class in &config.classes {
        for &metric in &metrics {
            for iou_set in IouSet::ALL {
                for difficulty in Difficulty::ALL {
                    let q = Query {
                        class,
                        metric,
                        difficulty,
                        min_overlap: iou_set.min_overlap(class),
                        dontcare: config.dontcare,
                    };
                    let curve = kitti_ap::eval_class(&prepared, &q, aos && metric == Metric::Image);
                    entries.push(ApEntry {
                        class: class.clone(),
                        metric,
                        iou_set,
                        min_overlap: q.min_overlap,
                        difficulty,
                        curve,
                    });
                }
            }
        }
    }
    let mut report = EvalReport {
        frames: n,
        config: config.clone(),
        has_2d,
        entries,
        table41: Vec::new(),
        fp_per_frame: fp::fp_per_frame(
            &prepared,
            &config.classes,
            |c| config.threshold(c),
            config.bootstrap,
        ),
        sampled: Vec::new(),
        operating: operating::rows(
            &prepared,
            &config.classes,
            |c| config.threshold(c),
            config.bootstrap,
        ),
        run,
    };
    for class in &config.classes {
        for difficulty in Difficulty::ALL {
            let q = Query {
                class,
                metric: Metric::Bev,
                difficulty,
                min_overlap: 0.5,
                dontcare: config.dontcare,
            };
            let s = kitti_ap::counts_at(&prepared, &q, config.threshold(class) as f64);
            let precision = ratio(s.tp, s.tp + s.fp);
            let recall = ratio(s.tp, s.tp + s.fn_);
            let f1 = if precision + recall > 0.0 {
                2.0 * precision * recall / (precision + recall)
            } else {
                0.0
            };
            let curves = sampled::FrameCurves::new(&prepared, &q);
            let sampled = curves.ap(0..curves.len());
            report.sampled.push(SampledAp {
                class: class.clone(),
                difficulty,
                ap_r40: sampled.map(|(r40, _)| r40),
                ap_r11: sampled.map(|(_, r11)| r11),
                interval_r40: bootstrap::sampled_ap_interval(&curves, config.bootstrap),
            });
            let e = report.entry(class, Metric::Bev, IouSet::Iou50, difficulty);
            let (ap_r11, ap_r40) = e.map_or((None, None), |e| (e.curve.ap_r11, e.curve.ap_r40));
            report.table41.push(PrfRow {
                class: class.clone(),
                difficulty,
                metric: Metric::Bev,
                min_overlap: 0.5,
                score_threshold: config.threshold(class),
                tp: s.tp,
                fp: s.fp,
                fn_: s.fn_,
                precision,
                recall,
                f1,
                ap_r11,
                ap_r40,
            });
        }
    }
    report
}

fn ratio(a: usize, b: usize) -> f64 {
    if b > 0 { a as f64 / b as f64 } else { 0.0 }
}

/// Writes `eval.md`, `eval.json` and the PR-curve PNGs into `dir` (created if needed);
/// `compare` adds rows from earlier reports to the comparison table. Returns the paths.
pub fn write_outputs(
    report: &EvalReport,
    compare: &[EvalReport],
    dir: &Path,
) -> Result<Vec<PathBuf>, EvalError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| EvalError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut written = Vec::new();
    let md = dir.join("eval.md");
    std::fs::write(&md, tables::markdown(report, compare)).map_err(io(&md))?;
    written.push(md);
    let json = dir.join("eval.json");
    std::fs::write(&json, tables::json(report)).map_err(io(&json))?;
    written.push(json);
    for (name, png) in plot::pr_curves(report) {
        let path = dir.join(name);
        std::fs::write(&path, png).map_err(io(&path))?;
        written.push(path);
    }
    Ok(written)
}
