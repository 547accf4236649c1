//! Closed-loop tests in ftq-sim (ground-truth state unless noted): the claims of
//! controllers/README.md. Each run prints its metrics (`cargo test -- --nocapture`).

mod common;

use common::*;
use ftq_controllers::allocation::AllocationMethod;
use ftq_controllers::{ControlError, ControllerConfig, Reference, build};
use ftq_core::msg::StateEstimate;
use ftq_core::vehicle::VehicleParams;
use nalgebra::{UnitQuaternion, Vector3};

fn both() -> [(&'static str, ControllerConfig); 2] {
    [
        ("ndi", ControllerConfig::ndi()),
        ("lqr", ControllerConfig::lqr()),
    ]
}

#[test]
fn failure_in_hover_spins_at_20_to_25_and_holds_position() {
    for (name, cfg) in both() {
        for failed in 0..4 {
            let log = run(&Scenario::hover(cfg.clone(), failed));
            let spin = log.mean_spin(T_SETTLED, 30.0);
            let rmse = log.rmse_setpoint(T_SETTLED, 30.0);
            println!("{name} rotor {failed}: spin {spin:.2} rad/s, RMSE {rmse:.4} m");
            assert!(
                log.crashed.is_none(),
                "{name} rotor {failed} crashed at {:?}",
                log.crashed
            );
            assert!(
                (20.0..=25.0).contains(&spin),
                "{name} rotor {failed}: spin {spin}"
            );
            assert!(rmse <= 0.05, "{name} rotor {failed}: RMSE {rmse}");
            assert_eq!(log.errors, 0);
        }
    }
}

#[test]
fn paper_square_both_controllers() {
    for (name, mut cfg) in both() {
        cfg.common_mut().setpoint_filter = Some(Default::default());
        let mut sc = Scenario::hover(cfg, 2);
        sc.reference = schedule(square_setpoints(), T_SETTLED, 5.0);
        sc.duration = T_SETTLED + 45.0;
        let log = run(&sc);
        let to_set = log.rmse_setpoint(T_SETTLED, T_SETTLED + 45.0);
        let to_ref = log.rmse_reference(T_SETTLED, T_SETTLED + 45.0);
        println!(
            "{name} square: RMSE to setpoints {to_set:.4} m, to sigmoid reference {to_ref:.4} m"
        );
        assert!(log.crashed.is_none());
        assert!(to_ref <= 0.06, "{name}: {to_ref}");
        assert!(to_set <= 0.3, "{name}: {to_set}");
    }
}

#[test]
fn robust_to_mass_inertia_mismatch_and_noise() {
    for (name, cfg) in both() {
        for (label, ms, js, noise) in [
            ("mass+20%", 1.2, 1.0, false),
            ("mass-20%", 0.8, 1.0, false),
            ("inertia+20%", 1.0, 1.2, false),
            ("inertia-20%", 1.0, 0.8, false),
            ("noise", 1.0, 1.0, true),
            ("mass,inertia+20% + noise", 1.2, 1.2, true),
            ("mass,inertia-20% + noise", 0.8, 0.8, true),
        ] {
            let mut sc = Scenario::hover(cfg.clone(), 2);
            sc.ctrl_vehicle.mass *= ms;
            for j in sc.ctrl_vehicle.inertia_diag.iter_mut() {
                *j *= js;
            }
            if noise {
                sc.noise = Some(Noise::estimator_like());
                sc.seed = 7;
            }
            let log = run(&sc);
            let rmse = log.rmse_setpoint(T_SETTLED, 30.0);
            let spin = log.mean_spin(T_SETTLED, 30.0);
            println!("{name} {label}: spin {spin:.2} rad/s, RMSE {rmse:.4} m");
            assert!(
                log.crashed.is_none(),
                "{name} {label} crashed at {:?}",
                log.crashed
            );
            assert!((19.0..=26.0).contains(&spin), "{name} {label}: spin {spin}");
            assert!(rmse <= 0.15, "{name} {label}: RMSE {rmse}");
        }
    }
}

#[test]
fn qp_allocation_flies_where_exact_allocation_saturates() {
    // With the paper's plain 1 / h_3 thrust (eq. 9) the spin-up after a failure in hover saturates
    // the rotors and the clipped exact allocation loses the vehicle; the QP keeps it. With the
    // bounded tilt compensation (the default) the spin-up asks for less and the exact allocation
    // is reported, not asserted.
    for (name, cfg) in both() {
        let mut exact = cfg.clone();
        exact.common_mut().allocation = AllocationMethod::Exact;
        let mut exact_paper = exact.clone();
        exact_paper.common_mut().thrust_tilt_floor = 0.0;
        let mut qp_paper = cfg.clone();
        qp_paper.common_mut().thrust_tilt_floor = 0.0;
        let le = run(&Scenario::hover(exact_paper, 2));
        let lq = run(&Scenario::hover(qp_paper, 2));
        let ld = run(&Scenario::hover(exact, 2));
        let lqd = run(&Scenario::hover(cfg, 2));
        let sat_e = le.saturated_fraction(2.0, 3.0);
        println!(
            "{name} failure transient, plain eq. 9: exact crashed {:?} (saturated {:.0}% of 2-3 s), qp crashed {:?} (saturated {:.0}%); bounded thrust: exact crashed {:?} (saturated {:.0}%), qp crashed {:?}",
            le.crashed,
            100.0 * sat_e,
            lq.crashed,
            100.0 * lq.saturated_fraction(2.0, 3.0),
            ld.crashed,
            100.0 * ld.saturated_fraction(2.0, 3.0),
            lqd.crashed,
        );
        assert!(sat_e > 0.5);
        assert!(lq.crashed.is_none() && lqd.crashed.is_none());
        assert!(
            le.crashed.is_some(),
            "{name}: exact allocation was expected to lose the vehicle"
        );
    }
}

#[test]
fn large_steps_from_the_relaxed_hover() {
    for (name, cfg) in both() {
        for dz in [-1.0f64, 3.0] {
            let mut r = Vec::new();
            for alloc in [AllocationMethod::Exact, AllocationMethod::default()] {
                let mut c = cfg.clone();
                c.common_mut().allocation = alloc;
                c.common_mut().position.a_max_vertical = 8.0;
                c.common_mut().position.a_max_horizontal = 6.0;
                let mut sc = Scenario::spinning(c, 2);
                let p0 = sc.p0;
                sc.reference = step(p0, p0 + Vector3::new(dz.abs(), 0.0, dz), 3.0);
                let log = run(&sc);
                assert!(log.crashed.is_none(), "{name} {alloc:?} dz {dz}");
                r.push((
                    log.rmse_setpoint(3.0, 20.0),
                    log.saturated_fraction(3.0, 20.0),
                ));
            }
            println!(
                "{name} step dz {dz} m: exact RMSE {:.3} m (saturated {:.1}%), qp RMSE {:.3} m (saturated {:.1}%)",
                r[0].0,
                100.0 * r[0].1,
                r[1].0,
                100.0 * r[1].1
            );
        }
    }
}

#[test]
fn failure_detected_from_the_imu_within_100_ms() {
    for (name, cfg) in both() {
        for failed in 0..4 {
            let mut sc = Scenario::hover(cfg.clone(), failed);
            sc.config.common_mut().detection = Some(Default::default());
            sc.declare_failure = false;
            let log = run(&sc);
            let (rotor, t) = log.detection.expect("no detection");
            let rmse = log.rmse_setpoint(T_SETTLED, 30.0);
            println!(
                "{name} rotor {failed}: detected rotor {rotor} after {:.0} ms, RMSE {rmse:.4} m",
                (t - T_FAIL) * 1e3
            );
            assert_eq!(rotor, failed);
            assert!(t >= T_FAIL && t - T_FAIL <= 0.1);
            assert!(log.crashed.is_none());
            assert!(rmse <= 0.06, "{rmse}");
        }
        // No false alarm in four-rotor hover with noise.
        let mut sc = Scenario::hover(cfg.clone(), 0);
        sc.config.common_mut().detection = Some(Default::default());
        sc.declare_failure = false;
        sc.t_fail = 1e9;
        sc.duration = 10.0;
        sc.noise = Some(Noise::estimator_like());
        let log = run(&sc);
        assert!(
            log.detection.is_none(),
            "{name}: false alarm {:?}",
            log.detection
        );
        assert!(log.rmse_setpoint(2.0, 10.0) < 0.05);
    }
}

#[test]
fn nan_and_bad_time_hold_the_last_command() {
    let v = VehicleParams::default();
    for (name, cfg) in both() {
        let mut c = build(&cfg, &v).unwrap();
        let p = Vector3::new(0.0, 0.0, 1.5);
        let est = |t: f64| StateEstimate {
            t_ns: (t * 1e9) as i64,
            p_BinW: p,
            q_WB: UnitQuaternion::identity(),
            v_BinW: Vector3::zeros(),
            omega_B: Vector3::new(0.0, 0.0, 5.0),
        };
        let r = Reference::hover(p);
        for failed in [false, true] {
            if failed {
                c.set_failed_rotor(1, 1.0).unwrap();
            }
            let t0 = if failed { 2.0 } else { 0.0 };
            let good = c.update(t0, &est(t0), &r);
            assert!(good.error.is_none(), "{name}: {:?}", good.error);
            let mut bad = est(t0 + 0.005);
            bad.omega_B.x = f64::NAN;
            let out = c.update(t0 + 0.005, &bad, &r);
            assert_eq!(out.thrust, good.thrust, "{name}: must hold");
            assert_eq!(
                out.error,
                Some(ControlError::NonFiniteInput("estimate.omega_B"))
            );
            let mut bad = est(t0 + 0.005);
            bad.q_WB =
                UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
            assert!(c.update(t0 + 0.005, &bad, &r).error.is_some());
            let mut rn = r;
            rn.p.z = f64::INFINITY;
            assert_eq!(
                c.update(t0 + 0.005, &est(t0 + 0.005), &rn).error,
                Some(ControlError::NonFiniteInput("reference"))
            );
            assert!(c.update(f64::NAN, &est(t0), &r).error.is_some());
            assert!(matches!(
                c.update(t0 - 1.0, &est(t0), &r).error,
                Some(ControlError::TimeWentBackwards { .. })
            ));
            let next = c.update(t0 + 0.005, &est(t0 + 0.005), &r);
            assert!(next.error.is_none());
            assert!(
                next.thrust
                    .iter()
                    .all(|u| u.is_finite() && (0.0..=v.thrust_max).contains(u))
            );
            if failed {
                assert_eq!(next.thrust[1], 0.0);
            }
        }
        assert!(c.set_failed_rotor(4, 0.0).is_err());
        c.reset();
        assert_eq!(c.failed_rotor(), None);
    }
}

#[test]
fn equilibrium_agrees_with_the_simulator() {
    let sim = ftq_sim::dynamics::DynamicsParams::default();
    let model = ftq_controllers::ModelParams {
        vehicle: sim.vehicle.clone(),
        yaw_damping: sim.yaw_damping,
        roll_pitch_damping: sim.roll_pitch_damping,
        rotor_inertia: sim.rotor_inertia,
        thrust_coefficient: sim.thrust_coefficient,
    };
    for failed in 0..4 {
        let n = ftq_controllers::equilibrium::primary_axis(&model.vehicle, failed, 0.15);
        let ns = ftq_sim::dynamics::paper_primary_axis(&sim.vehicle, failed, 0.15);
        assert!((n - ns).norm() < 1e-12);
        let a = ftq_controllers::equilibrium::relaxed_hover(&model, failed, &n).unwrap();
        let b = ftq_sim::dynamics::relaxed_hover(&sim, failed, ns).unwrap();
        for i in 0..4 {
            assert!(
                (a.thrust[i] - b.thrust[i]).abs() < 1e-8,
                "{:?} vs {:?}",
                a.thrust,
                b.thrust
            );
        }
        assert!((a.spin_rate - b.spin_rate).abs() < 1e-7);
        println!(
            "rotor {failed}: spin {:.3} rad/s, thrusts {:?}",
            a.spin_rate, a.thrust
        );
    }
}

#[test]
fn pure_ndi_flies_from_the_relaxed_hover() {
    let mut cfg = ControllerConfig::ndi();
    if let ControllerConfig::Ndi { attitude, .. } = &mut cfg {
        attitude.spin_up_below = 0.0;
        attitude.spin_up_max_error = 2.0;
    }
    let log = run(&Scenario::spinning(cfg.clone(), 2));
    let rmse = log.rmse_setpoint(5.0, 20.0);
    let spin = log.mean_spin(5.0, 20.0);
    println!("pure NDI from the relaxed hover: spin {spin:.2} rad/s, RMSE {rmse:.4} m");
    assert!(log.crashed.is_none());
    assert!(
        rmse <= 0.05 && (20.0..=25.0).contains(&spin),
        "{rmse} {spin}"
    );
    // From a level hover the pure NDI does not survive the spin-up (README, "Deviations").
    let from_hover = run(&Scenario::hover(cfg, 2));
    println!(
        "pure NDI, failure in hover: crashed at {:?}",
        from_hover.crashed
    );
}

/// The post-failure excursion in hover (controllers/src/ftc.rs, "Thrust", and
/// controllers/src/position.rs): with eq. (9)'s tilt compensation bounded and the horizontal
/// integrator input clipped, the peak excursion and the RMSE over 3-13 s after the failure (the
/// window of the hover experiments) are well below the paper's plain `1 / h_3` with the raw
/// integral, which swings 1.6 m out and overshoots 0.4 m on the way back.
#[test]
fn spin_up_excursion_is_bounded_and_does_not_overshoot() {
    for (name, cfg) in both() {
        let mut paper = cfg.clone();
        paper.common_mut().thrust_tilt_floor = 0.0;
        paper.common_mut().position.horizontal_integral_error_limit = 0.0;
        let mut m = Vec::new();
        for c in [cfg, paper] {
            let mut sc = Scenario::hover(c, 2);
            sc.duration = T_FAIL + 13.0;
            let log = run(&sc);
            assert!(
                log.crashed.is_none(),
                "{name}: crashed at {:?}",
                log.crashed
            );
            let peak = log
                .rows
                .iter()
                .filter(|r| r.t >= T_FAIL)
                .map(|r| (r.p - r.p_set).norm())
                .fold(0.0, f64::max);
            // The overshoot after the vehicle is back: the largest error 6-13 s after the failure.
            let late = log
                .rows
                .iter()
                .filter(|r| r.t >= T_FAIL + 6.0)
                .map(|r| (r.p - r.p_set).norm())
                .fold(0.0, f64::max);
            let rmse = log.rmse_setpoint(T_FAIL + 3.0, T_FAIL + 13.0);
            let spin = log.mean_spin(T_FAIL + 3.0, T_FAIL + 13.0);
            m.push((peak, late, rmse, spin));
        }
        let [(peak, late, rmse, spin), (peak0, late0, rmse0, _)] = [m[0], m[1]];
        println!(
            "{name}: peak {peak:.3} m (plain eq. 9 + raw integral {peak0:.3}), largest error 6-13 s after {late:.3} m ({late0:.3}), RMSE 3-13 s {rmse:.3} m ({rmse0:.3}), spin {spin:.2} rad/s"
        );
        assert!((20.0..=25.0).contains(&spin), "{name}: spin {spin}");
        assert!(
            peak <= 1.4 && peak < peak0 - 0.2,
            "{name}: peak {peak} vs {peak0}"
        );
        assert!(
            late <= 0.15 && late < 0.5 * late0,
            "{name}: late {late} vs {late0}"
        );
        assert!(
            rmse <= 0.2 && rmse < 0.7 * rmse0,
            "{name}: RMSE {rmse} vs {rmse0}"
        );
    }
}
