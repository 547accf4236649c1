//! Nominal four-rotor controller: position PID -> desired acceleration -> attitude with yaw ->
//! body torques -> allocation with all four rotors (take-off and flight before a failure).
//!
//! The desired attitude has `z_des = (a_des - g) / |a_des - g|` and the heading from the yaw
//! reference: `x_c = (cos psi, sin psi, 0)`, `y_des = z_des x x_c / |.|`, `x_des = y_des x z_des`.
//! The attitude error is the geometric one of Lee, Leok and McClamroch (2010),
//! `e_R = 1/2 vee(R_des^T R - R^T R_des)`, and the torque is an NDI of Euler's equation:
//!
//! ```text
//! omega'_des = -k_R e_R - k_w omega,         tau = J omega'_des - drift(u, omega)
//! T = m (a_des - g) . z_B
//! ```
//!
//! where `drift = tau_gyro - D omega - omega x J omega` (see [`crate::model`]).

use crate::model::ModelParams;
use crate::position::{PositionGains, PositionLoop, Reference};
use crate::reduced::thrust_direction;
use ftq_core::so3;
use ftq_core::vehicle::G0;
use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// Gains of the nominal controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NominalGains {
    /// Position loop. Default kp `[4, 4, 8]`, kd `[3, 3, 5]`, ki `[0.4, 0.4, 1]`, limits
    /// 5 m/s^2 horizontal and 5 m/s^2 vertical.
    pub position: PositionGains,
    /// Attitude proportional gain per body axis (1/s^2). Default `[150, 150, 10]`.
    pub attitude_kp: [f64; 3],
    /// Body-rate gain per axis (1/s). Default `[25, 25, 6]`.
    pub attitude_kd: [f64; 3],
}

impl Default for NominalGains {
    fn default() -> Self {
        NominalGains {
            position: PositionGains {
                kp: [4.0, 4.0, 8.0],
                kd: [3.0, 3.0, 5.0],
                ki: [0.4, 0.4, 1.0],
                a_max_horizontal: 5.0,
                a_max_vertical: 5.0,
                integral_limit: 2.0,
                horizontal_integral_error_limit: 0.0,
            },
            attitude_kp: [150.0, 150.0, 10.0],
            attitude_kd: [25.0, 25.0, 6.0],
        }
    }
}

/// The nominal controller's state (position integral).
#[derive(Debug, Clone)]
pub struct Nominal {
    gains: NominalGains,
    position: PositionLoop,
}

/// Output of the nominal controller before allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalOutput {
    /// Desired acceleration (world).
    pub a_des: Vector3<f64>,
    /// `[T, tau_x, tau_y, tau_z]`.
    pub wrench: Vector4<f64>,
}

/// Desired rotation from thrust direction `z` and yaw `psi` (a fallback heading is used when
/// `z` is horizontal along `x_c`).
pub fn desired_rotation(z: &Vector3<f64>, psi: f64) -> Matrix3<f64> {
    let xc = Vector3::new(psi.cos(), psi.sin(), 0.0);
    let y = z.cross(&xc).try_normalize(1e-6).unwrap_or_else(|| {
        z.cross(&Vector3::new(-psi.sin(), psi.cos(), 0.0))
            .normalize()
    });
    let x = y.cross(z);
    Matrix3::from_columns(&[x, y, *z])
}

impl Nominal {
    pub fn new(gains: NominalGains) -> Self {
        Nominal {
            gains,
            position: PositionLoop::new(gains.position),
        }
    }

    pub fn reset(&mut self) {
        self.position.reset();
    }

    /// One step: the wrench to allocate with four rotors. `u_prev` are the last thrusts (for
    /// the rotor-momentum term of the drift).
    #[allow(non_snake_case, clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        model: &ModelParams,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
        q_WB: &UnitQuaternion<f64>,
        omega_B: &Vector3<f64>,
        reference: &Reference,
        u_prev: &[f64; 4],
        dt: f64,
    ) -> NominalOutput {
        let a_des = self.position.update(p, v, reference, dt);
        let z_des = thrust_direction(&a_des);
        let r_des = desired_rotation(&z_des, reference.yaw);
        let r = q_WB.to_rotation_matrix().into_inner();
        let e_r = so3::vee(&(r_des.transpose() * r - r.transpose() * r_des)) * 0.5;
        let kp = Vector3::from(self.gains.attitude_kp);
        let kd = Vector3::from(self.gains.attitude_kd);
        let wd = -kp.component_mul(&e_r) - kd.component_mul(omega_B);
        let tau = model.j().component_mul(&wd) - model.drift_moment(u_prev, omega_B);
        let f = a_des + Vector3::new(0.0, 0.0, G0);
        let z_b = r.column(2).into_owned();
        let thrust = (model.vehicle.mass * f.dot(&z_b)).max(0.0);
        NominalOutput {
            a_des,
            wrench: Vector4::new(thrust, tau.x, tau.y, tau.z),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn desired_rotation_is_orthonormal_with_heading() {
        let z = thrust_direction(&Vector3::new(1.0, -0.5, 0.2));
        let r = desired_rotation(&z, 0.7);
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((r.column(2) - z).norm() < 1e-12);
        let r0 = desired_rotation(&Vector3::z(), 0.7);
        let yaw = r0[(1, 0)].atan2(r0[(0, 0)]);
        assert!((yaw - 0.7).abs() < 1e-12);
    }

    #[test]
    fn hover_wrench_is_weight() {
        let m = ModelParams::default();
        let mut n = Nominal::new(NominalGains::default());
        let p = Vector3::new(0.0, 0.0, 1.5);
        let out = n.update(
            &m,
            &p,
            &Vector3::zeros(),
            &UnitQuaternion::identity(),
            &Vector3::zeros(),
            &Reference::hover(p),
            &[m.vehicle.hover_thrust_per_rotor(); 4],
            0.005,
        );
        assert!((out.wrench[0] - m.vehicle.mass * G0).abs() < 1e-12);
        assert!(out.wrench.fixed_rows::<3>(1).norm() < 1e-12);
    }
}
