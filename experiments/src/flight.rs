//! The closed-loop flight: simulator -> sensors -> estimator -> controller -> simulator.
//!
//! ```text
//! every control period (200 Hz):
//!   messages = sim.step(last command, t + dt)        sensors, ground truth, failure notice
//!   each message -> log (MCAP), -> estimator         (onboard mode)
//!   estimate = estimator.estimate_at(t) | truth      (truth mode: the controller sees the plant)
//!   command  = controller.update(t, estimate, reference(t))
//! ```
//!
//! Take-off is flown on the true state (the paper's vehicle took off under external
//! positioning); the onboard estimator is initialized in hover at [`FlightOptions::onboard_from_s`]
//! with the true pose (which defines its world frame), and from then on, through the rotor
//! failure and every metric window, the controller sees only the onboard estimate.
//!
//! The failed rotor is declared to the controller when the simulator reports the failure (the
//! scenario's knowledge, as in the paper). The flight ends at the scenario's duration or at a
//! crash: position error to the reference the controller tracks above [`FlightOptions::crash_error_m`] (3 m), altitude
//! below 0.1 m once airborne, tilt above 80 degrees, or a ground impact reported by the
//! simulator. Metrics are computed on the truth the simulator logs:
//!
//! - `rmse_m`: RMSE of the true position to the reference after the failure transient
//!   (`transient_s` after the failure; without a failure, after the take-off);
//! - `ate_m`: RMSE of the estimated position against truth (no alignment: the estimator's world
//!   is the simulator's, fixed at its initialization), from the estimator's start to the end;
//! - `spin_rate_rad_s`: mean |r| (body yaw rate) after the transient.

use anyhow::{Context, Result, bail};
use ftq_controllers::{Controller, ControllerConfig, Reference};
use ftq_core::msg::{GroundTruth, RotorCommand, SensorMsg, StateEstimate};
use ftq_core::time::{Nanos, ns_to_s, s_to_ns};
use ftq_data::mcap_writer::{LogOptions, LogWriter};
use ftq_estimator::{Estimator, EstimatorConfig, FrontendKind};
use ftq_sim::scenario::{CameraChoice, Scenario};
use ftq_sim::simulator::Simulator;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

/// Where the controller's state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorMode {
    /// The onboard estimator (IMU, range, camera): the paper's setting.
    Onboard,
    /// The simulator's true state (controller studies).
    Truth,
}

/// Everything a flight needs.
#[derive(Debug, Clone)]
pub struct FlightOptions {
    pub scenario: Scenario,
    pub controller: ControllerConfig,
    pub estimator: EstimatorMode,
    pub estimator_config: EstimatorConfig,
    /// Write every message (sensors, truth, estimates, commands) to this MCAP file.
    pub log_path: Option<PathBuf>,
    /// Control rate (Hz).
    pub control_rate_hz: f64,
    /// Time after the failure excluded from `rmse_m` and `spin_rate_rad_s` (s).
    pub transient_s: f64,
    /// Position error to the reference that counts as a crash (m).
    pub crash_error_m: f64,
    /// Show a progress bar over simulated time.
    pub progress: bool,
    /// Time at which the onboard estimator starts (initialized in hover) and takes over the
    /// controller's state (s); `None`: one second after the take-off ramp (or 0 without one).
    pub onboard_from_s: Option<f64>,
    /// Keep the IMU samples and ground truth in the [`FlightRecord`] (for offline filters).
    pub capture_imu: bool,
}

/// `cfg` with the controller's sigmoid setpoint filter on (default duration and steepness):
/// a setpoint step becomes a smooth 2 s transition of the reference the controller tracks. The
/// flight's `rmse_m` is still measured against the stepped setpoints.
pub fn with_sigmoid_reference(mut cfg: ControllerConfig) -> ControllerConfig {
    cfg.common_mut().setpoint_filter = Some(Default::default());
    cfg
}

impl FlightOptions {
    /// Defaults around a scenario: NDI with the sigmoid setpoint filter, onboard estimation,
    /// 200 Hz, 3 s transient.
    pub fn new(scenario: Scenario) -> Self {
        FlightOptions {
            scenario,
            controller: with_sigmoid_reference(ControllerConfig::ndi()),
            estimator: EstimatorMode::Onboard,
            estimator_config: EstimatorConfig::default(),
            log_path: None,
            control_rate_hz: 200.0,
            transient_s: 3.0,
            crash_error_m: 3.0,
            progress: false,
            capture_imu: false,
            onboard_from_s: None,
        }
    }
}

