//! KITTI calibration: camera projection, rectification and the LiDAR → camera
//! transform, with the transforms between the Velodyne and rectified camera frames.

use super::KittiError;
use nalgebra::{Matrix3, Matrix3x4, Vector3, Vector4};
use std::path::Path;

/// The keys [`Calib::parse`] reads.
const REQUIRED: [&str; 5] = ["P2", "R0_rect", "R_rect", "Tr_velo_to_cam", "Tr_velo_cam"];

/// A 3×4 matrix, row-major.
pub type Mat34 = [[f64; 4]; 3];
/// A 3×3 matrix, row-major.
pub type Mat33 = [[f64; 3]; 3];

/// The calibration of one KITTI frame: what it takes to move between the Velodyne
/// frame, the rectified camera frame (x right, y down, z forward) and the left
/// colour image.
///
/// A Velodyne point `p` lands in the image at `P2 · R0_rect · Tr_velo_to_cam · p`
/// (homogeneous).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calib {
    /// Projection of the left colour camera (image_2), rectified frame → pixels.
    pub p2: Mat34,
    /// Rectifying rotation of the reference camera.
    pub r0_rect: Mat33,
    /// Rigid transform Velodyne → reference camera.
    pub tr_velo_to_cam: Mat34,
}

/// `Tr_imu_to_velo` of KITTI training frame 000000, written by
/// [`Calib::to_kitti_string`] (this crate never uses the IMU).
const TYPICAL_TR_IMU_TO_VELO: Mat34 = [
    [9.999976e-01, 7.553071e-04, -2.035826e-03, -8.086759e-01],
    [-7.854027e-04, 9.998898e-01, -1.482298e-02, 3.195559e-01],
    [2.024406e-03, 1.482454e-02, 9.998881e-01, -7.997231e-01],
];

/// The fourth columns of P0, P1 and P3 in KITTI frame 000000, written by
/// [`Calib::to_kitti_string`] around the stored P2's intrinsics.
const TYPICAL_P_OFFSETS: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [-3.797842e+02, 0.0, 0.0],
    [4.575831e+01, -3.454157e-01, 4.981016e-03],
    [-3.341081e+02, 2.330660e+00, 3.201153e-03],
];

impl Calib {
    /// The calibration of KITTI training frame 000000 (a typical KITTI calibration).
    pub fn typical() -> Calib {
        Calib {
            p2: [
                [7.070493e+02, 0.0, 6.040814e+02, 4.575831e+01],
                [0.0, 7.070493e+02, 1.805066e+02, -3.454157e-01],
                [0.0, 0.0, 1.0, 4.981016e-03],
            ],
            r0_rect: [
                [9.999128e-01, 1.009263e-02, -8.511932e-03],
                [-1.012729e-02, 9.999406e-01, -4.037671e-03],
                [8.470675e-03, 4.123522e-03, 9.999556e-01],
            ],
            tr_velo_to_cam: [
                [6.927964e-03, -9.999722e-01, -2.757829e-03, -2.457729e-02],
                [-1.162982e-03, 2.749836e-03, -9.999955e-01, -6.127237e-02],
                [9.999753e-01, 6.931141e-03, -1.143899e-03, -3.321029e-01],
            ],
        }
    }

    /// Parses a KITTI calib file (`KEY: v v v …` lines). `P2`, `R0_rect` and
    /// `Tr_velo_to_cam` are required (the older spellings `R_rect` and `Tr_velo_cam`
    /// are accepted too); other keys (P0, P1, P3, Tr_imu_to_velo, …) are ignored.
    pub fn parse(text: &str) -> Result<Calib, KittiError> {
        Calib::parse_keyed(text, false)
    }

