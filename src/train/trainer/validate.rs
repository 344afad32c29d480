//! Validation: the model (in eval mode, no autodiff) on a split, decoded with the server's
//! own [`erpn::postprocess`], its detections turned into KITTI label lines exactly as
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
use crate::erpn::{self, DecodeParams, HeadView};
use crate::eval::{
    self, Difficulty, DontCarePolicy, Frame, IouSet, Metric, PreparedFrame, Query, kitti_ap,
};
use crate::kitti::CameraFov;
use crate::model::{ModelMeta, Region};
use crate::train::data::{FovMode, FrameSource, Loader, LoaderConfig, Mix};
use crate::train::net::ComplexYolo;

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
    /// Frames per forward pass.
    pub batch_size: usize,
    /// Loader threads.
    pub workers: usize,
    /// At most this many frames (0: all).
    pub max_frames: usize,
    /// Decode score threshold: detections below it do not enter the AP.
    pub score: f32,
}

/// Validation results; every AP is a fraction in 0..1.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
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
    /// False positives per frame at the model's default score ([`fp_per_frame`]), when
    /// computed.
    pub fp_per_frame: Option<f32>,
}

/// Runs `model` over `source` (at most `opts.max_frames` frames) and scores its detections
/// with [`METRIC`] ([`score`]).
pub fn evaluate(
    model: &ComplexYolo,
    meta: &ModelMeta,
    source: Arc<FrameSource>,
    opts: &EvalOptions,
) -> Result<EvalReport, TrainError> {
    let device = Device::flex();
    let mut cfg = LoaderConfig::eval(opts.batch_size.max(1), opts.workers.max(1));
    cfg.ignore_iou = None;
    let limit = if opts.max_frames == 0 {
        usize::MAX
    } else {
        opts.max_frames
    };
    let params = DecodeParams {
        score: opts.score,
        nms_iou: meta.defaults.nms_iou,
        max_detections: meta.defaults.max_detections,
    };
    let mut frames: Vec<Frame> = Vec::new();
    let mix = Arc::new(Mix::single(source.clone()));
    for batch in Loader::new(mix, &cfg, 0) {
        if frames.len() >= limit {
            break;
        }
        let batch = batch?;
        let n = batch.len();
        let dims = [n, 3, meta.bev.rows, meta.bev.cols];
        let input = Tensor::<4>::from_data(TensorData::new(batch.input.clone(), dims), &device);
        let outputs: Vec<(Vec<f32>, [usize; 4])> = model
            .forward(input)
            .into_iter()
            .map(|t| {
                let dims = t.dims();
                let v = t
                    .into_data()
                    .convert::<f32>()
                    .try_to_vec::<f32>()
                    .unwrap_or_default();
                (v, dims)
            })
            .collect();
        for (item, id) in batch.ids.iter().enumerate() {
            if frames.len() >= limit {
                break;
            }
            let views: Vec<HeadView> = outputs
                .iter()
                // The network answers every item of its batch.
                .filter_map(|(v, dims)| HeadView::of_batch(v, *dims, item))
                .collect();
            let dets = erpn::postprocess(meta, &views, &params);
            let (mut frame, _) = eval::data::detector_frame(source.dataset(), id, &dets)?;
            if source.fov() == FovMode::Camera {
                let ds = source.dataset();
                let calib = ds.calib(id).map_err(eval::EvalError::from)?;
                let fov = CameraFov::new(&calib, eval::data::image_size(ds, id));
                keep_in_view(&mut frame, &fov);
            }
            frames.push(frame);
        }
    }
    let mut report = score(&meta.class_names(), frames.clone(), Some(&meta.bev.region));
    report.fp_per_frame = Some(fp_per_frame(
        &meta.class_names(),
        frames,
        Some(&meta.bev.region),
        meta.defaults.score,
    ));
    Ok(report)
}

/// Drops the detections (and any ground truth but `DontCare`) whose LiDAR-frame centre
/// lies outside the camera's view: outside it a real frame is not labelled, so a
/// detection there is neither right nor wrong.
pub fn keep_in_view(frame: &mut Frame, fov: &CameraFov) {
    let seen = |o: &eval::Object| o.lidar_xy.is_none_or(|[x, y]| fov.contains_bev(x, y));
    frame.det.retain(seen);
    frame
        .gt
        .retain(|o| o.kind.eq_ignore_ascii_case("DontCare") || seen(o));
}

