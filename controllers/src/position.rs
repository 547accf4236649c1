//! Position outer loop (shared by every controller) and the sigmoid setpoint reference.
//!
//! The outer loop is a PID on position with velocity and acceleration feed-forward:
//!
//! ```text
//! a_des = kp (p_ref - p) + kd (v_ref - v) + ki int (p_ref - p) dt + a_ref
//! ```
//!
//! per world axis, then limited: the horizontal part to `|a_xy| <= a_max_horizontal` (scaled, so
//! its direction is kept) and the vertical part to `|a_z| <= a_max_vertical` (so the commanded
//! specific force stays within `g +- a_max_vertical`). The integral is clamped to
//! `|ki int| <= integral_limit` and frozen on an axis while that axis is saturated and the error
//! would push it further (conditional integration, a standard anti-windup).
//!
//! The horizontal error fed to the integrator is clipped to `horizontal_integral_error_limit`
//! (`int += clamp(e, -l, l) dt`). The integral is there to remove small steady biases, which show
//! up as small errors (a bias `d` leaves `e = d / kp`), and for errors below the clip it is the
//! plain integral. A large transient error, such as the 1-1.6 m excursion of the spin-up after a
//! rotor failure, would otherwise be integrated at full size for seconds: with the paper's
//! horizontal gains (kp 1, kd 2, ki 0.2; slow closed-loop pair near -0.31 +- 0.22i) the
//! integral then carries ~1 m/s^2 when the vehicle is back and unwinds it in a second, slow
//! 0.4 m overshoot 4-10 s later. Clipped, the integral still removes a larger bias (its rate is
//! only bounded), and the overshoot is gone. The vertical axis (ki 0.5, kp 10) has no clip: it
//! never sees such an excursion and it must absorb mass errors quickly.
//!
//! The fault-tolerant gains of the paper (DESIGN.md) are the default: kp `[1, 1, 10]`, kd
//! `[2, 2, 8]`, ki `[0.2, 0.2, 0.5]`, limits 3 m/s^2 horizontal and 4 m/s^2 vertical.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A reference for the position loop: position, velocity and acceleration feed-forward, yaw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// Position (world, m).
    pub p: Vector3<f64>,
    /// Velocity feed-forward (world, m/s).
    pub v: Vector3<f64>,
    /// Acceleration feed-forward (world, m/s^2).
    pub a: Vector3<f64>,
    /// Yaw (rad); used only while all four rotors work.
    pub yaw: f64,
}

impl Reference {
    /// A constant setpoint at `p` with yaw 0.
    pub fn hover(p: Vector3<f64>) -> Self {
        Reference {
            p,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            yaw: 0.0,
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.p
            .iter()
            .chain(&self.v)
            .chain(&self.a)
            .all(|x| x.is_finite())
            && self.yaw.is_finite()
    }
}

/// Gains and limits of the position loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PositionGains {
    /// Proportional gain per axis (1/s^2). Default `[1, 1, 10]`.
    pub kp: [f64; 3],
    /// Derivative gain per axis (1/s). Default `[2, 2, 8]`.
    pub kd: [f64; 3],
    /// Integral gain per axis (1/s^3). Default `[0.2, 0.2, 0.5]`.
    pub ki: [f64; 3],
    /// Horizontal acceleration limit (m/s^2). Default 3.
    pub a_max_horizontal: f64,
    /// Vertical acceleration limit about gravity (m/s^2). Default 4.
    pub a_max_vertical: f64,
    /// Bound on the integral's contribution `|ki int|` per axis (m/s^2). Default 2.
    pub integral_limit: f64,
    /// Clip on the horizontal error fed to the integrator (m): `int += clamp(e, -l, l) dt` on x
    /// and y. 0 integrates the raw error. Default 0.05 (see the module docs).
    pub horizontal_integral_error_limit: f64,
}

impl Default for PositionGains {
    fn default() -> Self {
        PositionGains {
            kp: [1.0, 1.0, 10.0],
            kd: [2.0, 2.0, 8.0],
            ki: [0.2, 0.2, 0.5],
            a_max_horizontal: 3.0,
            a_max_vertical: 4.0,
            integral_limit: 2.0,
            horizontal_integral_error_limit: 0.05,
        }
    }
}

