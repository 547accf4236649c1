//! Synthetic tests of the smoother: a camera spinning at 20 rad/s over a textured flat ground.

use std::sync::Arc;

use super::*;
use crate::imu::ImuBias;
use crate::synthetic::{SpinScenario, SyntheticRun, generate};
use ftq_core::camera::{AnyCamera, Extrinsic, reference_frame_camera};
use ftq_core::msg::ImuSample;
use nalgebra::Vector3;

/// The reference frame camera and its extrinsic.
fn reference_camera() -> (Arc<AnyCamera>, Extrinsic) {
    let info = reference_frame_camera();
    let camera = Arc::new(AnyCamera::from_info(&info).unwrap());
    (camera, Extrinsic::from_info(&info).unwrap())
}

struct RunStats {
    rmse: f64,
    max: f64,
    /// Least-squares scale of the estimated displacement from the start against the truth's.
    scale: f64,
    keyframes: usize,
    mean_iterations: f64,
    /// Largest |ZYX yaw error| of the newest frame (rad).
    yaw_max: f64,
}

fn run(run: &SyntheticRun, config: SmootherConfig) -> RunStats {
    let (camera, ext) = reference_camera();
    let first = &run.frames[0];
    let mut sm =
        Smoother::new(config, camera.clone(), ext, first.truth, ImuBias::default()).unwrap();
    let mut init = ground_plane_initializer(camera, ext);
    let (mut se, mut max, mut num, mut den) = (0.0, 0.0f64, 0.0, 0.0);
    let (mut kfs, mut iters) = (0, 0usize);
    let mut yaw_max = 0.0f64;
    let p0 = first.truth.p_BinW;
    for f in &run.frames {
        let est = sm.add_frame(&f.input(), &mut init).unwrap();
        let e = (est.state.p_BinW - f.truth.p_BinW).norm();
        se += e * e;
        max = max.max(e);
        let (de, dt) = (est.state.p_BinW - p0, f.truth.p_BinW - p0);
        num += de.dot(&dt);
        den += de.dot(&de);
        kfs += est.keyframe as usize;
        let yaw_err = crate::priors::wrap_pi(
            crate::priors::yaw_of(&est.state.R_WB) - crate::priors::yaw_of(&f.truth.R_WB),
        );
        yaw_max = yaw_max.max(yaw_err.abs());
        iters += est.summary.map_or(0, |s| s.iterations);
    }
    let n = run.frames.len() as f64;
    RunStats {
        rmse: (se / n).sqrt(),
        max,
        scale: if den > 0.0 { den / num } else { 1.0 },
        keyframes: kfs,
        mean_iterations: iters as f64 / n,
        yaw_max,
    }
}

fn scenario(duration_s: f64) -> SyntheticRun {
    let (camera, ext) = reference_camera();
    generate(
        &SpinScenario {
            duration_s,
            ..Default::default()
        },
        camera.as_ref(),
        &ext,
    )
}

#[test]
fn spinning_hover_with_range_factor_stays_within_5cm_over_30s() {
    let data = scenario(30.0);
    let s = run(&data, SmootherConfig::default());
    eprintln!(
        "with range factor, 30 s: RMSE {:.4} m, max {:.4} m, scale {:.4}, {} keyframes, {:.2} iterations/frame",
        s.rmse, s.max, s.scale, s.keyframes, s.mean_iterations
    );
    assert!(s.rmse < 0.05, "RMSE {}", s.rmse);
    assert!(s.max < 0.05, "max {}", s.max);
}

