//! Accuracy against ground-truth logs: a simulated flight recorded to MCAP (as `ftq record`
//! writes it), then replayed open loop through the onboard estimator (as `ftq replay` does).
//!
//! Issue 6's bar: on a 30 s spinning hover at 500 lux flown on the true state, the position ATE
//! (yaw + translation alignment) is at most 0.10 m and the yaw error stays bounded (no drift
//! over 1 rad).

use ftq_estimator::EstimatorConfig;
use ftq_estimator::replay::{ReplayOptions, replay};
use ftq_experiments::cmd::replay::load_log;
use ftq_experiments::flight::{EstimatorMode, FlightOptions, fly};
use ftq_experiments::scenarios;
use ftq_sim::scenario::CameraChoice;

#[test]
fn frames_replay_of_a_30s_spinning_hover_log_meets_the_ate_bar() {
    // Take-off, failure at 6 s, 24 s of the spinning hover: 30 s in all.
    let sc = scenarios::hover(30.0 - scenarios::FAILURE_T_S - 3.0);
    let sc =
        scenarios::with_overrides(sc, Some(CameraChoice::Frames), Some(500.0), Some(4)).unwrap();
    let dir = std::env::temp_dir().join(format!("ftq-replay-accuracy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("hover-frames.mcap");
    let mut o = FlightOptions::new(sc);
    o.estimator = EstimatorMode::Truth;
    o.log_path = Some(path.clone());
    let (flight, _) = fly(&o).unwrap();
    assert!(!flight.crashed, "{:?}", flight.crash_reason);
    assert!(
        flight.spin_rate_rad_s > 20.0,
        "spin {}",
        flight.spin_rate_rad_s
    );

    let streams = load_log(&path).unwrap();
    let est = ftq_estimator::build_estimator(&EstimatorConfig::default(), &streams).unwrap();
    let rep = replay(&streams, est, &ReplayOptions::default()).unwrap();
    let score = rep.score.expect("the log has ground truth");
    eprintln!(
        "30 s hover, frames: ATE {:.4} m, yaw rms {:.2} deg, max {:.2} deg, {} poses, {} losses",
        score.ate_m,
        score.yaw_err_deg,
        score.yaw_err_max_deg,
        score.poses,
        rep.stats.tracking_losses
    );
    assert!(rep.duration_s > 29.0, "replayed {} s", rep.duration_s);
    assert!(score.ate_m <= 0.10, "ATE {} m", score.ate_m);
    assert!(
        score.yaw_err_max_deg < 57.3,
        "yaw max {} deg",
        score.yaw_err_max_deg
    );
    std::fs::remove_dir_all(&dir).ok();
}
