//! Write simulated spinning-hover logs (MCAP) for `ftq replay` / `ftq calibrate-dba`:
//!
//! ```text
//! cargo run --release -p ftq-estimator --example spin_logs -- OUT_DIR [SECONDS] [frames|events|both] [LUX] [SEED]
//! ```
//!
//! The seed (default 1, the logs of the README) drives the wobble, the sensor noise and the
//! ground texture; logs of another seed are named `..._seedN.mcap`.
//!
//! The flight is the test fixture of `tests/common` (relaxed-hover kinematics after a rotor
//! failure, > 20 rad/s, exact eq. 15 IMU through ftq-sim's IMU model, ftq-sim's range sensor,
//! frame camera and event camera over the procedural ground).
#[path = "../tests/common/mod.rs"]
mod common;

use common::{FlightSpec, spinning_flight};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map(String::as_str).unwrap_or("spin_logs"));
    let secs: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(30.0);
    let which = args.get(3).map(String::as_str).unwrap_or("both");
    let lux: f64 = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(500.0);
    let seed: u64 = args.get(5).map(|s| s.parse()).transpose()?.unwrap_or(1);
    std::fs::create_dir_all(&out)?;
    for (name, frames, events) in [("frames", true, false), ("events", false, true)] {
        if which != "both" && which != name {
            continue;
        }
        let t0 = std::time::Instant::now();
        let spec = FlightSpec {
            duration_s: secs,
            frames,
            events,
            lux,
            seed,
            ..FlightSpec::default()
        };
        let s = spinning_flight(&spec);
        let suffix = if seed == 1 {
            String::new()
        } else {
            format!("_seed{seed}")
        };
        let path = out.join(format!("spin_{name}_{lux:.0}lux_{secs:.0}s{suffix}.mcap"));
        ftq_data::write_streams(&path, &s, Default::default())?;
        println!(
            "{}: {} imu, {} range, {} images, {} event packets ({} events), {:.1} s",
            path.display(),
            s.imu.len(),
            s.range.len(),
            s.images.len(),
            s.events.len(),
            s.events.iter().map(|p| p.events.len()).sum::<usize>(),
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
