//! A sensor's extrinsic: the rigid transform from the sensor's own frame into the detector's
//! frame (both x forward, y left, z up, metres).
//!
//! A [`Pose`] maps a point `p` in the sensor frame to `R·p + t` in the detector frame. It is
//! written either as six numbers `x,y,z,roll,pitch,yaw` (the translation `t` in metres, then
//! the angles in degrees) or as sixteen numbers, a row-major 4×4 homogeneous matrix.
//!
//! # Angle convention
//!
//! Roll, pitch and yaw are **extrinsic** rotations about the detector's fixed axes, applied in
//! that order: first roll about x, then pitch about y, then yaw about z, so
//! `R = Rz(yaw)·Ry(pitch)·Rx(roll)` (the same as ROS's `setRPY` and REP 103). Each is
//! right-handed: a positive yaw turns forward (+x) towards the left (+y), a positive pitch
//! turns forward **down** (+x towards −z), a positive roll turns left (+y) up (+z). The
//! translation is applied after the rotation: it is where the sensor's origin lies in the
//! detector's frame.
//!
//! So a sensor mounted 1 m higher than the detector's origin and tilted 10° nose-down is
//! `0,0,1,0,10,0`.

use crate::pointcloud::Point;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::fmt;
use std::str::FromStr;

/// Largest deviation of `RᵀR` from the identity (and of `det R` from 1) accepted in a matrix.
const ORTHONORMAL_TOLERANCE: f64 = 1e-3;
/// Decimals written by [`Pose`]'s `Display` (µm and µ°).
const DISPLAY_DECIMALS: usize = 6;

/// Why a pose could not be built or parsed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// Neither 6 nor 16 numbers.
    #[error(
        "a pose is 6 numbers `x,y,z,roll,pitch,yaw` (metres, degrees) or 16 numbers \
         (a row-major 4x4 matrix), got {0}"
    )]
    Count(usize),
    /// A value that is not a number.
    #[error("pose value {index} ({text:?}) is not a number")]
    Number {
        /// 0-based position of the value.
        index: usize,
        /// The text found there.
        text: String,
    },
    /// A NaN or infinite value.
    #[error("pose value {index} is not finite")]
    NonFinite {
        /// 0-based position of the value.
        index: usize,
    },
    /// The matrix's last row is not `0 0 0 1`.
    #[error("the pose matrix's last row must be 0 0 0 1, got {0:?}")]
    LastRow([f64; 4]),
    /// The matrix's upper-left 3×3 block is not a rotation (rows not orthonormal).
    #[error(
        "the pose matrix's 3x3 part is not orthonormal: |R·Rᵀ − I| reaches {deviation:.2e} \
         (limit {ORTHONORMAL_TOLERANCE:e})"
    )]
    NotOrthonormal {
        /// Largest absolute entry of `R·Rᵀ − I`.
        deviation: f64,
    },
    /// The 3×3 block is orthonormal but a reflection (or its determinant is off).
    #[error("the pose matrix's 3x3 part has determinant {det:.4}, not +1 (a reflection?)")]
    Determinant {
        /// The determinant found.
        det: f64,
    },
}

