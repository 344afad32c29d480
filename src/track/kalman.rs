//! Constant-velocity Kalman filter over `[x, y, vx, vy]` and exponential smoothing of
//! box size and yaw.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};
use std::f64::consts::{PI, TAU};

/// Noise parameters of [`CvKalman`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CvParams {
    /// Spectral density of the white-noise acceleration, m²/s³ (per axis).
    pub accel_psd: f64,
    /// Standard deviation of a measured centre position, metres (per axis).
    pub meas_std_m: f64,
    /// Standard deviation of the unknown velocity at birth, m/s (per axis).
    pub init_vel_std: f64,
}

impl Default for CvParams {
    fn default() -> Self {
        CvParams {
            accel_psd: 2.0,
            meas_std_m: 0.2,
            init_vel_std: 10.0,
        }
    }
}

/// A constant-velocity Kalman filter over the state `[x, y, vx, vy]` (metres, m/s),
/// measuring position `[x, y]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CvKalman {
    x: Vector4<f64>,
    p: Matrix4<f64>,
    params: CvParams,
}

/// The measurement matrix: position out of `[x, y, vx, vy]`.
fn h() -> Matrix2x4<f64> {
    Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
}

/// `(P + Pᵀ) / 2`: keeps the covariance symmetric against rounding.
fn symmetrize(p: &Matrix4<f64>) -> Matrix4<f64> {
    (p + p.transpose()) * 0.5
}

/// The inverse of an innovation covariance; `None` unless its determinant is positive
/// and finite.
fn inv2(s: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let det = s.determinant();
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    s.try_inverse()
}

impl CvKalman {
    /// A filter born at position `(x, y)` with zero velocity: position variance is the
    /// measurement variance, velocity variance `init_vel_std²`.
    pub fn new(x: f64, y: f64, params: CvParams) -> Self {
        let pv = params.meas_std_m * params.meas_std_m;
        let vv = params.init_vel_std * params.init_vel_std;
        CvKalman {
            x: Vector4::new(x, y, 0.0, 0.0),
            p: Matrix4::from_diagonal(&Vector4::new(pv, pv, vv, vv)),
            params,
        }
    }

    /// The noise parameters.
    pub fn params(&self) -> &CvParams {
        &self.params
    }

    /// Propagates the state `dt` seconds ahead. A non-finite or non-positive `dt` does nothing.
    pub fn predict(&mut self, dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        self.x = f * self.x;
        let q = self.params.accel_psd;
        let (q_pp, q_pv, q_vv) = (q * dt.powi(3) / 3.0, q * dt * dt / 2.0, q * dt);
        let mut noise = Matrix4::zeros();
        for axis in 0..2 {
            let (pi, vi) = (axis, axis + 2);
            noise[(pi, pi)] = q_pp;
            noise[(pi, vi)] = q_pv;
            noise[(vi, pi)] = q_pv;
            noise[(vi, vi)] = q_vv;
        }
        self.p = symmetrize(&(f * self.p * f.transpose() + noise));
    }

    /// The innovation covariance `S = H P Hᵀ + R` of a position measurement, m².
    pub fn innovation_covariance(&self) -> Matrix2<f64> {
        let r = self.params.meas_std_m * self.params.meas_std_m;
        self.p.fixed_view::<2, 2>(0, 0) + Matrix2::from_diagonal_element(r)
    }

    /// The squared Mahalanobis distance of a measured position from the predicted one
    /// (χ² with 2 degrees of freedom); infinite when `S` is singular.
    pub fn mahalanobis2(&self, x: f64, y: f64) -> f64 {
        let Some(si) = inv2(&self.innovation_covariance()) else {
            return f64::INFINITY;
        };
        let d = Vector2::new(x, y) - h() * self.x;
        d.dot(&(si * d))
    }

    /// Corrects the state with a measured position `(x, y)`. Non-finite input does nothing.
    pub fn update(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let Some(si) = inv2(&self.innovation_covariance()) else {
            return;
        };
        let h = h();
        // K = P Hᵀ S⁻¹ (4×2).
        let k = self.p * h.transpose() * si;
        self.x += k * (Vector2::new(x, y) - h * self.x);
        // P = (I - K H) P.
        self.p = symmetrize(&((Matrix4::identity() - k * h) * self.p));
    }

