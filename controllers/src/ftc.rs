//! The fault-tolerant cascade shared by NDI and LQR: nominal flight before the failure, then
//! position loop -> desired thrust direction -> primary-axis schedule -> reduced-attitude law
//! (the generic part) -> collective thrust (eq. 9) -> three-rotor allocation (eq. 4 / 10).
//!
//! Primary-axis schedule after a failure at `t_f` (DESIGN.md): `n_fix = (0, 0, 1)` for
//! `t - t_f < hold_vertical_s`, then it tilts to the paper's axis ([`primary_axis`], horizontal
//! component `horizontal` away from the failed rotor), linearly over `ramp_s` (0 = a step).
//!
//! The position integral is frozen until the schedule is complete (`hold_vertical_s + ramp_s`
//! after the failure), so the spin-up transient does not wind it up; after that its horizontal
//! input is clipped ([`crate::position`]), so the rest of the excursion does not either.
//!
//! Thrust (eq. 9): `T = m |a_des - g| / max(h_3, thrust_tilt_floor n_fix,z)`. The paper's
//! `1 / h_3` makes the thrust component along `n_des` equal `m |a_des - g|` whatever the tilt
//! error, which is right near the relaxed hover (`h_3 ~ n_fix,z`). But the spin-up after a
//! failure in hover tumbles the vehicle (it cannot control the axis along the failed rotor's arm
//! until it spins): `h_3` falls to ~0.45 within 0.4 s, `1 / h_3` doubles the thrust, and the
//! component perpendicular to `n_des`, `m |a - g| tan(tilt error)`, reaches ~17 m/s^2 of
//! horizontal acceleration, which is what throws the vehicle 1.6 m sideways (the position loop
//! may only command 3 m/s^2 back). Bounding the compensation at `1 / (0.85 n_fix,z)` (a tilt
//! error of ~33 deg) trades that lateral push for a brief loss of vertical force, which the fast
//! vertical loop (kp 10) recovers in a few centimetres, while every horizontal metre costs
//! seconds under the paper's kp 1. Near the relaxed hover the thrust is eq. (9) unchanged.
//!
//! Safety: every input is checked; on a non-finite estimate or reference, time going backwards,
//! or a failure inside (law, allocation, non-finite result) the controller returns the last
//! safe command with the error set, and its state (integrators, filter) is left as before the call.

use crate::allocation::{AllocationMethod, Allocator};
use crate::controller::{ControlError, ControlOutput, Controller, Diagnostics, Mode, Reference};
use crate::detection::{Detection, DetectionConfig, FailureDetector};
use crate::equilibrium::primary_axis;
use crate::law::{LawInput, ReducedAttitudeLaw};
use crate::model::ModelParams;
use crate::nominal::{Nominal, NominalGains};
use crate::position::{PositionGains, PositionLoop, SigmoidReference};
use crate::reduced::{collective_thrust, reduced_attitude, thrust_direction};
use ftq_core::msg::StateEstimate;
use nalgebra::{Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// The primary-axis schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PrimaryAxisConfig {
    /// Horizontal component of n_fix. Default 0.15.
    pub horizontal: f64,
    /// n_fix = z_B for this long after the failure (s). Default 1.
    pub hold_vertical_s: f64,
    /// Duration of the tilt from z_B to the final axis (s). Default 0.5.
    pub ramp_s: f64,
}

impl Default for PrimaryAxisConfig {
    fn default() -> Self {
        PrimaryAxisConfig {
            horizontal: 0.15,
            hold_vertical_s: 1.0,
            ramp_s: 0.5,
        }
    }
}

impl PrimaryAxisConfig {
    /// n_fix at `dt_fail` seconds after the failure of `failed`.
    pub fn axis(
        &self,
        vehicle: &ftq_core::vehicle::VehicleParams,
        failed: usize,
        dt_fail: f64,
    ) -> Vector3<f64> {
        let s = if dt_fail < self.hold_vertical_s {
            0.0
        } else if self.ramp_s <= 0.0 {
            1.0
        } else {
            ((dt_fail - self.hold_vertical_s) / self.ramp_s).clamp(0.0, 1.0)
        };
        primary_axis(vehicle, failed, self.horizontal * s)
    }
}

/// Optional sigmoid shaping of setpoint steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SetpointFilter {
    /// Duration of the sigmoid transition (s). Default 2.
    pub duration_s: f64,
    /// Steepness k of the logistic. Default 10.
    pub steepness: f64,
}

