//! Paper Table I: closed-loop hover of the damaged quadrotor with onboard estimation, frame
//! camera vs event camera, at 500 / 100 / 50 / 10 / 1 lux.
//!
//! Protocol (the paper's): take off, hover, lose a rotor, hold the hover point; position RMSE to
//! the setpoint after the failure transient, N seeds per cell. The frame camera's exposure is
//! chosen by the simulated camera's auto-exposure (capped at 12 ms) from the light it receives;
//! the event front-end accumulates 15000 events per frame in bright light and 6000 in the dark,
//! as the paper configured it (a front-end setting of the protocol, listed in the table). Nothing
//! else depends on the lux value: whether a cell flies comes out of the sensor physics.

use super::common::{csv_table, fly_cell, markdown_table, mean_std, rmse_cell, set_event_sampling};
use crate::flight::{EstimatorMode, FlightOptions, FlightSummary};
use crate::scenarios;
use crate::sweep::{CellResult, Experiment, write_atomic};
use anyhow::Result;
use ftq_data::plot::{Series, plot_lines};
use ftq_sim::scenario::CameraChoice;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Scene illuminances of Table I (lux).
pub const LUX: [f64; 5] = [500.0, 100.0, 50.0, 10.0, 1.0];

/// One row of the paper's Table I: (env lux, cam lux, frame exposure ms, frames RMSE m
/// (None = crash), events per frame, events RMSE m).
pub type PaperRow = (f64, f64, f64, Option<f64>, usize, Option<f64>);

/// The paper's Table I.
pub const PAPER: [PaperRow; 5] = [
    (500.0, 71.5, 2.0, Some(0.50), 15000, Some(0.48)),
    (100.0, 18.0, 8.0, Some(0.93), 15000, Some(0.42)),
    (50.0, 7.3, 12.0, None, 6000, Some(0.58)),
    (10.0, 2.3, 12.0, None, 6000, Some(0.89)),
    (1.0, 0.2, 12.0, None, 6000, None),
];

/// The paper's events-per-frame setting at a given scene illuminance (protocol, Table I).
pub fn paper_events_per_frame(env_lux: f64) -> usize {
    PAPER
        .iter()
        .find(|r| (r.0 - env_lux).abs() < 1e-9)
        .map(|r| r.4)
        .unwrap_or(15000)
}

/// One cell: camera, illuminance, seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub camera: String,
    pub env_lux: f64,
    pub seed: u64,
    pub events_per_frame: usize,
}

/// The Table I sweep.
#[derive(Debug, Clone, clap::Args)]
pub struct Table1 {
    /// Seeds per cell.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Hover time after the failure transient (s).
    #[arg(long, default_value_t = 20.0)]
    pub hold_s: f64,
    /// Keep the MCAP log of every cell.
    #[arg(long)]
    pub keep_logs: bool,
    /// Event-camera sampling: largest image motion between two samples (px). Default: the
    /// simulator's (1 px). 2 px halves the event simulation's cost and changes the event count
    /// by about 2 % (`ftq sim-check`); it is the same at every illuminance.
    #[arg(long)]
    pub event_max_px_per_sample: Option<f64>,
    /// Estimator configuration for every flight (TOML or JSON; unknown keys are errors), e.g.
    /// `[vio] backend = "smoother"`; the cell's events per frame still apply.
    #[arg(long)]
    pub estimator_config: Option<std::path::PathBuf>,
}

impl Default for Table1 {
    fn default() -> Self {
        Table1 {
            seeds: 3,
            hold_s: 20.0,
            keep_logs: false,
            event_max_px_per_sample: None,
            estimator_config: None,
        }
    }
}

impl Experiment for Table1 {
    type Cell = Cell;
    type Row = FlightSummary;

