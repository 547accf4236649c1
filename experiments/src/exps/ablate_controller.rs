//! Controller ablation: NDI vs LQR, exact vs QP allocation, on the true state, in the hover, the
//! square and a large setpoint step that saturates the rotors.

use super::common::{fly_cell, markdown_table, rmse_cell};
use crate::flight::{EstimatorMode, FlightOptions, FlightSummary};
use crate::scenarios;
use crate::sweep::{CellResult, Experiment, write_atomic};
use anyhow::Result;
use ftq_controllers::ControllerConfig;
use ftq_controllers::allocation::AllocationMethod;
use ftq_sim::scenario::{CameraChoice, Scenario, Setpoint};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub controller: String,
    pub allocation: String,
    pub scenario: String,
    pub seed: u64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct AblateController {
    #[arg(long, default_value_t = 2)]
    pub seeds: u64,
}

impl Default for AblateController {
    fn default() -> Self {
        AblateController { seeds: 2 }
    }
}

/// Hover, fail, then a 2.5 m diagonal step with a 0.5 m climb at once (no reference smoothing;
/// under the 3 m error that counts as a crash).
pub fn step_scenario() -> Scenario {
    let mut sc = scenarios::hover(20.0);
    sc.name = "step".into();
    // After the spin-up excursion has settled (about 10 s with the paper's position gains).
    let t0 = scenarios::FAILURE_T_S + 10.0;
    sc.setpoints = vec![Setpoint {
        t_s: t0,
        position: [2.0, 1.5, scenarios::HOVER_HEIGHT_M + 0.5],
    }];
    sc
}

fn controller(c: &Cell) -> ControllerConfig {
    let mut cfg = if c.controller == "lqr" {
        ControllerConfig::lqr()
    } else {
        ControllerConfig::ndi()
    };
    if c.allocation == "exact" {
        cfg.common_mut().allocation = AllocationMethod::Exact;
    }
    // The step scenario tests saturation: its setpoint is taken raw.
    if c.scenario == "step" {
        cfg
    } else {
        crate::flight::with_sigmoid_reference(cfg)
    }
}

impl Experiment for AblateController {
    type Cell = Cell;
    type Row = FlightSummary;
    fn name(&self) -> &'static str {
        "ablate_controller"
    }
    fn cells(&self) -> Vec<Cell> {
        let mut v = Vec::new();
        for scenario in ["hover", "square", "step"] {
            for controller in ["ndi", "lqr"] {
                for allocation in ["exact", "qp"] {
                    for seed in 1..=self.seeds {
                        v.push(Cell {
                            controller: controller.into(),
                            allocation: allocation.into(),
                            scenario: scenario.into(),
                            seed,
                        });
                    }
                }
            }
        }
        v
    }
    fn run_cell(&self, c: &Cell, dir: &Path) -> Result<FlightSummary> {
        let sc = match c.scenario.as_str() {
            "step" => step_scenario(),
            other => scenarios::load(other)?,
        };
        let sc = scenarios::with_overrides(sc, Some(CameraChoice::None), None, Some(c.seed))?;
        let mut o = FlightOptions::new(sc);
        o.estimator = EstimatorMode::Truth;
        o.controller = controller(c);
        fly_cell(
            o,
            dir,
            &format!(
                "{}-{}-{}-seed{}",
                c.scenario, c.controller, c.allocation, c.seed
            ),
            false,
        )
    }
    fn report(&self, results: &[CellResult<Cell, FlightSummary>], dir: &Path) -> Result<()> {
        let mut rows = Vec::new();
        for scenario in ["hover", "square", "step"] {
            for controller in ["ndi", "lqr"] {
                let mut row = vec![scenario.to_string(), controller.to_string()];
                for allocation in ["exact", "qp"] {
                    let f: Vec<&FlightSummary> = results
                        .iter()
                        .filter(|r| {
                            r.cell.scenario == scenario
                                && r.cell.controller == controller
                                && r.cell.allocation == allocation
                        })
                        .filter_map(|r| r.row.as_ref())
                        .collect();
                    row.push(rmse_cell(&f));
                    let spin: Vec<f64> = f.iter().map(|s| s.spin_rate_rad_s).collect();
                    row.push(format!("{:.1}", super::common::mean_std(&spin).0));
                }
                rows.push(row);
            }
        }
        let md = format!(
            "# Controller ablation (true state, position RMSE after the failure transient)\n\n{}",
            markdown_table(
                &[
                    "scenario",
                    "controller",
                    "exact allocation: RMSE",
                    "exact: spin (rad/s)",
                    "QP allocation: RMSE",
                    "QP: spin (rad/s)"
                ],
                &rows
            )
        );
        write_atomic(&dir.join("ablate_controller.md"), md.as_bytes())
    }
}