/// A rigid transform from a sensor's frame into the detector's frame: `p ↦ R·p + t`.
///
/// See the [module docs](self) for the angle convention. `Display` writes the six-number
/// form (`x,y,z,roll,pitch,yaw`, rounded to 6 decimals) that `FromStr` reads back; serde
/// uses the same string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation.
    r: Matrix3<f64>,
    /// Translation (m).
    t: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// The identity: the sensor's frame is the detector's frame.
    pub fn identity() -> Self {
        Self {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// A translation `t` (m) and roll, pitch, yaw (degrees): `R = Rz(yaw)·Ry(pitch)·Rx(roll)`
    /// (extrinsic x, then y, then z), then `+ t`. See the [module docs](self) for the signs.
    ///
    /// The numbers should be finite (`FromStr` checks; here a NaN gives a NaN pose).
    pub fn from_xyz_rpy(t: [f64; 3], roll_pitch_yaw_deg: [f64; 3]) -> Self {
        let [roll, pitch, yaw] = roll_pitch_yaw_deg.map(f64::to_radians);
        Self {
            r: Rotation3::from_euler_angles(roll, pitch, yaw).into_inner(),
            t: t.into(),
        }
    }

    /// A row-major 4×4 homogeneous matrix `[R t; 0 0 0 1]`. Rejects non-finite entries, a
    /// last row other than `0 0 0 1`, and a 3×3 block that is not a rotation (orthonormal
    /// within 1e-3, determinant +1 within 1e-3). The block is used as given (not
    /// re-orthonormalised).
    pub fn from_matrix(m: [f64; 16]) -> Result<Self, PoseError> {
        if let Some(index) = m.iter().position(|v| !v.is_finite()) {
            return Err(PoseError::NonFinite { index });
        }
        let last = [m[12], m[13], m[14], m[15]];
        if last != [0.0, 0.0, 0.0, 1.0] {
            return Err(PoseError::LastRow(last));
        }
        let r = Matrix3::from_fn(|i, j| m[4 * i + j]);
        let deviation = (r * r.transpose() - Matrix3::identity()).amax();
        if deviation > ORTHONORMAL_TOLERANCE {
            return Err(PoseError::NotOrthonormal { deviation });
        }
        let det = r.determinant();
        if (det - 1.0).abs() > ORTHONORMAL_TOLERANCE {
            return Err(PoseError::Determinant { det });
        }
        Ok(Self {
            r,
            t: Vector3::new(m[3], m[7], m[11]),
        })
    }

    /// The row-major 4×4 homogeneous matrix.
    pub fn matrix(&self) -> [f64; 16] {
        let (r, t) = (&self.r, &self.t);
        [
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            t[0], //
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            t[1], //
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)],
            t[2], //
            0.0,
            0.0,
            0.0,
            1.0,
        ]
    }

    /// The rotation `R`, row-major.
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        std::array::from_fn(|i| std::array::from_fn(|j| self.r[(i, j)]))
    }

    /// The translation `t` (m): where the sensor's origin lies in the detector's frame.
    pub fn translation(&self) -> [f64; 3] {
        self.t.into()
    }

    /// Roll, pitch and yaw (degrees) of the rotation, in the convention of
    /// [`from_xyz_rpy`](Self::from_xyz_rpy): pitch in `[-90, 90]`, roll and yaw in
    /// `(-180, 180]`. At pitch ±90° (gimbal lock) roll is reported as 0.
    pub fn rpy_deg(&self) -> [f64; 3] {
        let r = &self.r;
        let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
        let (roll, yaw) = if r[(2, 0)].abs() < 1.0 - 1e-12 {
            (r[(2, 1)].atan2(r[(2, 2)]), r[(1, 0)].atan2(r[(0, 0)]))
        } else {
            // cos(pitch) = 0: only roll ∓ yaw is defined; put it all into yaw.
            (0.0, (-r[(0, 1)]).atan2(r[(1, 1)]))
        };
        [roll, pitch, yaw].map(f64::to_degrees)
    }

    /// True when the pose changes no point (rotation and translation within 1e-12 of the
    /// identity): [`transform_points`](Self::transform_points) then does nothing.
    pub fn is_identity(&self) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12;
        let id = Matrix3::identity();
        self.r.iter().zip(id.iter()).all(|(&a, &b)| close(a, b))
            && self.t.iter().all(|&v| close(v, 0.0))
    }

    /// The pose that applies `self` first, then `next`: `p ↦ next(self(p))`.
    pub fn then(&self, next: &Pose) -> Pose {
        Pose {
            r: next.r * self.r,
            t: next.r * self.t + next.t,
        }
    }

    /// The inverse transform (detector frame → sensor frame).
    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// Transforms one point (double precision).
    pub fn apply_f64(&self, p: [f64; 3]) -> [f64; 3] {
        (self.r * Vector3::from(p) + self.t).into()
    }

    /// Transforms one point (computed in `f64`, rounded to `f32`).
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        self.apply_f64(p.map(f64::from)).map(|v| v as f32)
    }

    /// Transforms points in place (x, y, z; reflectance untouched), in `f32`. Does nothing
    /// when the pose [is the identity](Self::is_identity).
    pub fn transform_points(&self, points: &mut [Point]) {
        if self.is_identity() {
            return;
        }
        let r: Matrix3<f32> = self.r.cast();
        let t: Vector3<f32> = self.t.cast();
        for p in points {
            let q = r * Vector3::new(p.x, p.y, p.z) + t;
            (p.x, p.y, p.z) = (q.x, q.y, q.z);
        }
    }
}