impl Default for SetpointFilter {
    fn default() -> Self {
        SetpointFilter {
            duration_s: 2.0,
            steepness: 10.0,
        }
    }
}

/// Parameters common to every fault-tolerant controller (all fields optional in a config file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommonConfig {
    /// Airframe model (damping, rotor inertia); the vehicle itself comes from `build`.
    pub airframe: Airframe,
    /// Nominal (four-rotor) controller.
    pub nominal: NominalGains,
    /// Position loop after the failure (paper gains by default).
    pub position: PositionGains,
    /// Primary-axis schedule.
    pub primary_axis: PrimaryAxisConfig,
    /// Allocation method (default: QP).
    pub allocation: AllocationMethod,
    /// Failure detection from the IMU; `None` (default) = the scenario declares the failure.
    pub detection: Option<DetectionConfig>,
    /// Sigmoid shaping of setpoint steps; `None` (default) = the reference is used as given.
    pub setpoint_filter: Option<SetpointFilter>,
    /// Floor on `h_3` in the thrust of eq. (9), relative to `n_fix,z`: `T = m |a_des - g| /
    /// max(h_3, thrust_tilt_floor n_fix,z)` (see the module docs). 0 = the paper's `1 / h_3`
    /// (with the 0.3 floor of [`collective_thrust`]). Default 0.85.
    pub thrust_tilt_floor: f64,
    /// Longest control step integrated (s); longer gaps are clamped. Default 0.05.
    pub max_dt_s: f64,
}

impl Default for CommonConfig {
    fn default() -> Self {
        CommonConfig {
            airframe: Airframe::default(),
            nominal: NominalGains::default(),
            position: PositionGains::default(),
            primary_axis: PrimaryAxisConfig::default(),
            allocation: AllocationMethod::default(),
            detection: None,
            setpoint_filter: None,
            thrust_tilt_floor: 0.85,
            max_dt_s: 0.05,
        }
    }
}

/// The airframe part of [`ModelParams`] (everything but the shared vehicle parameters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Airframe {
    /// Yaw damping (N m s / rad). Default 3.9e-3 (ftq-sim's calibration).
    pub yaw_damping: f64,
    /// Roll/pitch damping (N m s / rad). Default 0.
    pub roll_pitch_damping: f64,
    /// Rotor inertia (kg m^2). Default 6e-6.
    pub rotor_inertia: f64,
    /// Thrust coefficient (N s^2). Default 1.28e-6.
    pub thrust_coefficient: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        let m = ModelParams::default();
        Airframe {
            yaw_damping: m.yaw_damping,
            roll_pitch_damping: m.roll_pitch_damping,
            rotor_inertia: m.rotor_inertia,
            thrust_coefficient: m.thrust_coefficient,
        }
    }
}

impl Airframe {
    /// The full model for `vehicle`.
    pub fn model(&self, vehicle: ftq_core::vehicle::VehicleParams) -> ModelParams {
        ModelParams {
            vehicle,
            yaw_damping: self.yaw_damping,
            roll_pitch_damping: self.roll_pitch_damping,
            rotor_inertia: self.rotor_inertia,
            thrust_coefficient: self.thrust_coefficient,
        }
    }
}

#[derive(Debug, Clone)]
struct FilterState {
    target: Vector3<f64>,
    active: Option<SigmoidReference>,
}

/// Nominal + fault-tolerant cascade around the inner law `L`.
#[derive(Debug)]
pub struct FaultTolerant<L: ReducedAttitudeLaw> {
    model: ModelParams,
    cfg: CommonConfig,
    nominal: Nominal,
    position: PositionLoop,
    law: L,
    allocator: Allocator,
    detector: Option<FailureDetector>,
    failed: Option<(usize, f64)>,
    last_t: Option<f64>,
    last_cmd: [f64; 4],
    last_diag: Diagnostics,
    filter: Option<FilterState>,
}

