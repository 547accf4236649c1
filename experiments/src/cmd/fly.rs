//! `ftq fly`: one damaged-quadrotor flight in closed loop; also the main job (`cargo run
//! --release` with no subcommand flies the square with the event camera at 500 lux).
//!
//! Writes into `--out DIR`: `log.mcap` (every sensor message, truth, estimates, commands),
//! `summary.json`, `trajectory.csv` (truth, reference, estimate at the control rate),
//! `top_view.png` and `error.png`.

use crate::flight::{EstimatorMode, FlightOptions, FlightRecord, FlightSummary, fly};
use crate::scenarios;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use ftq_controllers::ControllerConfig;
use ftq_data::plot::{Series, plot_error_over_time, plot_top_view};
use ftq_data::traj_files::Trajectory;
use ftq_sim::scenario::CameraChoice;
use std::path::{Path, PathBuf};

/// Camera choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraArg {
    Frames,
    Events,
}

impl From<CameraArg> for CameraChoice {
    fn from(c: CameraArg) -> Self {
        match c {
            CameraArg::Frames => CameraChoice::Frames,
            CameraArg::Events => CameraChoice::Events,
        }
    }
}

/// Controller choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    Ndi,
    Lqr,
}

impl From<ControllerArg> for ControllerConfig {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Ndi => ControllerConfig::ndi(),
            ControllerArg::Lqr => ControllerConfig::lqr(),
        }
    }
}

/// How the controller follows setpoint steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReferenceArg {
    /// A 2 s sigmoid transition between setpoints (the controller's setpoint filter).
    Sigmoid,
    /// The raw step.
    Step,
}

#[derive(Debug, Clone, Args)]
pub struct FlyArgs {
    /// Built-in scenario (`hover`, `square`) or a scenario TOML file.
    #[arg(long, default_value = "square")]
    pub scenario: String,
    /// Onboard camera (default: the scenario's).
    #[arg(long, value_enum)]
    pub camera: Option<CameraArg>,
    /// Scene illuminance (lux) (default: the scenario's).
    #[arg(long)]
    pub lux: Option<f64>,
    /// Event camera: largest image motion between two samples of the simulation, px (default:
    /// the scenario's, 1 px; 2 px changes the event count by about 2 %, see ftq-sim).
    #[arg(long)]
    pub event_max_px_per_sample: Option<f64>,
    #[arg(long, value_enum, default_value = "ndi")]
    pub controller: ControllerArg,
    /// Reference through setpoint steps (RMSE is always to the stepped setpoints).
    #[arg(long, value_enum, default_value = "sigmoid")]
    pub reference: ReferenceArg,
    /// `onboard`: the paper's estimator; `truth`: the controller sees the true state.
    #[arg(long, value_enum, default_value = "onboard")]
    pub estimator: EstimatorMode,
    /// Estimator configuration (TOML; unknown keys are errors).
    #[arg(long)]
    pub estimator_config: Option<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory (default: results/fly/<scenario>-<camera>-<lux>lux).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Do not write the MCAP log.
    #[arg(long)]
    pub no_log: bool,
    /// Print one JSON object instead of the text summary.
    #[arg(long)]
    pub json: bool,
}

impl FlyArgs {
    /// The main job: the square with the event camera at 500 lux, onboard estimation. The
    /// event simulation samples at 2 px of image motion (about 0.6x real time during the
    /// 20 rad/s spin on two idle cores, against 0.45x at the default 1 px; the event count
    /// differs by about 2 %), so the ~55 s flight fits the job's 2-minute budget.
    pub fn main_job() -> Self {
        FlyArgs {
            scenario: "square".into(),
            camera: Some(CameraArg::Events),
            lux: Some(500.0),
            event_max_px_per_sample: Some(2.0),
            controller: ControllerArg::Ndi,
            reference: ReferenceArg::Sigmoid,
            estimator: EstimatorMode::Onboard,
            estimator_config: None,
            seed: None,
            out: None,
            no_log: false,
            json: false,
        }
    }
}

/// Build the flight options from the arguments.
pub fn options(a: &FlyArgs) -> Result<(FlightOptions, PathBuf)> {
    let sc = scenarios::load(&a.scenario)?;
    let mut sc = scenarios::with_overrides(sc, a.camera.map(Into::into), a.lux, a.seed)?;
    crate::exps::common::set_event_sampling(&mut sc, a.event_max_px_per_sample)?;
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("results/fly").join(format!(
            "{}-{}-{}lux",
            if sc.name.is_empty() {
                "scenario"
            } else {
                &sc.name
            },
            match sc.sensors.camera {
                CameraChoice::Frames => "frames",
                CameraChoice::Events => "events",
                CameraChoice::Both => "both",
                CameraChoice::None => "nocam",
            },
            sc.lighting.env_lux
        ))
    });
    let mut o = FlightOptions::new(sc);
    o.controller = match a.reference {
        ReferenceArg::Sigmoid => crate::flight::with_sigmoid_reference(a.controller.into()),
        ReferenceArg::Step => a.controller.into(),
    };
    o.estimator = a.estimator;
    if let Some(p) = &a.estimator_config {
        o.estimator_config = crate::cmd::replay::load_config(p)?;
    }
    if !a.no_log {
        o.log_path = Some(out.join("log.mcap"));
    }
    o.progress = !a.json;
    Ok((o, out))
}

