//! Local metric scale of an estimate: the Sim(3) (Umeyama) scale fitted over short windows.
//!
//! One Sim(3) fit over a whole log answers "which similarity maps the estimate best onto the
//! reference", and a slow yaw drift or an offset built up early (dead reckoning before the VIO
//! starts) make the best similarity shrink: a correctly scaled estimate whose yaw drifts by 10 deg
//! over the 2 m square flight fits with a scale of about 0.97. That is not scale drift.
//!
//! Here the associated pairs are cut into windows of `window_s` seconds and each window gets its
//! own Sim(3) fit; within a window the yaw drift is a fraction of a degree and the offset is
//! absorbed by the window's translation, so the window's scale is the estimate's metric scale
//! there. The median over the windows is reported. Windows with fewer than `min_poses` pairs or
//! less than `min_extent_m` of motion (RMS distance of the reference from the window's centroid)
//! are skipped: a hovering window has no scale to measure.
//!
//! With the Umeyama convention of [`umeyama`] (`reference ~ s R estimate + t`), `s < 1` means the
//! estimate is too large.

use super::MetricsError;
use super::align::umeyama;
use nalgebra::Vector3;
use serde::Serialize;

/// Settings of [`local_scale`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalScaleOptions {
    /// Window length (s).
    pub window_s: f64,
    /// Fewest pairs in a window that counts.
    pub min_poses: usize,
    /// Least motion in a window that counts: RMS distance of the reference from its centroid (m).
    pub min_extent_m: f64,
}

impl Default for LocalScaleOptions {
    fn default() -> Self {
        LocalScaleOptions {
            window_s: 10.0,
            min_poses: 10,
            min_extent_m: 0.25,
        }
    }
}

/// The result of [`local_scale`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LocalScale {
    /// Median of the windows' Sim(3) scales (estimate -> reference).
    pub median: f64,
    /// Smallest and largest window scale.
    pub min: f64,
    pub max: f64,
    /// Windows that counted.
    pub windows: usize,
}

/// Local Sim(3) scale of associated pairs: `t[i]` is the time (s, increasing) of the pair
/// `(estimate[i], reference[i])`. See the module docs.
pub fn local_scale(
    t: &[f64],
    estimate: &[Vector3<f64>],
    reference: &[Vector3<f64>],
    o: &LocalScaleOptions,
) -> Result<LocalScale, MetricsError> {
    if t.len() != estimate.len() || t.len() != reference.len() {
        return Err(MetricsError::LengthMismatch(
            estimate.len(),
            reference.len(),
        ));
    }
    if o.window_s.is_nan() || o.window_s <= 0.0 {
        return Err(MetricsError::Empty(format!(
            "local scale: window length {} s is not positive",
            o.window_s
        )));
    }
    let mut scales = Vec::new();
    let mut start = 0;
    while start < t.len() {
        let end = start + t[start..].partition_point(|&x| x < t[start] + o.window_s);
        let end = end.max(start + 1);
        let (e, r) = (&estimate[start..end], &reference[start..end]);
        if e.len() >= o.min_poses.max(3) {
            let c = r.iter().sum::<Vector3<f64>>() / r.len() as f64;
            let extent =
                (r.iter().map(|p| (p - c).norm_squared()).sum::<f64>() / r.len() as f64).sqrt();
            if extent >= o.min_extent_m
                && let Ok(a) = umeyama(e, r, true)
                && a.scale.is_finite()
            {
                scales.push(a.scale);
            }
        }
        start = end;
    }
    if scales.is_empty() {
        return Err(MetricsError::Empty(format!(
            "local scale: no {} s window with {} or more poses and {} m of motion",
            o.window_s, o.min_poses, o.min_extent_m
        )));
    }
    scales.sort_by(f64::total_cmp);
    let n = scales.len();
    let median = if n % 2 == 1 {
        scales[n / 2]
    } else {
        0.5 * (scales[n / 2 - 1] + scales[n / 2])
    };
    Ok(LocalScale {
        median,
        min: scales[0],
        max: scales[n - 1],
        windows: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::align::rot_z;

    /// The square flight: hover at the origin, then 9 setpoints on a 2 m square, 5 s apart,
    /// reached along 2 s sigmoids; 54 s at 10 Hz.
    fn square() -> (Vec<f64>, Vec<Vector3<f64>>) {
        let pts = [
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (-1.0, 1.0),
            (-1.0, 0.0),
            (-1.0, -1.0),
            (0.0, -1.0),
            (1.0, -1.0),
            (0.0, 0.0),
        ];
        let t: Vec<f64> = (0..540).map(|i| i as f64 * 0.1).collect();
        let p = t
            .iter()
            .map(|&s| {
                let mut p = Vector3::new(0.0, 0.0, 2.0);
                let mut prev = (0.0, 0.0);
                for (k, &(x, y)) in pts.iter().enumerate() {
                    let t0 = 9.0 + 5.0 * k as f64;
                    if s >= t0 - 1.0 {
                        let w = 1.0 / (1.0 + (-(s - t0 - 1.0) * 4.0).exp());
                        p.x += w * (x - prev.0);
                        p.y += w * (y - prev.1);
                    }
                    prev = (x, y);
                }
                p
            })
            .collect();
        (t, p)
    }

    /// The estimate of a correctly scaled odometry whose yaw error steps by -5 deg at 6.5 s
    /// and then drifts at -0.24 deg/s (what the estimator does on the square logs): each
    /// displacement is rotated by the yaw error of its time.
    fn yaw_drifted(t: &[f64], truth: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut e = vec![truth[0]];
        for k in 1..t.len() {
            let psi = if t[k] < 6.5 {
                0.0
            } else {
                (-5f64).to_radians() + (-0.24f64).to_radians() * (t[k] - 6.5)
            };
            let next = e[k - 1] + rot_z(psi) * (truth[k] - truth[k - 1]);
            e.push(next);
        }
        e
    }

    #[test]
    fn yaw_drift_is_not_scale_but_a_scaled_estimate_is() {
        let (t, truth) = square();
        let drifted = yaw_drifted(&t, &truth);
        let global = umeyama(&drifted, &truth, true).unwrap().scale;
        let local = local_scale(&t, &drifted, &truth, &LocalScaleOptions::default()).unwrap();
        assert!(
            global < 0.98,
            "the global fit reads the drift as scale: {global}"
        );
        assert!(
            (local.median - 1.0).abs() < 0.003,
            "local scale {local:?} (global {global})"
        );
        // 0-10 s hovers and 50-54 s barely moves: 4 windows count.
        assert_eq!(local.windows, 4);
        // A 5 % too large estimate (with the same drift) is seen as such.
        let big: Vec<Vector3<f64>> = drifted.iter().map(|p| 1.05 * p).collect();
        let local = local_scale(&t, &big, &truth, &LocalScaleOptions::default()).unwrap();
        assert!((local.median - 1.0 / 1.05).abs() < 0.003, "{local:?}");
    }

    #[test]
    fn hover_and_bad_input_are_errors() {
        let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.1).collect();
        let p: Vec<Vector3<f64>> = t.iter().map(|_| Vector3::new(0.0, 0.0, 2.0)).collect();
        let e = local_scale(&t, &p, &p, &LocalScaleOptions::default()).unwrap_err();
        assert!(e.to_string().contains("no 10 s window"), "{e}");
        assert!(local_scale(&t[1..], &p, &p, &LocalScaleOptions::default()).is_err());
        let o = LocalScaleOptions {
            window_s: f64::NAN,
            ..Default::default()
        };
        assert!(local_scale(&t, &p, &p, &o).is_err());
    }
}
