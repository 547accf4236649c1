//! Kalman filters for position and velocity: height from the range sensor, horizontal position
//! from VIO, both driven by the IMU's world-frame acceleration.
//!
//! Each axis is one linear Kalman filter [`AxisKf`] with state `x = [p, v, b]` (position,
//! velocity, acceleration bias along that world axis) and input `a` (the lever-arm-corrected
//! specific force rotated into the world by the complementary filter's attitude, plus gravity):
//!
//! ```text
//! p' = p + v dt + (a - b) dt^2 / 2        F = [1 dt -dt^2/2; 0 1 -dt; 0 0 1]
//! v' = v + (a - b) dt
//! b' = b + random walk
//! Q  = G G^T sigma_a^2 + diag(0, 0, sigma_b^2 dt),  G = [dt^2/2, dt, 0]^T
//! ```
//!
//! A position measurement `y = p + n`, `n ~ N(0, sigma^2)`, is gated by its Mahalanobis distance
//! `nu^2 / S` (chi-square, one degree of freedom) before the usual update. After
//! `reset_after_rejections` consecutive rejections the filter re-initializes on the measurement
//! (the scene changed or the filter diverged); this is what keeps a dropout from being permanent.
//!
//! [`HeightKf`] measures `z = r cos(tilt) - (R_WB p_RinB)_z` from a slant range `r` along `-z_B`
//! over flat ground at `z = 0` (`cos(tilt) = (R_WB e_z)_z`); [`HorizontalKf`] runs two axis filters
//! on VIO's x and y.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Noise and gating parameters of one axis filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AxisKfConfig {
    /// Acceleration input noise (m/s^2, per sample).
    pub sigma_acc: f64,
    /// Acceleration-bias random walk (m/s^2 / sqrt(s)).
    pub sigma_bias_rw: f64,
    /// Measurement noise (m).
    pub sigma_meas: f64,
    /// Mahalanobis gate on the squared normalized innovation (chi-square, 1 dof).
    pub gate_chi2: f64,
    /// Consecutive rejections after which the filter resets on the measurement.
    pub reset_after_rejections: u32,
    /// Standard deviations of p, v, b after [`AxisKf::set`] (a known initial state); a filter
    /// initialized by its first measurement takes that measurement's sigma for p.
    pub init_sigma: [f64; 3],
}

impl Default for AxisKfConfig {
    fn default() -> Self {
        AxisKfConfig {
            sigma_acc: 0.5,
            sigma_bias_rw: 0.05,
            sigma_meas: 0.02,
            gate_chi2: 16.0,
            reset_after_rejections: 20,
            init_sigma: [0.1, 0.5, 0.3],
        }
    }
}

