//! Closed-loop harness shared by the integration tests and the `closed_loop` example: the
//! ftq-sim plant at 1 kHz RK4, the controller at 200 Hz on the ground-truth state (optionally with
//! estimator-like noise), a rotor failure at a given time.
#![allow(dead_code)]

use ftq_controllers::{Controller, ControllerConfig, Reference, build};
use ftq_core::msg::StateEstimate;
use ftq_core::rng::Rng;
use ftq_core::time::s_to_ns;
use ftq_core::vehicle::VehicleParams;
use ftq_sim::dynamics::{DynamicsParams, Quadrotor, RigidBodyState};
use nalgebra::{UnitQuaternion, Vector3};
use std::io::Write;

/// Control period (s): 200 Hz as in the paper.
pub const DT: f64 = 0.005;

/// Failure time of the standard scenarios (s).
pub const T_FAIL: f64 = 2.0;
/// Start of the "after the transient" window: 15 s after the failure (the paper's horizontal
/// position gains kp 1, kd 2, ki 0.2 settle the ~1.6 m spin-up excursion in about that time).
pub const T_SETTLED: f64 = T_FAIL + 15.0;

/// Estimator-like noise on the state given to the controller (white, per control step) plus a
/// constant position bias and gyro bias.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    pub pos: f64,
    pub vel: f64,
    pub att: f64,
    pub gyro: f64,
    pub pos_bias: f64,
    pub gyro_bias: f64,
}

impl Noise {
    /// Representative of a VIO + complementary-filter estimate (cm-level position, sub-degree
    /// attitude, gyro noise of a MEMS IMU at 200 Hz).
    pub fn estimator_like() -> Self {
        Noise {
            pos: 0.01,
            vel: 0.03,
            att: 0.01,
            gyro: 0.02,
            pos_bias: 0.02,
            gyro_bias: 0.01,
        }
    }
}

pub struct Scenario {
    pub config: ControllerConfig,
    /// What the controller believes the vehicle is.
    pub ctrl_vehicle: VehicleParams,
    /// The simulated airframe.
    pub sim: DynamicsParams,
    pub failed: usize,
    pub t_fail: f64,
    pub duration: f64,
    pub p0: Vector3<f64>,
    pub reference: Box<dyn Fn(f64) -> Reference>,
    pub noise: Option<Noise>,
    pub seed: u64,
    /// true: the scenario tells the controller at `t_fail`; false: the controller must detect.
    pub declare_failure: bool,
    /// Initial state override (default: level four-rotor hover at `p0`).
    pub initial: Option<RigidBodyState>,
}

impl Scenario {
    /// Hover at 1.5 m with a failure of `failed` at 2 s, 30 s in total.
    pub fn hover(config: ControllerConfig, failed: usize) -> Self {
        let p = Vector3::new(0.0, 0.0, 1.5);
        Scenario {
            config,
            ctrl_vehicle: VehicleParams::default(),
            sim: DynamicsParams::default(),
            failed,
            t_fail: 2.0,
            duration: 30.0,
            p0: p,
            reference: Box::new(move |_| Reference::hover(p)),
            noise: None,
            seed: 1,
            declare_failure: true,
            initial: None,
        }
    }
}

impl Scenario {
    /// Already in the relaxed hover of ftq-sim (spinning about the paper's primary axis, which
    /// points up) at 1.5 m with `failed` dead from t = 0; the controller is told at t = 0 and
    /// its primary-axis schedule starts tilted (no vertical hold). 20 s in total.
    pub fn spinning(mut config: ControllerConfig, failed: usize) -> Self {
        let pa = &mut config.common_mut().primary_axis;
        pa.hold_vertical_s = 0.0;
        pa.ramp_s = 0.0;
        let mut sc = Scenario::hover(config, failed);
        let n = ftq_sim::dynamics::paper_primary_axis(
            &sc.sim.vehicle,
            failed,
            pa_horizontal(&sc.config),
        );
        let e = ftq_sim::dynamics::relaxed_hover(&sc.sim, failed, n).expect("relaxed hover");
        let q = UnitQuaternion::rotation_between(&n, &Vector3::z()).expect("axis");
        sc.initial = Some(RigidBodyState {
            p_BinW: sc.p0,
            v_BinW: Vector3::zeros(),
            q_WB: q,
            omega_B: e.omega_B,
            thrust: e.thrust,
        });
        sc.t_fail = 0.0;
        sc.duration = 20.0;
        sc
    }
}

