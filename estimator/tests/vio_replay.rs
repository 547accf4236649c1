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

/// The default configuration (the sliding-window smoother back-end, solved at 5 Hz).
#[test]
fn frames_spinning_hover() {
    let rep = run(FrontendKind::Frames, 3.0);
    let sc = rep.score.unwrap();
    eprintln!("frames: {sc:?}\n{:?}\n{:?}", rep.stats, rep.vio_timings);
    assert!(rep.stats.vio_poses > 80, "{:?}", rep.stats);
    assert!(sc.ate_m < 0.10, "ATE {}", sc.ate_m);
    assert!(sc.yaw_err_max_deg < 10.0, "yaw {}", sc.yaw_err_max_deg);
    check_timing(&rep);
    let w = rep.timing.vio.smoother_work;
    assert!(rep.timing.vio.smoother_solve_s > 0.0, "{:?}", rep.timing);
    // solved at 5 Hz (plus the start): most frames get a motion-only pose
    assert!(w.updates > 0 && w.unsolved > 3 * w.updates, "{w:?}");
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

/// The `ground_pose` back-end (the default before 2026-12-14).
#[test]
fn frames_spinning_hover_with_the_ground_pose_back_end() {
    let rep = run_with(FrontendKind::Frames, 3.0, |c| {
        c.vio.backend = ftq_estimator::pipeline::BackendKind::GroundPose;
    });
    let sc = rep.score.unwrap();
    eprintln!(
        "ground_pose: {sc:?}\n{:?}\n{:?}",
        rep.stats, rep.vio_timings
    );
    assert!(rep.stats.vio_poses > 80, "{:?}", rep.stats);
    assert!(sc.ate_m < 0.10, "ATE {}", sc.ate_m);
    assert!(sc.yaw_err_max_deg < 10.0, "yaw {}", sc.yaw_err_max_deg);
    check_timing(&rep);
    assert_eq!(rep.timing.vio.smoother_solve_s, 0.0, "{:?}", rep.timing);
}

/// `vio.smoother.solve = "keyframes"`: the smoother solves its window only at keyframes (with
/// the estimator's defaults at most every 10th frame, `min_solve_interval_frames`); the
/// frames in between still get a pose (motion-only solve against the solved landmarks), about
/// as accurate as the solved frames'. The pipeline is fed directly (IMU, range, frames in time
/// order, ground truth at the frame time as the prior) so that every pose can be compared with
/// the truth at its frame time.
#[test]
fn smoother_solved_at_keyframes_gives_accurate_poses_in_between() {
    use ftq_core::msg::StateEstimate;
    use ftq_estimator::pipeline::{BackendKind, VioPipeline};
    use ftq_estimator::{VioOutput, VisualOdometry};
    let spec = FlightSpec {
        duration_s: 3.0,
        frames: true,
        events: false,
        ..FlightSpec::default()
    };
    let s = spinning_flight(&spec);
    let mut cfg = EstimatorConfig::default();
    cfg.vio.backend = BackendKind::Smoother;
    cfg.vio.smoother = toml::from_str::<EstimatorConfig>("[vio.smoother]\nsolve = \"keyframes\"\n")
        .unwrap()
        .vio
        .smoother;
    let mut vio = VioPipeline::new(
        cfg.vio.clone(),
        s.camera.as_ref().unwrap(),
        spec.vehicle.d_ba.into(),
        spec.range.p_SinB.into(),
    )
    .unwrap();
    let truth_at = |t: i64| {
        let i = s.ground_truth.partition_point(|g| g.t_ns < t);
        let g = s.ground_truth[i.min(s.ground_truth.len() - 1)];
        StateEstimate {
            t_ns: g.t_ns,
            p_BinW: g.p_BinW,
            q_WB: g.q_WB,
            v_BinW: g.v_BinW,
            omega_B: g.omega_B,
        }
    };
    let (mut i_imu, mut i_rng) = (0, 0);
    let (mut solved, mut unsolved) = (Vec::new(), Vec::new());
    for im in &s.images {
        while i_imu < s.imu.len() && s.imu[i_imu].t_ns <= im.t_ns {
            vio.push_imu(&s.imu[i_imu]);
            i_imu += 1;
        }
        while i_rng < s.range.len() && s.range[i_rng].t_ns <= im.t_ns {
            vio.push_range(&s.range[i_rng]);
            i_rng += 1;
        }
        let before = vio.timings().smoother_work.unsolved;
        let out = vio.push_image(im, &truth_at(im.t_ns));
        let was_unsolved = vio.timings().smoother_work.unsolved > before;
        if let VioOutput::Pose(p) = out {
            let e = (p.p_BinW - truth_at(p.t_ns).p_BinW).norm();
            if was_unsolved {
                unsolved.push(e)
            } else {
                solved.push(e)
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let (rs, ru) = (rms(&solved), rms(&unsolved));
    let w = vio.timings().smoother_work;
    eprintln!(
        "solved {} poses rms {rs:.4} m, unsolved {} poses rms {ru:.4} m; {w:?}",
        solved.len(),
        unsolved.len()
    );
    let n = solved.len() + unsolved.len();
    assert!(
        n as f64 > 0.9 * s.images.len() as f64,
        "{n} poses / {} frames",
        s.images.len()
    );
    assert!(
        unsolved.len() as f64 > 0.2 * n as f64,
        "{} of {n} poses unsolved",
        unsolved.len()
    );
    assert!(
        w.updates > 0 && w.unsolved as usize >= unsolved.len(),
        "{w:?}"
    );
    assert!(ru < 0.03, "unsolved poses rms {ru} m");
    assert!(ru < 1.5 * rs + 0.005, "unsolved {ru} m vs solved {rs} m");
}