impl AxisKfConfig {
    /// Check the values; `what` prefixes the error.
    pub fn validate(&self, what: &str) -> Result<(), String> {
        let pos = [
            ("sigma_acc", self.sigma_acc),
            ("sigma_bias_rw", self.sigma_bias_rw),
            ("sigma_meas", self.sigma_meas),
            ("gate_chi2", self.gate_chi2),
            ("init_sigma[0]", self.init_sigma[0]),
            ("init_sigma[1]", self.init_sigma[1]),
            ("init_sigma[2]", self.init_sigma[2]),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{what}.{name} must be finite and > 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Result of offering a measurement to a filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MeasOutcome {
    /// Accepted; carries the squared normalized innovation.
    Accepted(f64),
    /// Rejected by the gate; carries the squared normalized innovation.
    Rejected(f64),
    /// The filter re-initialized on this measurement after too many rejections.
    Reset,
    /// The measurement was not usable (non-finite, geometry).
    Invalid,
}

/// One-axis position / velocity / acceleration-bias Kalman filter.
#[derive(Debug, Clone)]
pub struct AxisKf {
    cfg: AxisKfConfig,
    x: Vector3<f64>,
    p: Matrix3<f64>,
    initialized: bool,
    rejections: u32,
}

impl AxisKf {
    /// A filter that initializes on its first measurement (or [`AxisKf::set`]).
    pub fn new(cfg: AxisKfConfig) -> Self {
        let s = cfg.init_sigma;
        AxisKf {
            x: Vector3::zeros(),
            p: Matrix3::from_diagonal(&Vector3::new(s[0] * s[0], s[1] * s[1], s[2] * s[2])),
            cfg,
            initialized: false,
            rejections: 0,
        }
    }

    /// Set position and velocity (bias kept), resetting the covariance to the initial one.
    pub fn set(&mut self, p: f64, v: f64) {
        self.x[0] = p;
        self.x[1] = v;
        let s = self.cfg.init_sigma;
        self.p = Matrix3::from_diagonal(&Vector3::new(s[0] * s[0], s[1] * s[1], s[2] * s[2]));
        self.initialized = true;
        self.rejections = 0;
    }

    /// Whether a measurement or [`AxisKf::set`] has initialized the filter.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// State `[p, v, b]`.
    pub fn state(&self) -> Vector3<f64> {
        self.x
    }

    /// Covariance.
    pub fn covariance(&self) -> Matrix3<f64> {
        self.p
    }

    /// Propagate by `dt` with world acceleration input `a` (gravity already removed).
    pub fn predict(&mut self, a: f64, dt: f64) {
        if !(dt > 0.0 && dt.is_finite() && a.is_finite()) {
            return;
        }
        let dt2 = 0.5 * dt * dt;
        let f = Matrix3::new(1.0, dt, -dt2, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
        let u = a - self.x[2];
        self.x[0] += self.x[1] * dt + u * dt2;
        self.x[1] += u * dt;
        let g = Vector3::new(dt2, dt, 0.0);
        let mut q = g * g.transpose() * (self.cfg.sigma_acc * self.cfg.sigma_acc);
        q[(2, 2)] += self.cfg.sigma_bias_rw * self.cfg.sigma_bias_rw * dt;
        self.p = f * self.p * f.transpose() + q;
    }

    /// Offer a position measurement with standard deviation `sigma` (the configured one when
    /// `None`).
    pub fn update_position(&mut self, y: f64, sigma: Option<f64>) -> MeasOutcome {
        let sigma = sigma.unwrap_or(self.cfg.sigma_meas);
        if !(y.is_finite() && sigma.is_finite() && sigma > 0.0) {
            return MeasOutcome::Invalid;
        }
        if !self.initialized {
            self.set(y, 0.0);
            self.p[(0, 0)] = sigma * sigma;
            return MeasOutcome::Reset;
        }
        let r = sigma * sigma;
        let nu = y - self.x[0];
        let s = self.p[(0, 0)] + r;
        let d2 = nu * nu / s;
        if d2 > self.cfg.gate_chi2 {
            self.rejections += 1;
            if self.rejections >= self.cfg.reset_after_rejections.max(1) {
                let v = self.x[1];
                self.set(y, v);
                return MeasOutcome::Reset;
            }
            return MeasOutcome::Rejected(d2);
        }
        self.rejections = 0;
        let k = self.p.column(0) / s;
        self.x += k * nu;
        // Joseph form for symmetry and positive definiteness.
        let mut ikh = Matrix3::identity();
        ikh.column_mut(0).axpy(-1.0, &k, 1.0);
        self.p = ikh * self.p * ikh.transpose() + k * k.transpose() * r;
        MeasOutcome::Accepted(d2)
    }
}

/// Height configuration: axis filter plus the range-sensor geometry.
///
/// `p_rinb` is optional in a configuration document: when the document gives it,
/// [`HeightKfConfig::p_rinb_set`] is true and it wins over a log's own `body -> range` mount;
/// otherwise a log's mount replaces it ([`crate::EstimatorConfig::with_range_mount`], applied by
/// [`crate::build_estimator`]). Equality ignores where `p_rinb` came from.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(from = "HeightKfDoc")]
pub struct HeightKfConfig {
    pub kf: AxisKfConfig,
    /// Range-sensor origin in body axes (m). Default 0 (the c.g.).
    pub p_rinb: [f64; 3],
    /// Whether `p_rinb` was given by the configuration document (set it when code chooses a
    /// mount that a log's mount must not replace).
    #[serde(skip)]
    pub p_rinb_set: bool,
    /// Ranges are ignored when the tilt of `z_B` exceeds this (deg).
    pub max_tilt_deg: f64,
    /// Valid range interval (m).
    pub min_range_m: f64,
    pub max_range_m: f64,
}

impl PartialEq for HeightKfConfig {
    fn eq(&self, o: &Self) -> bool {
        self.kf == o.kf
            && self.p_rinb == o.p_rinb
            && self.max_tilt_deg == o.max_tilt_deg
            && self.min_range_m == o.min_range_m
            && self.max_range_m == o.max_range_m
    }
}

/// [`HeightKfConfig`] as written in a configuration document (`p_rinb` optional).
#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct HeightKfDoc {
    kf: AxisKfConfig,
    p_rinb: Option<[f64; 3]>,
    max_tilt_deg: f64,
    min_range_m: f64,
    max_range_m: f64,
}

impl Default for HeightKfDoc {
    fn default() -> Self {
        let d = HeightKfConfig::default();
        HeightKfDoc {
            kf: d.kf,
            p_rinb: None,
            max_tilt_deg: d.max_tilt_deg,
            min_range_m: d.min_range_m,
            max_range_m: d.max_range_m,
        }
    }
}

impl From<HeightKfDoc> for HeightKfConfig {
    fn from(d: HeightKfDoc) -> Self {
        HeightKfConfig {
            kf: d.kf,
            p_rinb: d.p_rinb.unwrap_or_default(),
            p_rinb_set: d.p_rinb.is_some(),
            max_tilt_deg: d.max_tilt_deg,
            min_range_m: d.min_range_m,
            max_range_m: d.max_range_m,
        }
    }
}

impl Default for HeightKfConfig {
    fn default() -> Self {
        HeightKfConfig {
            kf: AxisKfConfig {
                sigma_meas: 0.03,
                ..AxisKfConfig::default()
            },
            p_rinb: [0.0; 3],
            p_rinb_set: false,
            max_tilt_deg: 60.0,
            min_range_m: 0.05,
            max_range_m: 14.0,
        }
    }
}

/// Height Kalman filter: range projected by roll/pitch, IMU vertical acceleration.
#[derive(Debug, Clone)]
pub struct HeightKf {
    pub cfg: HeightKfConfig,
    pub kf: AxisKf,
}

impl HeightKf {
    pub fn new(cfg: HeightKfConfig) -> Self {
        HeightKf {
            kf: AxisKf::new(cfg.kf.clone()),
            cfg,
        }
    }

    /// Height measured by a slant range `r` at attitude `q_wb`, or `None` when the geometry or
    /// the value is unusable.
    pub fn height_from_range(&self, r: f64, q_wb: &UnitQuaternion<f64>) -> Option<f64> {
        if !r.is_finite() || r < self.cfg.min_range_m || r > self.cfg.max_range_m {
            return None;
        }
        let c = q_wb.transform_vector(&Vector3::z()).z;
        if c < self.cfg.max_tilt_deg.to_radians().cos() {
            return None;
        }
        let off = q_wb.transform_vector(&Vector3::from(self.cfg.p_rinb)).z;
        Some(r * c - off)
    }

    /// Offer a range reading.
    pub fn update_range(&mut self, r: f64, q_wb: &UnitQuaternion<f64>) -> MeasOutcome {
        match self.height_from_range(r, q_wb) {
            Some(z) => self.kf.update_position(z, None),
            None => MeasOutcome::Invalid,
        }
    }
}

/// Horizontal configuration: one axis filter setting shared by x and y.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HorizontalKfConfig {
    pub kf: AxisKfConfig,
}

impl Default for HorizontalKfConfig {
    fn default() -> Self {
        HorizontalKfConfig {
            kf: AxisKfConfig {
                sigma_acc: 1.0,
                sigma_meas: 0.03,
                ..AxisKfConfig::default()
            },
        }
    }
}

/// Horizontal position/velocity Kalman filter fed by VIO position.
#[derive(Debug, Clone)]
pub struct HorizontalKf {
    pub x: AxisKf,
    pub y: AxisKf,
}

impl HorizontalKf {
    pub fn new(cfg: HorizontalKfConfig) -> Self {
        HorizontalKf {
            x: AxisKf::new(cfg.kf.clone()),
            y: AxisKf::new(cfg.kf),
        }
    }

    pub fn predict(&mut self, ax: f64, ay: f64, dt: f64) {
        self.x.predict(ax, dt);
        self.y.predict(ay, dt);
    }

    /// Offer a VIO horizontal position.
    pub fn update(&mut self, px: f64, py: f64, sigma: Option<f64>) -> (MeasOutcome, MeasOutcome) {
        (
            self.x.update_position(px, sigma),
            self.y.update_position(py, sigma),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::rng::Rng;

    #[test]
    fn tracks_a_ramp_with_biased_acceleration_and_rejects_outliers() {
        let mut kf = AxisKf::new(AxisKfConfig::default());
        let mut rng = Rng::new(3);
        let dt = 0.005;
        let (mut p, mut v) = (1.0, 0.0);
        let a_true = |t: f64| 0.5 * (2.0 * t).sin();
        let bias = 0.2;
        let (mut rejected_outliers, mut rejected_inliers) = (0, 0);
        for k in 0..4000 {
            let t = k as f64 * dt;
            let a = a_true(t);
            p += v * dt + 0.5 * a * dt * dt;
            v += a * dt;
            kf.predict(a + bias + rng.gauss(0.0, 0.05), dt);
            if k % 2 == 0 {
                let outlier = k % 200 == 0 && k > 0;
                let y = p + rng.gauss(0.0, 0.02) + if outlier { 2.0 } else { 0.0 };
                if let MeasOutcome::Rejected(_) = kf.update_position(y, None) {
                    if outlier {
                        rejected_outliers += 1;
                    } else {
                        rejected_inliers += 1;
                    }
                }
            }
        }
        let x = kf.state();
        assert!((x[0] - p).abs() < 0.03, "{} vs {p}", x[0]);
        assert!((x[1] - v).abs() < 0.1, "{} vs {v}", x[1]);
        assert!((x[2] - bias).abs() < 0.1, "bias {}", x[2]);
        assert_eq!(
            rejected_outliers, 19,
            "every injected 2 m outlier is rejected"
        );
        assert!(
            rejected_inliers <= 2,
            "{rejected_inliers} good readings rejected"
        );
    }

    #[test]
    fn resets_after_persistent_rejections() {
        let cfg = AxisKfConfig {
            reset_after_rejections: 5,
            ..AxisKfConfig::default()
        };
        let mut kf = AxisKf::new(cfg);
        kf.set(0.0, 0.0);
        for _ in 0..50 {
            kf.predict(0.0, 0.005);
            kf.update_position(0.0, None);
        }
        let mut outcome = MeasOutcome::Invalid;
        for _ in 0..5 {
            outcome = kf.update_position(3.0, None);
        }
        assert_eq!(outcome, MeasOutcome::Reset);
        assert!((kf.state()[0] - 3.0).abs() < 1e-12);
    }

    #[test]
    fn range_projection() {
        let h = HeightKf::new(HeightKfConfig::default());
        let tilt = 0.3_f64;
        let q = UnitQuaternion::from_euler_angles(tilt, 0.0, 1.0);
        let z = h.height_from_range(2.0 / tilt.cos(), &q).unwrap();
        assert!((z - 2.0).abs() < 1e-12);
        assert!(h.height_from_range(f64::NAN, &q).is_none());
        let flipped = UnitQuaternion::from_euler_angles(2.0, 0.0, 0.0);
        assert!(h.height_from_range(1.0, &flipped).is_none());
    }
}