fn pa_horizontal(c: &ControllerConfig) -> f64 {
    c.common().primary_axis.horizontal
}

/// The paper-style square: 9 setpoints, 5 s apart, a 1 m square at 1.5 m traversed in 0.5 m
/// steps (corners and edge midpoints), starting and ending at the origin.
pub fn square_setpoints() -> Vec<Vector3<f64>> {
    [
        (0.0, 0.0),
        (0.5, 0.0),
        (1.0, 0.0),
        (1.0, 0.5),
        (1.0, 1.0),
        (0.5, 1.0),
        (0.0, 1.0),
        (0.0, 0.5),
        (0.0, 0.0),
    ]
    .iter()
    .map(|&(x, y)| Vector3::new(x, y, 1.5))
    .collect()
}

#[derive(Debug, Clone, Copy)]
pub struct Row {
    pub t: f64,
    pub p: Vector3<f64>,
    pub p_set: Vector3<f64>,
    pub p_ref: Vector3<f64>,
    pub omega: Vector3<f64>,
    pub cmd: [f64; 4],
    pub thrust: [f64; 4],
    pub saturated: bool,
    pub error: bool,
    pub h: Vector3<f64>,
    pub n_fix: Vector3<f64>,
    pub wrench: [f64; 4],
    pub a_des: Vector3<f64>,
    pub integral: Vector3<f64>,
}

#[derive(Debug, Clone, Default)]
pub struct Log {
    pub rows: Vec<Row>,
    pub crashed: Option<f64>,
    pub detection: Option<(usize, f64)>,
    pub errors: usize,
}

impl Log {
    fn window(&self, t0: f64, t1: f64) -> impl Iterator<Item = &Row> {
        self.rows.iter().filter(move |r| r.t >= t0 && r.t <= t1)
    }

    /// RMS of |p - p_set| over [t0, t1] (to the raw setpoint).
    pub fn rmse_setpoint(&self, t0: f64, t1: f64) -> f64 {
        rms(self.window(t0, t1).map(|r| (r.p - r.p_set).norm()))
    }

    /// RMS of |p - p_ref| over [t0, t1] (to the reference actually tracked, after the filter).
    pub fn rmse_reference(&self, t0: f64, t1: f64) -> f64 {
        rms(self.window(t0, t1).map(|r| (r.p - r.p_ref).norm()))
    }

    /// Mean |r| (yaw rate) over [t0, t1].
    pub fn mean_spin(&self, t0: f64, t1: f64) -> f64 {
        let v: Vec<f64> = self.window(t0, t1).map(|r| r.omega.z.abs()).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }

    pub fn min_z(&self) -> f64 {
        self.rows
            .iter()
            .map(|r| r.p.z)
            .fold(f64::INFINITY, f64::min)
    }

    pub fn saturated_fraction(&self, t0: f64, t1: f64) -> f64 {
        let v: Vec<bool> = self.window(t0, t1).map(|r| r.saturated).collect();
        v.iter().filter(|s| **s).count() as f64 / v.len().max(1) as f64
    }

    pub fn write_csv(&self, path: &std::path::Path) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(
            f,
            "t,x,y,z,x_set,y_set,z_set,x_ref,y_ref,z_ref,p,q,r,cmd0,cmd1,cmd2,cmd3,u0,u1,u2,u3,saturated,h1,h2,h3,n1,n2,n3,T,tx,ty,ax,ay,az,ix,iy,iz"
        )?;
        for r in &self.rows {
            write!(
                f,
                "{:.3},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
                r.t,
                r.p.x,
                r.p.y,
                r.p.z,
                r.p_set.x,
                r.p_set.y,
                r.p_set.z,
                r.p_ref.x,
                r.p_ref.y,
                r.p_ref.z,
                r.omega.x,
                r.omega.y,
                r.omega.z,
                r.cmd[0],
                r.cmd[1],
                r.cmd[2],
                r.cmd[3],
                r.thrust[0],
                r.thrust[1],
                r.thrust[2],
                r.thrust[3],
                r.saturated as u8
            )?;
            writeln!(
                f,
                ",{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                r.h.x,
                r.h.y,
                r.h.z,
                r.n_fix.x,
                r.n_fix.y,
                r.n_fix.z,
                r.wrench[0],
                r.wrench[1],
                r.wrench[2],
                r.a_des.x,
                r.a_des.y,
                r.a_des.z,
                r.integral.x,
                r.integral.y,
                r.integral.z
            )?;
        }
        Ok(())
    }
}

