//! Constant-velocity Kalman filter over `[x, y, vx, vy]` and exponential smoothing of
//! box size and yaw.

use std::f64::consts::{PI, TAU};

type M4 = [[f64; 4]; 4];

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
    x: [f64; 4],
    p: M4,
    params: CvParams,
}

fn mat_mul(a: &M4, b: &M4) -> M4 {
    let mut c = [[0.0; 4]; 4];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn transpose(a: &M4) -> M4 {
    let mut t = [[0.0; 4]; 4];
    for (i, row) in a.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            t[j][i] = *v;
        }
    }
    t
}

fn symmetrize(p: &mut M4) {
    let t = transpose(p);
    for (row, trow) in p.iter_mut().zip(t.iter()) {
        for (v, tv) in row.iter_mut().zip(trow.iter()) {
            *v = 0.5 * (*v + tv);
        }
    }
}

fn inv2(s: &[[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    Some([
        [s[1][1] / det, -s[0][1] / det],
        [-s[1][0] / det, s[0][0] / det],
    ])
}

impl CvKalman {
    /// A filter born at position `(x, y)` with zero velocity: position variance is the
    /// measurement variance, velocity variance `init_vel_std²`.
    pub fn new(x: f64, y: f64, params: CvParams) -> Self {
        let pv = params.meas_std_m * params.meas_std_m;
        let vv = params.init_vel_std * params.init_vel_std;
        let mut p = [[0.0; 4]; 4];
        p[0][0] = pv;
        p[1][1] = pv;
        p[2][2] = vv;
        p[3][3] = vv;
        CvKalman {
            x: [x, y, 0.0, 0.0],
            p,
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
        let mut f = [[0.0; 4]; 4];
        for (i, row) in f.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        f[0][2] = dt;
        f[1][3] = dt;
        let x = self.x;
        self.x = [x[0] + dt * x[2], x[1] + dt * x[3], x[2], x[3]];
        let mut p = mat_mul(&mat_mul(&f, &self.p), &transpose(&f));
        let q = self.params.accel_psd;
        let (q_pp, q_pv, q_vv) = (q * dt.powi(3) / 3.0, q * dt * dt / 2.0, q * dt);
        for axis in 0..2 {
            let (pi, vi) = (axis, axis + 2);
            p[pi][pi] += q_pp;
            p[pi][vi] += q_pv;
            p[vi][pi] += q_pv;
            p[vi][vi] += q_vv;
        }
        symmetrize(&mut p);
        self.p = p;
    }

    /// The innovation covariance `S = H P Hᵀ + R` of a position measurement, m².
    pub fn innovation_covariance(&self) -> [[f64; 2]; 2] {
        let r = self.params.meas_std_m * self.params.meas_std_m;
        [
            [self.p[0][0] + r, self.p[0][1]],
            [self.p[1][0], self.p[1][1] + r],
        ]
    }

    /// The squared Mahalanobis distance of a measured position from the predicted one
    /// (χ² with 2 degrees of freedom); infinite when `S` is singular.
    pub fn mahalanobis2(&self, x: f64, y: f64) -> f64 {
        let Some(si) = inv2(&self.innovation_covariance()) else {
            return f64::INFINITY;
        };
        let (dx, dy) = (x - self.x[0], y - self.x[1]);
        dx * (si[0][0] * dx + si[0][1] * dy) + dy * (si[1][0] * dx + si[1][1] * dy)
    }

    /// Corrects the state with a measured position `(x, y)`. Non-finite input does nothing.
    pub fn update(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let Some(si) = inv2(&self.innovation_covariance()) else {
            return;
        };
        // K = P Hᵀ S⁻¹ (4×2).
        let mut k = [[0.0; 2]; 4];
        for (i, row) in k.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = self.p[i][0] * si[0][c] + self.p[i][1] * si[1][c];
            }
        }
        let innov = [x - self.x[0], y - self.x[1]];
        for (i, row) in k.iter().enumerate() {
            self.x[i] += row[0] * innov[0] + row[1] * innov[1];
        }
        // P = (I - K H) P.
        let old = self.p;
        for ((row, old_row), k_row) in self.p.iter_mut().zip(old.iter()).zip(k.iter()) {
            for (j, v) in row.iter_mut().enumerate() {
                *v = old_row[j] - k_row[0] * old[0][j] - k_row[1] * old[1][j];
            }
        }
        symmetrize(&mut self.p);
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
    pub fn covariance(&self) -> &[[f64; 4]; 4] {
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
        assert!(s[0][0] > 0.04 && s[1][1] > 0.04);
        assert!(kf.mahalanobis2(kf.position()[0], kf.position()[1]) < 1e-12);
        assert!(kf.mahalanobis2(kf.position()[0] + 5.0, kf.position()[1]) > 9.0);
    }

    #[test]
    fn predict_grows_uncertainty() {
        let mut kf = CvKalman::new(1.0, 2.0, CvParams::default());
        kf.update(1.0, 2.0);
        let before = kf.covariance()[0][0];
        kf.predict(0.5);
        assert!(kf.covariance()[0][0] > before);
        kf.predict(f64::NAN);
        kf.update(f64::NAN, 0.0);
        assert!(kf.position().iter().all(|v| v.is_finite()));
    }
}
