//! Ground truth and detections for [`super::evaluate`], from a KITTI-format directory.
//!
//! - [`load_prediction_dir`]: one KITTI label file with scores per frame id
//!   (`<dir>/<id>.txt`); a missing file means no detections (counted). A detection
//!   without a usable 2D box (all zeros, as some LiDAR tools write) gets the projection
//!   of its 3D box, since the official metric drops detections lower than the
//!   difficulty's minimum 2D height.
//! - [`run_detector`]: a detector closure on every velodyne frame, timed, its boxes
//!   turned into KITTI labels with the frame's calibration
//!   ([`crate::kitti::box_to_label`]) by [`detector_frame`], which the trainer's
//!   validation shares.
//!
//! Both attach each object's LiDAR-frame centre (from the frame's calibration) for the
//! region filter ([`super::EvalConfig::region`]) and whether it lies inside the camera's
//! field of view (from the calibration and [`image_size`]) for the FOV filter
//! ([`super::EvalConfig::fov`]); [`load_prediction_dir`] leaves both out for a frame
//! without a calibration file.

use super::{EvalError, Frame, RunInfo};
use crate::erpn::Detection3d;
use crate::kitti::{self, Calib, CameraFov, Dataset, Label};
use crate::pointcloud::{self, Point};
use crate::synth::Levelling;
use std::path::Path;
use std::time::Instant;

/// KITTI's usual image size, used when a frame has no readable image.
pub const DEFAULT_IMAGE_SIZE: (u32, u32) = (1242, 375);

/// The size of frame `id`'s camera image from its PNG header, or
/// [`DEFAULT_IMAGE_SIZE`] when there is none.
pub fn image_size(ds: &Dataset, id: &str) -> (u32, u32) {
    ds.image_size(id).unwrap_or(DEFAULT_IMAGE_SIZE)
}

/// True when the label's 2D box has a positive area.
pub fn has_bbox(l: &Label) -> bool {
    l.bbox[2] > l.bbox[0] && l.bbox[3] > l.bbox[1]
}

/// Detections as KITTI label lines (with scores) in the camera frame of `calib`.
pub fn detections_to_labels(
    dets: &[Detection3d],
    calib: &Calib,
    image_size: (u32, u32),
) -> Vec<Label> {
    dets.iter()
        .map(|d| kitti::box_to_label(&d.box3d, &d.class, Some(d.score), calib, image_size))
        .collect()
}

/// One frame of a detector run: frame `id`'s ground truth paired with `dets` (LiDAR
/// frame), turned into KITTI label lines with the frame's calibration and image size
/// ([`detections_to_labels`]), every object with its LiDAR-frame centre and camera-FOV
/// flag ([`frame_with_calib`]). Returns the frame for the metric and the detection labels
/// (to write as a prediction file). [`run_detector`] builds every frame with it; the
/// trainer's validation builds its frames with the same [`scored_frame`], so both score
/// the same conversion.
pub fn detector_frame(
    ds: &Dataset,
    id: &str,
    dets: &[Detection3d],
) -> Result<(Frame, Vec<Label>), EvalError> {
    let gt = ground_truth(ds, id)?;
    let calib = ds.calib(id)?;
    Ok(scored_frame(&gt, dets, &calib, image_size(ds, id)))
}

/// Ground truth `gt` (camera-frame labels) paired with `dets` (LiDAR frame) turned into
/// label lines with `calib` and `image_size`: the frame for the metric and the detection
/// labels ([`detector_frame`] for a dataset's frame).
pub fn scored_frame(
    gt: &[Label],
    dets: &[Detection3d],
    calib: &Calib,
    image_size: (u32, u32),
) -> (Frame, Vec<Label>) {
    let det = detections_to_labels(dets, calib, image_size);
    (frame_with_calib(gt, &det, calib, image_size), det)
}

/// Ground truth and detections of one frame with everything the filters test: each
/// object's LiDAR-frame centre ([`Frame::from_labels_calib`]) and whether it lies inside
/// the field of view of the camera of `calib` for an image of `image_size`
/// ([`Frame::with_camera_fov`]).
pub fn frame_with_calib(
    gt: &[Label],
    det: &[Label],
    calib: &Calib,
    image_size: (u32, u32),
) -> Frame {
    Frame::from_labels_calib(gt, det, calib).with_camera_fov(&CameraFov::new(calib, image_size))
}

/// Predictions read from a directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Predictions {
    /// One frame per dataset id, in order.
    pub frames: Vec<Frame>,
    /// Ids without a prediction file (evaluated as no detections).
    pub missing: Vec<String>,
    /// Detections whose 2D box was filled in from their 3D box.
    pub projected: usize,
}