/// The oldest frame's gauge on a tilted spinning body (issue 6): fixing its ZYX yaw turns every
/// tilt correction of the oldest frame into a yaw rotation of the window, which the next oldest
/// frame keeps, so the yaw ratchets away; fixing its rotation about world z leaves tilt
/// corrections yaw-free. 17 deg of pitch under a 20 rad/s spin, 1 px noise, 10 s: yaw error max
/// 0.29 deg with the world-z fixation, 1.13 deg with the ZYX one.
#[test]
fn tilted_spin_yaw_stays_with_the_world_z_fixation() {
    let (camera, ext) = reference_camera();
    let data = generate(
        &SpinScenario {
            duration_s: 10.0,
            pitch_offset_rad: 0.3,
            pixel_sigma: 1.0,
            ..Default::default()
        },
        camera.as_ref(),
        &ext,
    );
    let world = run(&data, SmootherConfig::default());
    let mut cfg = SmootherConfig::default();
    cfg.fixation.mode = FixationMode::PositionYaw;
    let zyx = run(&data, cfg);
    eprintln!(
        "tilted spin, 10 s: yaw error max {:.3} deg (world-z fixation), {:.3} deg (ZYX yaw \
         fixation); position RMSE {:.4} / {:.4} m",
        world.yaw_max.to_degrees(),
        zyx.yaw_max.to_degrees(),
        world.rmse,
        zyx.rmse
    );
    assert!(
        world.yaw_max.to_degrees() < 0.6,
        "yaw max {}",
        world.yaw_max.to_degrees()
    );
    assert!(
        zyx.yaw_max > 2.0 * world.yaw_max,
        "ZYX fixation {}",
        zyx.yaw_max.to_degrees()
    );
    assert!(world.rmse < 0.05, "RMSE {}", world.rmse);
}

#[test]
fn range_factor_ablation_and_marginalization() {
    // 10 s to keep the test run short; the 30 s run above is the accuracy requirement.
    let data = scenario(10.0);
    let with = run(&data, SmootherConfig::default());
    let mut cfg = SmootherConfig::default();
    cfg.range_factor.enabled = false;
    let without = run(&data, cfg);
    let cfg = SmootherConfig {
        marginalization: Marginalization::Schur,
        ..Default::default()
    };
    let marg = run(&data, cfg);
    eprintln!(
        "10 s: with range RMSE {:.4} m (scale {:.4}); without range RMSE {:.4} m, max {:.4} m, \
         scale error {:+.2} %; marginalization RMSE {:.4} m, max {:.4} m",
        with.rmse,
        with.scale,
        without.rmse,
        without.max,
        100.0 * (without.scale - 1.0),
        marg.rmse,
        marg.max
    );
    assert!(with.rmse < 0.05);
    assert!(marg.rmse < 0.05, "marginalization RMSE {}", marg.rmse);
    assert!(without.rmse.is_finite() && without.scale.is_finite());
}

#[test]
fn config_round_trip_and_unknown_keys() {
    let cfg: SmootherConfig = toml::from_str("[range_factor]\nenabled = false\n").unwrap();
    assert!(!cfg.range_factor.enabled);
    assert_eq!(cfg.range_factor.sqrt_info, 10.0);
    assert_eq!(cfg.window.keyframes, 10);
    let e = toml::from_str::<SmootherConfig>("[range_factor]\nenabeld = false\n").unwrap_err();
    assert!(e.to_string().contains("enabeld"), "{e}");
    let s = toml::to_string(&SmootherConfig::default()).unwrap();
    let back: SmootherConfig = toml::from_str(&s).unwrap();
    assert_eq!(back, SmootherConfig::default());
}

