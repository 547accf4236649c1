//! Paper Fig. 8: the damaged quadrotor flies the 9-setpoint square with onboard estimation,
//! once with the frame camera and once with the event camera (500 lux).

use super::common::{fly_cell, markdown_table};
use crate::flight::{EstimatorMode, FlightOptions, FlightSummary};
use crate::scenarios;
use crate::sweep::{CellResult, Experiment, write_atomic};
use anyhow::{Context, Result};
use ftq_data::plot::plot_top_view;
use ftq_data::traj_files::Trajectory;
use ftq_sim::scenario::CameraChoice;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub camera: String,
    pub seed: u64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct Fig8 {
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    #[arg(long, default_value_t = 500.0)]
    pub lux: f64,
    /// Event-camera sampling step (px per sample; default: the simulator's 1 px).
    #[arg(long)]
    pub event_max_px_per_sample: Option<f64>,
}

impl Default for Fig8 {
    fn default() -> Self {
        Fig8 {
            seeds: 1,
            lux: 500.0,
            event_max_px_per_sample: None,
        }
    }
}

fn tag(c: &Cell) -> String {
    format!("{}-seed{}", c.camera, c.seed)
}

/// Read (truth, reference) top-view trajectories back from a run's trajectory.csv.
pub fn read_trajectory_csv(path: &Path) -> Result<(Trajectory, Trajectory, Trajectory)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let (mut truth, mut reference, mut est) = (
        Trajectory::default(),
        Trajectory::default(),
        Trajectory::default(),
    );
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}: bad number", path.display(), i + 1))?;
        if v.len() < 10 {
            anyhow::bail!("{}:{}: expected 11 columns", path.display(), i + 1);
        }
        let q = UnitQuaternion::identity();
        truth.push(v[0], Vector3::new(v[1], v[2], v[3]), q);
        reference.push(v[0], Vector3::new(v[4], v[5], v[6]), q);
        est.push(v[0], Vector3::new(v[7], v[8], v[9]), q);
    }
    Ok((truth, reference, est))
}

impl Experiment for Fig8 {
    type Cell = Cell;
    type Row = FlightSummary;
    fn name(&self) -> &'static str {
        "fig8"
    }
    fn cells(&self) -> Vec<Cell> {
        let mut v = Vec::new();
        for camera in ["frames", "events"] {
            for seed in 1..=self.seeds {
                v.push(Cell {
                    camera: camera.into(),
                    seed,
                });
            }
        }
        v
    }
    fn run_cell(&self, c: &Cell, dir: &Path) -> Result<FlightSummary> {
        let cam = if c.camera == "events" {
            CameraChoice::Events
        } else {
            CameraChoice::Frames
        };
        let mut sc = scenarios::with_overrides(
            scenarios::square(),
            Some(cam),
            Some(self.lux),
            Some(c.seed),
        )?;
        super::common::set_event_sampling(&mut sc, self.event_max_px_per_sample)?;
        let mut o = FlightOptions::new(sc);
        o.estimator = EstimatorMode::Onboard;
        fly_cell(o, dir, &tag(c), false)
    }
    fn report(&self, results: &[CellResult<Cell, FlightSummary>], dir: &Path) -> Result<()> {
        let mut rows = Vec::new();
        let mut reference = None;
        let mut lines: Vec<(String, Trajectory)> = Vec::new();
        for r in results {
            let Some(s) = &r.row else { continue };
            rows.push(vec![
                r.cell.camera.clone(),
                r.cell.seed.to_string(),
                if s.crashed {
                    format!("crash ({})", s.crash_reason.clone().unwrap_or_default())
                } else {
                    "no".into()
                },
                format!("{:.2}", s.rmse_m),
                format!("{:.2}", s.ate_m),
                format!("{:.1}", s.spin_rate_rad_s),
            ]);
            let p = dir.join("runs").join(tag(&r.cell)).join("trajectory.csv");
            if let Ok((truth, refr, _)) = read_trajectory_csv(&p) {
                reference.get_or_insert(refr);
                lines.push((format!("{} seed {}", r.cell.camera, r.cell.seed), truth));
            }
        }
        let md = format!(
            "# Fig. 8: the square after the rotor failure ({} lux)\n\n{}",
            self.lux,
            markdown_table(
                &[
                    "camera",
                    "seed",
                    "crashed",
                    "RMSE to reference (m)",
                    "estimator error (m)",
                    "spin (rad/s)"
                ],
                &rows
            )
        );
        write_atomic(&dir.join("fig8.md"), md.as_bytes())?;
        if let Some(reference) = reference {
            let l: Vec<(&str, &Trajectory)> = lines.iter().map(|(n, t)| (n.as_str(), t)).collect();
            plot_top_view(
                dir.join("fig8.png"),
                "Square flight after rotor failure: frames vs events",
                &reference,
                &l,
            )?;
        }
        Ok(())
    }
}
