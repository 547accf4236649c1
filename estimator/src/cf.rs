//! Complementary filters for attitude: standard and rotation-corrected (paper Sec. IV, eq. 15-16).
//!
//! # Attitude propagation and correction
//!
//! The filter keeps `R_WB` and a gyro bias `b_g`. Each IMU sample (rate `w~`, specific force
//! `a~`, step `dt`) does, with right perturbation,
//!
//! ```text
//! v_est  = R^T e_z                       (world "up" seen in the body)
//! v_meas = normalize(g_ref(a~, w~))      (measured "up" from the accelerometer)
//! e      = v_meas x v_est                (tilt error, body axes, |e| = sin angle)
//! R     <- R Exp((w~ - b_g) dt + kp' e dt)
//! b_g   <- b_g - ki' e dt
//! ```
//!
//! The gains of DESIGN.md (kp 0.05, ki 0.02) are per sample at `reference_rate_hz`, default
//! 5 Hz: continuous gains `kp' = kp * rate_ref = 0.25 /s` (a 4 s time constant) and
//! `ki' = 0.1 /s^2` (PI loop `s^2 + kp' s + ki'`: natural frequency 0.32 rad/s, damping 0.4).
//! A quadrotor's accelerometer sees the thrust direction, not gravity, whenever the vehicle
//! accelerates, so a fast accelerometer correction drags the attitude towards "level" in every
//! manoeuvre. Read per sample at 200 Hz (10 /s, a 0.1 s time constant) the gains made the replay
//! of a 1 m lateral step lose 12 deg of pitch during the acceleration (position ATE 0.175 m), and
//! the closed loop with onboard estimation diverged at the hand-over; at 5 Hz the same replay
//! gives 0.031 m (1 Hz: 0.030 m, 10 Hz: 0.046 m, 20 Hz: 0.078 m;
//! `ftq replay LOG --config` with `[cf] reference_rate_hz = ..`). The gyro carries the attitude;
//! the accelerometer removes the slow drift and the gyro bias.

//! # The gravity reference `g_ref`
//!
//! - **standard**: `g_ref = a~` (a quadrotor at hover measures `-g` rotated into the body);
//! - **rotation-corrected**, when `|w_z| >= spin_threshold` (10 rad/s): first the lever-arm terms
//!   of eq. (15) are removed, `f = a~ - w x (w x d_ba) - dw x d_ba` (`dw` from the gyro's
//!   low-passed numerical derivative, optional), giving the specific force at the centre of
//!   gravity `a_B`. Then the relaxed-hover acceleration is removed (eq. 16): in relaxed hover the
//!   vehicle spins at a constant rate about a primary axis `n` that is vertical in the world, so
//!   `w_B / |w_B| = R^T e_z`, while the thrust, along the tilted `z_B`, is `T/m e_z` with vertical
//!   part balancing gravity and horizontal part the centripetal acceleration of the c.g.'s small
//!   circle. That horizontal acceleration is `a_h = f - (f . n) n`, `n = w / |w|` (sign chosen
//!   towards `+z_B`); removing it leaves `g_ref = (f . n) n`, whose direction is the spin axis.
//!   Below the threshold the standard reference is used (the relaxed-hover model does not hold).
//!
//! # Yaw
//!
//! Roll and pitch are observable from gravity; yaw is not. Yaw is corrected from the VIO's yaw
//! (ZYX yaw `psi = atan2(R_10, R_00)`) each time a VIO pose arrives: the CF's yaw at the VIO
//! pose's timestamp is looked up in a short history (interpolated between IMU samples; a pose
//! stamped after the newest sample, as a frame stamped at mid-exposure is, is compared with the
//! yaw propagated to its time by the last bias-corrected rate, `psi(R Exp(w dt))`: holding the
//! newest yaw instead left the filter `w_z dt` behind the truth, 5 deg at 21 rad/s and 4 ms, and
//! each VIO re-initialization from the fused prior kept that offset), the error `e_psi` is applied now as a
//! world-z rotation `R <- Exp(yaw_kp e_psi e_z) R` and the gyro bias along the vertical is
//! integrated, `b_g <- b_g - yaw_ki e_psi v_est` (rad/s); an error above `yaw_snap_rad` (the
//! first fix, a VIO re-initialization) is applied whole and skips the integrator. Gains (0.5, 0.05) are per VIO update
//! (at 50 Hz frames: 25 /s and 2.5 /s^2 continuous).

