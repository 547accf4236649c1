//! Replay of simulated spinning-hover flights with rendered frames / events through the whole
//! estimator (front-end -> tracks -> range triangulation -> back-end -> fusion).
mod common;
use common::*;
use ftq_estimator::replay::{ReplayOptions, replay};
use ftq_estimator::{EstimatorConfig, FrontendKind, build_estimator};

fn run(frontend: FrontendKind, duration_s: f64) -> ftq_estimator::replay::ReplayReport {
    run_with(frontend, duration_s, |_| {})
}

fn run_with(
    frontend: FrontendKind,
    duration_s: f64,
    tweak: impl Fn(&mut EstimatorConfig),
) -> ftq_estimator::replay::ReplayReport {
    let spec = FlightSpec {
        duration_s,
        frames: frontend == FrontendKind::Frames,
        events: frontend == FrontendKind::Events,
        ..FlightSpec::default()
    };
    let s = spinning_flight(&spec);
    let mut cfg = EstimatorConfig {
        d_ba: spec.vehicle.d_ba,
        ..EstimatorConfig::default()
    };
    cfg.height.p_rinb = spec.range.p_SinB;
    cfg.vio.frontend = frontend;
    tweak(&mut cfg);
    let est = build_estimator(&cfg, &s).unwrap();
    replay(&s, est, &ReplayOptions::default()).unwrap()
}

#[test]
fn frames_spinning_hover() {
    let rep = run(FrontendKind::Frames, 3.0);
    let sc = rep.score.unwrap();
    eprintln!("frames: {sc:?}\n{:?}\n{:?}", rep.stats, rep.vio_timings);
    assert!(rep.stats.vio_poses > 80, "{:?}", rep.stats);
    assert!(sc.ate_m < 0.10, "ATE {}", sc.ate_m);
    assert!(sc.yaw_err_max_deg < 10.0, "yaw {}", sc.yaw_err_max_deg);
    check_timing(&rep);
}

/// The stage times are filled and partition the replay's wall time.
fn check_timing(rep: &ftq_estimator::replay::ReplayReport) {
    let t = rep.timing;
    eprintln!("{t}");
    let v = t.vio;
    assert_eq!(Some(v), rep.vio_timings);
    assert!(v.frames > 50, "{v:?}");
    for (name, s) in t.rows() {
        assert!(s.is_finite() && s >= 0.0, "{name}: {s}");
    }
    assert!(
        v.frontend_s > 0.0 && v.smoother_s > 0.0 && v.input_s > 0.0,
        "{v:?}"
    );
    assert!(v.bookkeeping_s > 0.0 && t.filters_s > 0.0, "{t:?}");
    let sum: f64 = t.rows().iter().map(|r| r.1).sum();
    assert!(
        (sum - t.wall_s).abs() < 1e-9 * (1.0 + t.wall_s),
        "{sum} vs {}",
        t.wall_s
    );
    assert_eq!(t.wall_s, rep.wall_s);
    assert!((t.sim_s - rep.duration_s).abs() < 1e-12);
    let sub = v.smoother_prepare_s + v.smoother_solve_s + v.smoother_post_s;
    assert!(sub <= v.smoother_s, "{sub} > {}", v.smoother_s);
}

/// The event camera simulation is slow (minutes for a few seconds of flight on 2 cores): run
/// with `cargo test --release -p ftq-estimator --test vio_replay -- --ignored`.
#[test]
#[ignore]
fn events_spinning_hover() {
    let rep = run(FrontendKind::Events, 4.0);
    let sc = rep.score.unwrap();
    eprintln!("events: {sc:?}\n{:?}\n{:?}", rep.stats, rep.vio_timings);
    assert!(rep.stats.vio_poses > 80, "{:?}", rep.stats);
    assert!(sc.ate_m < 0.10, "ATE {}", sc.ate_m);
    assert!(sc.yaw_err_max_deg < 10.0, "yaw {}", sc.yaw_err_max_deg);
    check_timing(&rep);
}

#[test]
fn frames_spinning_hover_with_the_sliding_window_smoother() {
    let rep = run_with(FrontendKind::Frames, 3.0, |c| {
        c.vio.backend = ftq_estimator::pipeline::BackendKind::Smoother;
    });
    let sc = rep.score.unwrap();
    eprintln!("smoother: {sc:?}\n{:?}\n{:?}", rep.stats, rep.vio_timings);
    assert!(rep.stats.vio_poses > 50, "{:?}", rep.stats);
    assert!(sc.ate_m < 0.10, "ATE {}", sc.ate_m);
    check_timing(&rep);
    assert!(rep.timing.vio.smoother_solve_s > 0.0, "{:?}", rep.timing);
}
