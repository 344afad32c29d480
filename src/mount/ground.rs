//! Ground-plane estimate (RANSAC) and the pose that puts the ground where the model expects it.
//!
//! The detector was trained on KITTI, whose Velodyne sits about 1.73 m above a level road:
//! the road lies near `z = -1.73` in the LiDAR frame and the BEV height channel is scaled
//! over a fixed `z` range. A sensor mounted higher, lower or tilted needs a [`Pose`] that
//! levels its ground and shifts it to that height. [`estimate`] finds the ground plane in a
//! cloud in the sensor's own frame and [`GroundPlane::pose`] proposes that pose.
//!
//! # Method
//!
//! 1. Non-finite points are dropped; at most [`GroundConfig::max_sample_points`] points are
//!    drawn at random for the search (all of them are used for the refinement).
//! 2. RANSAC: [`GroundConfig::iterations`] times, three random points define a plane; its
//!    normal is turned to point up (+z). Planes tilted more than
//!    [`GroundConfig::max_tilt_deg`] from the sensor's +z are discarded (walls).
//! 3. **The lowest large plane wins**: a candidate is rejected when more than
//!    [`GroundConfig::max_below_fraction`] of the points lie more than
//!    [`GroundConfig::below_margin_m`] *below* it. Car roofs, loading docks, a truck's own
//!    bed or a table top seen from above have the real ground under them, the real ground has
//!    (almost) nothing under it. Among the others, the plane with the most points within
//!    [`GroundConfig::inlier_distance_m`] wins.
//! 4. The winner is refined by a total-least-squares fit (the smallest-eigenvalue direction
//!    of the inliers' covariance, from nalgebra's symmetric eigen solver) over all points,
//!    three times, re-selecting inliers each time.
//!
//! All randomness comes from a ChaCha8 generator seeded with [`GroundConfig::seed`]: the same
//! points and configuration always give the same plane.

use super::pose::Pose;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Refinement rounds after RANSAC.
const REFINE_ROUNDS: usize = 3;

/// Settings of [`estimate`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct GroundConfig {
    /// RANSAC candidate planes tried.
    pub iterations: usize,
    /// A point within this distance (m) of a plane is one of its inliers.
    pub inlier_distance_m: f64,
    /// The plane's normal must be within this angle (degrees) of the sensor's +z.
    pub max_tilt_deg: f64,
    /// Seed of the random generator (same seed, same points: same plane).
    pub seed: u64,
    /// The sensor height above the road (m) that the model expects (KITTI: 1.73). Not used
    /// by [`estimate`]; pass it to [`GroundPlane::pose`].
    pub sensor_height_m: f64,
    /// Fewest finite points [`estimate`] accepts.
    pub min_points: usize,
    /// Points drawn at random for the RANSAC search when there are more.
    pub max_sample_points: usize,
    /// A point this far (m) or farther below a candidate plane counts against it.
    pub below_margin_m: f64,
    /// A candidate with more than this fraction of all points below it (by
    /// [`below_margin_m`](Self::below_margin_m)) is rejected: the ground is the lowest plane.
    pub max_below_fraction: f64,
    /// The winning plane must hold at least this fraction of the points as inliers.
    pub min_inlier_fraction: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            iterations: 300,
            inlier_distance_m: 0.1,
            max_tilt_deg: 45.0,
            seed: 0,
            sensor_height_m: 1.73,
            min_points: 100,
            max_sample_points: 20_000,
            below_margin_m: 0.5,
            max_below_fraction: 0.05,
            min_inlier_fraction: 0.05,
        }
    }
}

impl GroundConfig {
    /// Checks the settings (positive distances and counts, fractions in `[0, 1]`, tilt in
    /// `(0, 90]`).
    pub fn validate(&self) -> Result<(), GroundError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let fraction = |v: f64| (0.0..=1.0).contains(&v);
        let problem = if self.iterations == 0 {
            Some("iterations must be at least 1")
        } else if !positive(self.inlier_distance_m) {
            Some("inlier_distance_m must be positive")
        } else if !(self.max_tilt_deg > 0.0 && self.max_tilt_deg <= 90.0) {
            Some("max_tilt_deg must be in (0, 90]")
        } else if !self.sensor_height_m.is_finite() {
            Some("sensor_height_m must be finite")
        } else if self.max_sample_points < 3 {
            Some("max_sample_points must be at least 3")
        } else if !positive(self.below_margin_m) {
            Some("below_margin_m must be positive")
        } else if !fraction(self.max_below_fraction) || !fraction(self.min_inlier_fraction) {
            Some("max_below_fraction and min_inlier_fraction must be in [0, 1]")
        } else {
            None
        };
        problem.map_or(Ok(()), |p| Err(GroundError::Config(p)))
    }
}

