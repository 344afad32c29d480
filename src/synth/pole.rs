//! Where the simulated sensor is mounted (`cyolo synth --mount roof|pole[:HEIGHT]`).
//!
//! - [`Mount::Roof`]: single frames as KITTI records them, the sensor level on a car's
//!   roof at the configured sensor height, labels only inside the front camera's view;
//!   sequences as before (a low, level roadside sensor at the sensor height, camera-view
//!   labels), byte for byte.
//! - [`Mount::Pole`]: a roadside sensor on a pole at the kerb, `HEIGHT` metres above the
//!   road (default [`DEFAULT_POLE_HEIGHT`]), tilted by a small seeded roll and pitch (each
//!   uniform in ±[`MAX_TILT_DEG`], per frame or per sequence), road users all around it,
//!   and every road user within [`ALL_ROUND_RANGE`] labelled whatever its direction (no
//!   camera-view filter; `synth.json` says `"labels": "all-round"`).
//!
//! Frames with a pole: the points are written as the tilted sensor reports them (its own
//! frame); the labels (and [`super::SimObject::box3d`]) are in the *levelled* sensor
//! frame: origin at the sensor, z up, the road about `HEIGHT` below. The pose that takes
//! the points there is `0,0,0,roll,pitch,0` ([`Tilt::pose`], the `mount::Pose`
//! convention), written per frame / per sequence into `synth.json`; `cyolo ground`
//! recovers it from the points. The rays are cast from the levelled sensor with the beam
//! pattern level and the points then turned into the tilted frame, so the rings on the
//! road are those of a level sensor (a 1.5° tilt moves them by under 2 %); in a `--pcap`
//! capture each firing's ray is tilted instead, so there the pattern is exact.

use super::SimObject;
use crate::kitti::{self, Calib, Label, OCCLUSION_UNSET};
use crate::mount::Pose;
use crate::pointcloud::Point;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::str::FromStr;

/// Height of `--mount pole` without a height, metres.
pub const DEFAULT_POLE_HEIGHT: f32 = 5.0;
/// Largest roll and pitch of a pole-mounted sensor, degrees.
pub const MAX_TILT_DEG: f32 = 1.5;
/// Road users this close to a pole-mounted sensor (BEV distance) are labelled, metres.
pub const ALL_ROUND_RANGE: f32 = 40.0;
/// Pole heights accepted, metres.
pub const POLE_HEIGHTS: (f32, f32) = (1.0, 20.0);

/// How the simulated sensor is mounted (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Mount {
    /// On a car's roof (frames) / the legacy low roadside sensor (sequences).
    #[default]
    Roof,
    /// On a pole at the kerb, this many metres above the road.
    Pole {
        /// Sensor height above the road, metres.
        height: f32,
    },
}

/// Why a `--mount` value was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MountError {
    /// Neither `roof` nor `pole[:HEIGHT]`.
    #[error("mount {0:?}: expected roof, pole or pole:HEIGHT (metres, e.g. pole:6)")]
    Kind(String),
    /// A height that is not a number in range.
    #[error(
        "mount {0:?}: the pole height must be a number of metres in [{lo}, {hi}]",
        lo = POLE_HEIGHTS.0,
        hi = POLE_HEIGHTS.1
    )]
    Height(String),
}

impl Mount {
    /// True for [`Mount::Roof`] (`synth.json` then stays as it was).
    pub fn is_roof(&self) -> bool {
        *self == Mount::Roof
    }

    /// The pole's height, if on a pole.
    pub fn pole_height(&self) -> Option<f32> {
        match *self {
            Mount::Roof => None,
            Mount::Pole { height } => Some(height),
        }
    }
}

impl FromStr for Mount {
    type Err = MountError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        match t.split_once(':') {
            None if t.eq_ignore_ascii_case("roof") => Ok(Mount::Roof),
            None if t.eq_ignore_ascii_case("pole") => Ok(Mount::Pole {
                height: DEFAULT_POLE_HEIGHT,
            }),
            Some((kind, h)) if kind.eq_ignore_ascii_case("pole") => {
                let height: f32 = h
                    .trim()
                    .parse()
                    .map_err(|_| MountError::Height(s.to_string()))?;
                if !(POLE_HEIGHTS.0..=POLE_HEIGHTS.1).contains(&height) {
                    return Err(MountError::Height(s.to_string()));
                }
                Ok(Mount::Pole { height })
            }
            _ => Err(MountError::Kind(s.to_string())),
        }
    }
}

impl fmt::Display for Mount {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Mount::Roof => f.write_str("roof"),
            Mount::Pole { height } => write!(f, "pole:{height}"),
        }
    }
}

impl serde::Serialize for Mount {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// A pole-mounted sensor's tilt: roll and pitch in degrees (`mount::Pose` convention).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Tilt {
    /// Roll about x, degrees (positive: left side up).
    pub roll_deg: f32,
    /// Pitch about y, degrees (positive: nose down).
    pub pitch_deg: f32,
}