    fn name(&self) -> &'static str {
        "table1"
    }

    fn cells(&self) -> Vec<Cell> {
        let mut v = Vec::new();
        for camera in ["frames", "events"] {
            for lux in LUX {
                for seed in 1..=self.seeds {
                    v.push(Cell {
                        camera: camera.into(),
                        env_lux: lux,
                        seed,
                        events_per_frame: paper_events_per_frame(lux),
                    });
                }
            }
        }
        v
    }

    fn run_cell(&self, c: &Cell, dir: &Path) -> Result<FlightSummary> {
        let camera = if c.camera == "events" {
            CameraChoice::Events
        } else {
            CameraChoice::Frames
        };
        let mut sc = scenarios::with_overrides(
            scenarios::hover(self.hold_s),
            Some(camera),
            Some(c.env_lux),
            Some(c.seed),
        )?;
        set_event_sampling(&mut sc, self.event_max_px_per_sample)?;
        let mut o = FlightOptions::new(sc);
        o.estimator = EstimatorMode::Onboard;
        if let Some(p) = &self.estimator_config {
            o.estimator_config = crate::cmd::replay::load_config(p)?;
        }
        o.estimator_config.vio.events_per_frame = c.events_per_frame;
        fly_cell(
            o,
            dir,
            &format!("{}-{}lux-seed{}", c.camera, c.env_lux, c.seed),
            self.keep_logs,
        )
    }

    fn report(&self, results: &[CellResult<Cell, FlightSummary>], dir: &Path) -> Result<()> {
        let pick = |camera: &str, lux: f64| -> Vec<&FlightSummary> {
            results
                .iter()
                .filter(|r| r.cell.camera == camera && (r.cell.env_lux - lux).abs() < 1e-9)
                .filter_map(|r| r.row.as_ref())
                .collect()
        };
        let paper_rmse = |x: Option<f64>| x.map_or("crash".to_string(), |v| format!("{v:.2} m"));
        let header = [
            "env lux",
            "cam lux (paper)",
            "frame exposure: paper / ours",
            "frames RMSE: paper",
            "frames RMSE: ours",
            "frames estimator error",
            "events per frame",
            "events RMSE: paper",
            "events RMSE: ours",
            "events estimator error",
        ];
        // Estimator position error against truth (RMSE over the flight, up to a crash).
        let ate = |v: &[&FlightSummary]| {
            let a: Vec<f64> = v
                .iter()
                .map(|s| s.ate_m)
                .filter(|x| x.is_finite())
                .collect();
            if a.is_empty() {
                "-".to_string()
            } else {
                format!("{:.2} m", mean_std(&a).0)
            }
        };
        let mut rows = Vec::new();
        let mut frames_curve = Vec::new();
        let mut events_curve = Vec::new();
        for (lux, cam_lux, exp_ms, fr, epf, ev) in PAPER {
            let f = pick("frames", lux);
            let e = pick("events", lux);
            let exp: Vec<f64> = f.iter().filter_map(|s| s.exposure_ms).collect();
            let ours_exp = if exp.is_empty() {
                "-".to_string()
            } else {
                format!("{:.1} ms", mean_std(&exp).0)
            };
            rows.push(vec![
                format!("{lux}"),
                format!("{cam_lux}"),
                format!("{exp_ms} ms / {ours_exp}"),
                paper_rmse(fr),
                rmse_cell(&f),
                ate(&f),
                format!("{epf}"),
                paper_rmse(ev),
                rmse_cell(&e),
                ate(&e),
            ]);
            let flown = |v: &[&FlightSummary]| {
                let ok: Vec<f64> = v.iter().filter(|s| !s.crashed).map(|s| s.rmse_m).collect();
                (!ok.is_empty()).then(|| mean_std(&ok).0)
            };
            if let Some(m) = flown(&f) {
                frames_curve.push((lux.log10(), m));
            }
            if let Some(m) = flown(&e) {
                events_curve.push((lux.log10(), m));
            }
        }
        // Flights per (camera, lux) cell: "2" or "1-2" when cells differ.
        let counts: Vec<usize> = ["frames", "events"]
            .iter()
            .flat_map(|cam| LUX.iter().map(move |&lux| pick(cam, lux).len()))
            .filter(|&n| n > 0)
            .collect();
        let (lo, hi) = (
            counts.iter().copied().min().unwrap_or(0),
            counts.iter().copied().max().unwrap_or(0),
        );
        let n_seeds = if lo == hi {
            format!("{hi}")
        } else {
            format!("{lo}-{hi}")
        };
        let md = format!(
            "# Table I: hover RMSE after the rotor failure (ours vs paper)\n\n\
             {n_seeds} seed(s) per cell, mean +- std over the flights that did not crash; a crash is a \
             position error above 3 m, altitude below 0.1 m or tilt above 80 deg. Hover held {:.0} s \
             after the 3 s failure transient; event-camera sampling {}.\n\n{}",
            self.hold_s,
            self.event_max_px_per_sample
                .map_or("at the simulator's default".to_string(), |p| format!(
                    "at {p} px per sample"
                )),
            markdown_table(&header, &rows)
        );
        write_atomic(&dir.join("table1.md"), md.as_bytes())?;
        write_atomic(
            &dir.join("table1.csv"),
            csv_table(&header, &rows).as_bytes(),
        )?;
        let mut series = Vec::new();
        if !frames_curve.is_empty() {
            series.push(Series::new("frames (ours)", frames_curve));
        }
        if !events_curve.is_empty() {
            series.push(Series::new("events (ours)", events_curve));
        }
        let paper_pts = |k: usize| -> Vec<(f64, f64)> {
            PAPER
                .iter()
                .filter_map(|r| {
                    let v = if k == 0 { r.3 } else { r.5 };
                    v.map(|x| (r.0.log10(), x))
                })
                .collect()
        };
        series.push(Series::new("frames (paper)", paper_pts(0)));
        series.push(Series::new("events (paper)", paper_pts(1)));
        plot_lines(
            dir.join("table1.png"),
            "Hover RMSE after rotor failure vs illuminance (missing = crash)",
            "log10(env lux)",
            "RMSE (m)",
            &series,
        )?;
        Ok(())
    }
}