/// The printed / JSON summary of a flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightSummary {
    pub scenario: String,
    pub camera: String,
    pub env_lux: f64,
    pub controller: String,
    pub estimator: EstimatorMode,
    pub seed: u64,
    pub crashed: bool,
    /// Why the flight ended early, when it did.
    pub crash_reason: Option<String>,
    pub crash_t_s: Option<f64>,
    /// Position RMSE to the reference after the failure transient (m); NaN when no sample.
    #[serde(with = "crate::serde_nan")]
    pub rmse_m: f64,
    /// Largest position error to the reference after the transient (m).
    #[serde(with = "crate::serde_nan")]
    pub max_error_m: f64,
    /// Estimator position RMSE against truth (m); 0 in truth mode.
    #[serde(with = "crate::serde_nan")]
    pub ate_m: f64,
    /// Mean |yaw rate| after the failure transient (rad/s).
    #[serde(with = "crate::serde_nan")]
    pub spin_rate_rad_s: f64,
    /// Simulated time flown (s).
    #[serde(with = "crate::serde_nan")]
    pub sim_s: f64,
    /// Wall-clock time (s).
    #[serde(with = "crate::serde_nan")]
    pub wall_s: f64,
    /// Camera frames (or event frames) the VIO processed.
    pub frames: u64,
    pub tracking_losses: u64,
    /// Mean exposure time of the frames (ms), when frames were simulated.
    pub exposure_ms: Option<f64>,
    /// Mean event rate (events/s), when events were simulated.
    pub event_rate_per_s: Option<f64>,
    /// Messages written to the log.
    pub log_messages: u64,
    pub log_path: Option<String>,
}

/// Time series of a flight, at the control rate, for plots and tables.
#[derive(Debug, Clone, Default)]
pub struct FlightRecord {
    pub t_s: Vec<f64>,
    pub p_true: Vec<Vector3<f64>>,
    pub p_ref: Vec<Vector3<f64>>,
    pub p_est: Vec<Vector3<f64>>,
    pub q_true: Vec<nalgebra::UnitQuaternion<f64>>,
    pub q_est: Vec<nalgebra::UnitQuaternion<f64>>,
    pub yaw_rate: Vec<f64>,
    /// Failure time (s), when a rotor failed.
    pub failure_s: Option<f64>,
    /// IMU samples and ground truth as simulated (only with [`FlightOptions::capture_imu`]).
    pub imu: Vec<ftq_core::msg::ImuSample>,
    pub ground_truth: Vec<GroundTruth>,
}

fn truth_estimate(gt: &GroundTruth) -> StateEstimate {
    StateEstimate {
        t_ns: gt.t_ns,
        p_BinW: gt.p_BinW,
        q_WB: gt.q_WB,
        v_BinW: gt.v_BinW,
        omega_B: gt.omega_B,
    }
}