/// Why no ground plane was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GroundError {
    /// Too few finite points to fit a plane.
    #[error("too few points for a ground plane: {found} finite, need at least {needed}")]
    TooFewPoints {
        /// Finite points given.
        found: usize,
        /// The minimum ([`GroundConfig::min_points`], at least 3).
        needed: usize,
    },
    /// No candidate plane passed the tilt, lowest-plane and inlier tests.
    #[error(
        "no ground plane found among {points} points: the best plane within {max_tilt_deg}° \
         of level without many points below it holds {best_inliers} inliers (need {needed}); \
         the largest plane within {max_tilt_deg}° holds {largest_inliers} with {largest_below} \
         points well below it"
    )]
    NoPlane {
        /// [`GroundConfig::max_tilt_deg`].
        max_tilt_deg: f64,
        /// Points searched.
        points: usize,
        /// Inliers needed ([`GroundConfig::min_inlier_fraction`] of the points).
        needed: usize,
        /// Inliers of the best acceptable candidate (0 if none was acceptable).
        best_inliers: usize,
        /// Inliers of the largest candidate within the tilt limit, acceptable or not.
        largest_inliers: usize,
        /// Points more than [`GroundConfig::below_margin_m`] below that largest candidate.
        largest_below: usize,
    },
    /// An invalid [`GroundConfig`].
    #[error("invalid ground configuration: {0}")]
    Config(&'static str),
}

/// A plane `normal · p + d = 0` in the sensor's frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundPlane {
    /// Unit normal, pointing up (`normal[2] > 0`).
    pub normal: [f64; 3],
    /// Offset: `normal · p + d` is the signed height of `p` above the plane, so `d` is the
    /// sensor origin's height above it.
    pub d: f64,
    /// Points within [`GroundConfig::inlier_distance_m`] of the plane.
    pub inliers: usize,
    /// Finite points considered.
    pub points: usize,
}

impl GroundPlane {
    /// The sensor origin's height above the plane (m).
    pub fn height_m(&self) -> f64 {
        self.d
    }

