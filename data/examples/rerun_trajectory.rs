//! Log a synthetic flight (ground-truth trajectory, poses over time, camera images, event
//! frames, landmarks) to a rerun `.rrd` file. Needs the `rerun` feature:
//!
//! `cargo run --release -p ftq-data --features rerun --example rerun_trajectory -- OUT.rrd`
//!
//! Open the file with the rerun viewer (`rerun OUT.rrd`, same version as the SDK, 0.36).

use ftq_data::rerun_log::RerunLogger;
use ftq_data::synth::{self, SynthSpec};
use ftq_data::traj_files::Trajectory;
use nalgebra::Vector3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "ftq_trajectory.rrd".into());
    let s = synth::streams(&SynthSpec {
        duration_s: 2.0,
        ..Default::default()
    });
    let mut traj = Trajectory::default();
    for g in &s.ground_truth {
        traj.push(g.t_ns as f64 * 1e-9, g.p_BinW, g.q_WB);
    }
    let log = RerunLogger::save("ftq_rerun_example", &out)?;
    log.set_time(0.0);
    log.log_trajectory("ground_truth", &traj)?;
    let landmarks: Vec<Vector3<f64>> = (0..50)
        .map(|i| Vector3::new((i % 10) as f64 - 5.0, (i / 10) as f64 - 2.0, 0.0))
        .collect();
    log.log_landmarks(&landmarks)?;
    for g in s.ground_truth.iter().step_by(20) {
        log.set_time(g.t_ns as f64 * 1e-9);
        log.log_pose("ground_truth", &g.p_BinW, &g.q_WB)?;
    }
    for im in &s.images {
        log.set_time(im.t_ns as f64 * 1e-9);
        log.log_image(im)?;
        log.log_features(&[(10.0, 20.0), (100.0, 80.0)])?;
    }
    for p in s.events.iter().step_by(10) {
        log.set_time(p.t_ns as f64 * 1e-9);
        log.log_event_frame(p)?;
    }
    drop(log); // flushes and closes the file
    let n = std::fs::metadata(&out)?.len();
    println!(
        "wrote {out}: {n} bytes ({} poses, {} images, {} event frames)",
        traj.len(),
        s.images.len(),
        s.events.len().div_ceil(10)
    );
    Ok(())
}