use crate::lever_arm::{AngularAccel, LeverArm};
use ftq_core::so3;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Which gravity reference the filter uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CfMode {
    /// Accelerometer direction as gravity (a classic complementary filter).
    Standard,
    /// Lever-arm and relaxed-hover corrected reference when spinning (paper eq. 15-16).
    RotationCorrected,
}

/// Complementary-filter configuration (gains per sample at `reference_rate_hz`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CfConfig {
    pub mode: CfMode,
    /// Roll/pitch proportional gain per sample at the reference rate.
    pub kp: f64,
    /// Roll/pitch integral (gyro-bias) gain per sample at the reference rate.
    pub ki: f64,
    /// Yaw proportional gain per VIO update.
    pub yaw_kp: f64,
    /// Yaw integral gain per VIO update.
    pub yaw_ki: f64,
    /// Yaw errors larger than this (rad) are applied whole without the integrator (first VIO
    /// fix, re-initialization).
    pub yaw_snap_rad: f64,
    /// Rate at which `kp`, `ki` are defined (Hz).
    pub reference_rate_hz: f64,
    /// Rotation correction applies when `|w_z| >=` this (rad/s).
    pub spin_threshold_rad_s: f64,
    /// Remove the relaxed-hover c.g. acceleration (eq. 16) in the corrected mode.
    pub relaxed_hover_correction: bool,
    /// Include the tangential term `dw x d_ba` (angular acceleration from the gyro derivative).
    pub use_angular_acceleration: bool,
    /// Low-pass time constant of the gyro derivative (s).
    pub angular_accel_tau_s: f64,
    /// Clamp of each gyro-bias component (rad/s).
    pub max_gyro_bias_rad_s: f64,
    /// Skip the accelerometer correction when `| |g_ref| - g | >` this (m/s^2): free fall, impacts.
    pub accel_reject_m_s2: f64,
}

impl Default for CfConfig {
    fn default() -> Self {
        CfConfig {
            mode: CfMode::RotationCorrected,
            kp: 0.05,
            ki: 0.02,
            yaw_kp: 0.5,
            yaw_ki: 0.05,
            yaw_snap_rad: 0.3,
            reference_rate_hz: 5.0,
            spin_threshold_rad_s: 10.0,
            relaxed_hover_correction: true,
            use_angular_acceleration: true,
            angular_accel_tau_s: 0.02,
            max_gyro_bias_rad_s: 0.2,
            accel_reject_m_s2: 6.0,
        }
    }
}

impl CfConfig {
    /// Check the values; names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let nonneg = [
            ("cf.kp", self.kp),
            ("cf.ki", self.ki),
            ("cf.yaw_kp", self.yaw_kp),
            ("cf.yaw_ki", self.yaw_ki),
            ("cf.yaw_snap_rad", self.yaw_snap_rad),
            ("cf.spin_threshold_rad_s", self.spin_threshold_rad_s),
            ("cf.angular_accel_tau_s", self.angular_accel_tau_s),
            ("cf.max_gyro_bias_rad_s", self.max_gyro_bias_rad_s),
            ("cf.accel_reject_m_s2", self.accel_reject_m_s2),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if !(self.reference_rate_hz.is_finite() && self.reference_rate_hz > 0.0) {
            return Err(format!(
                "cf.reference_rate_hz must be > 0, got {}",
                self.reference_rate_hz
            ));
        }
        if self.kp > 1.0 || self.yaw_kp > 1.0 {
            return Err(
                "cf.kp and cf.yaw_kp are per-sample blend fractions and must be <= 1".into(),
            );
        }
        Ok(())
    }
}

