//! Rigid poses as 3×3 rotation + translation, with the conversions evo and scipy use, so
//! metrics computed here agree with theirs to rounding.

/// A rigid transform: `p' = r·p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation matrix, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub t: [f64; 3],
}

/// Quaternions shorter than this are treated as the identity (as in `transformations.py`).
const QUAT_EPS: f64 = f64::EPSILON * 4.0;

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        t: [0.0; 3],
    };

    /// From a translation and a quaternion `[w, x, y, z]` of any norm (normalised here the
    /// way evo's `quaternion_matrix` does: scaled by √(2/|q|²) before the outer product).
    pub fn from_quat_wxyz(t: [f64; 3], q: [f64; 4]) -> Pose {
        let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
        if n < QUAT_EPS {
            return Pose {
                t,
                ..Pose::IDENTITY
            };
        }
        let s = (2.0 / n).sqrt();
        let q = [q[0] * s, q[1] * s, q[2] * s, q[3] * s];
        let o = |i: usize, j: usize| q[i] * q[j];
        Pose {
            r: [
                [
                    1.0 - o(2, 2) - o(3, 3),
                    o(1, 2) - o(3, 0),
                    o(1, 3) + o(2, 0),
                ],
                [
                    o(1, 2) + o(3, 0),
                    1.0 - o(1, 1) - o(3, 3),
                    o(2, 3) - o(1, 0),
                ],
                [
                    o(1, 3) - o(2, 0),
                    o(2, 3) + o(1, 0),
                    1.0 - o(1, 1) - o(2, 2),
                ],
            ],
            t,
        }
    }

    /// A planar pose: position `(x, y, z)` and heading `yaw` about +z.
    pub fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
        let (s, c) = yaw.sin_cos();
        Pose {
            r: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
            t: [x, y, z],
        }
    }

    /// `self · o` (apply `o` first).
    pub fn compose(&self, o: &Pose) -> Pose {
        let a = &self.r;
        let b = &o.r;
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            }
        }
        Pose {
            r,
            t: self.apply(o.t),
        }
    }

    /// `R·p + t`: a point moved by this pose (the translation part of [`Pose::compose`],
    /// bit for bit, for callers that hold positions only).
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let a = &self.r;
        let mut t = [0.0; 3];
        for (i, v) in t.iter_mut().enumerate() {
            *v = a[i][0] * p[0] + a[i][1] * p[1] + a[i][2] * p[2] + self.t[i];
        }
        t
    }

    /// The inverse transform (rotation transposed).
    pub fn inverse(&self) -> Pose {
        let r = &self.r;
        let rt = [
            [r[0][0], r[1][0], r[2][0]],
            [r[0][1], r[1][1], r[2][1]],
            [r[0][2], r[1][2], r[2][2]],
        ];
        let t = [
            -(rt[0][0] * self.t[0] + rt[0][1] * self.t[1] + rt[0][2] * self.t[2]),
            -(rt[1][0] * self.t[0] + rt[1][1] * self.t[1] + rt[1][2] * self.t[2]),
            -(rt[2][0] * self.t[0] + rt[2][1] * self.t[1] + rt[2][2] * self.t[2]),
        ];
        Pose { r: rt, t }
    }

    /// `a⁻¹ · b`: `b` seen from `a`.
    pub fn between(a: &Pose, b: &Pose) -> Pose {
        a.inverse().compose(b)
    }

    /// Length of the translation.
    pub fn translation_norm(&self) -> f64 {
        norm3(self.t)
    }

    /// Rotation angle in radians, [0, π], computed like scipy's
    /// `Rotation.from_matrix(r).as_rotvec()` norm (Shepperd's quaternion, then atan2), which is
    /// accurate for tiny angles where `acos((trace − 1)/2)` is not.
    pub fn rotation_angle(&self) -> f64 {
        let q = quat_xyzw_of(&orthonormal(&self.r));
        let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
        let (x, y, z, w) = if w < 0.0 {
            (-x, -y, -z, -w)
        } else {
            (x, y, z, w)
        };
        let ax = (x * x + y * y + z * z).sqrt();
        let angle = 2.0 * ax.atan2(w);
        // scipy scales the axis part back to a rotation vector; its norm is the angle up to
        // the series' rounding, reproduced here so results agree to the last digits.
        let scale = if angle <= 1e-3 {
            let a2 = angle * angle;
            2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
        } else {
            angle / (angle / 2.0).sin()
        };
        scale * ax
    }

    /// Unit quaternion `[x, y, z, w]` with `w ≥ 0`.
    pub fn quat_xyzw(&self) -> [f64; 4] {
        let q = quat_xyzw_of(&self.r);
        if q[3] < 0.0 {
            [-q[0], -q[1], -q[2], -q[3]]
        } else {
            q
        }
    }

    /// Heading: rotation about +z of the body x axis (atan2 of the first column).
    pub fn yaw(&self) -> f64 {
        self.r[1][0].atan2(self.r[0][0])
    }
}

