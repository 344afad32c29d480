//! Which objects the metric looks at: the devkit counts every labelled object; two
//! optional filters ignore ground truth and detections by where their LiDAR-frame centre
//! lies, the devkit's way of ignoring objects that fail the difficulty filter (neither
//! true positive, false positive nor false negative; see [`super::kitti_ap`]).
//!
//! - **Region** ([`super::EvalConfig::region`], e.g. the model's BEV region): centre
//!   ([`Object::lidar_xy`]) inside the region's x/y bounds. AP inside the detection range,
//!   as Complex-YOLO-style evaluations report it.
//! - **Camera field of view** ([`super::EvalConfig::fov`]): centre inside the horizontal
//!   extent of the left colour camera's image ([`CameraFov::contains_bev`], about ±40°
//!   around +x), recorded in [`Object::in_fov`]. KITTI labels exist only there; outside
//!   it a real scan has unlabelled cars, where a detection is neither a hit nor a miss.
//!
//! An object is kept when it passes both. An object whose centre (or FOV flag) is unknown,
//! because its frame had no calibration, is never filtered out. The trainer's validation
//! prepares its frames with [`PreparedFrame::with_filters`] too, so both use one rule.

use super::kitti_ap::{Frame, Object, PreparedFrame};
use crate::kitti::CameraFov;
use crate::model::Region;
use serde::{Deserialize, Serialize};

/// Whether the camera's field of view limits the objects that count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fov {
    /// Every direction counts (the devkit; right for data labelled all round).
    #[default]
    All,
    /// Only objects whose centre lies inside the camera image's horizontal extent
    /// (real KITTI scans, labelled inside the camera's view only).
    Camera,
}

impl Fov {
    /// `all` or `camera`.
    pub fn name(self) -> &'static str {
        match self {
            Fov::All => "all",
            Fov::Camera => "camera",
        }
    }
}

/// Whether the filters ignore `o`: its centre is known and outside `region`, or (with
/// [`Fov::Camera`]) its FOV flag is known and false.
pub fn is_outside(o: &Object, region: Option<&Region>, fov: Fov) -> bool {
    let out_of_region = match (region, o.lidar_xy) {
        (Some(r), Some([x, y])) => !r.contains_xy(x, y),
        _ => false,
    };
    let out_of_view = fov == Fov::Camera && o.in_fov == Some(false);
    out_of_region || out_of_view
}

impl Object {
    /// The object with [`Object::in_fov`] set from its LiDAR-frame centre
    /// ([`CameraFov::contains_bev`]); `None` when the centre is unknown.
    pub fn with_camera_fov(mut self, fov: &CameraFov) -> Self {
        self.in_fov = self.lidar_xy.map(|[x, y]| fov.contains_bev(x, y));
        self
    }
}

impl Frame {
    /// The frame with every object's [`Object::in_fov`] set ([`Object::with_camera_fov`]).
    pub fn with_camera_fov(mut self, fov: &CameraFov) -> Self {
        for o in self.gt.iter_mut().chain(self.det.iter_mut()) {
            o.in_fov = o.lidar_xy.map(|[x, y]| fov.contains_bev(x, y));
        }
        self
    }

    /// Whether some object lacks what the filters test (its LiDAR-frame centre or, for
    /// `fov` [`Fov::Camera`], its FOV flag), so they cannot apply to it.
    pub fn has_unfilterable(&self, fov: Fov) -> bool {
        self.gt
            .iter()
            .chain(&self.det)
            .any(|o| o.lidar_xy.is_none() || (fov == Fov::Camera && o.in_fov.is_none()))
    }
}

impl PreparedFrame {
    /// Prepares `frame` with both filters: objects outside `region` (when given) or, with
    /// [`Fov::Camera`], outside the camera's field of view are ignored ([`is_outside`]).
    /// `with_filters(frame, None, Fov::All)` is [`PreparedFrame::new`], the official metric.
    pub fn with_filters(frame: Frame, region: Option<&Region>, fov: Fov) -> Self {
        PreparedFrame::with_ignored(frame, |o| is_outside(o, region, fov))
    }

    /// [`Self::with_filters`] with the region only (every direction counts).
    pub fn with_region(frame: Frame, region: Option<&Region>) -> Self {
        Self::with_filters(frame, region, Fov::All)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::kitti_ap::{self, Difficulty, DontCarePolicy, Metric, Query};
    use crate::geometry::Box3d;
    use crate::kitti::{Calib, Label, box_to_label};

    const CALIB: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/kitti/training/calib/000000.txt"
    );

