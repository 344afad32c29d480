//! The objects and frames the KITTI metric ([`super::kitti_ap`]) scores: ground truth and
//! detections from label lines, their 3D boxes in a z-up rotation of the camera frame
//! ([`camera_box`]), and a [`PreparedFrame`] holding each detection × ground-truth overlap
//! in every [`Metric`] (image boxes, rotated BEV boxes, 3D boxes) computed once, with the
//! objects the evaluation's filters ignore.

use crate::geometry::{Box3d, iou_3d, iou_bev};
use crate::kitti::{self, Calib, Label};
use serde::{Deserialize, Serialize};

/// Which overlap decides a match.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Metric {
    /// 2D image boxes (and AOS).
    #[serde(rename = "2d")]
    Image,
    /// Rotated boxes on the ground plane.
    Bev,
    /// Oriented 3D boxes.
    #[serde(rename = "3d")]
    Box3d,
}

impl Metric {
    /// Image, BEV, 3D.
    pub const ALL: [Metric; 3] = [Metric::Image, Metric::Bev, Metric::Box3d];

    /// `2d`, `bev`, `3d`.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Image => "2d",
            Metric::Bev => "bev",
            Metric::Box3d => "3d",
        }
    }
    pub(super) fn index(self) -> usize {
        self as usize
    }
}

/// One object as the metric sees it (ground truth or detection).
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// KITTI type (`Car`, `Van`, `DontCare`, …).
    pub kind: String,
    /// Truncation 0..1.
    pub truncated: f32,
    /// Occlusion level 0..3.
    pub occluded: u8,
    /// Observation angle (−10 when unknown).
    pub alpha: f32,
    /// 2D image box `[left, top, right, bottom]`, pixels.
    pub bbox: [f32; 4],
    /// The 3D box in the rotated camera frame of [`camera_box`].
    pub box3d: Box3d,
    /// Detection score (ground truth: 0).
    pub score: f32,
    /// Box centre `(x, y)` in the LiDAR frame, when the frame's calibration was known
    /// ([`Object::from_label_calib`]); the region filter tests it, and an object without
    /// it is never filtered out.
    pub lidar_xy: Option<[f32; 2]>,
    /// Whether that centre lies inside the camera's field of view, when the frame's
    /// calibration and image size were known ([`Object::with_camera_fov`]); the FOV filter
    /// tests it, and an object without it is never filtered out.
    pub in_fov: Option<bool>,
}

impl Object {
    /// From a KITTI label line (score 0 when it has none).
    pub fn from_label(l: &Label) -> Self {
        Object {
            kind: l.kind.clone(),
            truncated: l.truncated,
            occluded: l.occluded,
            alpha: l.alpha,
            bbox: l.bbox,
            box3d: camera_box(l),
            score: l.score.unwrap_or(0.0),
            lidar_xy: None,
            in_fov: None,
        }
    }

    /// From a KITTI label line and its frame's calibration, with the LiDAR-frame centre
    /// ([`kitti::label_to_box`]) for the region filter.
    pub fn from_label_calib(l: &Label, calib: &Calib) -> Self {
        let b = kitti::label_to_box(l, calib);
        Object {
            lidar_xy: Some([b.x, b.y]),
            ..Object::from_label(l)
        }
    }

    /// 2D box height in pixels.
    pub fn height(&self) -> f32 {
        (self.bbox[3] - self.bbox[1]).abs()
    }
}

/// A label's 3D box in the z-up frame `(x, y, z) = (z_cam, −x_cam, −y_cam)`: a rotation
/// of the rectified camera frame, so IoUs are those of the camera frame.
pub fn camera_box(l: &Label) -> Box3d {
    let [xc, yc, zc] = l.location;
    Box3d {
        x: zc,
        y: -xc,
        z: -yc + l.h / 2.0,
        l: l.l,
        w: l.w,
        h: l.h,
        yaw: -l.rotation_y - std::f32::consts::FRAC_PI_2,
    }
}

/// The ground truth and the detections of one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Ground-truth objects, DontCare included.
    pub gt: Vec<Object>,
    /// Detections, with scores.
    pub det: Vec<Object>,
}

impl Frame {
    /// From label lines.
    pub fn from_labels(gt: &[Label], det: &[Label]) -> Self {
        Frame {
            gt: gt.iter().map(Object::from_label).collect(),
            det: det.iter().map(Object::from_label).collect(),
        }
    }

    /// From label lines and the frame's calibration: every object carries its LiDAR-frame
    /// centre, so the region filter applies ([`PreparedFrame::with_filters`]; add the
    /// camera FOV with [`Frame::with_camera_fov`]).
    pub fn from_labels_calib(gt: &[Label], det: &[Label], calib: &Calib) -> Self {
        let with = |l: &Label| Object::from_label_calib(l, calib);
        Frame {
            gt: gt.iter().map(with).collect(),
            det: det.iter().map(with).collect(),
        }
    }
}