impl PositionGains {
    /// Check that every value is finite and non-negative; names the first bad one.
    pub fn validate(&self, prefix: &str) -> Result<(), String> {
        let named = [("kp", self.kp), ("kd", self.kd), ("ki", self.ki)];
        for (name, v) in named {
            if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(format!(
                    "{prefix}.{name} must be finite and >= 0, got {v:?}"
                ));
            }
        }
        for (name, v) in [
            ("a_max_horizontal", self.a_max_horizontal),
            ("a_max_vertical", self.a_max_vertical),
            ("integral_limit", self.integral_limit),
            (
                "horizontal_integral_error_limit",
                self.horizontal_integral_error_limit,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{prefix}.{name} must be finite and >= 0, got {v}"));
            }
        }
        if self.a_max_vertical >= ftq_core::vehicle::G0 {
            return Err(format!(
                "{prefix}.a_max_vertical must be < g = {} (the thrust must stay positive)",
                ftq_core::vehicle::G0
            ));
        }
        Ok(())
    }
}

/// The position PID with its integral state.
#[derive(Debug, Clone)]
pub struct PositionLoop {
    gains: PositionGains,
    integral: Vector3<f64>,
}

impl PositionLoop {
    pub fn new(gains: PositionGains) -> Self {
        PositionLoop {
            gains,
            integral: Vector3::zeros(),
        }
    }

    pub fn gains(&self) -> &PositionGains {
        &self.gains
    }

    /// Integral state `int (p_ref - p) dt` (m s).
    pub fn integral(&self) -> Vector3<f64> {
        self.integral
    }

    /// The integral's contribution `ki int (p_ref - p) dt` to the desired acceleration (m/s^2).
    pub fn integral_acceleration(&self) -> Vector3<f64> {
        Vector3::from(self.gains.ki).component_mul(&self.integral)
    }

    /// Clear the integral.
    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
    }

    /// Desired acceleration (world) from position `p`, velocity `v`, the reference and step `dt`.
    pub fn update(
        &mut self,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
        reference: &Reference,
        dt: f64,
    ) -> Vector3<f64> {
        self.update_with(p, v, reference, dt, true)
    }

    /// [`Self::update`] with the integrator optionally frozen (`integrate = false`).
    pub fn update_with(
        &mut self,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
        reference: &Reference,
        dt: f64,
        integrate: bool,
    ) -> Vector3<f64> {
        let g = &self.gains;
        let kp = Vector3::from(g.kp);
        let kd = Vector3::from(g.kd);
        let ki = Vector3::from(g.ki);
        let e = reference.p - p;
        let ev = reference.v - v;
        let raw = |integral: &Vector3<f64>| {
            kp.component_mul(&e) + kd.component_mul(&ev) + ki.component_mul(integral) + reference.a
        };
        let unlimited = raw(&self.integral);
        let limited = self.limit(&unlimited);
        // Conditional integration: skip an axis whose output is clipped in the error's direction.
        for k in 0..3 {
            let clipped = (limited[k] - unlimited[k]).abs() > 1e-12;
            let pushes = e[k] * unlimited[k] > 0.0;
            if integrate && !(clipped && pushes) && dt > 0.0 {
                let l = g.horizontal_integral_error_limit;
                let e_in = if k < 2 && l > 0.0 {
                    e[k].clamp(-l, l)
                } else {
                    e[k]
                };
                self.integral[k] += e_in * dt;
            }
            if ki[k] > 0.0 {
                let bound = g.integral_limit / ki[k];
                self.integral[k] = self.integral[k].clamp(-bound, bound);
            }
        }
        self.limit(&raw(&self.integral))
    }

    /// Apply the horizontal and vertical limits.
    pub fn limit(&self, a: &Vector3<f64>) -> Vector3<f64> {
        let g = &self.gains;
        let mut out = *a;
        let h = a.xy().norm();
        if h > g.a_max_horizontal && h > 0.0 {
            let s = g.a_max_horizontal / h;
            out.x *= s;
            out.y *= s;
        }
        out.z = out.z.clamp(-g.a_max_vertical, g.a_max_vertical);
        out
    }
}

/// A smooth setpoint step from `p0` to `p1` over `duration` seconds starting at `t0`, shaped by a
/// normalized logistic sigmoid `s(tau) = (sigma(k (tau - 1/2)) - sigma(-k/2)) / (sigma(k/2) -
/// sigma(-k/2))`, `tau = (t - t0) / duration`, steepness `k`. Gives position, velocity and
/// acceleration feed-forward (analytic derivatives `sigma' = sigma (1 - sigma)`,
/// `sigma'' = sigma' (1 - 2 sigma)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmoidReference {
    pub p0: Vector3<f64>,
    pub p1: Vector3<f64>,
    pub t0: f64,
    pub duration: f64,
    pub steepness: f64,
}

fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl SigmoidReference {
    /// The reference at time `t` (yaw 0). Before `t0` it is `p0`, after `t0 + duration` it is `p1`.
    pub fn sample(&self, t: f64) -> Reference {
        let d = self.duration.max(1e-6);
        let tau = ((t - self.t0) / d).clamp(0.0, 1.0);
        let k = self.steepness.max(1e-3);
        let lo = logistic(-0.5 * k);
        let hi = logistic(0.5 * k);
        let den = hi - lo;
        let sg = logistic(k * (tau - 0.5));
        let s = (sg - lo) / den;
        let inside = t > self.t0 && t < self.t0 + d;
        let d1 = sg * (1.0 - sg);
        let d2 = d1 * (1.0 - 2.0 * sg);
        let (sd, sdd) = if inside {
            (k * d1 / (den * d), k * k * d2 / (den * d * d))
        } else {
            (0.0, 0.0)
        };
        let dp = self.p1 - self.p0;
        Reference {
            p: self.p0 + dp * s,
            v: dp * sd,
            a: dp * sdd,
            yaw: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_and_feedforward() {
        let mut l = PositionLoop::new(PositionGains::default());
        let r = Reference::hover(Vector3::new(10.0, 10.0, 10.0));
        let a = l.update(&Vector3::zeros(), &Vector3::zeros(), &r, 0.005);
        assert!((a.xy().norm() - 3.0).abs() < 1e-12);
        assert!((a.xy().x - a.xy().y).abs() < 1e-12, "direction kept");
        assert_eq!(a.z, 4.0);
        // Saturated and pushing: integral frozen.
        assert_eq!(l.integral(), Vector3::zeros());
        let mut l = PositionLoop::new(PositionGains::default());
        let r = Reference {
            a: Vector3::new(0.5, 0.0, 0.0),
            ..Reference::hover(Vector3::new(0.0, 0.0, 1.0))
        };
        let a = l.update(&Vector3::new(0.0, 0.0, 1.0), &Vector3::zeros(), &r, 0.005);
        assert!((a - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn integral_removes_constant_bias() {
        // Double integrator with a constant disturbance d: p'' = a_des + d.
        let mut l = PositionLoop::new(PositionGains::default());
        let d = Vector3::new(0.1, -0.1, -0.8);
        let (mut p, mut v) = (Vector3::zeros(), Vector3::zeros());
        let r = Reference::hover(Vector3::zeros());
        let dt = 0.005;
        for _ in 0..(120.0 / dt) as usize {
            let a = l.update(&p, &v, &r, dt);
            v += (a + d) * dt;
            p += v * dt;
        }
        assert!(p.norm() < 1e-3, "{p}");
    }

    #[test]
    fn horizontal_integrator_input_is_clipped() {
        // A 1.5 m horizontal error for 2 s integrates only 0.05 m * 2 s; the vertical is raw.
        let mut l = PositionLoop::new(PositionGains::default());
        let r = Reference::hover(Vector3::new(1.5, -1.5, 0.1));
        for _ in 0..400 {
            l.update(&Vector3::zeros(), &Vector3::zeros(), &r, 0.005);
        }
        let i = l.integral();
        assert!((i.x - 0.1).abs() < 1e-9 && (i.y + 0.1).abs() < 1e-9, "{i}");
        assert!((i.z - 0.2).abs() < 1e-9, "{i}");
        let mut raw = PositionLoop::new(PositionGains {
            horizontal_integral_error_limit: 0.0,
            ..Default::default()
        });
        raw.update(&Vector3::zeros(), &Vector3::zeros(), &r, 0.005);
        assert!((raw.integral().x - 1.5 * 0.005).abs() < 1e-12);
        assert!((l.integral_acceleration().x - 0.2 * 0.1).abs() < 1e-9);
    }

    #[test]
    fn sigmoid_is_smooth_and_consistent() {
        let s = SigmoidReference {
            p0: Vector3::zeros(),
            p1: Vector3::new(2.0, 0.0, -1.0),
            t0: 1.0,
            duration: 2.0,
            steepness: 10.0,
        };
        assert_eq!(s.sample(0.0).p, s.p0);
        assert!((s.sample(1.0).p - s.p0).norm() < 1e-12);
        assert!((s.sample(3.0).p - s.p1).norm() < 1e-12);
        assert_eq!(s.sample(5.0).p, s.p1);
        let h = 1e-5;
        for t in [1.3, 2.0, 2.7] {
            let fd_v = (s.sample(t + h).p - s.sample(t - h).p) / (2.0 * h);
            let fd_a = (s.sample(t + h).v - s.sample(t - h).v) / (2.0 * h);
            assert!((fd_v - s.sample(t).v).norm() < 1e-6);
            assert!((fd_a - s.sample(t).a).norm() < 1e-5);
        }
    }
}