fn rms(it: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for e in it {
        s += e * e;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// Run a scenario to the end (or to a crash: below 5 cm or more than 5 m from the setpoint).
pub fn run(sc: &Scenario) -> Log {
    // The controller knows the simulated airframe's damping and rotor inertia (the vehicle's
    // mass and inertia may be mismatched through `ctrl_vehicle`).
    let mut config = sc.config.clone();
    let af = &mut config.common_mut().airframe;
    af.yaw_damping = sc.sim.yaw_damping;
    af.roll_pitch_damping = sc.sim.roll_pitch_damping;
    af.rotor_inertia = sc.sim.rotor_inertia;
    af.thrust_coefficient = sc.sim.thrust_coefficient;
    let mut ctrl: Box<dyn Controller> = build(&config, &sc.ctrl_vehicle).expect("config");
    let mut quad = Quadrotor::new(
        sc.sim.clone(),
        sc.initial
            .unwrap_or_else(|| RigidBodyState::hover(sc.p0, &sc.sim.vehicle)),
    );
    let mut rng = Rng::new(sc.seed);
    let noise = sc.noise;
    let pos_bias = noise
        .map(|n| rng.normal3(n.pos_bias))
        .unwrap_or_else(Vector3::zeros);
    let gyro_bias = noise
        .map(|n| rng.normal3(n.gyro_bias))
        .unwrap_or_else(Vector3::zeros);
    let mut log = Log::default();
    let steps = (sc.duration / DT).round() as usize;
    let mut failed = false;
    for k in 0..=steps {
        let t = k as f64 * DT;
        if !failed && t >= sc.t_fail - 1e-9 {
            quad.fail_rotor(sc.failed).expect("rotor");
            if sc.declare_failure {
                ctrl.set_failed_rotor(sc.failed, t).expect("rotor");
            }
            failed = true;
        }
        let s = *quad.state();
        let mut est = StateEstimate {
            t_ns: s_to_ns(t),
            p_BinW: s.p_BinW,
            q_WB: s.q_WB,
            v_BinW: s.v_BinW,
            omega_B: s.omega_B,
        };
        if let Some(n) = noise {
            est.p_BinW += pos_bias + rng.normal3(n.pos);
            est.v_BinW += rng.normal3(n.vel);
            est.q_WB = s.q_WB * UnitQuaternion::from_scaled_axis(rng.normal3(n.att));
            est.omega_B += gyro_bias + rng.normal3(n.gyro);
        }
        let reference = (sc.reference)(t);
        let out = ctrl.update(t, &est, &reference);
        if out.error.is_some() {
            log.errors += 1;
        }
        log.rows.push(Row {
            t,
            p: s.p_BinW,
            p_set: reference.p,
            p_ref: out.diagnostics.p_ref,
            omega: s.omega_B,
            cmd: out.thrust,
            thrust: s.thrust,
            saturated: out.diagnostics.saturated,
            error: out.error.is_some(),
            h: out.diagnostics.h_B,
            n_fix: out.diagnostics.n_fix_B,
            wrench: out.diagnostics.wrench,
            a_des: out.diagnostics.a_des,
            integral: out.diagnostics.position_integral,
        });
        if s.p_BinW.z < 0.05 || (s.p_BinW - reference.p).norm() > 5.0 || !s.p_BinW.z.is_finite() {
            log.crashed = Some(t);
            break;
        }
        quad.step(&out.thrust, DT);
    }
    log.detection = ctrl.detection().map(|d| (d.rotor, d.t_s));
    log
}

/// Setpoint schedule: `points[i]` from `t_start + i * period`.
pub fn schedule(
    points: Vec<Vector3<f64>>,
    t_start: f64,
    period: f64,
) -> Box<dyn Fn(f64) -> Reference> {
    Box::new(move |t| {
        let i = if t < t_start {
            0
        } else {
            (((t - t_start) / period) as usize).min(points.len() - 1)
        };
        Reference::hover(points[i])
    })
}

/// A setpoint step from `p0` to `p1` at `t_step`.
pub fn step(p0: Vector3<f64>, p1: Vector3<f64>, t_step: f64) -> Box<dyn Fn(f64) -> Reference> {
    Box::new(move |t| Reference::hover(if t < t_step { p0 } else { p1 }))
}