/// A frame with its detection × ground-truth overlaps computed once for every metric,
/// and which of its objects are ignored by the evaluation's filters (none without one).
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    frame: Frame,
    /// `overlaps[metric][j * gt.len() + i]` for detection `j`, ground truth `i`.
    overlaps: [Vec<f64>; 3],
    /// Per ground-truth object: rejected by a filter (ignored).
    gt_outside: Vec<bool>,
    /// Per detection: rejected by a filter (ignored).
    det_outside: Vec<bool>,
}

impl PreparedFrame {
    /// Computes the overlap matrices; every object counts (the official metric).
    pub fn new(frame: Frame) -> Self {
        Self::with_ignored(frame, |_| false)
    }

    /// As [`Self::new`], and the objects (ground truth and detections) for which
    /// `outside` is true are ignored (see the module docs). The evaluation's filters
    /// ([`Self::with_filters`]) are built on it.
    pub fn with_ignored(frame: Frame, outside: impl Fn(&Object) -> bool) -> Self {
        let (nd, ng) = (frame.det.len(), frame.gt.len());
        let mut overlaps = [
            Vec::with_capacity(nd * ng),
            Vec::with_capacity(nd * ng),
            Vec::with_capacity(nd * ng),
        ];
        for d in &frame.det {
            for g in &frame.gt {
                let dontcare = g.kind.eq_ignore_ascii_case("DontCare");
                overlaps[0].push(image_overlap(&d.bbox, &g.bbox, Criterion::Union));
                if dontcare {
                    overlaps[1].push(0.0);
                    overlaps[2].push(0.0);
                } else {
                    overlaps[1].push(iou_bev(&d.box3d.bev(), &g.box3d.bev()) as f64);
                    overlaps[2].push(iou_3d(&d.box3d, &g.box3d) as f64);
                }
            }
        }
        let gt_outside = frame.gt.iter().map(&outside).collect();
        let det_outside = frame.det.iter().map(&outside).collect();
        PreparedFrame {
            frame,
            overlaps,
            gt_outside,
            det_outside,
        }
    }

    /// A copy that also ignores the ground truth for which `gt_outside` is true and the
    /// detections for which `det_outside` is, keeping the overlaps already computed: a
    /// slice of the set (a distance band, a heading) scored by the same rules.
    pub fn also_ignoring(
        &self,
        gt_outside: impl Fn(&Object) -> bool,
        det_outside: impl Fn(&Object) -> bool,
    ) -> PreparedFrame {
        let or = |objects: &[Object], was: &[bool], outside: &dyn Fn(&Object) -> bool| {
            objects
                .iter()
                .zip(was)
                .map(|(o, &w)| w || outside(o))
                .collect::<Vec<bool>>()
        };
        PreparedFrame {
            gt_outside: or(&self.frame.gt, &self.gt_outside, &gt_outside),
            det_outside: or(&self.frame.det, &self.det_outside, &det_outside),
            frame: self.frame.clone(),
            overlaps: self.overlaps.clone(),
        }
    }

    /// The frame.
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// Per ground-truth object: whether a filter rejected it (ignored).
    pub(super) fn gt_outside(&self) -> &[bool] {
        &self.gt_outside
    }

    /// Per detection: whether a filter rejected it (ignored).
    pub(super) fn det_outside(&self) -> &[bool] {
        &self.det_outside
    }

    /// The overlap of detection `det` and ground truth `gt` in `metric`.
    pub(super) fn overlap(&self, metric: Metric, det: usize, gt: usize) -> f64 {
        self.overlaps[metric.index()][det * self.frame.gt.len() + gt]
    }
}

/// Denominator of [`image_overlap`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criterion {
    /// Intersection over union.
    Union,
    /// Intersection over the first box's area (the devkit's DontCare rule).
    First,
}

/// Overlap of two image boxes `[left, top, right, bottom]`, as the devkit's
/// `imageBoxOverlap`: 0 when they do not intersect.
pub fn image_overlap(a: &[f32; 4], b: &[f32; 4], criterion: Criterion) -> f64 {
    let [a0, a1, a2, a3] = a.map(f64::from);
    let [b0, b1, b2, b3] = b.map(f64::from);
    let w = a2.min(b2) - a0.max(b0);
    let h = a3.min(b3) - a1.max(b1);
    if w <= 0.0 || h <= 0.0 {
        return 0.0;
    }
    let inter = w * h;
    let area_a = (a2 - a0) * (a3 - a1);
    let den = match criterion {
        Criterion::Union => area_a + (b2 - b0) * (b3 - b1) - inter,
        Criterion::First => area_a,
    };
    if den > 0.0 { inter / den } else { 0.0 }
}
