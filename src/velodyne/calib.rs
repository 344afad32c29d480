//! Per-laser calibration and the math that turns one raw return into a point.
//!
//! The HDL-64E ships with a per-unit calibration. This module reads it in the YAML format of
//! the ROS velodyne driver (`gen_calibration.py` output):
//!
//! ```yaml
//! num_lasers: 64
//! distance_resolution: 0.002
//! lasers:
//!   - {laser_id: 0, rot_correction: -0.0794, vert_correction: -0.1098,
//!      dist_correction: 1.238, dist_correction_x: 1.281, dist_correction_y: 1.251,
//!      vert_offset_correction: 0.215, horiz_offset_correction: 0.026,
//!      focal_distance: 17.0, focal_slope: 1.2, min_intensity: 0, max_intensity: 255}
//! ```
//!
//! Angles are radians (`rot_correction` is subtracted from the azimuth, `vert_correction` is
//! the elevation), distances metres. Only `laser_id`, `rot_correction` and `vert_correction`
//! are required per laser; the rest default to 0 (`max_intensity` to 255).
//!
//! For the models with fixed tables, [`Calibration::for_sensor`] builds the equivalent
//! calibration so one decode path serves all models.
//!
//! The correction of a return follows the HDL-64E S3 manual: the distance correction is
//! added to the range, interpolated between the near (`dist_correction_x/_y`) and the far
//! (`dist_correction`, 25.04 m) calibration points for close returns, the horizontal and
//! vertical offsets move the point sideways and up, and the intensity gets the focal-distance
//! correction. A calibration where all of those are zero (the fixed-table models) takes the
//! plain spherical-to-Cartesian path.

use std::path::Path;

use super::sensor::SensorType;

/// Far calibration point distance of the two-point distance correction (m).
const FAR_POINT_M: f64 = 25.04;
/// Near calibration point, x distance (m).
const NEAR_POINT_X_M: f64 = 2.40;
/// Near calibration point, y distance (m).
const NEAR_POINT_Y_M: f64 = 1.93;

/// Errors reading a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The file could not be read.
    #[error("cannot read calibration file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The text is not valid YAML of the expected shape.
    #[error("invalid calibration YAML: {0}")]
    Yaml(#[from] serde_norway::Error),
    /// The contents are inconsistent.
    #[error("invalid calibration: {0}")]
    Invalid(String),
}

/// Calibration of one laser, as in the ROS velodyne driver's YAML file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LaserCorrection {
    /// Laser id (0-based, as numbered in the packets).
    pub laser_id: usize,
    /// Azimuth correction (rad), subtracted from the firing azimuth.
    pub rot_correction: f64,
    /// Elevation angle (rad).
    pub vert_correction: f64,
    /// Distance correction at the far calibration point (m), added to the range.
    #[serde(default)]
    pub dist_correction: f64,
    /// Distance correction at the near point along x (m).
    #[serde(default)]
    pub dist_correction_x: f64,
    /// Distance correction at the near point along y (m).
    #[serde(default)]
    pub dist_correction_y: f64,
    /// Vertical offset of the laser from the origin (m).
    #[serde(default)]
    pub vert_offset_correction: f64,
    /// Horizontal offset of the laser from the origin (m).
    #[serde(default)]
    pub horiz_offset_correction: f64,
    /// Focal distance for the intensity correction.
    #[serde(default)]
    pub focal_distance: f64,
    /// Focal slope for the intensity correction.
    #[serde(default)]
    pub focal_slope: f64,
    /// Lowest corrected intensity (raw units).
    #[serde(default)]
    pub min_intensity: f64,
    /// Highest corrected intensity (raw units).
    #[serde(default = "default_max_intensity")]
    pub max_intensity: f64,
}

fn default_max_intensity() -> f64 {
    255.0
}