    /// A car at LiDAR `(x, y)` as a KITTI label of frame 000000's calibration.
    fn car_at(calib: &Calib, x: f32, y: f32, score: Option<f32>) -> Label {
        let b = Box3d {
            x,
            y,
            z: -0.9,
            l: 3.9,
            w: 1.6,
            h: 1.5,
            yaw: 0.0,
        };
        let mut l = box_to_label(&b, "Car", score, calib, (1242, 375));
        // A box behind or beside the camera projects to no usable 2D box: give it one,
        // so only the FOV filter decides.
        l.bbox = [500.0, 150.0, 600.0, 210.0];
        (l.truncated, l.occluded) = (0.0, 0);
        l
    }

    fn counts(frame: Frame, fov: Fov) -> (usize, usize, usize) {
        counts_of(PreparedFrame::with_filters(frame, None, fov))
    }

    fn counts_of(p: PreparedFrame) -> (usize, usize, usize) {
        let p = [p];
        let q = Query {
            class: "Car",
            metric: Metric::Bev,
            difficulty: Difficulty::Moderate,
            min_overlap: 0.5,
            dontcare: DontCarePolicy::Devkit,
        };
        let s = kitti_ap::counts_at(&p, &q, 0.5);
        (s.tp, s.fp, s.fn_)
    }

    #[test]
    fn objects_beside_and_behind_the_camera_are_ignored_in_camera_mode() {
        let calib = Calib::load(std::path::Path::new(CALIB)).unwrap();
        let fov = CameraFov::new(&calib, (1242, 375));
        // Ahead: found. Beside (90° left): a missed car. Behind: a lone detection.
        let gt = [
            car_at(&calib, 20.0, 0.0, None),
            car_at(&calib, 1.0, 15.0, None),
        ];
        let det = [
            car_at(&calib, 20.0, 0.0, Some(0.9)),
            car_at(&calib, -15.0, 0.0, Some(0.9)),
        ];
        let frame = Frame::from_labels_calib(&gt, &det, &calib).with_camera_fov(&fov);
        let flags: Vec<_> = frame
            .gt
            .iter()
            .chain(&frame.det)
            .map(|o| o.in_fov)
            .collect();
        assert_eq!(flags, [Some(true), Some(false), Some(true), Some(false)]);
        assert!(!frame.has_unfilterable(Fov::Camera));
        assert_eq!(counts(frame.clone(), Fov::All), (1, 1, 1));
        assert_eq!(counts(frame.clone(), Fov::Camera), (1, 0, 0));
        // The region filter alone does not see the camera: the car beside (x 1, y 15) is
        // inside the thesis region, the detection behind is not.
        let p = PreparedFrame::with_region(frame.clone(), Some(&Region::THESIS));
        assert_eq!(counts_of(p), (1, 0, 1));
        let p = PreparedFrame::with_filters(frame, Some(&Region::THESIS), Fov::Camera);
        assert_eq!(counts_of(p), (1, 0, 0));
    }

    #[test]
    fn objects_without_a_centre_are_never_filtered() {
        let calib = Calib::load(std::path::Path::new(CALIB)).unwrap();
        let fov = CameraFov::new(&calib, (1242, 375));
        let behind = car_at(&calib, -15.0, 0.0, Some(0.9));
        let frame = Frame::from_labels(&[], std::slice::from_ref(&behind)).with_camera_fov(&fov);
        assert_eq!(frame.det[0].in_fov, None);
        assert!(frame.has_unfilterable(Fov::Camera));
        assert_eq!(counts(frame, Fov::Camera), (0, 1, 0));
        let o = Object::from_label_calib(&behind, &calib);
        assert!(!is_outside(&o, None, Fov::Camera), "flag not set yet");
        assert!(is_outside(&o.with_camera_fov(&fov), None, Fov::Camera));
    }

    #[test]
    fn fov_serialises_lowercase_and_defaults_to_all() {
        assert_eq!(serde_json::to_string(&Fov::Camera).unwrap(), "\"camera\"");
        assert_eq!(Fov::default(), Fov::All);
        assert_eq!(Fov::Camera.name(), "camera");
    }
}