/// `m` itself when orthogonal to scipy's tolerance (Gram matrix within 1e-12 absolute,
/// 1e-5 relative of the identity), else its nearest rotation `U·Vᵀ`, as scipy's
/// `from_matrix` does; rounded matrices from text files (KITTI) take this path.
fn orthonormal(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut ok = true;
    for i in 0..3 {
        for j in 0..3 {
            let g = m[i][0] * m[j][0] + m[i][1] * m[j][1] + m[i][2] * m[j][2];
            let e = if i == j { 1.0 } else { 0.0 };
            if (g - e).abs() > 1e-12 + 1e-5 * e {
                ok = false;
            }
        }
    }
    if ok {
        return *m;
    }
    let a = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
    let svd = a.svd(true, true);
    let r = svd.u.unwrap() * svd.v_t.unwrap();
    [
        [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
        [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
        [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
    ]
}

/// Euclidean norm of a 3-vector.
pub fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Quaternion of a rotation matrix by the largest-of-four choice (scipy's
/// `_from_matrix_orthogonal`), normalised.
fn quat_xyzw_of(m: &[[f64; 3]; 3]) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let decision = [m[0][0], m[1][1], m[2][2], tr];
    let mut choice = 0;
    for k in 1..4 {
        if decision[k] > decision[choice] {
            choice = k;
        }
    }
    let q = match choice {
        0 => [
            1.0 - tr + 2.0 * m[0][0],
            m[1][0] + m[0][1],
            m[2][0] + m[0][2],
            m[2][1] - m[1][2],
        ],
        1 => [
            m[1][0] + m[0][1],
            1.0 - tr + 2.0 * m[1][1],
            m[2][1] + m[1][2],
            m[0][2] - m[2][0],
        ],
        2 => [
            m[2][0] + m[0][2],
            m[2][1] + m[1][2],
            1.0 - tr + 2.0 * m[2][2],
            m[1][0] - m[0][1],
        ],
        _ => [
            m[2][1] - m[1][2],
            m[0][2] - m[2][0],
            m[1][0] - m[0][1],
            1.0 + tr,
        ],
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Spherical linear interpolation of `[w, x, y, z]` quaternions along the shorter arc
/// (`transformations.quaternion_slerp`, which evo's interpolation uses).
pub fn slerp_wxyz(q0: [f64; 4], q1: [f64; 4], fraction: f64) -> [f64; 4] {
    let unit = |q: [f64; 4]| {
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    };
    let q0 = unit(q0);
    let mut q1 = unit(q1);
    if fraction == 0.0 {
        return q0;
    }
    if fraction == 1.0 {
        return q1;
    }
    let mut d = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3];
    if (d.abs() - 1.0).abs() < QUAT_EPS {
        return q0;
    }
    if d < 0.0 {
        d = -d;
        q1 = [-q1[0], -q1[1], -q1[2], -q1[3]];
    }
    let angle = d.acos();
    if angle.abs() < QUAT_EPS {
        return q0;
    }
    let isin = 1.0 / angle.sin();
    let a = ((1.0 - fraction) * angle).sin() * isin;
    let b = (fraction * angle).sin() * isin;
    [
        q0[0] * a + q1[0] * b,
        q0[1] * a + q1[1] * b,
        q0[2] * a + q1[2] * b,
        q0[3] * a + q1[3] * b,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn quaternion_round_trip_and_angle() {
        let half = 0.3_f64;
        let q = [half.cos(), 0.0, 0.0, half.sin()];
        let p = Pose::from_quat_wxyz([1.0, 2.0, 3.0], q);
        assert!(close(p.yaw(), 0.6, 1e-15));
        assert!(close(p.rotation_angle(), 0.6, 1e-15));
        let back = p.quat_xyzw();
        assert!(close(back[2], half.sin(), 1e-15) && close(back[3], half.cos(), 1e-15));
        let i = p.compose(&p.inverse());
        for (k, row) in i.r.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!(close(*v, if k == j { 1.0 } else { 0.0 }, 1e-15));
            }
        }
        assert!(i.translation_norm() < 1e-15);
        // A non-unit quaternion is normalised, a zero one is the identity.
        let p2 = Pose::from_quat_wxyz([0.0; 3], [2.0 * half.cos(), 0.0, 0.0, 2.0 * half.sin()]);
        assert!(close(p2.yaw(), 0.6, 1e-15));
        assert_eq!(Pose::from_quat_wxyz([0.0; 3], [0.0; 4]).r, Pose::IDENTITY.r);
    }

    #[test]
    fn tiny_and_half_turn_angles() {
        let p = Pose::planar(0.0, 0.0, 0.0, 1e-9);
        assert!(close(p.rotation_angle(), 1e-9, 1e-22));
        let p = Pose::planar(0.0, 0.0, 0.0, std::f64::consts::PI);
        assert!(close(p.rotation_angle(), std::f64::consts::PI, 1e-12));
    }

    #[test]
    fn slerp_midpoint() {
        let a = [1.0, 0.0, 0.0, 0.0];
        let b = [0.5_f64.cos(), 0.0, 0.0, 0.5_f64.sin()];
        let m = slerp_wxyz(a, b, 0.5);
        assert!(close(m[0], 0.25_f64.cos(), 1e-15) && close(m[3], 0.25_f64.sin(), 1e-15));
        // The shorter arc: -b is the same rotation.
        let m2 = slerp_wxyz(a, [-b[0], 0.0, 0.0, -b[3]], 0.5);
        assert!(close(m2[3], 0.25_f64.sin(), 1e-15));
    }

    proptest! {
        #[test]
        fn angle_of_relative_rotation_matches_yaw_difference(a in -3.0f64..3.0, b in -3.0f64..3.0) {
            let pa = Pose::planar(1.0, 2.0, 0.0, a);
            let pb = Pose::planar(-1.0, 0.5, 0.0, b);
            let d = Pose::between(&pa, &pb);
            let mut e = (b - a).abs();
            if e > std::f64::consts::PI { e = 2.0 * std::f64::consts::PI - e; }
            prop_assert!((d.rotation_angle() - e).abs() < 1e-9);
            let back = pa.compose(&d);
            prop_assert!((back.t[0] - pb.t[0]).abs() < 1e-12 && (back.t[1] - pb.t[1]).abs() < 1e-12);
        }
    }
}
