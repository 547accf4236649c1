//! Gyro-aided two-point RANSAC for outlier rejection (Troiani et al., "2-Point-based Outlier
//! Rejection for Camera-IMU Systems with Applications to Micro Aerial Vehicles", ICRA 2014).
//!
//! With the inter-frame rotation `R = R_{C1C0}` known from the gyro, the epipolar constraint
//! `b1^T [t]x R b0 = 0` is linear in the translation direction `t`: `t . n = 0` with
//! `n = R b0 x b1`. Two correspondences give `t = n_1 x n_2`. A correspondence is an inlier when
//! the angle between `b1` and the epipolar plane spanned by `t` and `R b0`,
//! `asin(|b1 . (t x R b0)| / |t x R b0|)`, is below the threshold, or when the rotation alone
//! explains it (`angle(R b0, b1)` below the threshold; this covers pure rotation, where `t` is
//! undetermined). The model with most inliers wins; the number of iterations adapts to the
//! inlier ratio (99 % confidence), capped by `max_iters`. Sampling uses the seeded
//! [`ftq_core::rng::Rng`].

use ftq_core::rng::Rng;
use nalgebra::{Matrix3, Vector3};

/// RANSAC settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Inlier threshold on the angular error (rad); about `pixels / focal length`.
    pub threshold_rad: f64,
    /// Iteration cap.
    pub max_iters: usize,
    /// Target probability of drawing one outlier-free sample.
    pub confidence: f64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            threshold_rad: 2.0 / 240.0,
            max_iters: 100,
            confidence: 0.99,
        }
    }
}

/// Whether a correspondence is an inlier under translation direction `t` (see module docs):
/// its angular residual `min(epipolar angle, rotation-only angle)` is below `thr`. The
/// rotation-only angle `rot_only` does not depend on `t` and is computed once per
/// correspondence; the epipolar angle is only needed when the rotation alone does not explain
/// the correspondence (the same decision as computing the minimum, without its `asin`).
#[inline]
fn is_inlier(
    t: &Vector3<f64>,
    rb0: &Vector3<f64>,
    b1: &Vector3<f64>,
    rot_only: f64,
    thr: f64,
) -> bool {
    if rot_only < thr {
        return true;
    }
    let plane = t.cross(rb0);
    let pn = plane.norm();
    if pn < 1e-12 {
        return false;
    }
    (b1.dot(&plane) / pn).abs().min(1.0).asin() < thr
}

/// The rotation-only angle `angle(R b0, b1)`.
fn rotation_only(rb0: &Vector3<f64>, b1: &Vector3<f64>) -> f64 {
    rb0.cross(b1).norm().atan2(rb0.dot(b1))
}

