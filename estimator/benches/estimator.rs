//! Speed of the whole estimator (front-end, bookkeeping, triangulation, back-end, CF, KFs) on
//! simulated spinning flights, single thread.
//!
//! `cargo bench -p ftq-estimator --bench estimator`
//!
//! Every replay runs inside a 1-thread rayon pool (the generic solver path of ftq-solver uses
//! rayon; the estimator itself starts no threads), so the numbers are single-thread numbers.
//!
//! Before divan's table, one replay per (camera, back-end) prints the per-stage breakdown of
//! [`ftq_estimator::StageTimes`] and the real-time factor (sensor seconds / wall seconds); the
//! factor by on-CPU time of the replaying thread (`/proc/thread-self/schedstat`, without the
//! log check `Streams::validate` that `replay` starts with) is printed beside it, which is what
//! the wall factor would be on an idle core (the machine is shared).
//! Divan then times:
//! - `replay::{frames,events}_{ground_pose,smoother}`: whole replays, default configuration
//!   (the paper's front-end settings) with `vio.backend` set (`smoother` is the default);
//! - `replay::frames_smoother_every_frame`: the smoother solved at every frame
//!   (`vio.smoother.solve = "every_frame"`; the default solves only at keyframes, at most every
//!   10th frame, motion-only poses in between): the baseline of `frames_smoother`, same run;
//! - `replay::frames_fast_profile`: `configs/fast.toml` (cheaper KLT), `ground_pose`;
//! - `replay::frames_smoother_3_iterations`: the smoother with ftq-factors' own per-frame
//!   settings (3 dogleg iterations, 3 recent frames, a range residual per observation), the
//!   estimator's settings before 2026-12-13 (baseline of `frames_smoother`, same run);
//! - `replay::filters_only`: the frames log with the VIO off (CF + KFs), the baseline;
//! - `cf_step`, `estimate_at`: one 200 Hz filter step and one controller query.
//!
//! Logs: 3 s of frames (150 frames) and 1 s of events (50 event frames, ~10 M events),
//! spinning at 22 rad/s after a 0.5 s spin-up at 2 m, 500 lux. The event log takes minutes to
//! simulate, so it is cached as MCAP in Cargo's target tmp dir
//! (`target/tmp/ftq_estimator_bench_events_*.mcap`; delete it to re-simulate).
#[path = "../tests/common/mod.rs"]
mod common;

use common::{FlightSpec, spinning_flight};
use ftq_core::msg::Streams;
use ftq_estimator::cf::{CfConfig, ComplementaryFilter};
use ftq_estimator::pipeline::BackendKind;
use ftq_estimator::replay::{ReplayOptions, ReplayReport, replay};
use ftq_estimator::{EstimatorConfig, FrontendKind, build_estimator};
use std::sync::OnceLock;

const FRAMES_S: f64 = 3.0;
const EVENTS_S: f64 = 1.0;
const SPIN_UP_S: f64 = 0.5;

fn spec(duration_s: f64, frames: bool) -> FlightSpec {
    FlightSpec {
        duration_s,
        spin_up_s: SPIN_UP_S,
        frames,
        events: !frames,
        ..FlightSpec::default()
    }
}

fn frames_log() -> &'static Streams {
    static LOG: OnceLock<Streams> = OnceLock::new();
    LOG.get_or_init(|| spinning_flight(&spec(FRAMES_S, true)))
}

fn events_log() -> &'static Streams {
    static LOG: OnceLock<Streams> = OnceLock::new();
    LOG.get_or_init(|| {
        let s = spec(EVENTS_S, false);
        let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!(
            "ftq_estimator_bench_events_{}s_spinup{}_seed{}_{}lux.mcap",
            s.duration_s, s.spin_up_s, s.seed, s.lux
        ));
        if let Ok(log) = ftq_data::read_mcap(&path, &Default::default())
            && log.report.end == ftq_data::LogEnd::Complete
            && !log.streams.events.is_empty()
        {
            return log.streams;
        }
        eprintln!(
            "simulating {} s of events (cached in {})",
            s.duration_s,
            path.display()
        );
        let log = spinning_flight(&s);
        if let Err(e) = ftq_data::write_streams(&path, &log, Default::default()) {
            eprintln!("warning: could not cache the event log: {e}");
        }
        log
    })
}

