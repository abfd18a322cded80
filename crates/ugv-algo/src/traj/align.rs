//! Umeyama (1991) least-squares alignment of an estimate's positions onto a reference's,
//! in SE(3) or Sim(3), with the Kabsch sign fix, as evo's `umeyama_alignment`.

use nalgebra::{Matrix3, Vector3};

use super::pose::Pose;
use super::{TrajError, Trajectory};

/// Which transform the alignment may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// Compare as given.
    None,
    /// Rotation and translation.
    Se3,
    /// Rotation, translation and scale.
    Sim3,
}

/// The transform found: `y ≈ s·R·x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Umeyama {
    /// Rotation (row-major).
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub t: [f64; 3],
    /// Scale (1 for SE(3)).
    pub s: f64,
}

/// Solves for the transform taking points `x` onto `y`.
pub fn umeyama(x: &[[f64; 3]], y: &[[f64; 3]], with_scale: bool) -> Result<Umeyama, TrajError> {
    let n = x.len();
    if n != y.len() {
        return Err(TrajError::LengthMismatch {
            reference: y.len(),
            estimate: n,
        });
    }
    if n < 2 {
        return Err(TrajError::TooFew {
            what: "alignment",
            needed: 2,
            got: n,
        });
    }
    let mean = |p: &[[f64; 3]]| {
        let mut m = Vector3::zeros();
        for v in p {
            m += Vector3::from(*v);
        }
        m / n as f64
    };
    let (mx, my) = (mean(x), mean(y));
    let mut sigma_x = 0.0;
    let mut cov = Matrix3::zeros();
    for (a, b) in x.iter().zip(y) {
        let dx = Vector3::from(*a) - mx;
        let dy = Vector3::from(*b) - my;
        sigma_x += dx.norm_squared();
        cov += dy * dx.transpose();
    }
    sigma_x /= n as f64;
    cov /= n as f64;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = svd.singular_values;
    // nalgebra does not promise an order; the sign fix belongs to the smallest value.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| d[b].total_cmp(&d[a]));
    let u = Matrix3::from_columns(&[u.column(order[0]), u.column(order[1]), u.column(order[2])]);
    let vt = Matrix3::from_rows(&[vt.row(order[0]), vt.row(order[1]), vt.row(order[2])]);
    let d = Vector3::new(d[order[0]], d[order[1]], d[order[2]]);
    if d.iter().filter(|&&v| v > f64::EPSILON).count() < 2 {
        return Err(TrajError::Degenerate);
    }
    let mut s = Matrix3::identity();
    if u.determinant() * vt.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * vt;
    let c = if with_scale {
        (d[0] * s[(0, 0)] + d[1] * s[(1, 1)] + d[2] * s[(2, 2)]) / sigma_x
    } else {
        1.0
    };
    let t = my - c * r * mx;
    Ok(Umeyama {
        r: [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
        ],
        t: [t[0], t[1], t[2]],
        s: c,
    })
}

/// `estimate` aligned onto `reference` (same length, corresponding poses): scale applied to
/// the translations first, then the rigid transform from the left, as evo's `align`.
pub fn align(
    reference: &Trajectory,
    estimate: &Trajectory,
    how: Alignment,
) -> Result<(Trajectory, Umeyama), TrajError> {
    let identity = Umeyama {
        r: Pose::IDENTITY.r,
        t: [0.0; 3],
        s: 1.0,
    };
    if how == Alignment::None {
        return Ok((estimate.clone(), identity));
    }
    let x: Vec<[f64; 3]> = estimate.poses.iter().map(|p| p.t).collect();
    let y: Vec<[f64; 3]> = reference.poses.iter().map(|p| p.t).collect();
    let u = umeyama(&x, &y, how == Alignment::Sim3)?;
    let tf = Pose { r: u.r, t: u.t };
    let poses = estimate
        .poses
        .iter()
        .map(|p| {
            let scaled = Pose {
                r: p.r,
                t: [p.t[0] * u.s, p.t[1] * u.s, p.t[2] * u.s],
            };
            tf.compose(&scaled)
        })
        .collect();
    Ok((
        Trajectory {
            stamps: estimate.stamps.clone(),
            poses,
            quats_wxyz: None,
        },
        u,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_similarity() {
        let x: Vec<[f64; 3]> = (0..20)
            .map(|i| {
                let f = i as f64;
                [f.cos() * 3.0, f.sin() * 2.0 + 0.1 * f, 0.05 * f * f]
            })
            .collect();
        let tf = Pose::from_quat_wxyz([1.0, -2.0, 0.5], [0.9, 0.1, -0.2, 0.3]);
        let y: Vec<[f64; 3]> = x
            .iter()
            .map(|p| {
                let q = tf.compose(&Pose {
                    r: Pose::IDENTITY.r,
                    t: [p[0] * 1.7, p[1] * 1.7, p[2] * 1.7],
                });
                q.t
            })
            .collect();
        let u = umeyama(&x, &y, true).unwrap();
        assert!((u.s - 1.7).abs() < 1e-12, "{}", u.s);
        for i in 0..3 {
            assert!((u.t[i] - tf.t[i]).abs() < 1e-12);
            for j in 0..3 {
                assert!((u.r[i][j] - tf.r[i][j]).abs() < 1e-12);
            }
        }
        let rigid = umeyama(&x, &y, false).unwrap();
        assert_eq!(rigid.s, 1.0);
    }

    #[test]
    fn collinear_points_are_degenerate() {
        let x: Vec<[f64; 3]> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        assert_eq!(umeyama(&x, &x, false), Err(TrajError::Degenerate));
    }
}
