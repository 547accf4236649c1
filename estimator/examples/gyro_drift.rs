//! Integrate the gyro alone over a log (true bias removed: the log's mean `gyro - omega`) with
//! zero-order hold forward, and print every few seconds the yaw error against the ground truth:
//! how much of a yaw drift the IMU itself gives. On the square frame log (seed 1) it is a +3 deg
//! step at the spin-up (the hold's `dw/dt dt / 2` lag at 21 rad/s) and +0.15 deg over the 46 s
//! after it: the smoother's former -10 deg was not the gyro's.
//!
//! ```text
//! cargo run --release -p ftq-estimator --example gyro_drift -- LOG.mcap
//! ```
use ftq_core::so3;
use ftq_estimator::cf::{wrap_pi, yaw_of};
use ftq_estimator::replay::gt_at;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: gyro_drift LOG.mcap")?;
    let log = ftq_data::read_mcap(&path, &Default::default())?;
    let s = &log.streams;
    let gt = &s.ground_truth;
    // mean gyro - omega at the gt sample at/after each IMU sample
    let mut bias = nalgebra::Vector3::zeros();
    let mut n = 0.0_f64;
    for m in &s.imu {
        if let Some(g) = gt.get(gt.partition_point(|g| g.t_ns < m.t_ns))
            && (g.t_ns - m.t_ns).abs() < 100_000
        {
            bias += m.gyro - g.omega_B;
            n += 1.0;
        }
    }
    bias /= n.max(1.0);
    println!("mean gyro - omega: {:?} ({} samples)", bias, n);
    let first = s.imu.first().ok_or("the log has no IMU samples")?;
    let (_, q0) = gt_at(gt, first.t_ns).ok_or("no ground truth at the first IMU sample")?;
    let mut r = q0.to_rotation_matrix().into_inner();
    let mut next = 0.0;
    for w in s.imu.windows(2) {
        let dt = (w[1].t_ns - w[0].t_ns) as f64 * 1e-9;
        r = so3::normalize(&(r * so3::exp(&((w[0].gyro - bias) * dt))));
        let t = (w[1].t_ns - first.t_ns) as f64 * 1e-9;
        if t >= next {
            next += 2.0;
            if let Some((_, q)) = gt_at(gt, w[1].t_ns) {
                let rt = q.to_rotation_matrix().into_inner();
                let e = so3::log(&(rt.transpose() * r));
                println!(
                    "{t:6.2} yaw err {:8.3} deg  rot err {:8.3} deg  wz {:7.2}",
                    wrap_pi(yaw_of(&nalgebra::UnitQuaternion::from_matrix(&r)) - yaw_of(&q))
                        .to_degrees(),
                    e.norm().to_degrees(),
                    w[1].gyro.z
                );
            }
        }
    }
    Ok(())
}
