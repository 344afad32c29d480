//! Validation: the model (in eval mode, no autodiff) on a split, run as a [`Backend`]
//! ([`NetBackend`]) through the server's own [`Detector`] (BEV encoder, E-RPN decode,
//! NMS), its detections turned into KITTI label lines exactly as
//! `cyolo eval --model` turns them ([`eval::data::detector_frame`]), and scored with the
//! official KITTI metric of [`crate::eval`] ([`kitti_ap::eval_class`]): [`METRIC`], i.e.
//! BEV AP at IoU 0.5 for every class ([`IouSet::Iou50`]), Moderate difficulty, AP|R40, with
//! AP|R11 alongside, inside the model's BEV region: the ground truth is the split's label
//! files (as `cyolo eval` reads them), and ground truth and detections whose LiDAR-frame
//! centre lies outside `meta.bev.region` are ignored ([`EvalConfig::region`], as
//! `cyolo eval --region model`), so objects the model cannot see do not cap the AP.
//!
//! [`EvalConfig::region`]: crate::eval::EvalConfig::region
//!
//! Units: the eval module reports percent (0..100); every AP here is a fraction in 0..1.
//! The devkit's threshold rule applies: a class with fewer than about 40 ground-truth
//! objects that count at Moderate cannot reach 1 even with perfect detections (see
//! [`kitti_ap`]).

use std::sync::Arc;

use burn::tensor::{Device, Tensor, TensorData};

use super::TrainError;
use crate::engine::backend::{check_input, declared_io};
use crate::engine::{Backend, BackendInfo, EngineError, HeadOutput};
use crate::eval::{
    self, Difficulty, DontCarePolicy, Fov, Frame, IouSet, Metric, PreparedFrame, Query, kitti_ap,
};
use crate::model::{ModelMeta, Region, Thresholds};
use crate::pipeline::Detector;
use crate::train::data::{FovMode, FrameSource};
use crate::train::net::ComplexYolo;
use ndarray::ArrayView4;

/// The validation metric, for logs and docs.
pub const METRIC: &str = "KITTI BEV AP@0.5, Moderate, R40, inside the BEV region";

/// Overlap kind of [`METRIC`].
pub const METRIC_KIND: Metric = Metric::Bev;
/// IoU set of [`METRIC`]: 0.5 for every class.
pub const IOU_SET: IouSet = IouSet::Iou50;
/// Difficulty of [`METRIC`].
pub const DIFFICULTY: Difficulty = Difficulty::Moderate;

/// How to validate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// At most this many frames (0: all).
    pub max_frames: usize,
    /// Decode score threshold: detections below it do not enter the AP.
    pub score: f32,
}

/// Validation results; every AP is a fraction in 0..1.
#[derive(Debug, Clone, PartialEq)]
pub struct ValReport {
    /// [`METRIC`] (AP|R40) per class, class order of the model; `None` where the frames
    /// hold no ground truth of the class that counts at Moderate.
    pub ap: Vec<Option<f32>>,
    /// Mean of `ap` over the classes that have a value.
    pub map: Option<f32>,
    /// The same with AP|R11 (the devkit's 11 recall points).
    pub ap_r11: Vec<Option<f32>>,
    /// Mean of `ap_r11` over the classes that have a value.
    pub map_r11: Option<f32>,
    /// Frames evaluated.
    pub frames: usize,
    /// Detections that entered the AP.
    pub detections: usize,
    /// False positives per frame at the model's default score (all classes,
    /// [`eval::fp::fp_per_frame`]), when computed.
    pub fp_per_frame: Option<f32>,
    /// [`METRIC`]'s AP with the recall points sampled from the curve
    /// ([`eval::sampled::sampled_ap`], R40), per class: not capped on small sets.
    pub sampled_ap: Vec<Option<f32>>,
}

/// The network being trained as an inference [`Backend`], so validation turns points into
/// boxes through the same [`Detector`] as `cyolo detect` and `cyolo eval`.
pub struct NetBackend<'a> {
    model: &'a ComplexYolo,
    info: BackendInfo,
    device: Device,
}

