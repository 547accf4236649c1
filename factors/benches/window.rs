//! One sliding-window update of the smoother (`Smoother::add_frame`: IMU, keyframe decision,
//! window maintenance, problem build, optimization, culling): 10 keyframes, ~100 landmarks,
//! ~700 reprojection residuals, IMU factors, 2 dogleg iterations with the Schur complement on
//! landmarks, single thread (a one-thread global rayon pool; the fast backend uses no threads).
//! Baselines in the same run: the same update with the generic solver's sparse Cholesky on the
//! full system, and with the range factors enabled.
//!
//! Run: `cargo bench -p ftq-factors --bench window`. Afterwards, for 200 updates: the CPU time
//! per update (load-independent, from /proc/thread-self/schedstat) and the wall-time breakdown
//! of the fast backend (prepare, problem build, linearize, Schur, factorize/solve, dogleg, trial
//! cost, cull) from `FrameEstimate::fast_summary`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use ftq_core::camera::{AnyCamera, Extrinsic, reference_frame_camera};
use ftq_factors::imu::ImuBias;
use ftq_factors::smoother::*;
use ftq_factors::synthetic::{SpinScenario, SyntheticFrame, generate};

type Init = Box<dyn FnMut(&LandmarkRequest) -> Option<nalgebra::Vector3<f64>> + Send>;

struct Setup {
    smoother: Smoother<AnyCamera>,
    next: SyntheticFrame,
    init: Init,
}

fn config(range: bool, schur: bool) -> SmootherConfig {
    let mut c = SmootherConfig::default();
    c.window.keyframes = 10;
    c.window.recent_frames = 0;
    c.solver.max_iterations = 2;
    c.range_factor.enabled = range;
    if !schur {
        c.solver.linear_solver = LinearSolver::SparseCholesky;
    }
    c
}

/// Run the smoother until its window is full, stopping before a keyframe-sized update.
fn setup(cfg: SmootherConfig) -> Setup {
    let info = reference_frame_camera();
    let camera = Arc::new(AnyCamera::from_info(&info).unwrap());
    let ext = Extrinsic::from_info(&info).unwrap();
    let scn = SpinScenario {
        duration_s: 8.0,
        max_features: 75,
        ..Default::default()
    };
    let run = generate(&scn, camera.as_ref(), &ext);
    let mut sm = Smoother::new(
        cfg,
        camera.clone(),
        ext,
        run.frames[0].truth,
        ImuBias::default(),
    )
    .unwrap();
    let mut init = ground_plane_initializer(camera, ext);
    let n = run.frames.len() - 1;
    for f in &run.frames[..n] {
        sm.add_frame(&f.input(), &mut init).unwrap();
    }
    Setup {
        smoother: sm,
        next: run.frames[n].clone(),
        init: Box::new(init),
    }
}

fn bench_update(bencher: divan::Bencher, range: bool, schur: bool) {
    let mut s = setup(config(range, schur));
    let base = s.smoother.clone();
    bencher
        .with_inputs(|| base.clone())
        .bench_local_values(|mut sm| {
            sm.add_frame(&s.next.input(), &mut s.init).unwrap();
            sm
        });
}

#[divan::bench]
fn update_schur(bencher: divan::Bencher) {
    bench_update(bencher, false, true);
}

#[divan::bench]
fn update_sparse_cholesky(bencher: divan::Bencher) {
    bench_update(bencher, false, false);
}

#[divan::bench]
fn update_schur_with_range_factors(bencher: divan::Bencher) {
    bench_update(bencher, true, true);
}

/// CPU time of this thread (ns), from /proc/thread-self/schedstat (Linux): unlike wall time it
/// does not count the time the thread waits for a core on a loaded machine.
fn cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn breakdown(range: bool) {
    let mut s = setup(config(range, true));
    let reps = 200;
    let mut t = [Duration::ZERO; 10];
    let mut last = None;
    // CPU time of the updates: (clone + update) minus clone alone
    let c0 = cpu_ns();
    for _ in 0..reps {
        std::hint::black_box(s.smoother.clone());
    }
    let c1 = cpu_ns();
    for _ in 0..reps {
        let mut sm = s.smoother.clone();
        std::hint::black_box(sm.add_frame(&s.next.input(), &mut s.init).unwrap());
    }
    let c2 = cpu_ns();
    if let (Some(c0), Some(c1), Some(c2)) = (c0, c1, c2) {
        let per = ((c2 - c1) as f64 - (c1 - c0) as f64) / reps as f64 * 1e-3;
        println!("cpu time per update (range factors {range}): {per:.0} us (mean of {reps})");
    }
    for _ in 0..reps {
        let mut sm = s.smoother.clone();
        let t0 = Instant::now();
        let est = sm.add_frame(&s.next.input(), &mut s.init).unwrap();
        t[0] += t0.elapsed();
        let f = est.fast_summary.clone().expect("fast backend");
        for (k, d) in [
            est.time_prepare,
            est.time_solve,
            est.time_post,
            f.time_total,
            f.time_linearize,
            f.time_schur,
            f.time_factorize,
            f.time_dogleg,
            f.time_cost,
        ]
        .into_iter()
        .enumerate()
        {
            t[k + 1] += d;
        }
        last = Some(est);
    }
    let est = last.unwrap();
    let us = |d: Duration| d.as_secs_f64() * 1e6 / reps as f64;
    let f = est.fast_summary.unwrap();
    println!(
        "breakdown (range factors {range}), mean of {reps} updates: {} frames ({}x{} reduced system), \
         {} landmarks, {} reprojection + {} range residuals, {} iterations ({} accepted); \
         total {:.0} us = prepare {:.0} + problem build {:.0} + optimize {:.0} + cull {:.0}; \
         optimize = linearize {:.0} + Schur {:.0} + factorize/solve {:.0} + dogleg {:.0} + trial cost {:.0} \
         + other {:.0}",
        est.frames,
        f.reduced_dim,
        f.reduced_dim,
        est.landmarks,
        est.reprojection_factors,
        est.range_factors,
        f.iterations,
        f.accepted_steps,
        us(t[0]),
        us(t[1]),
        us(t[2]) - us(t[4]),
        us(t[4]),
        us(t[3]),
        us(t[5]),
        us(t[6]),
        us(t[7]),
        us(t[8]),
        us(t[9]),
        us(t[4]) - us(t[5]) - us(t[6]) - us(t[7]) - us(t[8]) - us(t[9]),
    );
}

fn main() {
    // single thread for the generic solver's rayon loops too (the fast backend uses none)
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .unwrap();
    divan::main();
    breakdown(false);
    breakdown(true);
}