/// `SmootherConfig::validate`: the defaults pass; each bad value or contradictory schedule is
/// an error naming its key(s); the schedule combinations only matter with `keyframes`.
#[test]
fn validate_names_the_bad_key() {
    fn config_err(c: &SmootherConfig) -> String {
        match c.validate() {
            Err(SmootherError::Config(m)) => m,
            other => panic!("expected a config error, got {other:?}"),
        }
    }
    SmootherConfig::default().validate().unwrap();
    let kf = SmootherConfig {
        solve: SolveSchedule::Keyframes,
        ..SmootherConfig::default()
    };
    kf.validate().unwrap();
    let mut c = kf.clone();
    c.window.keyframes = 1;
    assert!(config_err(&c).starts_with("window.keyframes"));
    let mut c = kf.clone();
    c.min_solve_interval_frames = 0;
    assert!(config_err(&c).starts_with("min_solve_interval_frames"));
    let mut c = kf.clone();
    c.fixation.sigma_yaw_rad = f64::NAN;
    assert!(config_err(&c).starts_with("fixation.sigma_yaw_rad"));
    // the longest interval that still has an effect: max_unsolved_frames + 1
    let mut c = kf.clone();
    c.max_unsolved_frames = 9;
    c.min_solve_interval_frames = 10;
    c.validate().unwrap();
    c.min_solve_interval_frames = 11;
    let m = config_err(&c);
    assert!(
        m.contains("min_solve_interval_frames") && m.contains("max_unsolved_frames"),
        "{m}"
    );
    c.solve = SolveSchedule::EveryFrame;
    c.validate().unwrap();
    // a landmark cap below keyframe.min_tracked would solve every frame
    let mut c = kf.clone();
    c.landmarks.max_solved = c.keyframe.min_tracked - 1;
    let m = config_err(&c);
    assert!(
        m.contains("landmarks.max_solved") && m.contains("keyframe.min_tracked"),
        "{m}"
    );
    c.landmarks.max_solved = c.keyframe.min_tracked;
    c.validate().unwrap();
    c.landmarks.max_solved = 1;
    c.solve = SolveSchedule::EveryFrame;
    c.validate().unwrap();
    // Smoother::new applies the same checks
    let mut c = kf;
    c.window.keyframes = 1;
    let (camera, ext) = reference_camera();
    let init = crate::imu::NavState {
        R_WB: nalgebra::Matrix3::identity(),
        p_BinW: Vector3::zeros(),
        v_BinW: Vector3::zeros(),
    };
    let e = Smoother::new(c, camera, ext, init, ImuBias::default()).err();
    assert!(matches!(e, Some(SmootherError::Config(m)) if m.starts_with("window.keyframes")));
}

#[test]
fn solve_schedule_parses_and_unknown_values_are_errors() {
    let cfg: SmootherConfig = toml::from_str("solve = \"keyframes\"\n").unwrap();
    assert_eq!(cfg.solve, SolveSchedule::Keyframes);
    assert_eq!(cfg.max_unsolved_frames, 4);
    assert_eq!(SmootherConfig::default().solve, SolveSchedule::EveryFrame);
    let e = toml::from_str::<SmootherConfig>("solve = \"often\"\n").unwrap_err();
    assert!(e.to_string().contains("often"), "{e}");
}

/// With `solve = "keyframes"` only keyframes (and every `max_unsolved_frames + 1`-th frame) are
/// solved; the frames in between carry the IMU prediction, which stays close to the truth,
/// and the run is about as accurate as solving every frame.
#[test]
fn keyframe_schedule_solves_only_keyframes() {
    let data = scenario(4.0);
    let (camera, ext) = reference_camera();
    let cfg = SmootherConfig {
        solve: SolveSchedule::Keyframes,
        max_unsolved_frames: 3,
        ..SmootherConfig::default()
    };
    let first = &data.frames[0];
    let mut sm = Smoother::new(cfg, camera.clone(), ext, first.truth, ImuBias::default()).unwrap();
    let mut init = ground_plane_initializer(camera, ext);
    let (mut n_solved, mut n_unsolved, mut run_len, mut se_u) = (0, 0, 0usize, 0.0);
    for f in &data.frames {
        let est = sm.add_frame(&f.input(), &mut init).unwrap();
        if est.solved {
            n_solved += 1;
            run_len = 0;
        } else {
            assert!(!est.keyframe && est.summary.is_none() && est.range_factors == 0);
            assert!(est.time_solve.is_zero());
            n_unsolved += 1;
            run_len += 1;
            assert!(run_len <= 3, "{run_len} unsolved frames in a row");
            se_u += (est.state.p_BinW - f.truth.p_BinW).norm_squared();
        }
    }
    assert!(sm.solved_landmarks().count() > 10);
    let rms_u = (se_u / n_unsolved.max(1) as f64).sqrt();
    let every = run(&data, SmootherConfig::default());
    let sched = run(
        &data,
        SmootherConfig {
            solve: SolveSchedule::Keyframes,
            max_unsolved_frames: 3,
            ..SmootherConfig::default()
        },
    );
    eprintln!(
        "solved {n_solved}, unsolved {n_unsolved}, unsolved rms {rms_u:.4} m; every frame rmse {:.4}, keyframes {:.4}",
        every.rmse, sched.rmse
    );
    assert!(n_unsolved > 0 && n_solved > 0);
    assert!(rms_u < 0.05, "unsolved rms {rms_u}");
    assert!(
        sched.rmse < 1.5 * every.rmse + 0.01,
        "{} vs {}",
        sched.rmse,
        every.rmse
    );
}

