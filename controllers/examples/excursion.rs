//! The post-failure excursion in hover: per-second RMS error to the setpoint along x / y / z after
//! a failure, the peak horizontal excursion and the RMSE over 3-13 s after the failure (the
//! window of the project's hover experiments), for NDI and LQR, every failed rotor.
//!
//! `cargo run --release -p ftq-controllers --example excursion -- [csv_dir] [all|one] [paper|new] [exact]`
//! (`paper`: eq. (9) with the plain `1 / h_3` and the unclipped position integral).

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use ftq_controllers::ControllerConfig;
use nalgebra::Vector3;

fn main() -> std::io::Result<()> {
    let out = std::env::args().nth(1).map(std::path::PathBuf::from);
    if let Some(o) = &out {
        std::fs::create_dir_all(o)?;
    }
    // Fourth argument "exact": the clipped exact allocation instead of the QP.
    let exact = std::env::args().nth(4).as_deref() == Some("exact");
    // Third argument "paper": eq. (9) with the plain 1 / h_3 and the unclipped integral.
    let paper = std::env::args().nth(3).as_deref() == Some("paper");
    // Second argument: "all" for every failed rotor (default: rotor 2 only).
    let rotors = match std::env::args().nth(2).as_deref() {
        Some("all") => 0..4,
        _ => 2..3,
    };
    for (name, cfg) in [
        ("ndi", ControllerConfig::ndi()),
        ("lqr", ControllerConfig::lqr()),
    ] {
        for failed in rotors.clone() {
            let mut cfg = cfg.clone();
            if exact {
                cfg.common_mut().allocation = ftq_controllers::allocation::AllocationMethod::Exact;
            }
            if paper {
                let c = cfg.common_mut();
                c.thrust_tilt_floor = 0.0;
                c.position.horizontal_integral_error_limit = 0.0;
            }
            let mut sc = Scenario::hover(cfg, failed);
            let p = Vector3::new(0.0, 0.0, 2.0);
            sc.p0 = p;
            sc.reference = Box::new(move |_| ftq_controllers::Reference::hover(p));
            sc.t_fail = 6.0;
            sc.duration = 26.0;
            let log = run(&sc);
            let tf = sc.t_fail;
            let mut line = String::new();
            for s in 0..14 {
                let (t0, t1) = (tf + s as f64, tf + s as f64 + 1.0);
                let rows: Vec<&Row> = log.rows.iter().filter(|r| r.t >= t0 && r.t < t1).collect();
                let n = rows.len().max(1) as f64;
                let e = |k: usize| {
                    (rows
                        .iter()
                        .map(|r| (r.p[k] - r.p_set[k]).powi(2))
                        .sum::<f64>()
                        / n)
                        .sqrt()
                };
                line += &format!(" {:.0}:{:.2}/{:.2}/{:.2}", t0, e(0), e(1), e(2));
            }
            let peak = log
                .rows
                .iter()
                .filter(|r| r.t >= tf)
                .map(|r| (r.p - r.p_set).norm())
                .fold(0.0, f64::max);
            println!(
                "{name} rotor {failed}: crashed {:?} spin {:.2} peak {:.3} m rmse(3-13 s) {:.4} m rmse(15-20 s) {:.4}\n  {line}",
                log.crashed,
                log.mean_spin(tf + 3.0, tf + 20.0),
                peak,
                log.rmse_setpoint(tf + 3.0, tf + 13.0),
                log.rmse_setpoint(tf + 15.0, tf + 20.0),
            );
            if let Some(o) = &out {
                log.write_csv(&o.join(format!("excursion_{name}_rotor{failed}.csv")))?;
            }
        }
    }
    Ok(())
}