    /// Angle between the plane's normal and the sensor's +z (degrees).
    pub fn tilt_deg(&self) -> f64 {
        self.normal[2].clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Fraction of the points that are inliers.
    pub fn inlier_fraction(&self) -> f64 {
        if self.points == 0 {
            0.0
        } else {
            self.inliers as f64 / self.points as f64
        }
    }

    /// Signed height of `p` above the plane (m; negative below).
    pub fn height_of(&self, p: [f64; 3]) -> f64 {
        Vector3::from(self.normal).dot(&Vector3::from(p)) + self.d
    }

    /// The pose that levels this plane and puts it at `z = -sensor_height_m` (the model's
    /// convention: sensor 1.73 m above the road).
    ///
    /// Its rotation is `Ry(pitch)·Rx(roll)` with no yaw (heading unchanged, in the
    /// convention of [`Pose::from_xyz_rpy`]): roll `atan2(n_y, n_z)` zeroes the normal's y,
    /// then pitch `atan2(-n_x, √(n_y² + n_z²))` its x. The translation is along z only,
    /// `height_m() - sensor_height_m`. To keep a mounting yaw as well, follow it with a pure
    /// yaw ([`Pose::then`]); the ground stays level at the same height.
    pub fn pose(&self, sensor_height_m: f64) -> Pose {
        let [nx, ny, nz] = self.normal;
        let roll = ny.atan2(nz);
        let pitch = (-nx).atan2(ny.hypot(nz));
        Pose::from_xyz_rpy(
            [0.0, 0.0, self.d - sensor_height_m],
            [roll.to_degrees(), pitch.to_degrees(), 0.0],
        )
    }
}

/// Estimates the ground plane of a cloud in the sensor's frame (see the [module
/// docs](self)). Non-finite points are ignored. Deterministic for a given
/// [`GroundConfig::seed`].
pub fn estimate(points: &[[f32; 3]], cfg: &GroundConfig) -> Result<GroundPlane, GroundError> {
    cfg.validate()?;
    let all: Vec<[f64; 3]> = points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| p.map(f64::from))
        .collect();
    let needed = cfg.min_points.max(3);
    if all.len() < needed {
        return Err(GroundError::TooFewPoints {
            found: all.len(),
            needed,
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let sample: Vec<[f64; 3]> = if all.len() > cfg.max_sample_points {
        (0..cfg.max_sample_points)
            .map(|_| all[rng.random_range(0..all.len())])
            .collect()
    } else {
        all.clone()
    };

    let min_nz = cfg.max_tilt_deg.to_radians().cos();
    let max_below = (cfg.max_below_fraction * sample.len() as f64).floor() as usize;
    let needed_inliers = ((cfg.min_inlier_fraction * sample.len() as f64).ceil() as usize).max(3);
    let mut best: Option<(usize, Plane)> = None;
    let (mut largest_inliers, mut largest_below) = (0usize, 0usize);
    for _ in 0..cfg.iterations {
        let (i, j, k) = three_distinct(&mut rng, sample.len());
        let Some(plane) = Plane::through(sample[i], sample[j], sample[k]) else {
            continue;
        };
        if plane.n[2] < min_nz {
            continue;
        }
        let (mut inliers, mut below) = (0usize, 0usize);
        for &p in &sample {
            let h = plane.height_of(p);
            if h.abs() <= cfg.inlier_distance_m {
                inliers += 1;
            } else if h <= -cfg.below_margin_m {
                below += 1;
            }
        }
        if inliers > largest_inliers {
            (largest_inliers, largest_below) = (inliers, below);
        }
        if below > max_below {
            continue;
        }
        if best.is_none_or(|(n, _)| inliers > n) {
            best = Some((inliers, plane));
        }
    }
    let best_inliers = best.map_or(0, |(n, _)| n);
    let Some((_, mut plane)) = best.filter(|&(n, _)| n >= needed_inliers) else {
        return Err(GroundError::NoPlane {
            max_tilt_deg: cfg.max_tilt_deg,
            points: sample.len(),
            needed: needed_inliers,
            best_inliers,
            largest_inliers,
            largest_below,
        });
    };

    for _ in 0..REFINE_ROUNDS {
        let inliers: Vec<[f64; 3]> = all
            .iter()
            .copied()
            .filter(|&p| plane.height_of(p).abs() <= cfg.inlier_distance_m)
            .collect();
        match Plane::fit(&inliers) {
            Some(fitted) => plane = fitted,
            None => break,
        }
    }
    let inliers = all
        .iter()
        .filter(|&&p| plane.height_of(p).abs() <= cfg.inlier_distance_m)
        .count();
    Ok(GroundPlane {
        normal: plane.n.into(),
        d: plane.d,
        inliers,
        points: all.len(),
    })
}

/// A plane with a unit, upward normal.
#[derive(Debug, Clone, Copy)]
struct Plane {
    n: Vector3<f64>,
    d: f64,
}

impl Plane {
    /// The plane through a point with a normal (normalised and turned up); `None` when the
    /// normal is (nearly) zero.
    fn new(point: Vector3<f64>, normal: Vector3<f64>) -> Option<Self> {
        let len = normal.norm();
        if len.is_nan() || len <= 1e-12 {
            return None;
        }
        let sign = if normal.z < 0.0 { -1.0 } else { 1.0 };
        let n = normal.map(|v| sign * v / len);
        Some(Self {
            n,
            d: -n.dot(&point),
        })
    }

    /// The plane through three points; `None` when they are (nearly) collinear.
    fn through(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<Self> {
        let a = Vector3::from(a);
        let u = Vector3::from(b) - a;
        let v = Vector3::from(c) - a;
        let n = u.cross(&v);
        // Reject slivers: |u × v| = |u||v| sin θ must not be tiny relative to |u||v|.
        let scale = u.norm() * v.norm();
        let area = n.norm();
        if area.is_nan() || area <= 1e-6 * scale {
            return None;
        }
        Self::new(a, n)
    }

    /// Total-least-squares plane through points (their centroid, normal along the
    /// covariance's smallest eigenvector); `None` for fewer than three points.
    fn fit(points: &[[f64; 3]]) -> Option<Self> {
        if points.len() < 3 {
            return None;
        }
        let count = points.len() as f64;
        let c = points
            .iter()
            .fold(Vector3::zeros(), |c, p| c + Vector3::from(*p) / count);
        let cov = points.iter().fold(Matrix3::zeros(), |cov, p| {
            let q = Vector3::from(*p) - c;
            cov + q * q.transpose()
        });
        Self::new(c, smallest_eigenvector(cov))
    }

    fn height_of(&self, p: [f64; 3]) -> f64 {
        self.n.dot(&Vector3::from(p)) + self.d
    }
}

/// Three distinct indices below `n` (`n >= 3`).
fn three_distinct(rng: &mut ChaCha8Rng, n: usize) -> (usize, usize, usize) {
    let i = rng.random_range(0..n);
    let mut j = rng.random_range(0..n - 1);
    if j >= i {
        j += 1;
    }
    let mut k = rng.random_range(0..n - 2);
    for m in [i.min(j), i.max(j)] {
        if k >= m {
            k += 1;
        }
    }
    (i, j, k)
}

/// Eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix.
fn smallest_eigenvector(a: Matrix3<f64>) -> Vector3<f64> {
    let eigen = a.symmetric_eigen();
    eigen
        .eigenvectors
        .column(eigen.eigenvalues.imin())
        .into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A street seen by a level sensor `height` m above the road, in the level frame: ring
    /// returns on the road, two building walls, three car-sized boxes on the road, a few
    /// returns below the road (noise), all with ±1 cm noise.
    fn street(height: f64, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut noise = move || rng.random_range(-0.01..0.01);
        let mut pts = Vec::new();
        let ground = -height;
        for ring in 0..24 {
            let range = 3.0 + 1.5 * f64::from(ring);
            for step in 0..360 {
                let az = f64::from(step).to_radians();
                let (x, y) = (range * az.cos(), range * az.sin());
                if y.abs() < 9.0 {
                    pts.push([x + noise(), y + noise(), ground + noise()]);
                }
            }
        }
        for side in [-9.0, 9.0] {
            for i in 0..200 {
                for j in 0..20 {
                    let x = -30.0 + 0.3 * f64::from(i);
                    let z = ground + 0.3 * f64::from(j);
                    pts.push([x + noise(), side + noise(), z + noise()]);
                }
            }
        }
        for (cx, cy) in [(8.0, 3.0), (15.0, -4.0), (-10.0, 2.5)] {
            for i in 0..40 {
                for j in 0..18 {
                    let x = cx - 2.0 + 0.1 * f64::from(i);
                    let y = cy - 0.9 + 0.1 * f64::from(j);
                    pts.push([x + noise(), y + noise(), ground + 1.5 + noise()]);
                }
                for k in 0..15 {
                    let x = cx - 2.0 + 0.1 * f64::from(i);
                    let z = ground + 0.1 * f64::from(k);
                    pts.push([x + noise(), cy - 0.9 + noise(), z + noise()]);
                }
            }
        }
        for i in 0..50 {
            pts.push([5.0 + f64::from(i), 0.0, ground - 0.8 + noise()]);
        }
        pts
    }

    fn angle_deg(a: impl Into<Vector3<f64>>, b: [f64; 3]) -> f64 {
        a.into().angle(&Vector3::from(b)).to_degrees()
    }

    #[test]
    fn recovers_a_tilted_ground_under_clutter() {
        let height = 2.4;
        // The sensor is rolled 4° and pitched -7° (nose up): its points are the level ones
        // seen through the inverse rotation.
        let level_from_sensor = Pose::from_xyz_rpy([0.0; 3], [4.0, -7.0, 0.0]);
        let sensor_from_level = level_from_sensor.inverse();
        let world = street(height, 1);
        let cloud: Vec<[f32; 3]> = world
            .iter()
            .map(|&p| sensor_from_level.apply_f64(p).map(|v| v as f32))
            .collect();
        let plane = estimate(&cloud, &GroundConfig::default()).unwrap();
        let want_normal = sensor_from_level.apply_f64([0.0, 0.0, 1.0]);
        let err = angle_deg(plane.normal, want_normal);
        assert!(err < 0.5, "normal off by {err}°: {plane:?}");
        assert!((plane.height_m() - height).abs() < 0.02, "{plane:?}");
        assert!((plane.tilt_deg() - angle_deg(want_normal, [0.0, 0.0, 1.0])).abs() < 0.5);
        assert!(plane.inlier_fraction() > 0.2, "{plane:?}");
        assert_eq!(plane.points, cloud.len());

        // The proposed pose levels the ground at the model's height, keeps the heading.
        let pose = plane.pose(1.73);
        assert!(pose.rpy_deg()[2].abs() < 1e-9);
        for (s, w) in cloud.iter().zip(&world) {
            let q = pose.apply_f64(s.map(f64::from));
            if (w[2] + height).abs() < 0.02 {
                assert!((q[2] + 1.73).abs() < 0.05, "ground point at {q:?}");
            }
        }
        // Box tops, 1.5 m above the road, end up 1.5 m above -1.73.
        let top = pose.apply_f64(sensor_from_level.apply_f64([8.0, 3.0, -height + 1.5]));
        assert!((top[2] - (1.5 - 1.73)).abs() < 0.03, "{top:?}");
        // Forward stays forward.
        let ahead = pose.apply_f64(sensor_from_level.apply_f64([20.0, 0.0, 0.0]));
        assert!(ahead[1].abs() < 0.1 && ahead[0] > 19.9, "{ahead:?}");
    }

    #[test]
    fn the_lowest_large_plane_wins() {
        // A big platform 0.8 m above the ground holds more points than the ground itself.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut cloud = Vec::new();
        for _ in 0..6000 {
            let (x, y) = (rng.random_range(2.0..12.0), rng.random_range(-5.0..5.0));
            cloud.push([x, y, -1.2 + rng.random_range(-0.01..0.01)]);
        }
        for _ in 0..4000 {
            let (x, y) = (rng.random_range(-20.0..30.0), rng.random_range(-20.0..20.0));
            cloud.push([x, y, -2.0 + rng.random_range(-0.01..0.01)]);
        }
        let plane = estimate(&cloud, &GroundConfig::default()).unwrap();
        assert!((plane.height_m() - 2.0).abs() < 0.02, "{plane:?}");
        // Without the lowest-plane rule the platform wins.
        let naive = GroundConfig {
            max_below_fraction: 1.0,
            ..GroundConfig::default()
        };
        let plane = estimate(&cloud, &naive).unwrap();
        assert!((plane.height_m() - 1.2).abs() < 0.02, "{plane:?}");
    }

    #[test]
    fn deterministic_for_a_seed() {
        let cloud: Vec<[f32; 3]> = street(1.9, 5).iter().map(|p| p.map(|v| v as f32)).collect();
        let cfg = GroundConfig {
            max_sample_points: 2000,
            ..GroundConfig::default()
        };
        let a = estimate(&cloud, &cfg).unwrap();
        assert_eq!(a, estimate(&cloud, &cfg).unwrap());
        assert!((a.height_m() - 1.9).abs() < 0.02, "{a:?}");
        let b = estimate(&cloud, &GroundConfig { seed: 9, ..cfg }).unwrap();
        assert!(angle_deg(a.normal, b.normal) < 0.5);
    }

    #[test]
    fn errors() {
        let cfg = GroundConfig::default();
        let few = vec![[1.0f32, 0.0, -1.7]; 50];
        assert_eq!(
            estimate(&few, &cfg),
            Err(GroundError::TooFewPoints {
                found: 50,
                needed: 100
            })
        );
        // NaN points do not count.
        let mut nan = vec![[f32::NAN, 0.0, 0.0]; 500];
        nan.extend(&few);
        assert!(matches!(
            estimate(&nan, &cfg),
            Err(GroundError::TooFewPoints { found: 50, .. })
        ));
        // Only a wall: nothing level enough.
        let wall: Vec<[f32; 3]> = (0..1000)
            .map(|i| [5.0, (i % 40) as f32 * 0.2, (i / 40) as f32 * 0.1])
            .collect();
        let err = estimate(&wall, &cfg).unwrap_err();
        assert!(matches!(err, GroundError::NoPlane { .. }), "{err}");
        assert!(err.to_string().contains("no ground plane"));
        let bad = GroundConfig {
            iterations: 0,
            ..cfg
        };
        assert!(matches!(estimate(&wall, &bad), Err(GroundError::Config(_))));
    }

    #[test]
    fn fit_finds_the_smallest_axis() {
        let pts: Vec<[f64; 3]> = (0..100)
            .map(|i| {
                let (x, y) = (f64::from(i % 10), f64::from(i / 10));
                [x, y, 0.3 * x - 0.2 * y + 1.0]
            })
            .collect();
        let plane = Plane::fit(&pts).unwrap();
        let want = [-0.3, 0.2, 1.0];
        assert!(angle_deg(plane.n, want) < 1e-6, "{plane:?}");
        for p in &pts {
            assert!(plane.height_of(*p).abs() < 1e-9);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..100 {
            let (i, j, k) = three_distinct(&mut rng, 3);
            assert!(i != j && j != k && i != k && i.max(j).max(k) < 3);
        }
    }
}
