//! Proprioceptive and estimated-pose sensors: wheel odometry (drifts; slips off-road while
//! its reported covariance stays the pavement one), visual odometry (noisier where features
//! are poor, with honest covariances), an IMU and ground truth.

use crate::rng::Rng;
use crate::route::{wrap, State};

/// Quaternion (x, y, z, w) of roll, pitch, yaw (ZYX).
pub fn quat_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

/// A planar odometry estimate with its (reported) covariance.
#[derive(Debug, Clone, Copy, Default)]
pub struct OdomEstimate {
    /// Position (m).
    pub x: f64,
    /// Position (m).
    pub y: f64,
    /// Height (m).
    pub z: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Measured forward speed (m/s).
    pub v: f64,
    /// Measured yaw rate (rad/s).
    pub w: f64,
    /// Reported pose variances: x, y, yaw.
    pub pose_var: [f64; 3],
    /// Reported twist variances: v, ω.
    pub twist_var: [f64; 2],
}

/// Wheel odometry integrated from encoder speeds at the driver's rate.
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    rng: Rng,
    est: OdomEstimate,
    dist: f64,
    slip: f64,
    skid: f64,
}

/// Standard deviations the wheel odometry reports (measured on pavement).
pub const WHEEL_SIGMA_V: f64 = 0.02;
/// Reported yaw-rate standard deviation (rad/s): honest for the pavement skid, an error
/// correlated over ~0.3 s, so 15 readings at 50 Hz are not 15 independent ones.
pub const WHEEL_SIGMA_W: f64 = 0.5;

impl WheelOdometry {
    /// Starts at `s`.
    pub fn new(seed: u64, s: &State) -> Self {
        WheelOdometry {
            rng: Rng::new(seed, "wheel"),
            est: OdomEstimate {
                x: s.x,
                y: s.y,
                yaw: s.yaw,
                ..Default::default()
            },
            dist: 0.0,
            slip: 0.0,
            skid: 0.0,
        }
    }

    /// Integrates one step of `dt` seconds of the true motion `s`.
    pub fn step(&mut self, s: &State, dt: f64, off_road: bool) {
        // Slip: an Ornstein–Uhlenbeck excess wheel speed, around +25 % off-road, ~0 on pavement.
        // Skid: the yaw rate a skid-steer base reads from its wheels is poor even on pavement
        // (track scrub in every turn), a fast OU error its covariance reports; off-road worse.
        let (mean, sd, skid_sd) = if off_road {
            (0.25, 0.15, 0.12)
        } else {
            (0.0, 0.01, 0.06)
        };
        let (tau, skid_tau) = (0.8, 0.3);
        self.slip +=
            (mean - self.slip) * dt / tau + sd * (2.0 * dt / tau).sqrt() * self.rng.normal();
        self.skid +=
            -self.skid * dt / skid_tau + skid_sd * (2.0 * dt / skid_tau).sqrt() * self.rng.normal();
        let v = s.v * (1.005 + self.slip.max(-0.1));
        let w = s.w * 0.995 + 1.5e-4 * s.v + self.skid + 0.002 * self.rng.normal();
        let e = &mut self.est;
        let mid = e.yaw + 0.5 * w * dt;
        e.x += v * mid.cos() * dt;
        e.y += v * mid.sin() * dt;
        e.yaw = wrap(e.yaw + w * dt);
        e.v = v;
        e.w = w;
        self.dist += v.abs() * dt;
        // Reported covariance: what pavement calibration predicts, regardless of the ground.
        let sxy = 0.01 * self.dist + 0.001;
        let syaw = 0.002 * self.dist + 0.001;
        e.pose_var = [sxy * sxy, sxy * sxy, syaw * syaw];
        e.twist_var = [WHEEL_SIGMA_V * WHEEL_SIGMA_V, WHEEL_SIGMA_W * WHEEL_SIGMA_W];
    }

    /// The current estimate.
    pub fn estimate(&self) -> OdomEstimate {
        self.est
    }
}

/// Visual odometry: frame-to-frame motion with noise scaled by the scene's feature poverty.
#[derive(Debug, Clone)]
pub struct VisualOdometry {
    rng: Rng,
    est: OdomEstimate,
    last: Option<State>,
    var: [f64; 3],
}

impl VisualOdometry {
    /// Starts at `s`.
    pub fn new(seed: u64, s: &State) -> Self {
        VisualOdometry {
            rng: Rng::new(seed, "vo"),
            est: OdomEstimate {
                x: s.x,
                y: s.y,
                z: 0.0,
                yaw: s.yaw,
                ..Default::default()
            },
            last: None,
            var: [0.0; 3],
        }
    }

