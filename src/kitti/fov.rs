//! The left colour camera's field of view in the LiDAR frame: KITTI labels exist only
//! where image_2 sees, so real frames are scored and trained inside it only.
//!
//! A LiDAR point is inside when it lies in front of the camera and projects
//! (`P2 · R0_rect · Tr_velo_to_cam`, as OpenPCDet's `get_fov_flag` does for points) into
//! the image. For places on the ground plane (a box centre, a BEV cell) only the
//! horizontal extent counts ([`CameraFov::contains_bev`]): the image's lower edge would
//! otherwise cut off the labelled, truncated objects a few metres ahead of the car.

use super::Calib;

/// Height (LiDAR frame, metres) at which [`CameraFov::contains_bev`] projects a ground
/// place: about the centre of a car on a road 1.73 m below the sensor.
pub const BEV_PROBE_Z: f64 = -0.9;

/// The camera's view as a test on LiDAR-frame points.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFov {
    /// `P2 · R0_rect · [Tr_velo_to_cam]`: Velodyne point (homogeneous) → pixels (homogeneous).
    m: [[f64; 4]; 3],
    width: f64,
    height: f64,
}

impl CameraFov {
    /// The view of `calib`'s image_2 for an image of `image_size` (width, height) pixels.
    pub fn new(calib: &Calib, (width, height): (u32, u32)) -> Self {
        let tr = &calib.tr_velo_to_cam;
        let r0 = &calib.r0_rect;
        // R0 · Tr as a 3×4 (rotation part and translation column).
        let rt: [[f64; 4]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|k| r0[i][k] * tr[k][j]).sum())
        });
        let p2 = &calib.p2;
        let m = std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                let rot: f64 = (0..3).map(|k| p2[i][k] * rt[k][j]).sum();
                if j == 3 { rot + p2[i][3] } else { rot }
            })
        });
        CameraFov {
            m,
            width: f64::from(width),
            height: f64::from(height),
        }
    }

    /// Pixel coordinates of a LiDAR-frame point, `None` behind the camera (depth ≤ 1 mm)
    /// or for non-finite input.
    pub fn project(&self, [x, y, z]: [f64; 3]) -> Option<[f64; 2]> {
        let q: [f64; 3] = std::array::from_fn(|i| {
            self.m[i][0] * x + self.m[i][1] * y + self.m[i][2] * z + self.m[i][3]
        });
        (q[2] > 1e-3 && q.iter().all(|v| v.is_finite())).then(|| [q[0] / q[2], q[1] / q[2]])
    }

    /// Whether the point is in front of the camera and projects inside the image.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        self.project(p)
            .is_some_and(|[u, v]| (0.0..self.width).contains(&u) && (0.0..self.height).contains(&v))
    }

    /// Whether the ground place `(x, y)` lies inside the image's horizontal extent (seen
    /// from the camera at [`BEV_PROBE_Z`]), whatever the height in the image.
    pub fn contains_bev(&self, x: f32, y: f32) -> bool {
        self.project([f64::from(x), f64::from(y), BEV_PROBE_Z])
            .is_some_and(|[u, _]| (0.0..self.width).contains(&u))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::tests::{TRAINING, frame_ids};
    use std::path::Path;

    #[test]
    fn agrees_with_the_calibration_projection() {
        for id in frame_ids() {
            let c = Calib::load(Path::new(&format!("{TRAINING}/calib/{id}.txt"))).unwrap();
            let fov = CameraFov::new(&c, (1242, 375));
            for p in [
                [15.0, 0.0, -1.0],
                [30.0, 12.0, 0.5],
                [8.0, -5.0, -1.5],
                [-4.0, 1.0, 0.0],
            ] {
                let a = fov.project(p);
                let b = c.project_velo_to_image(p);
                match (a, b) {
                    (Some(a), Some(b)) => {
                        assert!(
                            (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6,
                            "{id} {p:?}"
                        )
                    }
                    (None, None) => {}
                    other => panic!("{id} {p:?}: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn sees_about_forty_degrees_either_side_of_ahead() {
        let fov = CameraFov::new(&Calib::typical(), (1242, 375));
        assert!(fov.contains_bev(20.0, 0.0));
        // ±35° is inside, ±48° is outside (KITTI's image spans about ±41°).
        for side in [1.0f32, -1.0] {
            let at = |deg: f32| {
                let a = deg.to_radians();
                fov.contains_bev(20.0 * a.cos(), side * 20.0 * a.sin())
            };
            assert!(at(35.0), "35° side {side}");
            assert!(!at(48.0), "48° side {side}");
        }
        assert!(!fov.contains_bev(-10.0, 0.0), "behind");
        assert!(!fov.contains_bev(f32::NAN, 0.0));
        // A point far above the image's top edge is outside; the same place on the
        // ground plane is inside.
        assert!(!fov.contains([10.0, 0.0, 8.0]));
        assert!(fov.contains([10.0, 0.0, -1.0]));
    }
}
