//! The `ftq` command-line interface. Each subcommand lives in its own module under `cmd/`;
//! this file only declares them and dispatches.

use anyhow::Result;
use clap::{Parser, Subcommand};

/// ftq: state estimation and control of a quadrotor that has lost a rotor.
#[derive(Debug, Parser)]
#[command(name = "ftq", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly a damaged quadrotor in closed loop (simulator, onboard estimator, controller).
    Fly(crate::cmd::fly::FlyArgs),
    /// Fly a scenario on the true state and write its log (sensors + ground truth) as MCAP.
    Record(crate::cmd::record::RecordArgs),
    /// Merge the per-cell results of a sweep directory into its tables and plots.
    Report(crate::cmd::report::ReportArgs),
    /// Predict the state at t1 from EuRoC ground truth at t0 by IMU preintegration.
    ImuPredict(crate::cmd::imu_predict::ImuPredictArgs),
    /// FAST-9 corners of an 8-bit gray image (OpenCV-compatible).
    Features(crate::cmd::features::FeaturesArgs),
    /// Pyramidal Lucas-Kanade tracking of points between two images (OpenCV-compatible).
    Track(crate::cmd::track::TrackArgs),
    /// Trajectory errors (ATE, RPE) of an estimate against ground truth, as evo / rpg compute them.
    Eval(crate::cmd::eval::EvalArgs),
    /// Replay a log through the onboard estimator and report ATE, yaw error, tracking losses.
    Replay(crate::cmd::replay::ReplayArgs),
    /// Least-squares IMU displacement d_ba (paper eq. 15) from a flight log.
    CalibrateDba(crate::cmd::calibrate_dba::CalibrateDbaArgs),
    /// Solve a g2o pose graph (SE2 / SE3) with ftq-solver and print a summary.
    G2o(crate::cmd::g2o::G2oArgs),
    /// Solve a NIST StRD nonlinear regression problem; LRE of parameters and RSS.
    Nist(crate::cmd::nist::NistArgs),
    /// Simulator fidelity report (Markdown): spin after failure, blur, event sampling, lux table.
    SimCheck(crate::cmd::sim_check::SimCheckArgs),
}

/// Parse the process arguments and run the chosen subcommand (the main job when none is given).
pub fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        None => main_job(),
        Some(cmd) => match cmd {
            Command::Fly(a) => crate::cmd::fly::run(a),
            Command::Record(a) => crate::cmd::record::run(a),
            Command::Report(a) => crate::cmd::report::run(a),
            Command::ImuPredict(a) => crate::cmd::imu_predict::run(a),
            Command::Features(a) => crate::cmd::features::run(a),
            Command::Track(a) => crate::cmd::track::run(a),
            Command::Eval(a) => crate::cmd::eval::run(a),
            Command::Replay(a) => crate::cmd::replay::run(a),
            Command::CalibrateDba(a) => crate::cmd::calibrate_dba::run(a),
            Command::G2o(a) => crate::cmd::g2o::run(a),
            Command::Nist(a) => crate::cmd::nist::run(a),
            Command::SimCheck(a) => crate::cmd::sim_check::run(a),
        },
    }
}

/// The main job (`cargo run --release`): the paper's Fig. 8 flight, a damaged quadrotor flying
/// the 9-setpoint square with the event camera at 500 lux and onboard state estimation (the
/// frame camera: `ftq fly --camera frames`).
fn main_job() -> Result<()> {
    println!(
        "ftq main job: take off on four rotors, initialize VIO in hover, lose rotor 2 at {} s, \
         fly the 9-setpoint square; event camera at 500 lux, NDI, onboard estimation \
         (other runs: `ftq fly --help`, `ftq --help`)",
        crate::scenarios::FAILURE_T_S
    );
    let start = std::time::Instant::now();
    crate::cmd::fly::run(crate::cmd::fly::FlyArgs::main_job())?;
    let wall = start.elapsed().as_secs_f64();
    if wall > 120.0 {
        println!(
            "note: the main job took {wall:.0} s, more than its 2-minute budget on this machine"
        );
    }
    Ok(())
}