    /// Processes the frame at true state `s`; `factor` ≥ 1 grows the noise (feature-poor).
    pub fn frame(&mut self, s: &State, factor: f64) {
        let Some(prev) = self.last.replace(*s) else {
            return;
        };
        let dt = (s.t - prev.t).max(1e-6);
        let (c, sn) = (prev.yaw.cos(), prev.yaw.sin());
        let dx = s.x - prev.x;
        let dy = s.y - prev.y;
        let fwd = c * dx + sn * dy;
        let left = -sn * dx + c * dy;
        let dyaw = wrap(s.yaw - prev.yaw);
        let step = (fwd * fwd + left * left).sqrt();
        let st = (0.004 + 0.01 * step) * factor;
        let sy = (0.0015 + 0.01 * dyaw.abs()) * factor;
        // Monocular scale drifts: 3 % short, which the covariance does not report.
        let fwd_m = fwd * 0.97 + st * self.rng.normal();
        let left_m = left + st * self.rng.normal();
        let dyaw_m = dyaw + sy * self.rng.normal();
        let e = &mut self.est;
        let (c, sn) = (e.yaw.cos(), e.yaw.sin());
        e.x += c * fwd_m - sn * left_m;
        e.y += sn * fwd_m + c * left_m;
        e.z += 0.0005 * factor * self.rng.normal();
        e.yaw = wrap(e.yaw + dyaw_m);
        e.v = fwd_m / dt;
        e.w = dyaw_m / dt;
        self.var[0] += st * st;
        self.var[1] += st * st;
        self.var[2] += sy * sy;
        e.pose_var = self.var;
        e.twist_var = [(st / dt).powi(2), (sy / dt).powi(2)];
    }

    /// The current estimate.
    pub fn estimate(&self) -> OdomEstimate {
        self.est
    }
}

/// IMU readings from the true motion: body rates and specific force, with bias and noise;
/// orientation from the integrated (drifting) gyro yaw and the true roll and pitch.
#[derive(Debug, Clone)]
pub struct ImuModel {
    rng: Rng,
    bias: [f64; 3],
    yaw: f64,
    last: Option<State>,
}

/// One IMU reading.
#[derive(Debug, Clone, Copy, Default)]
pub struct ImuReading {
    /// Orientation quaternion (x, y, z, w).
    pub q: [f64; 4],
    /// Angular velocity (rad/s), body frame.
    pub gyro: [f64; 3],
    /// Specific force (m/s²), body frame.
    pub accel: [f64; 3],
}

impl ImuModel {
    /// A fresh IMU with seeded biases.
    pub fn new(seed: u64, s: &State) -> Self {
        let mut rng = Rng::new(seed, "imu");
        let bias = [
            0.002 * rng.normal(),
            0.002 * rng.normal(),
            0.002 * rng.normal(),
        ];
        ImuModel {
            rng,
            bias,
            yaw: s.yaw,
            last: None,
        }
    }

    /// The reading at true state `s`.
    pub fn read(&mut self, s: &State) -> ImuReading {
        let prev = self.last.replace(*s).unwrap_or(*s);
        let dt = (s.t - prev.t).max(1e-3);
        let droll = (s.roll - prev.roll) / dt;
        let dpitch = (s.pitch - prev.pitch) / dt;
        let gyro = [
            droll + self.bias[0] + 0.001 * self.rng.normal(),
            dpitch + self.bias[1] + 0.001 * self.rng.normal(),
            s.w + self.bias[2] + 0.001 * self.rng.normal(),
        ];
        if s.t > prev.t {
            self.yaw = wrap(self.yaw + gyro[2] * dt);
        }
        let g = 9.80665;
        let ax = (s.v - prev.v) / dt;
        let ay = s.v * s.w;
        let accel = [
            ax + g * s.pitch.sin() + 0.02 * self.rng.normal(),
            ay - g * s.roll.sin() * s.pitch.cos() + 0.02 * self.rng.normal(),
            g * s.roll.cos() * s.pitch.cos() + 0.02 * self.rng.normal(),
        ];
        ImuReading {
            q: quat_rpy(s.roll, s.pitch, self.yaw),
            gyro,
            accel,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_of_yaw() {
        let q = quat_rpy(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!((q[2] - 0.5f64.sqrt()).abs() < 1e-12 && (q[3] - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn wheel_slips_off_road_but_reports_the_same_covariance() {
        let mut s = State {
            v: 2.0,
            ..Default::default()
        };
        let mut on = WheelOdometry::new(1, &s);
        let mut off = WheelOdometry::new(1, &s);
        for _ in 0..2000 {
            s.t += 0.005;
            s.x += 2.0 * 0.005;
            on.step(&s, 0.005, false);
            off.step(&s, 0.005, true);
        }
        let (a, b) = (on.estimate(), off.estimate());
        let err_on = (a.x - s.x).abs();
        let err_off = (b.x - s.x).abs();
        assert!(err_off > 5.0 * err_on, "on {err_on} off {err_off}");
        assert!((a.twist_var[0] - b.twist_var[0]).abs() < 1e-15);
    }
}