impl Tilt {
    /// Draws a tilt, each angle uniform in ±[`MAX_TILT_DEG`].
    pub fn sample(rng: &mut ChaCha8Rng) -> Tilt {
        Tilt {
            roll_deg: rng.random_range(-MAX_TILT_DEG..MAX_TILT_DEG),
            pitch_deg: rng.random_range(-MAX_TILT_DEG..MAX_TILT_DEG),
        }
    }

    /// The pose that levels the sensor's points: sensor frame → levelled frame.
    pub fn pose(&self) -> Pose {
        Pose::from_xyz_rpy(
            [0.0; 3],
            [f64::from(self.roll_deg), f64::from(self.pitch_deg), 0.0],
        )
    }

    /// Turns points of the levelled frame into the tilted sensor's frame.
    pub fn to_sensor(&self, points: &mut [Point]) {
        self.pose().inverse().transform_points(points);
    }

    /// A ray's (azimuth, elevation) in degrees, sensor frame → levelled frame.
    pub fn ray_to_level(&self, (az, el): (f32, f32)) -> (f32, f32) {
        let (sa, ca) = az.to_radians().sin_cos();
        let (se, ce) = el.to_radians().sin_cos();
        let [x, y, z] = self.pose().apply([ce * ca, ce * sa, se]);
        (
            y.atan2(x).to_degrees(),
            z.clamp(-1.0, 1.0).asin().to_degrees(),
        )
    }
}

/// The all-round label of a road user, `None` beyond [`ALL_ROUND_RANGE`]: its class with
/// at least `min_points` points, `DontCare` (3D box kept, for a bird's-eye evaluation to
/// ignore) with fewer. The 3D box is in the rectified camera frame of `calib` as KITTI's
/// are, also behind the camera; the 2D box is the projection where it falls inside the
/// image and `0 0 0 0` otherwise, `truncated` then 0. Returns the label and whether it
/// counts as seen.
pub fn all_round_label(o: &SimObject, calib: &Calib, min_points: usize) -> Option<(Label, bool)> {
    let b = &o.box3d;
    if b.x.hypot(b.y) > ALL_ROUND_RANGE {
        return None;
    }
    let mut label = kitti::box_to_label(b, o.class.name(), None, calib, super::IMAGE_SIZE);
    if !super::in_image(&label.bbox) || label.truncated >= 0.95 {
        (label.bbox, label.truncated) = ([0.0; 4], 0.0);
    }
    let seen = o.points_on >= min_points;
    if seen {
        label.occluded = o.occlusion;
    } else {
        label.kind = "DontCare".to_string();
        (label.truncated, label.occluded, label.alpha) = (-1.0, OCCLUSION_UNSET, -10.0);
    }
    Some((label, seen))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn parses_and_refuses_mounts() {
        assert_eq!("roof".parse::<Mount>(), Ok(Mount::Roof));
        assert_eq!("pole".parse::<Mount>(), Ok(Mount::Pole { height: 5.0 }));
        assert_eq!("pole:6".parse::<Mount>(), Ok(Mount::Pole { height: 6.0 }));
        assert_eq!(Mount::Pole { height: 6.5 }.to_string(), "pole:6.5");
        for bad in [
            "pole:-1", "pole:0", "pole:abc", "pole:", "pole:25", "pole:nan",
        ] {
            let e = bad.parse::<Mount>().unwrap_err();
            assert!(matches!(e, MountError::Height(_)), "{bad}: {e}");
            assert!(e.to_string().contains("pole height"), "{e}");
        }
        for bad in ["tower", "", "roof:2", "gantry:5"] {
            let e = bad.parse::<Mount>().unwrap_err();
            assert!(e.to_string().contains("expected roof, pole"), "{bad}: {e}");
        }
    }

    #[test]
    fn tilts_are_small_seeded_and_invert() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let t = Tilt::sample(&mut rng);
        assert_eq!(t, Tilt::sample(&mut ChaCha8Rng::seed_from_u64(3)));
        assert!(t.roll_deg.abs() <= MAX_TILT_DEG && t.pitch_deg.abs() <= MAX_TILT_DEG);
        assert!(t.roll_deg != 0.0 && t.pitch_deg != 0.0);
        let level = [Point::new(20.0, -3.0, -5.0, 0.5)];
        let mut p = level;
        t.to_sensor(&mut p);
        assert!((p[0].z - level[0].z).abs() > 0.01, "the tilt moves points");
        t.pose().transform_points(&mut p);
        assert!((p[0].x - 20.0).abs() < 1e-4 && (p[0].z + 5.0).abs() < 1e-4);
        // A nose-down pitch: a ray level in the sensor frame points down once levelled.
        let down = Tilt {
            roll_deg: 0.0,
            pitch_deg: 1.0,
        };
        let (az, el) = down.ray_to_level((0.0, 0.0));
        assert!(az.abs() < 1e-4 && (el + 1.0).abs() < 1e-4, "{az} {el}");
    }
}