/// Solves of the window during a run: (frame index, landmarks, accepted steps) of each solve,
/// the unsolved frames that were keyframes, and the run's position RMSE.
fn solves(data: &SyntheticRun, cfg: SmootherConfig) -> (Vec<(usize, usize, usize)>, usize, f64) {
    let (camera, ext) = reference_camera();
    let mut sm = Smoother::new(
        cfg,
        camera.clone(),
        ext,
        data.frames[0].truth,
        ImuBias::default(),
    )
    .unwrap();
    let mut init = ground_plane_initializer(camera, ext);
    let (mut out, mut deferred, mut se) = (Vec::new(), 0, 0.0);
    for (i, f) in data.frames.iter().enumerate() {
        let est = sm.add_frame(&f.input(), &mut init).unwrap();
        se += (est.state.p_BinW - f.truth.p_BinW).norm_squared();
        if est.solved {
            let acc = est.summary.map_or(0, |s| s.accepted_steps);
            out.push((i, est.landmarks, acc));
            assert!(sm.solved_landmarks().count() <= est.landmarks);
        } else if est.keyframe {
            deferred += 1;
        }
    }
    (out, deferred, (se / data.frames.len() as f64).sqrt())
}

/// `min_solve_interval_frames` defers keyframes: solves are at least that many frames apart
/// once the window has solved landmarks, fewer than with every keyframe solved, and the run
/// stays about as accurate (the frames in between keep the IMU prediction).
#[test]
fn minimum_solve_interval_defers_keyframes() {
    let data = scenario(4.0);
    let base = SmootherConfig {
        solve: SolveSchedule::Keyframes,
        max_unsolved_frames: 5,
        ..SmootherConfig::default()
    };
    let (every_kf, deferred0, rmse0) = solves(&data, base.clone());
    assert_eq!(deferred0, 0, "interval 1 defers nothing");
    let (spaced, deferred, rmse) = solves(
        &data,
        SmootherConfig {
            min_solve_interval_frames: 6,
            ..base
        },
    );
    eprintln!(
        "solves {} -> {}, deferred keyframes {deferred}, rmse {rmse0:.4} -> {rmse:.4}",
        every_kf.len(),
        spaced.len()
    );
    assert!(deferred > 0);
    assert!(spaced.len() < every_kf.len());
    // after the start (first solves while the window has no solved landmarks)
    let gaps: Vec<usize> = spaced
        .windows(2)
        .filter(|w| w[0].0 >= 10)
        .map(|w| w[1].0 - w[0].0)
        .collect();
    assert!(!gaps.is_empty() && gaps.iter().all(|&g| g == 6), "{gaps:?}");
    assert!(rmse < 1.5 * rmse0 + 0.01, "{rmse} vs {rmse0}");
    let bad = SmootherConfig {
        min_solve_interval_frames: 0,
        ..SmootherConfig::default()
    };
    let (camera, ext) = reference_camera();
    let e = Smoother::new(bad, camera, ext, data.frames[0].truth, ImuBias::default()).err();
    assert!(matches!(e, Some(SmootherError::Config(m)) if m.contains("min_solve_interval")));
}

/// `landmarks.max_solved` caps the landmarks of each optimization (and the solved landmarks
/// the caller sees) without losing the track.
#[test]
fn landmark_cap_bounds_each_solve() {
    let data = scenario(3.0);
    let (all, _, rmse_all) = solves(&data, SmootherConfig::default());
    let mut cfg = SmootherConfig::default();
    cfg.landmarks.max_solved = 25;
    let (capped, _, rmse) = solves(&data, cfg);
    let most = all.iter().map(|s| s.1).max().unwrap();
    eprintln!("landmarks per solve up to {most} -> 25; rmse {rmse_all:.4} -> {rmse:.4}");
    assert!(most > 25);
    assert!(capped.iter().all(|s| s.1 <= 25));
    assert!(capped.iter().filter(|s| s.1 == 25).count() > capped.len() / 2);
    assert!(rmse < 0.05, "{rmse}");
}