impl<L: ReducedAttitudeLaw> FaultTolerant<L> {
    /// A controller for `model` with inner law `law`. The configuration is assumed valid (see
    /// [`crate::config::build`], which validates).
    pub fn new(model: ModelParams, cfg: CommonConfig, law: L) -> Self {
        let hover = model.vehicle.hover_thrust_per_rotor();
        FaultTolerant {
            nominal: Nominal::new(cfg.nominal),
            position: PositionLoop::new(cfg.position),
            allocator: Allocator::new(model.vehicle.clone(), cfg.allocation),
            detector: cfg.detection.map(FailureDetector::new),
            model,
            cfg,
            law,
            failed: None,
            last_t: None,
            last_cmd: [hover; 4],
            last_diag: Diagnostics::default(),
            filter: None,
        }
    }

    /// The model the controller uses.
    pub fn model(&self) -> &ModelParams {
        &self.model
    }

    /// The inner law.
    pub fn law(&self) -> &L {
        &self.law
    }

    fn hold(&self, error: ControlError) -> ControlOutput {
        ControlOutput {
            thrust: self.last_cmd,
            mode: self.mode(),
            error: Some(error),
            diagnostics: self.last_diag,
        }
    }

    fn mode(&self) -> Mode {
        match self.failed {
            Some((failed, _)) => Mode::FaultTolerant { failed },
            None => Mode::Nominal,
        }
    }

    fn filtered_reference(&mut self, t: f64, r: &Reference) -> Reference {
        let Some(f) = self.cfg.setpoint_filter else {
            return *r;
        };
        let st = self.filter.get_or_insert(FilterState {
            target: r.p,
            active: None,
        });
        if (r.p - st.target).norm() > 1e-9 {
            let start = st.active.map(|s| s.sample(t).p).unwrap_or(st.target);
            st.active = Some(SigmoidReference {
                p0: start,
                p1: r.p,
                t0: t,
                duration: f.duration_s,
                steepness: f.steepness,
            });
            st.target = r.p;
        }
        match st.active {
            Some(s) => {
                let sr = s.sample(t);
                Reference {
                    p: sr.p,
                    v: sr.v + r.v,
                    a: sr.a + r.a,
                    yaw: r.yaw,
                }
            }
            None => *r,
        }
    }

    #[allow(non_snake_case)]
    fn step(
        &mut self,
        t: f64,
        est: &StateEstimate,
        reference: &Reference,
        dt: f64,
    ) -> Result<([f64; 4], Diagnostics), ControlError> {
        let mut diag = Diagnostics {
            p_ref: reference.p,
            n_fix_B: Vector3::z(),
            ..Default::default()
        };
        match self.failed {
            None => {
                let out = self.nominal.update(
                    &self.model,
                    &est.p_BinW,
                    &est.v_BinW,
                    &est.q_WB,
                    &est.omega_B,
                    reference,
                    &self.last_cmd,
                    dt,
                );
                let alloc = self.allocator.full(&out.wrench)?;
                diag.a_des = out.a_des;
                diag.n_des_W = thrust_direction(&out.a_des);
                diag.wrench = [out.wrench[0], out.wrench[1], out.wrench[2], out.wrench[3]];
                diag.saturated = alloc.saturated;
                diag.qp_fallback = alloc.qp_fallback;
                Ok((alloc.thrust, diag))
            }
            Some((failed, t_f)) => {
                let pa = &self.cfg.primary_axis;
                let settled = t - t_f >= pa.hold_vertical_s + pa.ramp_s;
                let a_des =
                    self.position
                        .update_with(&est.p_BinW, &est.v_BinW, reference, dt, settled);
                let n_des = thrust_direction(&a_des);
                let (h, h_dot) = reduced_attitude(&est.q_WB, &n_des, &est.omega_B);
                let n_fix = self
                    .cfg
                    .primary_axis
                    .axis(&self.model.vehicle, failed, t - t_f);
                let input = LawInput {
                    model: &self.model,
                    failed,
                    h,
                    h_dot,
                    omega_B: est.omega_B,
                    n_fix,
                    u_prev: self.last_cmd,
                    dt,
                };
                let tau = self.law.torque(&input).map_err(ControlError::Law)?;
                // Eq. (9) with the tilt compensation bounded (module docs).
                let h3 = h.z.max(self.cfg.thrust_tilt_floor * n_fix.z);
                let thrust = collective_thrust(self.model.vehicle.mass, &a_des, h3);
                let w = Vector3::new(thrust, tau.x, tau.y);
                let alloc = self.allocator.reduced(failed, &w)?;
                diag.a_des = a_des;
                diag.position_integral = self.position.integral_acceleration();
                diag.n_des_W = n_des;
                diag.h_B = h;
                diag.n_fix_B = n_fix;
                diag.wrench = [thrust, tau.x, tau.y, 0.0];
                diag.saturated = alloc.saturated;
                diag.qp_fallback = alloc.qp_fallback;
                Ok((alloc.thrust, diag))
            }
        }
    }
}