impl<'a> NetBackend<'a> {
    /// `model` (in eval mode) with `meta`'s contract, on Burn's CPU backend.
    pub fn new(model: &'a ComplexYolo, meta: &ModelMeta) -> Self {
        let (inputs, outputs) = declared_io(meta);
        NetBackend {
            model,
            info: BackendInfo {
                meta: meta.clone(),
                device: crate::engine::Device::Cpu,
                path: "burn:training".into(),
                inputs,
                outputs,
            },
            device: Device::flex(),
        }
    }
}

impl Backend for NetBackend<'_> {
    fn info(&self) -> &BackendInfo {
        &self.info
    }

    fn run(&mut self, input: ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError> {
        check_input(&self.info.meta, &input)?;
        let dims = input.dim();
        let data = TensorData::new(input.iter().copied().collect::<Vec<f32>>(), input.shape());
        let x = Tensor::<4>::from_data(data, &self.device);
        self.model
            .forward(x)
            .into_iter()
            .map(|t| {
                let [b, c, h, w] = t.dims();
                let v = t
                    .into_data()
                    .convert::<f32>()
                    .try_to_vec::<f32>()
                    .map_err(|e| EngineError::Inference(format!("{e:?}")))?;
                HeadOutput::from_shape_vec((b, c, h, w), v)
                    .map_err(|e| EngineError::Inference(format!("head for input {dims:?}: {e}")))
            })
            .collect()
    }
}

/// Frame `index` (id `id`) of `source` with detections `dets` (LiDAR frame) for the
/// metric: `cyolo eval`'s conversion ([`eval::data::scored_frame`]), read through the
/// source's layout (object or tracking, [`crate::train::data::Frames`]).
pub fn labelled_frame(
    source: &FrameSource,
    index: usize,
    id: &str,
    dets: &[crate::erpn::Detection3d],
) -> Result<Frame, TrainError> {
    let frames = source.frames();
    let frame_err = |path: std::path::PathBuf, e: crate::kitti::KittiError| {
        TrainError::Data(crate::train::data::DataError::Frame {
            id: id.to_string(),
            path,
            msg: e.to_string(),
        })
    };
    let gt = frames
        .labels(index)
        .map_err(|e| frame_err(frames.label_path(index), e))?;
    let calib = frames
        .calib(index)
        .map_err(|e| frame_err(frames.calib_path(index), e))?;
    let size = frames
        .image_size(index)
        .unwrap_or(eval::data::DEFAULT_IMAGE_SIZE);
    Ok(eval::data::scored_frame(&gt, dets, &calib, size).0)
}

/// Runs `model` over `source` (at most `opts.max_frames` frames, unaugmented) through a
/// [`Detector`] and scores its detections with [`METRIC`] ([`score`]).
pub fn evaluate(
    model: &ComplexYolo,
    meta: &ModelMeta,
    source: Arc<FrameSource>,
    opts: &EvalOptions,
) -> Result<ValReport, TrainError> {
    let limit = if opts.max_frames == 0 {
        usize::MAX
    } else {
        opts.max_frames
    };
    let params = Thresholds {
        score: opts.score,
        per_class: false,
        ..meta.defaults
    };
    let mut detector = Detector::new(NetBackend::new(model, meta)).with_params(params);
    let mut frames: Vec<Frame> = Vec::new();
    for (index, id) in source.ids().iter().enumerate().take(limit) {
        let sample = source.load(index)?;
        let dets = detector.detect(&sample.points)?.detections;
        // The frame's objects carry their camera-view flag; whether it filters is
        // the source's view mode (below), as in `cyolo eval`.
        frames.push(labelled_frame(&source, index, id, &dets)?);
    }
    let fov = match source.fov() {
        FovMode::Camera => Fov::Camera,
        _ => Fov::All,
    };
    let region = Some(&meta.bev.region);
    let mut report = score(&meta.class_names(), frames.clone(), region, fov);
    let prepared: Vec<PreparedFrame> = frames
        .into_iter()
        .map(|f| PreparedFrame::with_filters(f, region, fov))
        .collect();
    let classes: Vec<String> = meta.class_names().iter().map(|c| c.to_string()).collect();
    report.fp_per_frame = eval::fp::fp_per_frame(&prepared, &classes, |c| meta.default_score(c), 0)
        .iter()
        .find(|r| r.class == eval::fp::ALL_CLASSES)
        .map(|r| r.fp_per_frame as f32);
    Ok(report)
}

