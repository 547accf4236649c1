//! Cross-crate closed-loop flights: simulator -> controller (-> estimator) -> simulator.

use ftq_experiments::flight::{EstimatorMode, FlightOptions, fly};
use ftq_experiments::scenarios;
use ftq_sim::scenario::CameraChoice;

/// Take-off, rotor failure at 6 s, hover on the true state: the vehicle survives and settles
/// into the paper's spin (20-25 rad/s) close to the setpoint.
#[test]
fn hover_after_rotor_failure_on_true_state() {
    let sc = scenarios::with_overrides(
        scenarios::hover(8.0),
        Some(CameraChoice::None),
        None,
        Some(3),
    )
    .unwrap();
    let mut o = FlightOptions::new(sc);
    o.estimator = EstimatorMode::Truth;
    o.capture_imu = true;
    let (s, rec) = fly(&o).unwrap();
    assert!(!s.crashed, "{:?}", s.crash_reason);
    assert!(
        (20.0..=25.0).contains(&s.spin_rate_rad_s),
        "spin {} rad/s",
        s.spin_rate_rad_s
    );
    assert!(s.rmse_m < 1.0, "rmse {}", s.rmse_m);
    assert_eq!(rec.imu.len(), rec.ground_truth.len());
    // The same seed flies the same flight.
    let (s2, _) = fly(&o).unwrap();
    assert_eq!(s.rmse_m, s2.rmse_m);
    assert_eq!(s.spin_rate_rad_s, s2.spin_rate_rad_s);
}

/// Bad scenario input is an error naming the problem, not a panic.
#[test]
fn bad_scenarios_are_reported() {
    let e = scenarios::load("/nonexistent/scenario.toml").unwrap_err();
    assert!(format!("{e:#}").contains("no such file"), "{e:#}");
    let dir = std::env::temp_dir().join(format!("ftq-bad-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.toml");
    std::fs::write(&p, "seed = 1\nduration_s = 5.0\nwind = 3.0\n").unwrap();
    let e = scenarios::load(p.to_str().unwrap()).unwrap_err();
    assert!(format!("{e:#}").contains("wind"), "{e:#}");
}

/// A recorded log carries the range sensor's mount (`body -> range` on /tf_static), so a replay
/// gives the estimator the same lever arm the simulator used.
#[test]
#[allow(non_snake_case)]
fn recorded_logs_carry_the_range_mount() {
    let sc = scenarios::with_overrides(
        scenarios::hover(1.0),
        Some(CameraChoice::None),
        None,
        Some(1),
    )
    .unwrap();
    let p_SinB = sc.sensors.range.p_SinB;
    let dir = std::env::temp_dir().join(format!("ftq-record-mount-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("hover.mcap");
    let mut o = FlightOptions::new(sc);
    o.estimator = EstimatorMode::Truth;
    o.log_path = Some(path.clone());
    fly(&o).unwrap();
    let log = ftq_data::read_mcap(&path, &Default::default()).unwrap();
    assert_eq!(log.streams.range_mount, Some(p_SinB.into()));
    assert!(!log.streams.range.is_empty());
}