    /// [`Calib::parse`], and with `colon_optional` also lines `KEY v v v …` without
    /// the colon, as KITTI tracking's `calib/SSSS.txt` writes `R_rect`, `Tr_velo_cam`
    /// and `Tr_imu_velo` (see [`super::parse_tracking_calib`]).
    pub(super) fn parse_keyed(text: &str, colon_optional: bool) -> Result<Calib, KittiError> {
        let mut p2 = None;
        let mut r0 = None;
        let mut tr = None;
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let err = |reason: String| KittiError::Calib {
                line: n + 1,
                reason,
            };
            let (key, rest) = match line.split_once(':') {
                Some((key, rest)) if !(colon_optional && key.contains(char::is_whitespace)) => {
                    (key, rest)
                }
                _ if colon_optional => line.split_once(char::is_whitespace).unwrap_or((line, "")),
                _ => return Err(err(format!("expected `KEY: values`, found {line:?}"))),
            };
            let key = key.trim();
            if !REQUIRED.contains(&key) {
                continue;
            }
            let values = rest
                .split_whitespace()
                .map(|v| {
                    v.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| err(format!("`{key}`: {v:?} is not a finite number")))
                })
                .collect::<Result<Vec<f64>, _>>()?;
            let want = |count: usize| {
                if values.len() == count {
                    Ok(())
                } else {
                    Err(err(format!(
                        "`{key}` has {} values, expected {count}",
                        values.len()
                    )))
                }
            };
            match key {
                "P2" => {
                    want(12)?;
                    p2 = Some(to_34(&values));
                }
                "R0_rect" | "R_rect" => {
                    want(9)?;
                    r0 = Some(std::array::from_fn(|i| {
                        std::array::from_fn(|j| values[i * 3 + j])
                    }));
                }
                "Tr_velo_to_cam" | "Tr_velo_cam" => {
                    want(12)?;
                    tr = Some(to_34(&values));
                }
                _ => {}
            }
        }
        let missing = |key: &'static str| KittiError::CalibMissing(key);
        Ok(Calib {
            p2: p2.ok_or(missing("P2"))?,
            r0_rect: r0.ok_or(missing("R0_rect"))?,
            tr_velo_to_cam: tr.ok_or(missing("Tr_velo_to_cam"))?,
        })
    }

    /// Reads and parses a calib file.
    pub fn load(path: &Path) -> Result<Calib, KittiError> {
        let text = super::read_text(path)?;
        Calib::parse(&text).map_err(|e| e.in_file(path))
    }

    /// The calibration as a full KITTI calib file: P0..P3, R0_rect, Tr_velo_to_cam and
    /// Tr_imu_to_velo, numbers as `%.12e` like the KITTI files. P0, P1 and P3 are
    /// written with P2's intrinsics and the fourth columns of KITTI frame 000000
    /// (this type keeps only what the crate uses); Tr_imu_to_velo is frame 000000's.
    pub fn to_kitti_string(&self) -> String {
        let p2 = &self.p2;
        let cam = |k: usize| -> Mat34 {
            std::array::from_fn(|i| [p2[i][0], p2[i][1], p2[i][2], TYPICAL_P_OFFSETS[k][i]])
        };
        let mut out = String::new();
        let mut write = |key: &str, values: &[f64]| {
            out.push_str(key);
            out.push(':');
            for v in values {
                out.push(' ');
                out.push_str(&sci(*v));
            }
            out.push('\n');
        };
        write("P0", cam(0).as_flattened());
        write("P1", cam(1).as_flattened());
        write("P2", self.p2.as_flattened());
        write("P3", cam(3).as_flattened());
        write("R0_rect", self.r0_rect.as_flattened());
        write("Tr_velo_to_cam", self.tr_velo_to_cam.as_flattened());
        write("Tr_imu_to_velo", TYPICAL_TR_IMU_TO_VELO.as_flattened());
        out
    }

    /// Velodyne point → rectified camera frame: `R0_rect · (R · p + t)`.
    pub fn velo_to_rect(&self, p: [f64; 3]) -> [f64; 3] {
        let (r, t) = rigid(&self.tr_velo_to_cam);
        (mat33(&self.r0_rect) * (r * Vector3::from(p) + t)).into()
    }

    /// Rectified camera point → Velodyne frame, the exact inverse of
    /// [`Self::velo_to_rect`]: `R⁻¹ · (R0_rect⁻¹ · p − t)`. The 3×3 parts are inverted
    /// as general matrices (for a rigid `R` that is `Rᵀ`; KITTI's 7-digit values are
    /// only nearly orthonormal, and the general inverse keeps the round trip exact).
    pub fn rect_to_velo(&self, p: [f64; 3]) -> [f64; 3] {
        let cam = inverse33(&mat33(&self.r0_rect)) * Vector3::from(p);
        let (r, t) = rigid(&self.tr_velo_to_cam);
        (inverse33(&r) * (cam - t)).into()
    }

    /// Projects a rectified-camera point into image_2 with P2: `Some([u, v])` pixels,
    /// `None` when the point is not in front of the camera (projective depth ≤ 1 mm).
    pub fn project_rect_to_image(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let p2 = Matrix3x4::from_fn(|i, j| self.p2[i][j]);
        let q = p2 * Vector4::new(p[0], p[1], p[2], 1.0);
        (q.z > 1e-3).then(|| [q.x / q.z, q.y / q.z])
    }

    /// Projects a Velodyne point into image_2 (see [`Self::project_rect_to_image`]).
    pub fn project_velo_to_image(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        self.project_rect_to_image(self.velo_to_rect(p))
    }
}

fn to_34(v: &[f64]) -> Mat34 {
    std::array::from_fn(|i| std::array::from_fn(|j| v[i * 4 + j]))
}

/// A row-major 3×3 array as a matrix.
fn mat33(m: &Mat33) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

/// The rotation and the translation of a `[R | t]` 3×4 transform.
fn rigid(m: &Mat34) -> (Matrix3<f64>, Vector3<f64>) {
    (
        Matrix3::from_fn(|i, j| m[i][j]),
        Vector3::new(m[0][3], m[1][3], m[2][3]),
    )
}

/// The general inverse; the identity for a singular matrix (never the case for a real
/// calibration, and no panics on bad input).
fn inverse33(m: &Matrix3<f64>) -> Matrix3<f64> {
    let det = m.determinant();
    if det.abs() < 1e-12 || !det.is_finite() {
        return Matrix3::identity();
    }
    m.try_inverse().unwrap_or_else(Matrix3::identity)
}