impl LaserCorrection {
    /// A laser with only an elevation and an azimuth correction (both radians).
    pub fn simple(laser_id: usize, rot_correction: f64, vert_correction: f64) -> Self {
        Self {
            laser_id,
            rot_correction,
            vert_correction,
            dist_correction: 0.0,
            dist_correction_x: 0.0,
            dist_correction_y: 0.0,
            vert_offset_correction: 0.0,
            horiz_offset_correction: 0.0,
            focal_distance: 0.0,
            focal_slope: 0.0,
            min_intensity: 0.0,
            max_intensity: 255.0,
        }
    }

    fn all_finite(&self) -> bool {
        [
            self.rot_correction,
            self.vert_correction,
            self.dist_correction,
            self.dist_correction_x,
            self.dist_correction_y,
            self.vert_offset_correction,
            self.horiz_offset_correction,
            self.focal_distance,
            self.focal_slope,
            self.min_intensity,
            self.max_intensity,
        ]
        .iter()
        .all(|v| v.is_finite())
    }

    /// Whether this laser uses more than the two angles (distance, offset or intensity terms).
    pub fn is_advanced(&self) -> bool {
        self.dist_correction != 0.0
            || self.dist_correction_x != 0.0
            || self.dist_correction_y != 0.0
            || self.horiz_offset_correction != 0.0
            || self.focal_distance != 0.0
            || self.focal_slope != 0.0
            || self.min_intensity != 0.0
            || self.max_intensity != 255.0
    }
}

/// The YAML file as written by the ROS driver.
#[derive(serde::Deserialize)]
struct CalibFile {
    num_lasers: Option<usize>,
    distance_resolution: Option<f64>,
    lasers: Vec<LaserCorrection>,
}

/// Trigonometry cached per laser.
#[derive(Debug, Clone, Copy)]
struct LaserCache {
    cos_rot: f64,
    sin_rot: f64,
    cos_vert: f64,
    sin_vert: f64,
}

/// One corrected return: coordinates in the project frame and intensity in `0..=1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectedReturn {
    /// Forward (m).
    pub x: f32,
    /// Left (m).
    pub y: f32,
    /// Up (m).
    pub z: f32,
    /// Intensity, `0..=1`.
    pub intensity: f32,
    /// Azimuth after the laser's azimuth correction (degrees, clockwise, `[0, 360)`).
    pub azimuth_deg: f32,
}

/// Calibration of all lasers of one sensor.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Metres per raw distance unit.
    pub distance_resolution_m: f64,
    /// Per-laser corrections, index = laser id.
    pub lasers: Vec<LaserCorrection>,
    advanced: bool,
    cache: Vec<LaserCache>,
}

impl Calibration {
    /// Builds a calibration from per-laser corrections (any order, ids `0..n` each exactly
    /// once) and the distance resolution in metres.
    pub fn new(
        mut lasers: Vec<LaserCorrection>,
        distance_resolution_m: f64,
    ) -> Result<Self, CalibError> {
        if lasers.is_empty() || lasers.len() > 256 {
            return Err(CalibError::Invalid(format!(
                "expected 1 to 256 lasers, got {}",
                lasers.len()
            )));
        }
        if !(distance_resolution_m.is_finite() && distance_resolution_m > 0.0) {
            return Err(CalibError::Invalid(format!(
                "distance_resolution must be positive, got {distance_resolution_m}"
            )));
        }
        if let Some(l) = lasers.iter().find(|l| !l.all_finite()) {
            return Err(CalibError::Invalid(format!(
                "laser {} has a non-finite correction value",
                l.laser_id
            )));
        }
        lasers.sort_by_key(|l| l.laser_id);
        for (i, l) in lasers.iter().enumerate() {
            if l.laser_id != i {
                return Err(CalibError::Invalid(format!(
                    "laser ids must be 0..{} each once; laser id {} missing or repeated",
                    lasers.len(),
                    i
                )));
            }
        }
        let cache = lasers
            .iter()
            .map(|l| LaserCache {
                cos_rot: l.rot_correction.cos(),
                sin_rot: l.rot_correction.sin(),
                cos_vert: l.vert_correction.cos(),
                sin_vert: l.vert_correction.sin(),
            })
            .collect();
        let advanced = lasers.iter().any(LaserCorrection::is_advanced);
        Ok(Self {
            distance_resolution_m,
            lasers,
            advanced,
            cache,
        })
    }