fn estimate_finite(e: &StateEstimate) -> Result<(), ControlError> {
    let f3 = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    if !f3(&e.p_BinW) {
        return Err(ControlError::NonFiniteInput("estimate.p_BinW"));
    }
    if !f3(&e.v_BinW) {
        return Err(ControlError::NonFiniteInput("estimate.v_BinW"));
    }
    if !e.q_WB.coords.iter().all(|x| x.is_finite()) {
        return Err(ControlError::NonFiniteInput("estimate.q_WB"));
    }
    if !f3(&e.omega_B) {
        return Err(ControlError::NonFiniteInput("estimate.omega_B"));
    }
    Ok(())
}

impl<L: ReducedAttitudeLaw + Clone> Controller for FaultTolerant<L> {
    fn name(&self) -> &'static str {
        self.law.name()
    }

    fn update(&mut self, t: f64, est: &StateEstimate, reference: &Reference) -> ControlOutput {
        if !t.is_finite() {
            return self.hold(ControlError::NonFiniteInput("time"));
        }
        if let Err(e) = estimate_finite(est) {
            return self.hold(e);
        }
        if !reference.is_finite() {
            return self.hold(ControlError::NonFiniteInput("reference"));
        }
        let dt = match self.last_t {
            None => 0.0,
            Some(prev) if t < prev => {
                return self.hold(ControlError::TimeWentBackwards {
                    prev_s: prev,
                    t_s: t,
                });
            }
            Some(prev) => (t - prev).min(self.cfg.max_dt_s),
        };
        if self.failed.is_none()
            && let Some(det) = &mut self.detector
            && let Some(d) = det.update(&self.model, t, &est.omega_B, &self.last_cmd)
        {
            self.failed = Some((d.rotor, t));
            self.position.reset();
            self.law.reset();
        }
        // Work on a copy of the mutable state so that a failed step leaves it untouched.
        let saved = (
            self.nominal.clone(),
            self.position.clone(),
            self.filter.clone(),
            self.law.clone(),
        );
        let reference = self.filtered_reference(t, reference);
        match self.step(t, est, &reference, dt) {
            Ok((thrust, diag)) if thrust.iter().all(|u| u.is_finite()) => {
                self.last_t = Some(t);
                self.last_cmd = thrust;
                self.last_diag = diag;
                ControlOutput {
                    thrust,
                    mode: self.mode(),
                    error: None,
                    diagnostics: diag,
                }
            }
            other => {
                (self.nominal, self.position, self.filter, self.law) = saved;
                let e = match other {
                    Err(e) => e,
                    Ok(_) => ControlError::NonFiniteOutput,
                };
                self.hold(e)
            }
        }
    }

    fn set_failed_rotor(&mut self, rotor: usize, t_s: f64) -> Result<(), ControlError> {
        if rotor > 3 {
            return Err(ControlError::BadRotor(rotor));
        }
        if !t_s.is_finite() {
            return Err(ControlError::NonFiniteInput("failure time"));
        }
        if self.failed.map(|f| f.0) != Some(rotor) {
            self.failed = Some((rotor, t_s));
            self.position.reset();
            self.law.reset();
            self.last_cmd[rotor] = 0.0;
        }
        Ok(())
    }

    fn failed_rotor(&self) -> Option<usize> {
        self.failed.map(|f| f.0)
    }

    fn detection(&self) -> Option<Detection> {
        self.detector.as_ref().and_then(|d| d.detection())
    }

    fn reset(&mut self) {
        self.nominal.reset();
        self.position.reset();
        self.law.reset();
        if let Some(d) = &mut self.detector {
            d.reset();
        }
        self.failed = None;
        self.last_t = None;
        self.last_cmd = [self.model.vehicle.hover_thrust_per_rotor(); 4];
        self.last_diag = Diagnostics::default();
        self.filter = None;
    }
}

/// Helper for tests and tools: the wrench `G u` of thrusts `u`.
pub fn wrench_of(vehicle: &ftq_core::vehicle::VehicleParams, u: &[f64; 4]) -> Vector4<f64> {
    vehicle.allocation() * Vector4::from(*u)
}
