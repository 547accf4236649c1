//! Priors and gauge fixation.
//!
//! - [`PositionYawFactor`]: fixes the position and the yaw of a pose (the paper fixes the oldest
//!   frame's position and yaw; roll and pitch stay observable through gravity). With
//!   `yaw(R) = atan2(R_10, R_00)` and the right perturbation `R Exp(d)`:
//!   `d yaw / d d = (0, y R_02 - x R_12, x R_11 - y R_01) / (x^2 + y^2)` with `x = R_00`,
//!   `y = R_10`; residual `[p - p0 ; wrap(yaw - yaw0)]` (4), `d(p + R dp)/d dp = R`.
//! - [`PositionWorldYawFactor`]: fixes the position and the rotation about the world's z axis of
//!   a pose at a reference `(R0, p0)`, leaving its tilt free: with `phi = Log(R R0^T)` (the
//!   world-frame rotation from the reference to `R`), residual `[p - p0 ; e_z^T phi]` (4). The
//!   world-z angle and the ZYX yaw fix the same gauge (a rotation `Rz(g)` of the whole window
//!   changes both by `g`), but a change of tilt `Exp(d) R` about a horizontal world axis `d`
//!   changes the ZYX yaw of a body pitched by `theta` by about `tan(theta) d . x_h` (its heading
//!   `x_h`), and not `e_z^T phi`. So when the window corrects the oldest frame's tilt, the ZYX
//!   fixation turns the correction into a yaw rotation of the whole window, which the next
//!   oldest frame keeps: on a tilted spinning vehicle, whose re-anchored heading turns 24 deg per
//!   frame at 21 rad/s, these rotations add up to a yaw drift. Right perturbation
//!   `R Exp(d) = Exp(R d) R`: `Log(Exp(R d) Exp(phi)) = phi + J_l^-1(phi) R d`, so
//!   `d r_yaw / d d = e_z^T J_l^-1(phi) R` with `J_l^-1(phi) = J_r^-1(-phi)`, and
//!   `d(p + R dp)/d dp = R`.
//! - [`GravityDirectionFactor`]: a roll/pitch prior from an attitude filter, as the direction of
//!   world up in the body frame: `r = R_WB^T e_z - u` (3, rank 2: yaw-free),
//!   `dr/dd = [R_WB^T e_z]x`, `u = R_meas^T e_z` from the filter's roll and pitch.
//! - Generic priors on any variable: [`ftq_solver::PriorFactor`].

use ftq_core::so3;
use ftq_solver::factor::value;
use ftq_solver::{Factor, KeyId, Linearization, SE3, Values};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Yaw (rad) of a rotation: `atan2(R_10, R_00)` (ZYX convention).
pub fn yaw_of(r: &Matrix3<f64>) -> f64 {
    r[(1, 0)].atan2(r[(0, 0)])
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = a % t;
    if x > std::f64::consts::PI {
        x -= t;
    } else if x <= -std::f64::consts::PI {
        x += t;
    }
    x
}

/// Up direction in the body frame from roll and pitch (ZYX: `R = Rz(yaw) Ry(pitch) Rx(roll)`):
/// `R^T e_z = (-sin(pitch), sin(roll) cos(pitch), cos(roll) cos(pitch))`.
pub fn up_in_body(roll: f64, pitch: f64) -> Vector3<f64> {
    Vector3::new(
        -pitch.sin(),
        roll.sin() * pitch.cos(),
        roll.cos() * pitch.cos(),
    )
}

/// Roll and pitch (ZYX) of a rotation.
pub fn roll_pitch_of(r: &Matrix3<f64>) -> (f64, f64) {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    (roll, pitch)
}

/// Position and yaw prior on a pose (see the module docs).
#[derive(Debug, Clone)]
pub struct PositionYawFactor {
    keys: [KeyId; 1],
    p0: Vector3<f64>,
    yaw0: f64,
}

impl PositionYawFactor {
    /// Hold `pose` at position `p0` and yaw `yaw0`.
    pub fn new(pose: impl Into<KeyId>, p0: Vector3<f64>, yaw0: f64) -> Self {
        PositionYawFactor {
            keys: [pose.into()],
            p0,
            yaw0,
        }
    }
    /// Hold `pose` at the position and yaw of `at`.
    pub fn at(pose: impl Into<KeyId>, at: &SE3) -> Self {
        Self::new(pose, at.p, yaw_of(&at.r))
    }
}