    /// Parses the ROS velodyne driver's calibration YAML. `distance_resolution` defaults to
    /// 2 mm when absent; `num_lasers`, when present, must match the number of lasers listed.
    pub fn from_yaml_str(text: &str) -> Result<Self, CalibError> {
        let file: CalibFile = serde_norway::from_str(text)?;
        if let Some(n) = file.num_lasers
            && n != file.lasers.len()
        {
            return Err(CalibError::Invalid(format!(
                "num_lasers is {n} but {} lasers are listed",
                file.lasers.len()
            )));
        }
        Self::new(file.lasers, file.distance_resolution.unwrap_or(0.002))
    }

    /// Reads and parses a calibration YAML file.
    pub fn from_yaml_file(path: impl AsRef<Path>) -> Result<Self, CalibError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_yaml_str(&text)
    }

    /// The calibration equivalent to a fixed-table model's laser tables (elevations, azimuth
    /// offsets, vertical beam offsets); `None` for the HDL-64E, which needs its own file.
    pub fn for_sensor(sensor: SensorType) -> Option<Self> {
        let elevations = sensor.elevations_deg();
        if elevations.is_empty() {
            return None;
        }
        let lasers = elevations
            .iter()
            .zip(sensor.azimuth_offsets_deg())
            .zip(sensor.vertical_offsets_m())
            .enumerate()
            .map(|(id, ((elev, offset), vert_offset))| {
                // The manuals' offsets are added to the azimuth; rot_correction is subtracted.
                let mut l = LaserCorrection::simple(
                    id,
                    -f64::from(*offset).to_radians(),
                    f64::from(*elev).to_radians(),
                );
                l.vert_offset_correction = f64::from(vert_offset);
                l
            })
            .collect();
        Self::new(lasers, f64::from(sensor.distance_resolution_m())).ok()
    }

    /// Number of lasers.
    pub fn num_lasers(&self) -> usize {
        self.lasers.len()
    }

    /// Whether any laser uses distance, offset or intensity corrections.
    pub fn is_advanced(&self) -> bool {
        self.advanced
    }

    /// Corrects one raw return of `laser` fired at `azimuth_deg` (clockwise, degrees).
    ///
    /// Returns `None` for an unknown laser, a zero distance, or a corrected range outside
    /// `[min_range_m, max_range_m]`.
    pub fn correct(
        &self,
        laser: usize,
        azimuth_deg: f64,
        raw_distance: u16,
        raw_intensity: u8,
        min_range_m: f32,
        max_range_m: f32,
    ) -> Option<CorrectedReturn> {
        if raw_distance == 0 {
            return None;
        }
        let cal = self.lasers.get(laser)?;
        let c = self.cache.get(laser)?;
        let measured = f64::from(raw_distance) * self.distance_resolution_m;
        let (sin_az, cos_az) = azimuth_deg.to_radians().sin_cos();
        // angle = azimuth - rot_correction
        let cos_a = cos_az * c.cos_rot + sin_az * c.sin_rot;
        let sin_a = sin_az * c.cos_rot - cos_az * c.sin_rot;
        let azimuth_out = degrees_in_turn(azimuth_deg - cal.rot_correction.to_degrees());
        let in_range = |r: f64| r >= f64::from(min_range_m) && r <= f64::from(max_range_m);

        if !self.advanced {
            if !in_range(measured) {
                return None;
            }
            let xy = measured * c.cos_vert;
            return Some(CorrectedReturn {
                x: (xy * cos_a) as f32,
                y: (-xy * sin_a) as f32,
                z: (measured * c.sin_vert + cal.vert_offset_correction) as f32,
                intensity: f32::from(raw_intensity) / 255.0,
                azimuth_deg: azimuth_out,
            });
        }

        let far_corrected = measured + cal.dist_correction;
        if !in_range(far_corrected) {
            return None;
        }
        let (mut corr_x, mut corr_y, mut corr_z) = (
            cal.dist_correction,
            cal.dist_correction,
            cal.dist_correction,
        );
        let two_point = cal.dist_correction_x != 0.0 && cal.dist_correction_y != 0.0;
        if two_point && measured < FAR_POINT_M {
            // Interpolate between the near-point and far-point corrections by how far the
            // point lies along each Velodyne axis (x_v to the right, y_v forward).
            let xy = far_corrected * c.cos_vert;
            let xx = (xy * sin_a).abs();
            let yy = (xy * cos_a).abs();
            let kx = (xx - NEAR_POINT_X_M) / (FAR_POINT_M - NEAR_POINT_X_M);
            let ky = (yy - NEAR_POINT_Y_M) / (FAR_POINT_M - NEAR_POINT_Y_M);
            corr_x = kx * cal.dist_correction + (1.0 - kx) * cal.dist_correction_x;
            corr_y = ky * cal.dist_correction + (1.0 - ky) * cal.dist_correction_y;
            corr_z = 0.5 * (corr_x + corr_y);
        }
        let h = cal.horiz_offset_correction;
        // Velodyne frame (x_v right, y_v forward), then rotated into x forward, y left.
        let x_v = (measured + corr_x) * c.cos_vert * sin_a - h * cos_a;
        let y_v = (measured + corr_y) * c.cos_vert * cos_a + h * sin_a;
        let z_v = (measured + corr_z) * c.sin_vert + cal.vert_offset_correction;

        let mut intensity = f64::from(raw_intensity);
        if cal.focal_slope != 0.0 {
            let focal = 1.0 - cal.focal_distance / 131.0;
            let dist = 1.0 - f64::from(raw_distance) / 65535.0;
            intensity += 256.0 * cal.focal_slope * (focal * focal - dist * dist).abs();
        }
        // Within 0..=255 whatever the calibration says (a NaN bound would make `clamp` panic).
        let lo = if cal.min_intensity.is_nan() {
            0.0
        } else {
            cal.min_intensity.clamp(0.0, 255.0)
        };
        let hi = cal.max_intensity.min(255.0).max(lo);
        let intensity = intensity.clamp(lo, hi);
        Some(CorrectedReturn {
            x: y_v as f32,
            y: (-x_v) as f32,
            z: z_v as f32,
            intensity: (intensity / 255.0) as f32,
            azimuth_deg: azimuth_out,
        })
    }
}