/// `%.12e` as C writes it (`7.070493000000e+02`).
fn sci(v: f64) -> String {
    let s = format!("{v:.12e}");
    match s.split_once('e') {
        Some((mantissa, exp)) => {
            let exp: i32 = exp.parse().unwrap_or(0);
            let sign = if exp < 0 { '-' } else { '+' };
            format!("{mantissa}e{sign}{:02}", exp.abs())
        }
        None => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::tests::{TRAINING, frame_ids};

    fn calib(id: &str) -> Calib {
        Calib::load(Path::new(&format!("{TRAINING}/calib/{id}.txt"))).unwrap()
    }

    #[test]
    fn parses_all_real_calib_files() {
        for id in frame_ids() {
            let c = calib(&id);
            assert!(c.p2[0][0] > 700.0 && c.p2[0][0] < 730.0, "{id}: {:?}", c.p2);
            assert_eq!(c.p2[2][2], 1.0);
            // Tr maps the Velodyne's forward axis (x) onto the camera's (z).
            assert!(c.tr_velo_to_cam[2][0] > 0.99);
        }
    }

    #[test]
    fn typical_is_frame_000000() {
        assert_eq!(calib("000000"), Calib::typical());
    }

    #[test]
    fn writes_a_file_that_reads_back() {
        let c = calib("000003");
        let text = c.to_kitti_string();
        for key in [
            "P0:",
            "P1:",
            "P2:",
            "P3:",
            "R0_rect:",
            "Tr_velo_to_cam:",
            "Tr_imu_to_velo:",
        ] {
            assert!(
                text.lines().any(|l| l.starts_with(key)),
                "{key} missing:\n{text}"
            );
        }
        assert_eq!(Calib::parse(&text).unwrap(), c);
        // Frame 000000 is written byte for byte as KITTI stores it.
        let stored = std::fs::read_to_string(format!("{TRAINING}/calib/000000.txt")).unwrap();
        assert_eq!(Calib::typical().to_kitti_string().trim(), stored.trim());
        assert_eq!(sci(-3.454157e-01), "-3.454157000000e-01");
        assert_eq!(sci(0.0), "0.000000000000e+00");
    }

    #[test]
    fn parse_errors_name_the_line_and_key() {
        let err = Calib::parse("P2: 1 2 3\n").unwrap_err().to_string();
        assert!(
            err.contains("line 1") && err.contains("P2") && err.contains("12"),
            "{err}"
        );
        let err = Calib::parse("P0: 1 2\ncalib_time: 09-Jan-2012\nR0_rect: 1 0 0 0 x 0 0 0 1\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 3") && err.contains("\"x\""), "{err}");
        let err = Calib::parse("garbage\n").unwrap_err().to_string();
        assert!(err.contains("KEY: values"), "{err}");
        let text = Calib::typical().to_kitti_string().replace("R0_rect", "R9");
        let err = Calib::parse(&text).unwrap_err().to_string();
        assert!(err.contains("R0_rect"), "{err}");
    }

    #[test]
    fn velo_rect_round_trip() {
        for id in frame_ids() {
            let c = calib(&id);
            for p in [
                [10.0, 2.0, -1.0],
                [0.0, 0.0, 0.0],
                [60.0, -30.0, 3.0],
                [-5.0, 7.0, 1.5],
            ] {
                let back = c.rect_to_velo(c.velo_to_rect(p));
                for k in 0..3 {
                    assert!((back[k] - p[k]).abs() < 1e-9, "{id}: {p:?} -> {back:?}");
                }
            }
        }
    }

    #[test]
    fn velo_axes_map_onto_camera_axes() {
        let c = Calib::typical();
        // 10 m ahead of the sensor is ~10 m along the camera's z, a little below
        // (camera y points down, the camera sits below the LiDAR).
        let p = c.velo_to_rect([10.0, 0.0, 0.0]);
        assert!(
            (p[2] - 9.67).abs() < 0.1 && p[0].abs() < 0.2 && p[1].abs() < 0.2,
            "{p:?}"
        );
        // 1 m to the left is -x in the camera.
        let q = c.velo_to_rect([10.0, 1.0, 0.0]);
        assert!((q[0] - p[0] + 1.0).abs() < 0.02, "{q:?}");
        // 1 m up is -y.
        let q = c.velo_to_rect([10.0, 0.0, 1.0]);
        assert!((q[1] - p[1] + 1.0).abs() < 0.02, "{q:?}");
    }

    #[test]
    fn projects_a_point_ahead_into_the_image() {
        for id in frame_ids() {
            let c = calib(&id);
            let [u, v] = c.project_velo_to_image([15.0, 0.0, -1.0]).unwrap();
            assert!(
                (0.0..1242.0).contains(&u) && (0.0..375.0).contains(&v),
                "{id}: {u} {v}"
            );
            // Straight ahead projects close to the principal point column.
            assert!((u - c.p2[0][2]).abs() < 40.0, "{u}");
            // Below the horizon.
            assert!(v > c.p2[1][2], "{v}");
            // Behind the car: not in the image.
            assert!(c.project_velo_to_image([-10.0, 0.0, 0.0]).is_none());
        }
    }
}