/// Scores `frames` (ground truth and detections as KITTI labels, see
/// [`eval::data::detector_frame`]) with [`METRIC`] for each of `classes`, plus AP|R11 and
/// the recall-sampled AP; objects whose LiDAR-frame centre lies outside `region` (`None`:
/// every object counts, the official metric) or, with [`Fov::Camera`], outside the
/// camera's view are ignored — [`PreparedFrame::with_filters`], `cyolo eval`'s rule.
pub fn score(classes: &[&str], frames: Vec<Frame>, region: Option<&Region>, fov: Fov) -> ValReport {
    let n = frames.len();
    let detections = frames.iter().map(|f| f.det.len()).sum();
    let prepared: Vec<PreparedFrame> = frames
        .into_iter()
        .map(|f| PreparedFrame::with_filters(f, region, fov))
        .collect();
    let (mut ap, mut ap_r11, mut sampled_ap) = (Vec::new(), Vec::new(), Vec::new());
    for class in classes {
        let q = Query {
            class,
            metric: METRIC_KIND,
            difficulty: DIFFICULTY,
            min_overlap: IOU_SET.min_overlap(class),
            dontcare: DontCarePolicy::Devkit,
        };
        let curve = kitti_ap::eval_class(&prepared, &q, false);
        let fraction = |percent: Option<f64>| percent.map(|p| (p / 100.0) as f32);
        ap.push(fraction(curve.ap_r40));
        ap_r11.push(fraction(curve.ap_r11));
        sampled_ap.push(fraction(eval::sampled::sampled_ap(&prepared, &q).0));
    }
    ValReport {
        map: mean(&ap),
        map_r11: mean(&ap_r11),
        ap,
        ap_r11,
        frames: n,
        detections,
        fp_per_frame: None,
        sampled_ap,
    }
}