impl Factor for PositionYawFactor {
    fn keys(&self) -> &[KeyId] {
        &self.keys
    }
    fn dim(&self) -> usize {
        4
    }
    fn linearize(&self, values: &Values) -> Linearization {
        let t: &SE3 = value(values, self.keys[0]);
        let r = &t.r;
        let (x, y) = (r[(0, 0)], r[(1, 0)]);
        let n = x * x + y * y;
        let mut j = DMatrix::zeros(4, 6);
        for i in 0..3 {
            for k in 0..3 {
                j[(i, 3 + k)] = r[(i, k)];
            }
        }
        j[(3, 1)] = (y * r[(0, 2)] - x * r[(1, 2)]) / n;
        j[(3, 2)] = (x * r[(1, 1)] - y * r[(0, 1)]) / n;
        let dp = t.p - self.p0;
        let res = DVector::from_column_slice(&[dp.x, dp.y, dp.z, wrap_pi(yaw_of(r) - self.yaw0)]);
        (res, vec![j])
    }
}

/// Position and world-z rotation prior on a pose, tilt free (see the module docs).
#[derive(Debug, Clone)]
pub struct PositionWorldYawFactor {
    keys: [KeyId; 1],
    p0: Vector3<f64>,
    r0: Matrix3<f64>,
}

impl PositionWorldYawFactor {
    /// Hold `pose` at position `p0` and at the rotation about world z of `r0` (`R_WB`).
    pub fn new(pose: impl Into<KeyId>, p0: Vector3<f64>, r0: Matrix3<f64>) -> Self {
        PositionWorldYawFactor {
            keys: [pose.into()],
            p0,
            r0,
        }
    }
    /// Hold `pose` at the position and world-z rotation of `at`.
    pub fn at(pose: impl Into<KeyId>, at: &SE3) -> Self {
        Self::new(pose, at.p, at.r)
    }
}

impl Factor for PositionWorldYawFactor {
    fn keys(&self) -> &[KeyId] {
        &self.keys
    }
    fn dim(&self) -> usize {
        4
    }
    fn linearize(&self, values: &Values) -> Linearization {
        let t: &SE3 = value(values, self.keys[0]);
        let r = &t.r;
        let phi = so3::log(&(r * self.r0.transpose()));
        // e_z^T J_l^-1(phi) R: the third row of J_r^-1(-phi) times R
        let row = so3::right_jacobian_inv(&(-phi)).row(2) * r;
        let mut j = DMatrix::zeros(4, 6);
        for i in 0..3 {
            for k in 0..3 {
                j[(i, 3 + k)] = r[(i, k)];
            }
            j[(3, i)] = row[i];
        }
        let dp = t.p - self.p0;
        let res = DVector::from_column_slice(&[dp.x, dp.y, dp.z, phi.z]);
        (res, vec![j])
    }
}

/// Roll/pitch prior as the body-frame up direction (see the module docs).
#[derive(Debug, Clone)]
pub struct GravityDirectionFactor {
    keys: [KeyId; 1],
    up_b: Vector3<f64>,
}

impl GravityDirectionFactor {
    /// Prior from the filter's roll and pitch (rad).
    pub fn new(pose: impl Into<KeyId>, roll: f64, pitch: f64) -> Self {
        GravityDirectionFactor {
            keys: [pose.into()],
            up_b: up_in_body(roll, pitch),
        }
    }
}

impl Factor for GravityDirectionFactor {
    fn keys(&self) -> &[KeyId] {
        &self.keys
    }
    fn dim(&self) -> usize {
        3
    }
    fn linearize(&self, values: &Values) -> Linearization {
        let t: &SE3 = value(values, self.keys[0]);
        let u = t.r.transpose() * Vector3::z();
        let j = so3::hat(&u);
        (
            DVector::from_column_slice((u - self.up_b).as_slice()),
            vec![DMatrix::from_fn(
                3,
                6,
                |i, k| if k < 3 { j[(i, k)] } else { 0.0 },
            )],
        )
    }
}