/// Inlier mask of the correspondences `(b0[i], b1[i])` (unit bearings in the previous and
/// current camera frames) given the gyro rotation `r_c1c0`. Fewer than 2 correspondences: all
/// are judged on the rotation-only error.
pub fn two_point_ransac(
    b0: &[Vector3<f64>],
    b1: &[Vector3<f64>],
    r_c1c0: &Matrix3<f64>,
    params: &RansacParams,
    rng: &mut Rng,
) -> Vec<bool> {
    let n = b0.len().min(b1.len());
    let rb0: Vec<Vector3<f64>> = b0[..n].iter().map(|b| r_c1c0 * b).collect();
    let normals: Vec<Vector3<f64>> = rb0.iter().zip(&b1[..n]).map(|(a, b)| a.cross(b)).collect();
    let thr = params.threshold_rad;
    let rot: Vec<f64> = (0..n).map(|i| rotation_only(&rb0[i], &b1[i])).collect();
    if n < 2 {
        return rot.iter().map(|&a| a < thr).collect();
    }
    let score = |t: &Vector3<f64>| -> (usize, Vec<bool>) {
        let m: Vec<bool> = (0..n)
            .map(|i| is_inlier(t, &rb0[i], &b1[i], rot[i], thr))
            .collect();
        (m.iter().filter(|&&v| v).count(), m)
    };
    // Rotation-only model as the baseline.
    let (mut best_n, mut best) = score(&Vector3::zeros());
    let mut iters_needed = params.max_iters;
    let mut k = 0;
    while k < iters_needed.min(params.max_iters) {
        k += 1;
        let i = rng.below(n as u64) as usize;
        let mut j = rng.below(n as u64 - 1) as usize;
        if j >= i {
            j += 1;
        }
        let t = normals[i].cross(&normals[j]);
        if t.norm() < 1e-12 {
            continue;
        }
        let t = t.normalize();
        let (c, m) = score(&t);
        if c > best_n {
            best_n = c;
            best = m;
            let w = best_n as f64 / n as f64;
            let p_good = w * w;
            iters_needed = if p_good >= 1.0 - 1e-12 {
                0
            } else {
                ((1.0 - params.confidence).ln() / (1.0 - p_good).ln()).ceil() as usize
            };
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::so3;

    /// The short-cut inlier test decides exactly as `min(epipolar, rotation-only) < thr`
    /// (random bearings, hypotheses and thresholds, including degenerate `t`).
    #[test]
    fn inlier_test_equals_the_minimum_residual() {
        let mut rng = Rng::new(8);
        let unit = |rng: &mut Rng| rng.normal3(1.0).normalize();
        let mut agree = 0;
        for k in 0..20000 {
            let (rb0, b1) = (unit(&mut rng), unit(&mut rng));
            // Nearby pairs so that both branches are exercised.
            let b1 = (rb0 + b1 * rng.uniform_range(0.0, 0.02)).normalize();
            let t = if k % 50 == 0 {
                Vector3::zeros()
            } else {
                unit(&mut rng)
            };
            let thr = rng.uniform_range(0.0, 0.02);
            let rot = rotation_only(&rb0, &b1);
            let plane = t.cross(&rb0);
            let pn = plane.norm();
            let reference = if pn < 1e-12 {
                rot
            } else {
                (b1.dot(&plane) / pn).abs().min(1.0).asin().min(rot)
            };
            assert_eq!(
                is_inlier(&t, &rb0, &b1, rot, thr),
                reference < thr,
                "case {k}"
            );
            agree += (reference < thr) as usize;
        }
        assert!(agree > 1000 && agree < 19000, "{agree} inliers");
    }

    #[test]
    fn finds_the_outliers() {
        let mut rng = Rng::new(3);
        let r_c1c0 = so3::exp(&Vector3::new(0.02, -0.05, 0.4));
        let t_c1 = Vector3::new(0.1, -0.05, 0.02); // camera-1 origin offset, in C1
        let mut b0 = vec![];
        let mut b1 = vec![];
        let mut truth = vec![];
        for i in 0..60 {
            let p0 = Vector3::new(
                rng.uniform_range(-1.0, 1.0),
                rng.uniform_range(-0.7, 0.7),
                rng.uniform_range(2.0, 4.0),
            );
            let p1 = r_c1c0 * p0 + t_c1;
            let mut q1 = p1.normalize();
            let outlier = i % 5 == 0;
            if outlier {
                q1 = (q1 + Vector3::new(0.05, -0.04, 0.0)).normalize();
            }
            b0.push(p0.normalize());
            b1.push(q1);
            truth.push(!outlier);
        }
        let m = two_point_ransac(
            &b0,
            &b1,
            &r_c1c0,
            &RansacParams {
                threshold_rad: 1e-3,
                ..Default::default()
            },
            &mut rng,
        );
        assert_eq!(m, truth);
        // A wrong rotation is not compensated by a translation: almost everything is rejected.
        let wrong = so3::exp(&Vector3::new(0.02, -0.05, 0.5));
        let m = two_point_ransac(
            &b0,
            &b1,
            &wrong,
            &RansacParams {
                threshold_rad: 1e-3,
                ..Default::default()
            },
            &mut rng,
        );
        assert!(m.iter().filter(|&&v| v).count() < 30);
    }
}
