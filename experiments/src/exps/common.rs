//! Pieces the experiments share: one flight per cell, statistics over seeds, Markdown tables.

use crate::cmd::fly::write_outputs;
use crate::flight::{FlightOptions, FlightSummary, fly};
use anyhow::Result;
use ftq_sim::scenario::Scenario;
use std::path::Path;

/// Fly one cell and keep its outputs (summary, trajectory, plots; the log when asked) in
/// `dir/runs/<tag>/`.
pub fn fly_cell(
    mut opts: FlightOptions,
    dir: &Path,
    tag: &str,
    keep_log: bool,
) -> Result<FlightSummary> {
    let out = dir.join("runs").join(tag);
    opts.log_path = keep_log.then(|| out.join("log.mcap"));
    opts.progress = false;
    let (summary, record) = fly(&opts)?;
    write_outputs(&summary, &record, &out)?;
    Ok(summary)
}

/// Set the event camera's sampling step (largest image motion between two samples, px) when
/// asked; the scenario is validated again. The step is a numerical setting of the simulation,
/// the same at every illuminance.
pub fn set_event_sampling(sc: &mut Scenario, max_px_per_sample: Option<f64>) -> Result<()> {
    if let Some(px) = max_px_per_sample {
        sc.sensors.event_camera.max_px_per_sample = px;
        sc.validate()?;
    }
    Ok(())
}

/// Mean and (population) standard deviation; NaN for no values.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt();
    (m, s)
}

/// "0.42 +- 0.03 m (3 flights)" over the flights that did not crash, with "k/n crashed" when
/// some did; one flight is "0.42 m (1 flight)" (no spread to show).
pub fn rmse_cell(flights: &[&FlightSummary]) -> String {
    let n = flights.len();
    if n == 0 {
        return "-".into();
    }
    let crashed = flights.iter().filter(|f| f.crashed).count();
    let ok: Vec<f64> = flights
        .iter()
        .filter(|f| !f.crashed && f.rmse_m.is_finite())
        .map(|f| f.rmse_m)
        .collect();
    if ok.is_empty() {
        return format!("crash ({crashed}/{n})");
    }
    let (m, s) = mean_std(&ok);
    let value = if ok.len() == 1 {
        format!("{m:.2} m")
    } else {
        format!("{m:.2} +- {s:.2} m")
    };
    if crashed > 0 {
        format!("{value} ({crashed}/{n} crashed)")
    } else if n == 1 {
        format!("{value} (1 flight)")
    } else {
        format!("{value} ({n} flights)")
    }
}

pub use crate::sweep::{csv_table, markdown_table};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_and_stats() {
        let (m, s) = mean_std(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 1.0));
        assert!(mean_std(&[]).0.is_nan());
        let md = markdown_table(&["a", "b"], &[vec!["1".into(), "2".into()]]);
        assert_eq!(md, "| a | b |\n| --- | --- |\n| 1 | 2 |\n");
        let csv = csv_table(&["a", "b"], &[vec!["1,5".into(), "2".into()]]);
        assert_eq!(csv, "a,b\n\"1,5\",2\n");
    }

    #[test]
    fn rmse_cells_say_how_many_flights() {
        let f = |rmse_m: f64, crashed: bool| FlightSummary {
            scenario: "hover".into(),
            camera: "frames".into(),
            env_lux: 500.0,
            controller: "ndi".into(),
            estimator: crate::flight::EstimatorMode::Onboard,
            seed: 1,
            crashed,
            crash_reason: None,
            crash_t_s: None,
            rmse_m,
            max_error_m: rmse_m,
            ate_m: 0.0,
            spin_rate_rad_s: 21.0,
            sim_s: 19.0,
            wall_s: 1.0,
            frames: 1,
            tracking_losses: 0,
            exposure_ms: None,
            event_rate_per_s: None,
            log_messages: 0,
            log_path: None,
        };
        let (a, b, c) = (f(0.2, false), f(0.4, false), f(9.0, true));
        assert_eq!(rmse_cell(&[]), "-");
        assert_eq!(rmse_cell(&[&a]), "0.20 m (1 flight)");
        assert_eq!(rmse_cell(&[&a, &b]), "0.30 +- 0.10 m (2 flights)");
        assert_eq!(rmse_cell(&[&a, &c]), "0.20 m (1/2 crashed)");
        assert_eq!(rmse_cell(&[&c, &c]), "crash (2/2)");
    }
}
