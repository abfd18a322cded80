//! A planar extended Kalman filter over `[x, y, yaw, v, ω]` (unicycle, constant velocity),
//! updated with any subset of pose (x, y, yaw) and twist (v, ω) components, each with its
//! own covariance. The update is filterpy's `ExtendedKalmanFilter.update` (Joseph form), so
//! the two agree to rounding on the same scenario.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// State dimension.
pub const N: usize = 5;
/// State vector.
pub type State = SVector<f64, N>;
/// State covariance.
pub type Cov = SMatrix<f64, N, N>;

/// Index of each state component.
pub mod idx {
    /// x (m).
    pub const X: usize = 0;
    /// y (m).
    pub const Y: usize = 1;
    /// Heading (rad).
    pub const YAW: usize = 2;
    /// Forward speed (m/s).
    pub const V: usize = 3;
    /// Yaw rate (rad/s).
    pub const W: usize = 4;
}

/// The filter.
#[derive(Debug, Clone)]
pub struct Ekf {
    /// Mean.
    pub x: State,
    /// Covariance.
    pub p: Cov,
    /// Process noise density per state component (variance per second).
    pub q: [f64; N],
}

/// Outcome of one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Update {
    /// Applied.
    Accepted {
        /// Squared Mahalanobis distance of the innovation.
        d2: f64,
    },
    /// Refused by the Mahalanobis gate.
    Rejected {
        /// Squared Mahalanobis distance of the innovation.
        d2: f64,
    },
    /// Innovation covariance not invertible (or not finite): skipped.
    Singular,
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut r = a.rem_euclid(tau);
    if r > std::f64::consts::PI {
        r -= tau;
    }
    r
}

impl Ekf {
    /// A filter at `x` with covariance `p` and process noise density `q`.
    pub fn new(x: State, p: Cov, q: [f64; N]) -> Ekf {
        Ekf { x, p, q }
    }

    /// The motion model's Jacobian for a step of `dt` at the current mean.
    pub fn jacobian(&self, dt: f64) -> Cov {
        let (s, c) = self.x[idx::YAW].sin_cos();
        let v = self.x[idx::V];
        let mut f = Cov::identity();
        f[(idx::X, idx::YAW)] = -v * s * dt;
        f[(idx::X, idx::V)] = c * dt;
        f[(idx::Y, idx::YAW)] = v * c * dt;
        f[(idx::Y, idx::V)] = s * dt;
        f[(idx::YAW, idx::W)] = dt;
        f
    }

    /// Advances by `dt` seconds: `x ← f(x)`, `P ← F P Fᵀ + Q·dt`.
    pub fn predict(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let f = self.jacobian(dt);
        let (s, c) = self.x[idx::YAW].sin_cos();
        let v = self.x[idx::V];
        self.x[idx::X] += v * c * dt;
        self.x[idx::Y] += v * s * dt;
        self.x[idx::YAW] = wrap(self.x[idx::YAW] + self.x[idx::W] * dt);
        let q = Cov::from_diagonal(&SVector::<f64, N>::from_iterator(
            self.q.iter().map(|q| q * dt),
        ));
        self.p = f * self.p * f.transpose() + q;
    }

    /// Updates with a direct measurement `z` of the state components `rows` (covariance `r`);
    /// residuals of the heading are wrapped. `gate` is the Mahalanobis threshold (in standard
    /// deviations) above which the measurement is refused; `None` accepts everything.
    pub fn update(
        &mut self,
        rows: &[usize],
        z: &[f64],
        r: &DMatrix<f64>,
        gate: Option<f64>,
    ) -> Update {
        let m = rows.len();
        let mut h = DMatrix::<f64>::zeros(m, N);
        for (k, &i) in rows.iter().enumerate() {
            h[(k, i)] = 1.0;
        }
        let p = DMatrix::from_column_slice(N, N, self.p.as_slice());
        let x = DVector::from_column_slice(self.x.as_slice());
        let pht = &p * h.transpose();
        let s = &h * &pht + r;
        let Some(si) = s.clone().try_inverse() else {
            return Update::Singular;
        };
        if !si.iter().all(|v| v.is_finite()) {
            return Update::Singular;
        }
        let hx = &h * &x;
        let mut y = DVector::from_column_slice(z) - hx;
        for (k, &i) in rows.iter().enumerate() {
            if i == idx::YAW {
                y[k] = wrap(y[k]);
            }
        }
        let d2 = (y.transpose() * &si * &y)[(0, 0)];
        if let Some(g) = gate {
            if d2.is_nan() || d2 > g * g {
                return Update::Rejected { d2 };
            }
        }
        let k = &pht * &si;
        let x = x + &k * y;
        let i_kh = DMatrix::<f64>::identity(N, N) - &k * &h;
        let p = &i_kh * &p * i_kh.transpose() + &k * r * k.transpose();
        self.x = State::from_column_slice(x.as_slice());
        self.x[idx::YAW] = wrap(self.x[idx::YAW]);
        self.p = Cov::from_column_slice(p.as_slice());
        Update::Accepted { d2 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predicts_a_unicycle() {
        let mut f = Ekf::new(
            State::from([0.0, 0.0, 0.0, 2.0, 0.1]),
            Cov::identity() * 0.01,
            [0.0; N],
        );
        f.predict(0.5);
        assert!((f.x[0] - 1.0).abs() < 1e-15 && f.x[1] == 0.0 && (f.x[2] - 0.05).abs() < 1e-15);
        // The position uncertainty grows with the speed uncertainty.
        assert!(f.p[(0, 0)] > 0.01);
    }

    #[test]
    fn update_pulls_towards_the_measurement_by_the_gain() {
        let mut f = Ekf::new(State::zeros(), Cov::identity(), [0.0; N]);
        let r = DMatrix::from_diagonal_element(1, 1, 1.0);
        assert!(matches!(
            f.update(&[idx::V], &[2.0], &r, None),
            Update::Accepted { .. }
        ));
        assert!((f.x[idx::V] - 1.0).abs() < 1e-15);
        assert!((f.p[(idx::V, idx::V)] - 0.5).abs() < 1e-15);
        // A wild value is gated out: d² = 100² / 1.5.
        assert!(matches!(
            f.update(&[idx::V], &[101.0], &r, Some(5.0)),
            Update::Rejected { .. }
        ));
    }

    #[test]
    fn heading_residuals_wrap() {
        let mut f = Ekf::new(
            State::from([0.0, 0.0, 3.1, 0.0, 0.0]),
            Cov::identity(),
            [0.0; N],
        );
        let r = DMatrix::from_diagonal_element(1, 1, 1.0);
        f.update(&[idx::YAW], &[-3.1], &r, None);
        // Halfway across ±π, not through zero.
        assert!(f.x[idx::YAW].abs() > 3.1, "{}", f.x[idx::YAW]);
        assert!((wrap(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-15);
    }
}