/// What one CF step produced (also consumed by the Kalman filters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CfOutput {
    /// Attitude after the step.
    pub q_wb: UnitQuaternion<f64>,
    /// Bias-corrected body rate (rad/s).
    pub omega_b: Vector3<f64>,
    /// Angular-acceleration estimate (rad/s^2).
    pub domega_b: Vector3<f64>,
    /// Specific force at the centre of gravity, body axes (lever arm removed), m/s^2.
    pub f_cg_b: Vector3<f64>,
    /// Whether the rotation correction was active this step.
    pub corrected: bool,
}

/// Complementary filter for `R_WB` with gyro-bias integration and VIO yaw fusion.
#[derive(Debug, Clone)]
pub struct ComplementaryFilter {
    cfg: CfConfig,
    lever: LeverArm,
    q: UnitQuaternion<f64>,
    bias: Vector3<f64>,
    dw: AngularAccel,
    last_t: Option<f64>,
    initialized: bool,
    /// (t, unwrapped yaw) history for delayed VIO yaw comparison.
    yaw_hist: VecDeque<(f64, f64)>,
    yaw_unwrapped: f64,
    last_output: Option<CfOutput>,
}

/// History kept for delayed yaw comparisons (s).
const YAW_HISTORY_S: f64 = 2.0;

/// Longest propagation of the yaw past the newest IMU sample for a yaw measurement (s).
pub const MAX_EXTRAPOLATION_S: f64 = 0.05;

/// ZYX yaw of a rotation: `atan2(R_10, R_00)`.
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let r = q.to_rotation_matrix();
    let m = r.matrix();
    m[(1, 0)].atan2(m[(0, 0)])
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let mut x = a % std::f64::consts::TAU;
    if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    } else if x <= -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

impl ComplementaryFilter {
    /// A filter with the given configuration and IMU lever arm (`d_ba`, body axes, m).
    pub fn new(cfg: CfConfig, d_ba: Vector3<f64>) -> Self {
        let tau = cfg.angular_accel_tau_s;
        ComplementaryFilter {
            cfg,
            lever: LeverArm { d_ba },
            q: UnitQuaternion::identity(),
            bias: Vector3::zeros(),
            dw: AngularAccel::new(tau),
            last_t: None,
            initialized: false,
            yaw_hist: VecDeque::new(),
            yaw_unwrapped: 0.0,
            last_output: None,
        }
    }

    /// Configuration in use.
    pub fn config(&self) -> &CfConfig {
        &self.cfg
    }

    /// Set the attitude (e.g. from ground truth or a previous run); otherwise the first sample
    /// aligns roll/pitch with its gravity reference and sets yaw to 0.
    pub fn set_attitude(&mut self, q_wb: UnitQuaternion<f64>) {
        self.q = q_wb;
        self.initialized = true;
        self.yaw_hist.clear();
        self.yaw_unwrapped = yaw_of(&q_wb);
    }