fn tilt_deg(gt: &GroundTruth) -> f64 {
    let z_w = gt.q_WB * Vector3::z();
    z_w.z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Fly one scenario in closed loop.
pub fn fly(opts: &FlightOptions) -> Result<(FlightSummary, FlightRecord)> {
    let sc = &opts.scenario;
    sc.validate().context("scenario")?;
    if !(opts.control_rate_hz.is_finite() && opts.control_rate_hz > 0.0) {
        bail!("control rate must be > 0 Hz, got {}", opts.control_rate_hz);
    }
    let wall = Instant::now();
    let mut sim = Simulator::new(sc).context("building the simulator")?;
    let vehicle = sc.dynamics.vehicle.clone();
    let mut controller: Box<dyn Controller> =
        ftq_controllers::build(&opts.controller, &vehicle).context("building the controller")?;

    let mut estimator = match opts.estimator {
        EstimatorMode::Truth => None,
        EstimatorMode::Onboard => Some(build_estimator(opts, &sim)?),
    };

    let mut log = match &opts.log_path {
        Some(p) => {
            if let Some(parent) = p.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("creating {}", parent.display()))?;
            }
            let mut w = LogWriter::create(p, LogOptions::default())
                .with_context(|| format!("creating log {}", p.display()))?;
            if let Some(c) = sim.camera_info() {
                w.set_camera(0, &c)?;
            }
            if let Some(c) = sim.event_camera_info() {
                w.set_event_camera(0, &c)?;
            }
            w.set_range_mount(0, &opts.scenario.sensors.range.p_SinB.into())?;
            Some(w)
        }
        None => None,
    };

    let dt_ns = s_to_ns(1.0 / opts.control_rate_hz).max(1);
    let end_ns = s_to_ns(sc.duration_s);
    let failure_s = sc.failure.as_ref().map(|f| f.time_s);
    let metric_start_s = match (failure_s, &sc.takeoff) {
        (Some(tf), _) => tf + opts.transient_s,
        (None, Some(t)) => t.duration_s + opts.transient_s,
        (None, None) => opts.transient_s,
    };

    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(end_ns.max(0) as u64 / 1_000_000);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "flight [{elapsed_precise}] {bar:30} {pos}/{len} ms sim {msg}",
            )
            .expect("static template"),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let mut record = FlightRecord {
        failure_s,
        ..FlightRecord::default()
    };
    let mut last_gt: GroundTruth = sim.quadrotor().ground_truth(0);
    let mut cmd = [vehicle.mass * ftq_core::vehicle::G0 / 4.0; 4];
    if !sc.start.hovering {
        cmd = [0.0; 4];
    }
    let mut crash: Option<(f64, String)> = None;
    let mut airborne = sc.start.hovering;
    let (mut se_ref, mut n_ref, mut max_err) = (0.0, 0usize, 0.0f64);
    let (mut se_est, mut n_est) = (0.0, 0usize);
    let (mut spin_sum, mut n_spin) = (0.0, 0usize);
    let mut t_ns: Nanos = 0;
    let onboard_from_ns = s_to_ns(
        opts.onboard_from_s
            .unwrap_or_else(|| sc.takeoff.as_ref().map_or(0.0, |t| t.duration_s + 1.0)),
    );
    let mut estimator_started = false;
    let (mut exposure_sum, mut n_images, mut n_events) = (0.0, 0usize, 0usize);

    while t_ns < end_ns {
        let next = (t_ns + dt_ns).min(end_ns);
        let msgs = sim
            .step(&cmd, next)
            .with_context(|| format!("simulator step at t = {:.3} s", ns_to_s(t_ns)))?;
        for m in &msgs {
            if let Some(w) = log.as_mut() {
                w.write(m).context("writing the log")?;
            }
            match m {
                SensorMsg::GroundTruth(gt) => {
                    last_gt = *gt;
                    if opts.capture_imu {
                        record.ground_truth.push(*gt);
                    }
                }
                SensorMsg::Imu(s) if opts.capture_imu => record.imu.push(*s),
                SensorMsg::Image(im) => {
                    exposure_sum += im.exposure_s;
                    n_images += 1;
                }
                SensorMsg::Events(p) => n_events += p.events.len(),
                SensorMsg::Failure(f) => {
                    controller
                        .set_failed_rotor(f.rotor as usize, ns_to_s(f.t_ns))
                        .context("declaring the failed rotor")?;
                }
                _ => {}
            }
            if !estimator_started && m.t_ns() >= onboard_from_ns {
                if let Some(e) = estimator.as_mut() {
                    e.initialize(&truth_estimate(&last_gt));
                }
                estimator_started = true;
            }
            if let Some(e) = estimator.as_mut().filter(|_| estimator_started) {
                // A bad message is reported by the estimator and skipped; the flight goes on.
                if let Err(err) = e.push(m) {
                    eprintln!("estimator: {err} (message at {} ns skipped)", m.t_ns());
                }
            }
        }
        t_ns = next;
        let t_s = ns_to_s(t_ns);

        let onboard = estimator
            .as_ref()
            .filter(|e| estimator_started && e.is_ready());
        let est = match onboard {
            Some(e) => e.estimate_at(t_ns),
            // Truth mode, the take-off, and the first samples after the estimator's start.
            None => truth_estimate(&last_gt),
        };
        let reference = reference_at(sc, t_s);
        let p_ref = reference.p;
        let out = controller.update(t_s, &est, &reference);
        if let Some(err) = &out.error {
            eprintln!("controller at t = {t_s:.3} s: {err}");
        }
        cmd = out.thrust;
        if let Some(w) = log.as_mut() {
            if onboard.is_some() {
                w.write(&SensorMsg::Estimate(est))
                    .context("writing the log")?;
            }
            w.write(&SensorMsg::Command(RotorCommand { t_ns, thrust: cmd }))
                .context("writing the log")?;
        }

        // Metrics and crash checks on the truth: the RMSE is to the scenario's (stepped)
        // setpoints, the crash check to the reference the controller tracks (its sigmoid
        // transition through a step, when the filter is on), so that a setpoint step longer
        // than the crash distance is not a crash by itself.
        let p = last_gt.p_BinW;
        let err = (p - p_ref).norm();
        let p_tracked = out.diagnostics.p_ref;
        let tracking_err = if p_tracked.iter().all(|v| v.is_finite()) {
            (p - p_tracked).norm()
        } else {
            err
        };
        if p.z > 0.3 {
            airborne = true;
        }
        record.t_s.push(t_s);
        record.p_true.push(p);
        record.p_ref.push(p_ref);
        record.p_est.push(est.p_BinW);
        record.q_true.push(last_gt.q_WB);
        record.q_est.push(est.q_WB);
        record.yaw_rate.push(last_gt.omega_B.z);
        if t_s >= metric_start_s {
            se_ref += err * err;
            n_ref += 1;
            max_err = max_err.max(err);
            spin_sum += last_gt.omega_B.z.abs();
            n_spin += 1;
        }
        if onboard.is_some() {
            se_est += (est.p_BinW - p).norm_squared();
            n_est += 1;
        }
        let reason = if let Some(tc) = sim.crashed() {
            Some(format!("ground impact at {:.2} s", ns_to_s(tc)))
        } else if tracking_err > opts.crash_error_m {
            Some(format!(
                "position error {tracking_err:.2} m > {} m",
                opts.crash_error_m
            ))
        } else if airborne && p.z < 0.1 {
            Some(format!("altitude {:.2} m < 0.1 m", p.z))
        } else if tilt_deg(&last_gt) > 80.0 {
            Some(format!("tilt {:.0} deg > 80 deg", tilt_deg(&last_gt)))
        } else {
            None
        };
        if let Some(r) = reason {
            crash = Some((t_s, r));
            break;
        }
        bar.set_position(t_ns as u64 / 1_000_000);
    }
    bar.finish_and_clear();

    let log_messages = log.as_ref().map(|w| w.message_count()).unwrap_or(0);
    if let Some(w) = log.take() {
        w.finish().context("closing the log")?;
    }
    let (frames, tracking_losses) = estimator
        .as_ref()
        .map(|e| {
            let s = e.stats();
            let frames = e.vio_timings().map(|t| t.frames).unwrap_or(s.frames);
            (frames, s.tracking_losses)
        })
        .unwrap_or((0, 0));
    let summary = FlightSummary {
        scenario: sc.name.clone(),
        camera: camera_name(sc.sensors.camera).to_string(),
        env_lux: sc.lighting.env_lux,
        controller: controller.name().to_string(),
        estimator: opts.estimator,
        seed: sc.seed,
        crashed: crash.is_some(),
        crash_reason: crash.as_ref().map(|c| c.1.clone()),
        crash_t_s: crash.as_ref().map(|c| c.0),
        rmse_m: if n_ref > 0 {
            (se_ref / n_ref as f64).sqrt()
        } else {
            f64::NAN
        },
        max_error_m: max_err,
        ate_m: if n_est > 0 {
            (se_est / n_est as f64).sqrt()
        } else {
            0.0
        },
        spin_rate_rad_s: if n_spin > 0 {
            spin_sum / n_spin as f64
        } else {
            0.0
        },
        sim_s: ns_to_s(t_ns),
        wall_s: wall.elapsed().as_secs_f64(),
        frames,
        tracking_losses,
        exposure_ms: (n_images > 0).then(|| 1e3 * exposure_sum / n_images as f64),
        event_rate_per_s: sc
            .sensors
            .camera
            .events()
            .then(|| n_events as f64 / ns_to_s(t_ns).max(1e-9)),
        log_messages,
        log_path: opts.log_path.as_ref().map(|p| p.display().to_string()),
    };
    Ok((summary, record))
}