/// `v` with [`DISPLAY_DECIMALS`] decimals, trailing zeros (and a lone `-0`) removed.
fn short(v: f64) -> String {
    let s = format!("{v:.DISPLAY_DECIMALS$}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

impl fmt::Display for Pose {
    /// `x,y,z,roll,pitch,yaw` (metres, degrees; 6 decimals, trailing zeros dropped).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [roll, pitch, yaw] = self.rpy_deg();
        let [x, y, z]: [f64; 3] = self.t.into();
        let parts = [x, y, z, roll, pitch, yaw].map(short);
        f.write_str(&parts.join(","))
    }
}

impl FromStr for Pose {
    type Err = PoseError;

    /// Six numbers `x,y,z,roll,pitch,yaw` (metres, degrees) or sixteen (a row-major 4×4
    /// matrix), separated by commas and/or whitespace.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let values = s
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|part| !part.is_empty())
            .enumerate()
            .map(|(index, text)| {
                let v: f64 = text.parse().map_err(|_| PoseError::Number {
                    index,
                    text: text.to_string(),
                })?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(PoseError::NonFinite { index })
                }
            })
            .collect::<Result<Vec<f64>, _>>()?;
        match values.len() {
            6 => Ok(Self::from_xyz_rpy(
                [values[0], values[1], values[2]],
                [values[3], values[4], values[5]],
            )),
            16 => Self::from_matrix(values.try_into().expect("16 values")),
            n => Err(PoseError::Count(n)),
        }
    }
}

impl serde::Serialize for Pose {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Pose {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn identity_changes_nothing() {
        let id = Pose::identity();
        assert!(id.is_identity());
        assert_eq!(id, Pose::default());
        assert_eq!(id.apply([1.5, -2.0, 0.25]), [1.5, -2.0, 0.25]);
        assert_eq!(id.to_string(), "0,0,0,0,0,0");
        assert_eq!("0,0,0,0,0,0".parse::<Pose>().unwrap(), id);
        let mut pts = vec![Point::new(1.0, 2.0, 3.0, 0.5)];
        id.transform_points(&mut pts);
        assert_eq!(pts, vec![Point::new(1.0, 2.0, 3.0, 0.5)]);
        assert!(!Pose::from_xyz_rpy([0.0, 0.0, 0.1], [0.0; 3]).is_identity());
    }