/// False positives per frame over `classes` at `score`: detections at or above it that
/// match no ground truth of their class at BEV IoU 0.5 (Moderate; detections on ignored
/// ground truth, neighbouring classes and `DontCare` do not count), divided by the frames.
pub fn fp_per_frame(
    classes: &[&str],
    frames: Vec<Frame>,
    region: Option<&Region>,
    score: f32,
) -> f32 {
    let n = frames.len().max(1);
    let prepared: Vec<PreparedFrame> = frames
        .into_iter()
        .map(|f| PreparedFrame::with_region(f, region))
        .collect();
    let fp: usize = classes
        .iter()
        .map(|class| {
            let q = Query {
                class,
                metric: Metric::Bev,
                difficulty: Difficulty::Moderate,
                min_overlap: 0.5,
                dontcare: DontCarePolicy::Devkit,
            };
            kitti_ap::counts_at(&prepared, &q, f64::from(score)).fp
        })
        .sum();
    fp as f32 / n as f32
}

/// Scores `frames` (ground truth and detections as KITTI labels, see
/// [`eval::data::detector_frame`]) with [`METRIC`] for each of `classes`, plus AP|R11;
/// objects whose LiDAR-frame centre lies outside `region` are ignored (`None`: every
/// object counts, the official metric).
pub fn score(classes: &[&str], frames: Vec<Frame>, region: Option<&Region>) -> EvalReport {
    let n = frames.len();
    let detections = frames.iter().map(|f| f.det.len()).sum();
    let prepared: Vec<PreparedFrame> = frames
        .into_iter()
        .map(|f| PreparedFrame::with_region(f, region))
        .collect();
    let (mut ap, mut ap_r11) = (Vec::new(), Vec::new());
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
    }
    EvalReport {
        map: mean(&ap),
        map_r11: mean(&ap_r11),
        ap,
        ap_r11,
        frames: n,
        detections,
        fp_per_frame: None,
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
    use crate::kitti;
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
        let ds = src.dataset();
        let mut k = 0;
        ds.ids
            .iter()
            .map(|id| {
                let calib = ds.calib(id).unwrap();
                let dets: Vec<Detection3d> = ds
                    .labels(id)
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
                eval::data::detector_frame(ds, id, &dets).unwrap().0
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
        let r = score(&classes, copies, region);
        assert_eq!(r.frames, 246);
        assert!(r.detections >= 41 * 8, "{r:?}");
        assert_eq!(r.ap, vec![Some(1.0), Some(1.0), None], "{r:?}");
        assert_eq!(r.ap_r11, vec![Some(1.0), Some(1.0), None], "{r:?}");
        assert_eq!((r.map, r.map_r11), (Some(1.0), Some(1.0)));

        // The frames once: 3 cars give 3 thresholds, precision [1, 1, 1, 0, …], so the
        // devkit's rule keeps perfect detections at R40 2/40 and R11 1/11.
        let once = score(&classes, frames, region);
        let close = |a: Option<f32>, b: f32| a.is_some_and(|a| (a - b).abs() < 1e-6);
        assert!(close(once.ap[0], 2.0 / 40.0), "{once:?}");
        assert!(close(once.ap_r11[0], 1.0 / 11.0), "{once:?}");
        assert!(close(once.ap[1], 1.0 / 40.0), "{once:?}");

        // No car fed back: every car is missed, AP 0 (not undefined); the rest stays 1.
        let no_cars = gt_as_detections(&src, &meta, |c| c != 0);
        let r = score(
            &classes,
            (0..41).flat_map(|_| no_cars.clone()).collect(),
            region,
        );
        assert_eq!(r.ap, vec![Some(0.0), Some(1.0), None], "{r:?}");
        assert_eq!(r.map, Some(0.5));
    }

    #[test]
    fn detections_outside_the_camera_view_are_neither_right_nor_wrong() {
        let meta = NetConfig::new(256, 512).meta(Default::default());
        let src = FrameSource::open(Path::new(KITTI), None, &meta).unwrap();
        let ds = src.dataset();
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
        let (mut frame, _) = eval::data::detector_frame(ds, id, &dets).unwrap();
        let fov = CameraFov::new(&calib, eval::data::image_size(ds, id));
        keep_in_view(&mut frame, &fov);
        assert_eq!(frame.det.len(), 1, "only the one in view stays");
        // The labelled car and the DontCare boxes stay.
        assert!(frame.gt.iter().any(|o| o.kind == "Car"));
        let classes = meta.class_names();
        let fp = fp_per_frame(&classes, vec![frame], Some(&meta.bev.region), 0.5);
        assert_eq!(fp, 1.0);
    }

    #[test]
    fn a_class_without_ground_truth_has_no_ap() {
        let r = score(&["Car", "Tram"], vec![Frame::default(); 3], None);
        assert_eq!(r.ap, vec![None, None]);
        assert_eq!((r.map, r.frames, r.detections), (None, 3, 0));
    }
}