/// The reference at `t_s`: the scenario's setpoint, with the take-off ramp's velocity as
/// feed-forward while the ramp is the active setpoint (setpoint steps get no feed-forward).
pub fn reference_at(sc: &Scenario, t_s: f64) -> Reference {
    let mut r = Reference::hover(sc.setpoint_at(t_s));
    if let Some(to) = &sc.takeoff {
        let ramp_active = t_s < to.duration_s && !sc.setpoints.iter().any(|s| s.t_s <= t_s);
        if ramp_active {
            r.v.z = (to.height_m - sc.start_position().z) / to.duration_s;
        }
    }
    r
}

fn camera_name(c: CameraChoice) -> &'static str {
    match c {
        CameraChoice::Frames => "frames",
        CameraChoice::Events => "events",
        CameraChoice::Both => "both",
        CameraChoice::None => "none",
    }
}

fn build_estimator(opts: &FlightOptions, sim: &Simulator) -> Result<Estimator> {
    let mut cfg = opts.estimator_config.clone();
    let camera = opts.scenario.sensors.camera;
    cfg.vio.frontend = if camera.events() && !camera.frames() {
        FrontendKind::Events
    } else {
        FrontendKind::Frames
    };
    if camera == CameraChoice::None {
        cfg.vio.enabled = false;
    }
    // The range sensor's mount is a known extrinsic of the vehicle (like T_BC): the estimator
    // uses the simulated one, so the height filter and the range factor see the sensor where it
    // is (3 cm below the c.g. by default) rather than at the c.g.
    cfg.height.p_rinb = opts.scenario.sensors.range.p_SinB;
    ftq_estimator::build_estimator_for(
        &cfg,
        sim.camera_info().as_ref(),
        sim.event_camera_info().as_ref(),
    )
    .context("building the estimator")
}