    /// The estimated position `[x, y]`, metres.
    pub fn position(&self) -> [f64; 2] {
        [self.x[0], self.x[1]]
    }

    /// The estimated velocity `[vx, vy]`, m/s.
    pub fn velocity(&self) -> [f64; 2] {
        [self.x[2], self.x[3]]
    }

    /// The state covariance, rows and columns in `[x, y, vx, vy]` order.
    pub fn covariance(&self) -> &Matrix4<f64> {
        &self.p
    }
}

/// Wraps an angle to `(-π, π]`; non-finite input is returned unchanged.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI { r + TAU } else { r }
}

/// Exponential smoothing: `prev + alpha·(meas − prev)`, `alpha` in `[0, 1]`
/// (1 takes the measurement). A non-finite measurement keeps `prev`.
pub fn smooth(prev: f64, meas: f64, alpha: f64) -> f64 {
    if !meas.is_finite() {
        return prev;
    }
    prev + alpha.clamp(0.0, 1.0) * (meas - prev)
}

/// How close to a half turn a yaw difference must be to count as a heading flip: 30°.
pub const FLIP_TOLERANCE_RAD: f64 = PI / 6.0;

/// Smooths a yaw continuously: a measured yaw within [`FLIP_TOLERANCE_RAD`] of the
/// opposite of `prev` (a BEV detector's heading flip) is turned by π first; the step is
/// taken along the shorter arc and the result wrapped to `(-π, π]`.
pub fn smooth_yaw(prev: f64, meas: f64, alpha: f64) -> f64 {
    if !meas.is_finite() {
        return prev;
    }
    let mut d = wrap_angle(meas - prev);
    if d.abs() > PI - FLIP_TOLERANCE_RAD {
        d = wrap_angle(d + PI);
    }
    wrap_angle(prev + alpha.clamp(0.0, 1.0) * d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_is_half_open() {
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-9);
        assert!((wrap_angle(0.5 + TAU) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 2.0 * TAU) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn yaw_flip_is_undone_and_wrap_is_crossed() {
        // A flipped measurement keeps the heading.
        assert!((smooth_yaw(0.1, 0.1 - PI, 0.5) - 0.1).abs() < 1e-12);
        assert!((smooth_yaw(0.1, 0.1 + PI + 0.2, 1.0) - 0.3).abs() < 1e-12);
        // Across ±π the short arc is taken.
        let y = smooth_yaw(PI - 0.1, -PI + 0.1, 0.5);
        assert!((y.abs() - PI).abs() < 1e-12, "{y}");
        // A real 90° turn is followed.
        assert!((smooth_yaw(0.0, PI / 2.0, 1.0) - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn converges_to_constant_velocity() {
        let mut kf = CvKalman::new(0.0, 0.0, CvParams::default());
        for k in 1..=30 {
            kf.predict(0.1);
            let t = k as f64 * 0.1;
            kf.update(5.0 * t, -2.0 * t);
        }
        let v = kf.velocity();
        assert!(
            (v[0] - 5.0).abs() < 0.05 && (v[1] + 2.0).abs() < 0.05,
            "{v:?}"
        );
        let s = kf.innovation_covariance();
        assert!(s[(0, 0)] > 0.04 && s[(1, 1)] > 0.04);
        assert!(kf.mahalanobis2(kf.position()[0], kf.position()[1]) < 1e-12);
        assert!(kf.mahalanobis2(kf.position()[0] + 5.0, kf.position()[1]) > 9.0);
    }

    #[test]
    fn predict_grows_uncertainty() {
        let mut kf = CvKalman::new(1.0, 2.0, CvParams::default());
        kf.update(1.0, 2.0);
        let before = kf.covariance()[(0, 0)];
        kf.predict(0.5);
        assert!(kf.covariance()[(0, 0)] > before);
        kf.predict(f64::NAN);
        kf.update(f64::NAN, 0.0);
        assert!(kf.position().iter().all(|v| v.is_finite()));
    }
}