/// `solver.function_tolerance = 1`: every solve stops after its first accepted step (the
/// default keeps iterating up to the budget).
#[test]
fn function_tolerance_stops_after_a_small_decrease() {
    let data = scenario(1.0);
    let (full, _, _) = solves(&data, SmootherConfig::default());
    assert!(full.iter().any(|s| s.2 >= 2));
    let mut cfg = SmootherConfig::default();
    cfg.solver.function_tolerance = 1.0;
    let (early, _, rmse) = solves(&data, cfg.clone());
    assert!(early.iter().all(|s| s.2 <= 1));
    assert!(rmse < 0.05, "{rmse}");
    cfg.solver.function_tolerance = f64::NAN;
    let (camera, ext) = reference_camera();
    let e = Smoother::new(cfg, camera, ext, data.frames[0].truth, ImuBias::default()).err();
    assert!(matches!(e, Some(SmootherError::Config(m)) if m.contains("function_tolerance")));
}

#[test]
fn bad_input_is_an_error() {
    let data = scenario(0.1);
    let (camera, ext) = reference_camera();
    let mut sm = Smoother::new(
        SmootherConfig::default(),
        camera.clone(),
        ext,
        data.frames[0].truth,
        ImuBias::default(),
    )
    .unwrap();
    let mut init = ground_plane_initializer(camera, ext);
    let input = data.frames[0].input();
    sm.add_frame(&input, &mut init).unwrap();
    assert!(matches!(
        sm.add_frame(&input, &mut init),
        Err(SmootherError::FrameOutOfOrder { .. })
    ));
    let f1 = &data.frames[1];
    let mut obs = f1.observations.clone();
    obs.push(obs[0]);
    let bad = FrameInput {
        t_ns: f1.t_ns,
        imu: &f1.imu,
        observations: &obs,
        range_m: None,
        roll_pitch: None,
    };
    assert!(matches!(
        sm.add_frame(&bad, &mut init),
        Err(SmootherError::DuplicateTrack { .. })
    ));
    let mut cfg = SmootherConfig::default();
    cfg.reprojection.sigma_px = 0.0;
    let (camera, _) = reference_camera();
    let e = Smoother::new(cfg, camera, ext, data.frames[0].truth, ImuBias::default())
        .err()
        .unwrap();
    assert!(e.to_string().contains("sigma_px"), "{e}");
}

/// Run the generic backend over `duration_s` of the scenario and, at every update, the fast
/// backend from the same window; returns the worst state difference (max abs over poses,
/// velocities, biases, landmarks) and the worst relative final-cost difference. With `exact`,
/// the initial costs, iteration counts and accepted steps must agree.
fn compare_backends(cfg: SmootherConfig, duration_s: f64, exact: bool) -> (f64, f64) {
    let data = scenario(duration_s);
    let (camera, ext) = reference_camera();
    let mut cfg = cfg;
    cfg.solver.backend = Backend::Generic;
    let mut generic = Smoother::new(
        cfg,
        camera.clone(),
        ext,
        data.frames[0].truth,
        ImuBias::default(),
    )
    .unwrap();
    let mut init = ground_plane_initializer(camera.clone(), ext);
    let (mut worst_x, mut worst_cost) = (0.0f64, 0.0f64);
    let rel = |x: f64, y: f64| (x - y).abs() / (1.0 + y.abs());
    for (k, f) in data.frames.iter().enumerate() {
        let input = f.input();
        let mut fast = generic.clone();
        fast.set_backend(Backend::Fast);
        let a = fast.add_frame(&input, &mut init).unwrap();
        let b = generic.add_frame(&input, &mut init).unwrap();
        let (sa, sb) = (a.summary.unwrap(), b.summary.unwrap());
        assert!(a.fast_summary.is_some() && b.fast_summary.is_none());
        assert_eq!(a.reprojection_factors, b.reprojection_factors);
        assert!(
            rel(sa.initial_cost, sb.initial_cost) <= 1e-12,
            "frame {k}: initial costs {} {}",
            sa.initial_cost,
            sb.initial_cost
        );
        if exact {
            assert_eq!(
                (sa.iterations, sa.accepted_steps),
                (sb.iterations, sb.accepted_steps),
                "frame {k}"
            );
        }
        worst_cost = worst_cost.max(rel(sa.final_cost, sb.final_cost));
        for ((_, x, bx, _), (_, y, by, _)) in
            fast.window_states().iter().zip(generic.window_states())
        {
            worst_x = worst_x
                .max((x.p_BinW - y.p_BinW).amax())
                .max((x.v_BinW - y.v_BinW).amax())
                .max((x.R_WB - y.R_WB).amax())
                .max((bx.to_vector() - by.to_vector()).amax());
        }
        for ((ia, pa), (ib, pb)) in sorted(fast.landmarks())
            .iter()
            .zip(sorted(generic.landmarks()))
        {
            assert_eq!(*ia, ib);
            worst_x = worst_x.max((pa - pb).amax());
        }
    }
    (worst_x, worst_cost)
}