/// `deg` wrapped into [0, 360) as f32. `rem_euclid` alone is not enough: an f64 just below
/// 360 (or a tiny negative one, which `rem_euclid` maps to 360 - ε) rounds to 360.0 as f32.
fn degrees_in_turn(deg: f64) -> f32 {
    let wrapped = deg.rem_euclid(360.0) as f32;
    if wrapped >= 360.0 { 0.0 } else { wrapped }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn azimuths_stay_below_360_in_f32() {
        for deg in [-1e-12, 360.0 - 1e-9, 719.999_999_999, 0.0, 358.6] {
            let a = degrees_in_turn(deg);
            assert!((0.0..360.0).contains(&a), "{deg} -> {a}");
        }
        assert_eq!(degrees_in_turn(-90.0), 270.0);
    }

    const YAML: &str = "\
num_lasers: 3
distance_resolution: 0.002
lasers:
  - {laser_id: 1, rot_correction: 0.0, vert_correction: 0.1}
  - laser_id: 0
    rot_correction: -0.05
    vert_correction: -0.1
    dist_correction: 1.2
    dist_correction_x: 1.3
    dist_correction_y: 1.25
    vert_offset_correction: 0.2
    horiz_offset_correction: 0.026
    focal_distance: 17.0
    focal_slope: 1.2
    min_intensity: 10
    max_intensity: 240
  - {laser_id: 2, rot_correction: 0.02, vert_correction: 0.0, dist_correction: 1.0}
";

    #[test]
    fn parses_ros_yaml() {
        let c = Calibration::from_yaml_str(YAML).expect("valid yaml");
        assert_eq!(c.num_lasers(), 3);
        assert!(c.is_advanced());
        assert_eq!(c.lasers[0].laser_id, 0);
        assert_eq!(c.lasers[0].focal_distance, 17.0);
        assert_eq!(c.lasers[1].max_intensity, 255.0);
        assert_eq!(c.lasers[2].dist_correction, 1.0);
        assert!((c.distance_resolution_m - 0.002).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_yaml() {
        assert!(Calibration::from_yaml_str("lasers: 3").is_err());
        let wrong_count = YAML.replace("num_lasers: 3", "num_lasers: 4");
        assert!(matches!(
            Calibration::from_yaml_str(&wrong_count),
            Err(CalibError::Invalid(_))
        ));
        let dup = YAML.replace("laser_id: 2", "laser_id: 1");
        assert!(Calibration::from_yaml_str(&dup).is_err());
        assert!(Calibration::from_yaml_str("{{{").is_err());
        let nan = YAML.replace("vert_correction: 0.1", "vert_correction: .nan");
        assert!(matches!(
            Calibration::from_yaml_str(&nan),
            Err(CalibError::Invalid(_))
        ));
    }

    #[test]
    fn advanced_correction() {
        let c = Calibration::from_yaml_str(YAML).expect("valid yaml");
        // Laser 2: far-point correction only, no offsets, 0 elevation, rot 0.02 rad.
        let p = c.correct(2, 0.0, 5000, 100, 0.0, 500.0).expect("point");
        let r = 10.0 + 1.0;
        let a = -0.02f64; // azimuth - rot_correction
        assert!((f64::from(p.x) - r * a.cos()).abs() < 1e-4);
        assert!((f64::from(p.y) + r * a.sin()).abs() < 1e-4);
        assert!(p.z.abs() < 1e-6);
        // Laser 0: intensity clamped into [10, 240]/255 and z raised by the offset.
        let p = c.correct(0, 90.0, 20000, 255, 0.0, 500.0).expect("point");
        assert!(p.intensity <= 240.0 / 255.0 + 1e-6);
        assert!(p.y < -30.0, "azimuth 90 deg is to the right: {p:?}");
        assert!(c.correct(0, 0.0, 0, 1, 0.0, 500.0).is_none());
        assert!(c.correct(9, 0.0, 10, 1, 0.0, 500.0).is_none());
    }

    #[test]
    fn fixed_tables() {
        assert!(Calibration::for_sensor(SensorType::Hdl64e).is_none());
        let c = Calibration::for_sensor(SensorType::Vlp16).expect("table");
        assert!(!c.is_advanced());
        // Laser 1 is at +1 deg: a 10 m return straight ahead.
        let p = c.correct(1, 0.0, 5000, 255, 0.0, 500.0).expect("point");
        assert!((p.x - 10.0 * 1f32.to_radians().cos()).abs() < 1e-4);
        assert!(p.y.abs() < 1e-5);
        let vert_offset = SensorType::Vlp16.vertical_offsets_m()[1];
        assert!((p.z - 10.0 * 1f32.to_radians().sin() - vert_offset).abs() < 1e-4);
        assert_eq!(p.intensity, 1.0);
        // VLP-32C laser 0 has +1.4 deg azimuth offset: at azimuth 0 it points right.
        let c = Calibration::for_sensor(SensorType::Vlp32c).expect("table");
        let p = c.correct(0, 0.0, 2500, 0, 0.0, 500.0).expect("point");
        assert!(p.y < 0.0);
        assert!((p.azimuth_deg - 1.4).abs() < 1e-4);
    }
}