/// Ground truth of frame `id`.
pub fn ground_truth(ds: &Dataset, id: &str) -> Result<Vec<Label>, EvalError> {
    Ok(ds.labels(id)?)
}

/// Reads `<dir>/<id>.txt` for every id of the dataset and its ground truth.
pub fn load_prediction_dir(ds: &Dataset, dir: &Path) -> Result<Predictions, EvalError> {
    if ds.ids.is_empty() {
        return Err(EvalError::Empty);
    }
    let mut out = Predictions {
        frames: Vec::with_capacity(ds.ids.len()),
        missing: Vec::new(),
        projected: 0,
    };
    for id in &ds.ids {
        let gt = ground_truth(ds, id)?;
        let path = dir.join(format!("{id}.txt"));
        let mut det = if path.exists() {
            kitti::load_labels(&path)?
        } else {
            out.missing.push(id.clone());
            Vec::new()
        };
        if let Some(line) = det.iter().position(|d| d.score.is_none()) {
            return Err(EvalError::MissingScore {
                path,
                line: line + 1,
            });
        }
        let needs_calib = det.iter().any(|d| !has_bbox(d));
        let calib = if needs_calib || ds.calib_path(id).exists() {
            Some(ds.calib(id)?)
        } else {
            None
        };
        let size = image_size(ds, id);
        if let Some(calib) = calib.as_ref().filter(|_| needs_calib) {
            for d in det.iter_mut().filter(|d| !has_bbox(d)) {
                let b = kitti::label_to_box(d, calib);
                d.bbox = kitti::box_to_label(&b, &d.kind, d.score, calib, size).bbox;
                out.projected += 1;
            }
        }
        out.frames.push(match &calib {
            Some(calib) => frame_with_calib(&gt, &det, calib, size),
            None => Frame::from_labels(&gt, &det),
        });
    }
    Ok(out)
}

/// What [`run_detector`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorRun {
    /// Ground truth and detections, one frame per dataset id.
    pub frames: Vec<Frame>,
    /// Timing (`model` left empty for the caller to fill).
    pub run: RunInfo,
    /// The detections as KITTI label lines, per frame (to write as a prediction dir).
    pub labels: Vec<Vec<Label>>,
}

/// Runs `detect` on every velodyne frame of the dataset and pairs its detections
/// (as KITTI labels) with the ground truth. Only the detector call is timed; the first
/// frame is a warm-up and not timed when there are more than one. With `level` (a
/// pole-mounted data set), each frame is levelled and raised as a served pole sensor's
/// is, and the boxes found are lowered back to the labels' frame.
pub fn run_detector<F, E>(
    ds: &Dataset,
    level: Option<&Levelling>,
    mut detect: F,
) -> Result<DetectorRun, EvalError>
where
    F: FnMut(&[Point]) -> Result<Vec<Detection3d>, E>,
    E: std::fmt::Display,
{
    if ds.ids.is_empty() {
        return Err(EvalError::Empty);
    }
    let mut frames = Vec::with_capacity(ds.ids.len());
    let mut labels = Vec::with_capacity(ds.ids.len());
    let mut timed = 0usize;
    let mut seconds = 0.0f64;
    for (k, id) in ds.ids.iter().enumerate() {
        let vpath = ds.velodyne_path(id);
        let mut points = pointcloud::read_bin(&vpath).map_err(|e| EvalError::Points {
            path: vpath.clone(),
            message: e.to_string(),
        })?;
        if let Some(level) = level {
            level
                .apply(id, &mut points)
                .map_err(|e| EvalError::Points {
                    path: vpath.clone(),
                    message: e.to_string(),
                })?;
        }
        let start = Instant::now();
        let mut dets = detect(&points).map_err(|e| EvalError::Detector {
            id: id.clone(),
            message: e.to_string(),
        })?;
        let dt = start.elapsed().as_secs_f64();
        if let Some(level) = level {
            for d in &mut dets {
                d.box3d.z = level.label_z(d.box3d.z);
            }
        }
        if k > 0 || ds.ids.len() == 1 {
            timed += 1;
            seconds += dt;
        }
        let (frame, det) = detector_frame(ds, id, &dets)?;
        frames.push(frame);
        labels.push(det);
    }
    let run = RunInfo {
        model: String::new(),
        frames: timed,
        fps: (seconds > 0.0).then(|| timed as f64 / seconds),
        mean_ms: (timed > 0).then(|| seconds * 1000.0 / timed as f64),
    };
    Ok(DetectorRun {
        frames,
        run,
        labels,
    })
}