fn sorted<'a>(
    it: impl Iterator<Item = (u64, &'a nalgebra::Vector3<f64>)>,
) -> Vec<(u64, nalgebra::Vector3<f64>)> {
    let mut v: Vec<_> = it.map(|(i, p)| (i, *p)).collect();
    v.sort_by_key(|x| x.0);
    v
}

#[test]
fn fast_backend_matches_generic_solver_to_rounding() {
    // Without a robust kernel the two backends solve the same problem with the same dogleg
    // decisions: every update (3 iterations, from the same window) gives the same steps, so the
    // same states to rounding. (With the default Huber kernel they differ by design for
    // residuals beyond the kernel's scale: there `ftq_solver::RobustKernel::correct` applies the
    // Triggs correction with `alpha = 1 - sqrt(1 + 2 s rho''/rho')`, whose discriminant is 0 up to
    // rounding for Huber, so its step depends on rounding (seen: 1e-3 to 4e-2 between runs that
    // differ at 1e-16); the fast backend uses Ceres' rule, see `fast::robustify`.)
    let mut cfg = SmootherConfig::default();
    cfg.reprojection.kernel = Kernel::None;
    let (dx, dc) = compare_backends(cfg, 1.0, true);
    eprintln!("fast vs generic, no kernel: worst state difference {dx:.2e}, final cost {dc:.2e}");
    assert!(dx < 1e-9 && dc < 1e-12, "{dx} {dc}");
}

/// The rotation angle about z of a frame's IMU segment for a yaw rate ramping at `alpha`
/// (`w_z = alpha t`), point-sampled at 200 Hz, between frame times `t_from` and `t_to`, and the
/// exact angle `alpha (t_to^2 - t_from^2) / 2`.
fn ramp_segment_angle(alpha: f64, t_from: i64, t_to: i64) -> (f64, f64) {
    let dt_ns = 5_000_000;
    let sample = |k: i64| ImuSample {
        t_ns: k * dt_ns,
        acc: Vector3::new(0.0, 0.0, 9.81),
        gyro: Vector3::new(0.0, 0.0, alpha * (k * dt_ns) as f64 * 1e-9),
    };
    let last = sample(t_from / dt_ns);
    let imu: Vec<ImuSample> = (t_from / dt_ns + 1..=t_to / dt_ns).map(sample).collect();
    let seg = window::imu_segment(
        Default::default(),
        ImuBias::default(),
        t_from,
        Some(last),
        &imu,
        t_to,
    )
    .unwrap();
    let r = seg.preintegrated().delta_R();
    let (a, b) = (t_from as f64 * 1e-9, t_to as f64 * 1e-9);
    (r[(1, 0)].atan2(r[(0, 0)]), alpha * (b * b - a * a) / 2.0)
}

#[test]
fn imu_segment_integrates_a_ramping_rate_without_lag() {
    // 20 rad/s^2 over 0.1 s, a rotor failure's spin-up: holding each sample over its interval
    // would lose alpha T dt / 2 = 5e-3 rad; the trapezoidal rule is exact for a linear rate
    // when the frame times are sample times
    let (got, want) = ramp_segment_angle(20.0, 1_000_000_000, 1_100_000_000);
    assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    // frame times between samples: only the two partial end intervals err, each by at most
    // alpha dt^2 / 2 = 2.5e-4 rad
    let (got, want) = ramp_segment_angle(20.0, 1_002_000_000, 1_103_000_000);
    assert!((got - want).abs() < 5e-4, "{got} vs {want}");
}