    #[test]
    fn yaw_90_maps_forward_to_left() {
        let p = Pose::from_xyz_rpy([0.0; 3], [0.0, 0.0, 90.0]);
        assert!(close(p.apply_f64([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], 1e-12));
        assert!(close(p.apply_f64([0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0], 1e-12));
        // Positive pitch turns forward down, positive roll turns left up.
        let pitch = Pose::from_xyz_rpy([0.0; 3], [0.0, 90.0, 0.0]);
        assert!(close(
            pitch.apply_f64([1.0, 0.0, 0.0]),
            [0.0, 0.0, -1.0],
            1e-12
        ));
        let roll = Pose::from_xyz_rpy([0.0; 3], [90.0, 0.0, 0.0]);
        assert!(close(
            roll.apply_f64([0.0, 1.0, 0.0]),
            [0.0, 0.0, 1.0],
            1e-12
        ));
    }

    #[test]
    fn rotation_order_is_roll_then_pitch_then_yaw() {
        let (r, p, y) = (20.0, -35.0, 110.0);
        let composed = Pose::from_xyz_rpy([0.0; 3], [r, 0.0, 0.0])
            .then(&Pose::from_xyz_rpy([0.0; 3], [0.0, p, 0.0]))
            .then(&Pose::from_xyz_rpy([1.0, 2.0, 3.0], [0.0, 0.0, y]));
        let direct = Pose::from_xyz_rpy([1.0, 2.0, 3.0], [r, p, y]);
        for v in [[1.0, 0.0, 0.0], [0.3, -2.0, 5.0]] {
            assert!(close(composed.apply_f64(v), direct.apply_f64(v), 1e-12));
        }
        let back = direct.rpy_deg();
        assert!(close(back, [r, p, y], 1e-9), "{back:?}");
    }

    #[test]
    fn tilted_sensor_five_metres_up_sees_the_road_at_model_height() {
        // A sensor 5 m above a flat road, tilted 10° nose-down; the model wants the road at
        // z = -1.73 (sensor 1.73 m above it), so the pose lifts the frame by 5 - 1.73 m.
        let pose = Pose::from_xyz_rpy([0.0, 0.0, 5.0 - 1.73], [0.0, 10.0, 0.0]);
        // The sensor's boresight (its +x) hits the road 5 / tan 10° ahead.
        let range = 5.0 / 10f64.to_radians().sin();
        let hit = pose.apply_f64([range, 0.0, 0.0]);
        assert!(
            close(hit, [5.0 / 10f64.to_radians().tan(), 0.0, -1.73], 1e-9),
            "{hit:?}"
        );
        // Any road point, seen in the tilted sensor's frame, lands at z = -1.73.
        let level_to_sensor = Pose::from_xyz_rpy([0.0; 3], [0.0, 10.0, 0.0]).inverse();
        let mut pts: Vec<Point> = [[3.0, 0.0], [12.0, -4.0], [30.0, 8.0], [-6.0, 2.0]]
            .iter()
            .map(|&[x, y]| {
                let s = level_to_sensor.apply([x, y, -5.0]);
                Point::new(s[0], s[1], s[2], 0.1)
            })
            .collect();
        assert!(pts.iter().any(|p| (p.z + 5.0).abs() > 0.5), "tilt shows");
        pose.transform_points(&mut pts);
        for (p, [x, y]) in pts
            .iter()
            .zip([[3.0, 0.0], [12.0, -4.0], [30.0, 8.0], [-6.0, 2.0]])
        {
            assert!((p.x - x).abs() < 1e-4 && (p.y - y).abs() < 1e-4, "{p:?}");
            assert!((p.z + 1.73).abs() < 1e-4, "{p:?}");
            assert_eq!(p.r, 0.1);
        }
    }

    #[test]
    fn inverse_and_then() {
        let p = Pose::from_xyz_rpy([1.0, -2.0, 0.5], [3.0, -7.0, 170.0]);
        let round = p.then(&p.inverse());
        assert!(
            round.is_identity() || close(round.apply_f64([4.0, 5.0, 6.0]), [4.0, 5.0, 6.0], 1e-12)
        );
        assert!(close(
            p.inverse().apply_f64(p.apply_f64([4.0, 5.0, 6.0])),
            [4.0, 5.0, 6.0],
            1e-12
        ));
    }

    #[test]
    fn display_round_trips() {
        for (t, rpy) in [
            ([0.0, 0.0, 5.0 - 1.73], [0.0, 10.0, 0.0]),
            ([1.25, -0.5, 1.9], [-2.5, 1.75, 179.0]),
            ([0.0; 3], [0.0, 0.0, -90.0]),
            ([-3.0, 2.0, 0.0], [45.0, -30.0, 60.0]),
        ] {
            let pose = Pose::from_xyz_rpy(t, rpy);
            let text = pose.to_string();
            let back: Pose = text.parse().unwrap();
            for (a, b) in pose.matrix().iter().zip(back.matrix()) {
                assert!((a - b).abs() < 1e-7, "{text}");
            }
            assert_eq!(back.to_string(), text);
        }
        assert_eq!(
            Pose::from_xyz_rpy([0.0, 0.0, 3.27], [0.0, 10.0, 0.0]).to_string(),
            "0,0,3.27,0,10,0"
        );
        // Matrix input and space separators; displayed as 6 numbers.
        let m = "0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1";
        assert_eq!(m.parse::<Pose>().unwrap().to_string(), "1,2,3,0,0,90");
        // serde uses the same string.
        let pose = Pose::from_xyz_rpy([0.5, 0.0, 1.0], [0.0, 0.0, 30.0]);
        let json = serde_json::to_string(&pose).unwrap();
        assert_eq!(json, "\"0.5,0,1,0,0,30\"");
        let back: Pose = serde_json::from_str(&json).unwrap();
        assert_eq!(back.to_string(), pose.to_string());
        assert!(serde_json::from_str::<Pose>("\"1,2,3\"").is_err());
    }

    #[test]
    fn matrix_form_matches_rpy() {
        let pose = Pose::from_xyz_rpy([1.0, 2.0, 3.0], [5.0, -12.0, 33.0]);
        let again = Pose::from_matrix(pose.matrix()).unwrap();
        assert_eq!(again, pose);
        let text = pose
            .matrix()
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(",");
        assert_eq!(text.parse::<Pose>().unwrap(), pose);
    }

    #[test]
    fn invalid_input_is_rejected() {
        let err = |s: &str| s.parse::<Pose>().unwrap_err();
        assert_eq!(err(""), PoseError::Count(0));
        assert_eq!(err("1,2,3,4,5"), PoseError::Count(5));
        assert_eq!(
            err("1,2,x,4,5,6"),
            PoseError::Number {
                index: 2,
                text: "x".into()
            }
        );
        assert_eq!(err("1,2,3,4,5,NaN"), PoseError::NonFinite { index: 5 });
        assert_eq!(err("inf,2,3,4,5,6"), PoseError::NonFinite { index: 0 });
        let id = Pose::identity().matrix();
        let mut m = id;
        m[14] = 0.5;
        assert!(matches!(Pose::from_matrix(m), Err(PoseError::LastRow(_))));
        let mut m = id;
        m[0] = 1.01;
        assert!(matches!(
            Pose::from_matrix(m),
            Err(PoseError::NotOrthonormal { .. })
        ));
        let mut m = id;
        m[1] = 0.2; // shear
        assert!(matches!(
            Pose::from_matrix(m),
            Err(PoseError::NotOrthonormal { .. })
        ));
        let mut m = id;
        m[10] = -1.0; // mirror z
        assert!(matches!(
            Pose::from_matrix(m),
            Err(PoseError::Determinant { .. })
        ));
        let mut m = id;
        m[0] = 1.0 + 4e-4; // within tolerance
        assert!(Pose::from_matrix(m).is_ok());
        let mut m = id;
        m[3] = f64::NAN;
        assert_eq!(Pose::from_matrix(m), Err(PoseError::NonFinite { index: 3 }));
        // Messages say what is expected.
        assert!(err("1").to_string().contains("6 numbers"));
        assert!(
            err("1 0 0 0 0 1 0 0 0 0 -1 0 0 0 0 1")
                .to_string()
                .contains("determinant")
        );
    }
}