fn trajectory(
    t: &[f64],
    p: &[nalgebra::Vector3<f64>],
    q: &[nalgebra::UnitQuaternion<f64>],
) -> Trajectory {
    let mut tr = Trajectory::default();
    for i in 0..t.len() {
        tr.push(t[i], p[i], q[i]);
    }
    tr
}

/// Write summary.json, trajectory.csv and the plots of a flight into `out`.
pub fn write_outputs(s: &FlightSummary, r: &FlightRecord, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::sweep::write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(s)?.as_bytes(),
    )?;
    let mut csv =
        String::from("t_s,x_true,y_true,z_true,x_ref,y_ref,z_ref,x_est,y_est,z_est,yaw_rate\n");
    for i in 0..r.t_s.len() {
        let (p, pr, pe) = (r.p_true[i], r.p_ref[i], r.p_est[i]);
        csv.push_str(&format!(
            "{:.3},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4}\n",
            r.t_s[i], p.x, p.y, p.z, pr.x, pr.y, pr.z, pe.x, pe.y, pe.z, r.yaw_rate[i]
        ));
    }
    crate::sweep::write_atomic(&out.join("trajectory.csv"), csv.as_bytes())?;
    if r.t_s.is_empty() {
        return Ok(());
    }
    let reference = trajectory(&r.t_s, &r.p_ref, &r.q_true);
    let truth = trajectory(&r.t_s, &r.p_true, &r.q_true);
    let est = trajectory(&r.t_s, &r.p_est, &r.q_est);
    let mut lines: Vec<(&str, &Trajectory)> = vec![("truth", &truth)];
    if s.estimator == EstimatorMode::Onboard {
        lines.push(("estimate", &est));
    }
    let title = format!(
        "{} | {} {} lux | {} | rmse {:.2} m{}",
        s.scenario,
        s.camera,
        s.env_lux,
        s.controller,
        s.rmse_m,
        if s.crashed { " | CRASHED" } else { "" }
    );
    plot_top_view(out.join("top_view.png"), &title, &reference, &lines)?;
    let err_ref: Vec<(f64, f64)> = (0..r.t_s.len())
        .map(|i| (r.t_s[i], (r.p_true[i] - r.p_ref[i]).norm()))
        .collect();
    let mut series = vec![Series::new("|p - p_ref|", err_ref)];
    if s.estimator == EstimatorMode::Onboard {
        let err_est: Vec<(f64, f64)> = (0..r.t_s.len())
            .map(|i| (r.t_s[i], (r.p_est[i] - r.p_true[i]).norm()))
            .collect();
        series.push(Series::new("|p_est - p|", err_est));
    }
    plot_error_over_time(out.join("error.png"), &title, "error (m)", &series)?;
    Ok(())
}

/// Print a human-readable summary.
pub fn print_summary(s: &FlightSummary, out: &Path) {
    println!(
        "flight `{}`: {} camera at {} lux, {} controller, {:?} estimator, seed {}",
        s.scenario, s.camera, s.env_lux, s.controller, s.estimator, s.seed
    );
    if s.crashed {
        println!(
            "  CRASHED at {:.2} s: {}",
            s.crash_t_s.unwrap_or(f64::NAN),
            s.crash_reason.as_deref().unwrap_or("?")
        );
    } else {
        println!("  flew the whole scenario ({:.1} s simulated)", s.sim_s);
    }
    println!(
        "  position RMSE to the reference after the failure transient: {:.3} m (max {:.3} m)",
        s.rmse_m, s.max_error_m
    );
    println!(
        "  estimator position error (RMSE vs truth): {:.3} m; {} VIO frames, {} tracking losses",
        s.ate_m, s.frames, s.tracking_losses
    );
    println!(
        "  mean spin rate after the failure: {:.1} rad/s",
        s.spin_rate_rad_s
    );
    println!(
        "  wall time {:.1} s ({:.2}x real time)",
        s.wall_s,
        s.sim_s / s.wall_s.max(1e-9)
    );
    if let Some(p) = &s.log_path {
        println!("  log: {p} ({} messages)", s.log_messages);
    }
    println!(
        "  outputs: {}/{{summary.json, trajectory.csv, top_view.png, error.png}}",
        out.display()
    );
}

pub fn run(a: FlyArgs) -> Result<()> {
    let (opts, out) = options(&a)?;
    let (summary, record) = fly(&opts)?;
    write_outputs(&summary, &record, &out)?;
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_summary(&summary, &out);
    }
    Ok(())
}