    /// Current attitude.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.q
    }

    /// Current gyro-bias estimate.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.bias
    }

    /// Output of the last step, if any.
    pub fn last_output(&self) -> Option<&CfOutput> {
        self.last_output.as_ref()
    }

    /// The gravity reference ("up" in body axes, unnormalized) for one sample, and whether the
    /// rotation correction was applied.
    pub fn gravity_reference(
        &self,
        acc: &Vector3<f64>,
        omega: &Vector3<f64>,
        domega: &Vector3<f64>,
    ) -> (Vector3<f64>, bool) {
        let spinning = omega.z.abs() >= self.cfg.spin_threshold_rad_s;
        if self.cfg.mode == CfMode::Standard || !spinning {
            return (*acc, false);
        }
        let dw = if self.cfg.use_angular_acceleration {
            *domega
        } else {
            Vector3::zeros()
        };
        let f = self.lever.specific_force_at_cg(acc, omega, &dw);
        if !self.cfg.relaxed_hover_correction {
            return (f, true);
        }
        let wn = omega.norm();
        if wn < 1e-9 {
            return (f, true);
        }
        let mut n = omega / wn;
        if n.z < 0.0 {
            n = -n;
        }
        (n * f.dot(&n), true)
    }

    /// Lever-arm-corrected specific force at the c.g. (always, independent of the mode), used by
    /// the Kalman filters.
    pub fn specific_force_at_cg(
        &self,
        acc: &Vector3<f64>,
        omega: &Vector3<f64>,
        domega: &Vector3<f64>,
    ) -> Vector3<f64> {
        let dw = if self.cfg.use_angular_acceleration {
            *domega
        } else {
            Vector3::zeros()
        };
        self.lever.specific_force_at_cg(acc, omega, &dw)
    }

    /// One IMU step. Samples whose time does not advance are ignored for propagation (the output
    /// of the previous step is returned); non-finite samples are skipped.
    pub fn update(&mut self, t_s: f64, acc: &Vector3<f64>, gyro: &Vector3<f64>) -> CfOutput {
        let finite = acc.iter().chain(gyro.iter()).all(|v| v.is_finite()) && t_s.is_finite();
        if !finite {
            return self.last_output.unwrap_or(CfOutput {
                q_wb: self.q,
                omega_b: Vector3::zeros(),
                domega_b: Vector3::zeros(),
                f_cg_b: Vector3::zeros(),
                corrected: false,
            });
        }
        let omega = gyro - self.bias;
        let domega = self.dw.update(t_s, &omega);
        let (g_ref, corrected) = self.gravity_reference(acc, &omega, &domega);
        let f_cg = self.specific_force_at_cg(acc, &omega, &domega);
        let g_norm = g_ref.norm();

        if !self.initialized {
            if g_norm > 1e-6 {
                // Roll/pitch from the reference, yaw 0.
                let up = g_ref / g_norm;
                let q_tilt = UnitQuaternion::rotation_between(&up, &Vector3::z())
                    .unwrap_or_else(UnitQuaternion::identity);
                let yaw = yaw_of(&q_tilt);
                self.q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * q_tilt;
                self.yaw_unwrapped = yaw_of(&self.q);
                self.initialized = true;
            }
            self.last_t = Some(t_s);
            let out = CfOutput {
                q_wb: self.q,
                omega_b: omega,
                domega_b: domega,
                f_cg_b: f_cg,
                corrected,
            };
            self.last_output = Some(out);
            self.push_yaw(t_s);
            return out;
        }

        let dt = match self.last_t {
            Some(tp) if t_s > tp => (t_s - tp).min(0.1),
            _ => 0.0,
        };
        self.last_t = Some(t_s.max(self.last_t.unwrap_or(t_s)));
        if dt > 0.0 {
            let kp = self.cfg.kp * self.cfg.reference_rate_hz;
            let ki = self.cfg.ki * self.cfg.reference_rate_hz;
            let mut e = Vector3::zeros();
            if g_norm > 1e-6 && (g_norm - ftq_core::vehicle::G0).abs() <= self.cfg.accel_reject_m_s2
            {
                let v_meas = g_ref / g_norm;
                let v_est = self.q.inverse_transform_vector(&Vector3::z());
                e = v_meas.cross(&v_est);
            }
            let step = omega * dt + e * (kp * dt);
            self.q *= so3::exp_q(&step);
            self.q.renormalize_fast();
            self.bias -= e * (ki * dt);
            let m = self.cfg.max_gyro_bias_rad_s;
            self.bias = self.bias.map(|b| b.clamp(-m, m));
        }
        self.push_yaw(t_s);
        let out = CfOutput {
            q_wb: self.q,
            omega_b: omega,
            domega_b: domega,
            f_cg_b: f_cg,
            corrected,
        };
        self.last_output = Some(out);
        out
    }

    fn push_yaw(&mut self, t_s: f64) {
        let y = yaw_of(&self.q);
        let prev = self.yaw_unwrapped;
        self.yaw_unwrapped = prev + wrap_pi(y - wrap_pi(prev));
        self.yaw_hist.push_back((t_s, self.yaw_unwrapped));
        while let Some(&(t0, _)) = self.yaw_hist.front() {
            if t_s - t0 > YAW_HISTORY_S {
                self.yaw_hist.pop_front();
            } else {
                break;
            }
        }
    }

    /// The filter's (unwrapped) yaw at time `t_s`: linearly interpolated in the history, or,
    /// after the newest sample, propagated from the current attitude with the last
    /// bias-corrected rate (at most [`MAX_EXTRAPOLATION_S`]). A camera frame is stamped at
    /// mid-exposure, between IMU samples, and its pose arrives after the IMU sample before it:
    /// holding the newest yaw instead would compare the pose with a yaw `w_z dt` old (21 rad/s
    /// and 4 ms: 5 deg), and the loop would settle the filter that far behind the truth.
    fn yaw_at(&self, t_s: f64) -> Option<f64> {
        let h = &self.yaw_hist;
        let last = h.back()?;
        if t_s >= last.0 {
            let dt = (t_s - last.0).min(MAX_EXTRAPOLATION_S);
            if dt <= 0.0 {
                return Some(last.1);
            }
            let omega = self.last_output.map_or(Vector3::zeros(), |o| o.omega_b);
            let ahead = self.q * so3::exp_q(&(omega * dt));
            return Some(last.1 + wrap_pi(yaw_of(&ahead) - yaw_of(&self.q)));
        }
        let first = h.front()?;
        if t_s < first.0 {
            return None;
        }
        let idx = h.partition_point(|(t, _)| *t <= t_s);
        let (t0, y0) = h[idx - 1];
        let (t1, y1) = h[idx.min(h.len() - 1)];
        if t1 <= t0 {
            return Some(y0);
        }
        Some(y0 + (y1 - y0) * (t_s - t0) / (t1 - t0))
    }

    /// Fuse a yaw measurement (e.g. from VIO) taken at time `t_s` (may be in the past). Returns
    /// the yaw error used (rad), or `None` when `t_s` is older than the kept history.
    pub fn fuse_yaw(&mut self, t_s: f64, yaw_meas: f64) -> Option<f64> {
        if !yaw_meas.is_finite() || !self.initialized {
            return None;
        }
        let y_then = self.yaw_at(t_s)?;
        let e = wrap_pi(yaw_meas - wrap_pi(y_then));
        // A large disagreement (first fix, VIO re-initialization) is taken whole and does not
        // charge the bias integrator; small ones go through the PI loop.
        let snap = e.abs() > self.cfg.yaw_snap_rad;
        let corr = if snap { e } else { self.cfg.yaw_kp * e };
        self.q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), corr) * self.q;
        // Shift the history too so later delayed comparisons see the corrected yaw.
        for s in self.yaw_hist.iter_mut() {
            s.1 += corr;
        }
        self.yaw_unwrapped += corr;
        let v_est = self.q.inverse_transform_vector(&Vector3::z());
        // e > 0: the filter's yaw lags the measurement, the gyro reads too little about "up".
        // Per-update bias step yaw_ki * e (rad/s), the analogue of the roll/pitch integrator.
        if !snap {
            self.bias -= v_est * (self.cfg.yaw_ki * e);
        }
        let m = self.cfg.max_gyro_bias_rad_s;
        self.bias = self.bias.map(|b| b.clamp(-m, m));
        Some(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_level_converges_and_learns_bias() {
        let mut cf = ComplementaryFilter::new(CfConfig::default(), Vector3::zeros());
        let tilt = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.0);
        let acc = tilt.inverse_transform_vector(&Vector3::new(0.0, 0.0, 9.81));
        let bias = Vector3::new(0.01, -0.02, 0.0);
        // Continuous gains 0.25 /s and 0.1 /s^2: the PI loop settles within a minute.
        for k in 0..24_000 {
            cf.update(k as f64 * 0.005, &acc, &bias);
        }
        let q = cf.attitude();
        let up = q.inverse_transform_vector(&Vector3::z());
        let up_true = tilt.inverse_transform_vector(&Vector3::z());
        assert!(up.angle(&up_true) < 1e-3, "{}", up.angle(&up_true));
        assert!(
            (cf.gyro_bias() - bias).xy().norm() < 2e-3,
            "{:?}",
            cf.gyro_bias()
        );
    }

    #[test]
    fn yaw_fusion_pulls_yaw() {
        let mut cf = ComplementaryFilter::new(CfConfig::default(), Vector3::zeros());
        let acc = Vector3::new(0.0, 0.0, 9.81);
        for k in 0..200 {
            let t = k as f64 * 0.005;
            cf.update(t, &acc, &Vector3::zeros());
            if k % 4 == 0 {
                cf.fuse_yaw(t - 0.01, 1.0);
            }
        }
        assert!((yaw_of(&cf.attitude()) - 1.0).abs() < 1e-3);
    }

    #[test]
    fn yaw_fusion_learns_a_yaw_gyro_bias() {
        let mut cf = ComplementaryFilter::new(CfConfig::default(), Vector3::zeros());
        let acc = Vector3::new(0.0, 0.0, 9.81);
        let bias = Vector3::new(0.0, 0.0, 0.01);
        let rate = 0.5; // true yaw rate
        for k in 0..20_000 {
            let t = k as f64 * 0.005;
            cf.update(t, &acc, &(Vector3::new(0.0, 0.0, rate) + bias));
            if k % 4 == 0 {
                cf.fuse_yaw(t, wrap_pi(rate * t));
            }
        }
        assert!(
            (cf.gyro_bias().z - 0.01).abs() < 1e-3,
            "{:?}",
            cf.gyro_bias()
        );
        assert!(wrap_pi(yaw_of(&cf.attitude()) - wrap_pi(rate * 99.995)).abs() < 1e-3);
    }

    /// Spinning at 21 rad/s with the gyro-z error of the closed-loop square logs (scale
    /// 0.99982, bias -0.001 rad/s) and a yaw fix stamped 3.5 ms after each fourth IMU sample
    /// (a frame's mid-exposure time), fused once that sample is in: the filter's yaw stays on
    /// the truth and the integrator learns the effective gyro-z error. Holding the newest yaw
    /// for the comparison instead settles 21 * 0.0035 rad = 4.2 deg behind.
    #[test]
    fn yaw_fix_between_imu_samples_while_spinning() {
        let mut cf = ComplementaryFilter::new(CfConfig::default(), Vector3::zeros());
        let acc = Vector3::new(0.0, 0.0, 9.81);
        let rate = -21.0;
        let gyro_z = rate * 0.99982 - 0.001;
        let mut worst: f64 = 0.0;
        for k in 0..6000 {
            let t = k as f64 * 0.005;
            cf.update(t, &acc, &Vector3::new(0.0, 0.0, gyro_z));
            if k % 4 == 0 {
                let t_frame = t + 0.0035;
                cf.fuse_yaw(t_frame, wrap_pi(rate * t_frame));
            }
            if t > 10.0 {
                let e = wrap_pi(yaw_of(&cf.attitude()) - wrap_pi(rate * t));
                worst = worst.max(e.abs());
            }
        }
        assert!(
            worst.to_degrees() < 0.05,
            "yaw error {} deg",
            worst.to_degrees()
        );
        let effective = gyro_z - rate;
        assert!(
            (cf.gyro_bias().z - effective).abs() < 2e-4,
            "bias {} vs {effective}",
            cf.gyro_bias().z
        );
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