/// Mean over the classes that have a value.
fn mean(ap: &[Option<f32>]) -> Option<f32> {
    let v: Vec<f32> = ap.iter().flatten().copied().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f32>() / v.len() as f32)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::erpn::Detection3d;
    use crate::kitti::{self, CameraFov};
    use crate::train::data::class_index;
    use crate::train::net::NetConfig;

    const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti");

    /// The real KITTI frames' ground truth of the model's classes as LiDAR-frame
    /// detections (what the decoder emits), scores falling from 1 in label order; `keep`
    /// picks the classes fed back.
    fn gt_as_detections(
        src: &FrameSource,
        meta: &ModelMeta,
        keep: impl Fn(usize) -> bool,
    ) -> Vec<Frame> {
        let frames = src.frames();
        let mut k = 0;
        src.ids()
            .iter()
            .enumerate()
            .map(|(index, id)| {
                let calib = frames.calib(index).unwrap();
                let dets: Vec<Detection3d> = frames
                    .labels(index)
                    .unwrap()
                    .iter()
                    .filter_map(|l| {
                        let class = class_index(meta, &l.kind).filter(|&c| keep(c))?;
                        let b = kitti::label_to_box(l, &calib);
                        k += 1;
                        Some(Detection3d::from_box3d(
                            meta.classes[class].name.clone(),
                            1.0 - k as f32 * 1e-3,
                            &b,
                        ))
                    })
                    .collect();
                labelled_frame(src, index, id, &dets).unwrap()
            })
            .collect()
    }

    #[test]
    fn ground_truth_fed_back_scores_one_with_the_kitti_metric() {
        let meta = NetConfig::new(256, 512).meta(Default::default());
        let classes = meta.class_names();
        let region = Some(&meta.bev.region);
        // The first six real frames (the counts below are theirs).
        let dir = tempfile::tempdir().unwrap();
        let split = dir.path().join("six.txt");
        std::fs::write(&split, "000000\n000001\n000002\n000003\n000004\n000005\n").unwrap();
        let src = FrameSource::open(Path::new(KITTI), split.to_str(), &meta).unwrap();
        let frames = gt_as_detections(&src, &meta, |_| true);
        assert_eq!(frames.len(), 6);

        // Moderate ground truth of the 6 frames: 3 cars (two more are under 25 px and
        // ignored), 2 pedestrians, no cyclist (the one there is occluded: ignored). 41
        // copies of the frames give each class at least 41 objects, so the devkit's 41
        // thresholds exist and perfect detections score exactly 1 (the eval module's
        // 100 %) at R40 and R11; a class without Moderate ground truth has no AP.
        let copies: Vec<Frame> = (0..41).flat_map(|_| frames.clone()).collect();
        let r = score(&classes, copies, region, Fov::All);
        assert_eq!(r.frames, 246);
        assert!(r.detections >= 41 * 8, "{r:?}");
        assert_eq!(r.ap, vec![Some(1.0), Some(1.0), None], "{r:?}");
        assert_eq!(r.ap_r11, vec![Some(1.0), Some(1.0), None], "{r:?}");
        assert_eq!((r.map, r.map_r11), (Some(1.0), Some(1.0)));

        // The frames once: 3 cars give 3 thresholds, precision [1, 1, 1, 0, …], so the
        // devkit's rule keeps perfect detections at R40 2/40 and R11 1/11.
        let once = score(&classes, frames, region, Fov::All);
        let close = |a: Option<f32>, b: f32| a.is_some_and(|a| (a - b).abs() < 1e-6);
        assert!(close(once.ap[0], 2.0 / 40.0), "{once:?}");
        // The recall-sampled AP is not capped: perfect detections score 1.
        assert!(close(once.sampled_ap[0], 1.0), "{once:?}");
        assert!(close(once.ap_r11[0], 1.0 / 11.0), "{once:?}");
        assert!(close(once.ap[1], 1.0 / 40.0), "{once:?}");

        // No car fed back: every car is missed, AP 0 (not undefined); the rest stays 1.
        let no_cars = gt_as_detections(&src, &meta, |c| c != 0);
        let r = score(
            &classes,
            (0..41).flat_map(|_| no_cars.clone()).collect(),
            region,
            Fov::All,
        );
        assert_eq!(r.ap, vec![Some(0.0), Some(1.0), None], "{r:?}");
        assert_eq!(r.map, Some(0.5));
    }

    #[test]
    fn detections_outside_the_camera_view_are_neither_right_nor_wrong() {
        let meta = NetConfig::new(256, 512).meta(Default::default());
        let ds = &kitti::Dataset::open(Path::new(KITTI), None).unwrap();
        let id = "000003";
        let calib = ds.calib(id).unwrap();
        let car = |x: f32, y: f32| {
            Detection3d::from_box3d(
                "Car".into(),
                0.9,
                &crate::geometry::Box3d {
                    x,
                    y,
                    z: -0.9,
                    l: 4.0,
                    w: 1.7,
                    h: 1.5,
                    yaw: 0.0,
                },
            )
        };
        // Beside the car (90° left) and 30° right, both inside the BEV region.
        let dets = vec![car(2.0, 20.0), car(20.0, -11.5)];
        let (frame, _) = eval::data::detector_frame(ds, id, &dets).unwrap();
        let fov = CameraFov::new(&calib, eval::data::image_size(ds, id));
        let in_view: Vec<bool> = frame.det.iter().map(|d| d.in_fov == Some(true)).collect();
        assert_eq!(in_view, [false, true], "only the second is in view");
        assert!(fov.contains_bev(20.0, -11.5) && !fov.contains_bev(2.0, 20.0));
        // Scored as `cyolo eval --fov camera` scores it: the car out of view is ignored,
        // the one in view is a false positive (the labelled car is elsewhere).
        let region = Some(&meta.bev.region);
        let classes: Vec<String> = meta.class_names().iter().map(|c| c.to_string()).collect();
        let fp = |fov: Fov| {
            let p = [PreparedFrame::with_filters(frame.clone(), region, fov)];
            eval::fp::fp_per_frame(&p, &classes, |_| 0.5, 0)[0].fp
        };
        assert_eq!((fp(Fov::Camera), fp(Fov::All)), (1, 2));
    }

    #[test]
    fn a_class_without_ground_truth_has_no_ap() {
        let r = score(&["Car", "Tram"], vec![Frame::default(); 3], None, Fov::All);
        assert_eq!(r.ap, vec![None, None]);
        assert_eq!((r.map, r.frames, r.detections), (None, 3, 0));
    }
}