fn log(frontend: FrontendKind) -> &'static Streams {
    match frontend {
        FrontendKind::Frames => frames_log(),
        FrontendKind::Events => events_log(),
    }
}

fn pool() -> &'static rayon::ThreadPool {
    static POOL: OnceLock<rayon::ThreadPool> = OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a 1-thread rayon pool")
    })
}

/// The smoother's per-frame settings of ftq-factors (baseline for the estimator's defaults).
fn factors_smoother_settings(cfg: &mut EstimatorConfig) {
    let f = ftq_factors::smoother::SmootherConfig::default();
    cfg.vio.smoother.solver.max_iterations = f.solver.max_iterations;
    cfg.vio.smoother.window.recent_frames = f.window.recent_frames;
    cfg.vio.smoother.range_factor.max_landmarks_per_frame = f.range_factor.max_landmarks_per_frame;
    cfg.vio.smoother.solve = f.solve;
}

/// The smoother solved at every frame (`vio.smoother.solve = "every_frame"`, the estimator's
/// setting before 2026-12-14; now it solves only at keyframes, at most at 5 Hz, motion-only
/// poses in between).
fn every_frame_schedule(cfg: &mut EstimatorConfig) {
    cfg.vio.smoother.solve = ftq_factors::smoother::SolveSchedule::EveryFrame;
}

fn config(frontend: FrontendKind, backend: BackendKind, fast: bool, vio: bool) -> EstimatorConfig {
    let mut cfg = if fast {
        EstimatorConfig::from_toml_str(include_str!("../configs/fast.toml")).unwrap()
    } else {
        EstimatorConfig::default()
    };
    let sp = spec(1.0, true);
    cfg.d_ba = sp.vehicle.d_ba;
    cfg.height.p_rinb = sp.range.p_SinB;
    cfg.vio.enabled = vio;
    cfg.vio.frontend = frontend;
    cfg.vio.backend = backend;
    cfg
}

/// One replay in the 1-thread pool; also returns the replaying thread's on-CPU seconds
/// without the log check (`replay` starts with `Streams::validate`, outside its wall clock:
/// ~15 ms for the 10 M events of the event log, ~10 % of that replay; it is timed here on its
/// own in the same thread and subtracted).
fn run(cfg: &EstimatorConfig) -> (ReplayReport, Option<(f64, f64)>) {
    let s = log(cfg.vio.frontend);
    pool().install(|| {
        let est = build_estimator(cfg, s).unwrap();
        let v0 = thread_cpu_s();
        s.validate().unwrap();
        let v1 = thread_cpu_s();
        let rep = replay(s, est, &ReplayOptions::default()).unwrap();
        let c = thread_cpu_s();
        let cpu = match (v0, v1, c) {
            (Some(v0), Some(v1), Some(c)) => Some(((c - v1) - (v1 - v0), v1 - v0)),
            _ => None,
        };
        (rep, cpu)
    })
}

/// On-CPU time of the calling thread (Linux schedstat, ns), when available.
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn report(frontend: FrontendKind, backend: BackendKind, fast: bool) {
    report_cfg(
        &config(frontend, backend, fast, true),
        if fast { ", configs/fast.toml" } else { "" },
    );
}

fn report_cfg(cfg: &EstimatorConfig, label: &str) {
    let (frontend, backend) = (cfg.vio.frontend, cfg.vio.backend);
    let (rep, cpu) = run(cfg);
    let t = rep.timing;
    eprintln!(
        "\n== {frontend:?}, backend {backend:?}{}: {} poses, ATE {:.4} m, yaw max {:.2} deg; \
         {:.1}x real time (wall), {}",
        label,
        rep.stats.vio_poses,
        rep.score.map_or(f64::NAN, |s| s.ate_m),
        rep.score.map_or(f64::NAN, |s| s.yaw_err_max_deg),
        t.realtime_factor(),
        cpu.map_or("no CPU clock".into(), |(c, v)| format!(
            "{:.1}x by on-CPU time ({:.3} s; log check {:.1} ms not counted)",
            t.sim_s / c,
            c,
            1e3 * v
        )),
    );
    eprintln!("{t}");
}

fn main() {
    for frontend in [FrontendKind::Frames, FrontendKind::Events] {
        for backend in [BackendKind::GroundPose, BackendKind::Smoother] {
            report(frontend, backend, false);
        }
    }
    report(FrontendKind::Frames, BackendKind::GroundPose, true);
    let mut base = config(FrontendKind::Frames, BackendKind::Smoother, false, true);
    factors_smoother_settings(&mut base);
    report_cfg(
        &base,
        ", ftq-factors' per-frame settings (3 iterations, 3 recent frames)",
    );
    for frontend in [FrontendKind::Frames, FrontendKind::Events] {
        let mut ef = config(frontend, BackendKind::Smoother, false, true);
        every_frame_schedule(&mut ef);
        report_cfg(&ef, ", solve = \"every_frame\"");
    }
    eprintln!();
    divan::main();
}

mod replay {
    use super::*;

    fn wall(frontend: FrontendKind, backend: BackendKind, fast: bool, vio: bool) -> f64 {
        run(&config(frontend, backend, fast, vio)).0.wall_s
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn frames_ground_pose() -> f64 {
        wall(FrontendKind::Frames, BackendKind::GroundPose, false, true)
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn frames_smoother() -> f64 {
        wall(FrontendKind::Frames, BackendKind::Smoother, false, true)
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn frames_smoother_3_iterations() -> f64 {
        let mut cfg = config(FrontendKind::Frames, BackendKind::Smoother, false, true);
        factors_smoother_settings(&mut cfg);
        run(&cfg).0.wall_s
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn frames_smoother_every_frame() -> f64 {
        let mut cfg = config(FrontendKind::Frames, BackendKind::Smoother, false, true);
        every_frame_schedule(&mut cfg);
        run(&cfg).0.wall_s
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn frames_fast_profile() -> f64 {
        wall(FrontendKind::Frames, BackendKind::GroundPose, true, true)
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn events_ground_pose() -> f64 {
        wall(FrontendKind::Events, BackendKind::GroundPose, false, true)
    }

    #[divan::bench(sample_count = 3, sample_size = 1)]
    fn events_smoother() -> f64 {
        wall(FrontendKind::Events, BackendKind::Smoother, false, true)
    }

    #[divan::bench(sample_count = 10, sample_size = 1)]
    fn filters_only() -> f64 {
        wall(FrontendKind::Frames, BackendKind::GroundPose, false, false)
    }
}

#[divan::bench]
fn cf_step(b: divan::Bencher) {
    let s = frames_log();
    let mut cf = ComplementaryFilter::new(
        CfConfig::default(),
        nalgebra::Vector3::from([0.0102, -0.0053, -0.0021]),
    );
    let mut k = 0usize;
    b.bench_local(|| {
        let m = &s.imu[k % s.imu.len()];
        k += 1;
        cf.update(k as f64 * 0.005, &m.acc, &m.gyro)
    });
}

#[divan::bench]
fn estimate_at(b: divan::Bencher) {
    let s = frames_log();
    let mut est = build_estimator(
        &config(FrontendKind::Frames, BackendKind::GroundPose, false, false),
        s,
    )
    .unwrap();
    for m in &s.imu[..100] {
        est.push_imu(m).unwrap();
    }
    let t = est.latest().t_ns;
    b.bench_local(|| est.estimate_at(divan::black_box(t + 2_000_000)));
}
