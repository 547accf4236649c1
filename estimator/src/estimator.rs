//! [`Estimator`]: the fused 200 Hz state estimate (paper Fig. 2), one API for replay and the
//! closed loop.
//!
//! Per IMU sample: the complementary filter updates the attitude ([`crate::cf`]); the lever-arm
//! corrected specific force at the c.g. is rotated into the world, gravity added, and the three
//! axis Kalman filters ([`crate::kf`]) predict with it. A range reading updates the height filter
//! (projected with the current roll/pitch, Mahalanobis-gated). A frame or event packet goes to the
//! visual odometry ([`crate::vio::VisualOdometry`]) with the current estimate as prior; a VIO pose
//! updates the horizontal filter (x, y) and the CF's yaw. When the VIO is lost, nothing else
//! stops: the CF keeps the attitude, the filters propagate on the IMU, and the VIO re-initializes
//! from the fused estimate.
//!
//! [`Estimator::estimate_at`] is O(1): it extrapolates the latest state to the requested time
//! (constant velocity and rate), so a controller can call it every step.

use crate::cf::{ComplementaryFilter, yaw_of};
use crate::config::EstimatorConfig;
use crate::error::EstimatorError;
use crate::kf::{HeightKf, HorizontalKf, MeasOutcome};
use crate::timing::StageTimes;
use crate::vio::{VioOutput, VioPose, VioTimings, VisualOdometry};
use ftq_core::msg::{EventPacket, Image, ImuSample, RangeSample, SensorMsg, StateEstimate};
use ftq_core::time::{Nanos, ns_to_s};
use ftq_core::vehicle::G0;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Counters and per-stage wall-clock times.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EstimatorStats {
    pub imu_samples: u64,
    pub ranges_accepted: u64,
    pub ranges_rejected: u64,
    pub ranges_invalid: u64,
    pub frames: u64,
    pub event_packets: u64,
    pub vio_poses: u64,
    pub vio_poses_rejected: u64,
    /// Transitions from tracking to lost.
    pub tracking_losses: u64,
    /// Messages ignored because out of order or non-finite.
    pub ignored: u64,
    /// Wall-clock time in the CF + KF (s).
    pub filters_s: f64,
    /// Wall-clock time in the VIO (s).
    pub vio_s: f64,
}

/// The onboard estimator.
pub struct Estimator {
    cfg: EstimatorConfig,
    cf: ComplementaryFilter,
    height: HeightKf,
    horizontal: HorizontalKf,
    vio: Option<Box<dyn VisualOdometry>>,
    first_imu_ns: Option<Nanos>,
    last_imu_ns: Option<Nanos>,
    last_range_ns: Option<Nanos>,
    last_valid_range_ns: Option<Nanos>,
    latest: StateEstimate,
    have_estimate: bool,
    tracking: bool,
    stats: EstimatorStats,
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator")
            .field("vio", &self.vio.as_ref().map(|v| v.name().to_string()))
            .field("latest", &self.latest)
            .field("stats", &self.stats)
            .finish()
    }
}

fn zero_estimate() -> StateEstimate {
    StateEstimate {
        t_ns: 0,
        p_BinW: Vector3::zeros(),
        q_WB: UnitQuaternion::identity(),
        v_BinW: Vector3::zeros(),
        omega_B: Vector3::zeros(),
    }
}

impl Estimator {
    /// An estimator without vision (attitude, height, dead-reckoned horizontal state); attach a
    /// VIO with [`Estimator::with_vio`].
    pub fn new(cfg: EstimatorConfig) -> Result<Self, EstimatorError> {
        cfg.validate()?;
        Ok(Estimator {
            cf: ComplementaryFilter::new(cfg.cf.clone(), Vector3::from(cfg.d_ba)),
            height: HeightKf::new(cfg.height.clone()),
            horizontal: HorizontalKf::new(cfg.horizontal.clone()),
            cfg,
            vio: None,
            first_imu_ns: None,
            last_imu_ns: None,
            last_range_ns: None,
            last_valid_range_ns: None,
            latest: zero_estimate(),
            have_estimate: false,
            tracking: false,
            stats: EstimatorStats::default(),
        })
    }

    /// Attach a visual odometry.
    pub fn with_vio(mut self, vio: Box<dyn VisualOdometry>) -> Self {
        self.vio = Some(vio);
        self
    }

    /// Configuration in use.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Initialize the state (e.g. from the known take-off pose). Optional: without it the CF
    /// aligns roll/pitch with gravity and yaw 0, the height filter starts at the first range and
    /// the horizontal filter at the first VIO position (or at 0).
    pub fn initialize(&mut self, s: &StateEstimate) {
        self.cf.set_attitude(s.q_WB);
        self.height.kf.set(s.p_BinW.z, s.v_BinW.z);
        self.horizontal.x.set(s.p_BinW.x, s.v_BinW.x);
        self.horizontal.y.set(s.p_BinW.y, s.v_BinW.y);
        self.latest = *s;
        self.have_estimate = true;
    }

    /// Whether an estimate exists (at least one IMU sample or an initialization).
    pub fn is_ready(&self) -> bool {
        self.have_estimate
    }

    /// Counters and stage times.
    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// VIO stage timings, when a VIO is attached.
    pub fn vio_timings(&self) -> Option<VioTimings> {
        self.vio.as_ref().map(|v| v.timings())
    }

    /// Per-stage wall-clock times inside the estimator ([`crate::timing`]): the VIO's stages,
    /// the filters, and the sensor time processed. `wall_s` is the time spent inside the
    /// estimator (`other_s = 0`); [`crate::replay::replay`] adds the time outside it.
    pub fn timing(&self) -> StageTimes {
        let vio = self.vio_timings().unwrap_or_default();
        let sim_s = match (self.first_imu_ns, self.last_imu_ns) {
            (Some(a), Some(b)) => ns_to_s(b - a),
            _ => 0.0,
        };
        StageTimes {
            vio,
            filters_s: self.stats.filters_s,
            vio_other_s: (self.stats.vio_s - vio.total_s()).max(0.0),
            other_s: 0.0,
            wall_s: self.stats.filters_s + self.stats.vio_s.max(vio.total_s()),
            sim_s,
            imu_samples: self.stats.imu_samples,
        }
    }

    /// Whether the VIO is currently tracking.
    pub fn is_tracking(&self) -> bool {
        self.tracking
    }

    /// The complementary filter (read access, e.g. its gyro bias).
    pub fn complementary_filter(&self) -> &ComplementaryFilter {
        &self.cf
    }

    /// The latest estimate (at the last IMU sample).
    pub fn latest(&self) -> &StateEstimate {
        &self.latest
    }

    /// The estimate extrapolated to `t_ns` from the latest one (constant velocity and body
    /// rate); O(1). Before any IMU sample it is the initialization (or zero state).
    pub fn estimate_at(&self, t_ns: Nanos) -> StateEstimate {
        let s = &self.latest;
        let dt = ns_to_s(t_ns - s.t_ns).clamp(-0.1, 0.1);
        if !self.have_estimate || dt == 0.0 {
            return StateEstimate { t_ns, ..*s };
        }
        crate::pipeline::prior_at(s, t_ns)
    }

    /// Feed one message. Ground truth, estimates, commands and failures are ignored. A message
    /// that is out of order or non-finite is ignored and reported as an error; the estimator's
    /// state is unchanged by it.
    pub fn push(&mut self, msg: &SensorMsg) -> Result<(), EstimatorError> {
        match msg {
            SensorMsg::Imu(s) => self.push_imu(s),
            SensorMsg::Range(r) => self.push_range(r),
            SensorMsg::Image(im) => {
                self.push_image(im);
                Ok(())
            }
            SensorMsg::Events(ev) => {
                self.push_events(ev);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Feed a frame (what [`Estimator::push`] does for `SensorMsg::Image`, without a clone).
    pub fn push_image(&mut self, im: &Image) {
        self.stats.frames += 1;
        let prior = self.estimate_at(im.t_ns);
        if let Some(vio) = self.vio.as_mut() {
            let t0 = Instant::now();
            let out = vio.push_image(im, &prior);
            self.stats.vio_s += t0.elapsed().as_secs_f64();
            self.handle_vio(out);
        }
    }

    /// Feed an event packet (as [`Estimator::push`] does for `SensorMsg::Events`).
    pub fn push_events(&mut self, ev: &EventPacket) {
        self.stats.event_packets += 1;
        let prior = self.estimate_at(ev.t_ns);
        if let Some(vio) = self.vio.as_mut() {
            let t0 = Instant::now();
            let out = vio.push_events(ev, &prior);
            self.stats.vio_s += t0.elapsed().as_secs_f64();
            self.handle_vio(out);
        }
    }

    fn handle_vio(&mut self, out: VioOutput) {
        match out {
            VioOutput::Pose(p) => {
                self.push_vio_pose(&p);
            }
            VioOutput::Lost => {
                if self.tracking {
                    self.stats.tracking_losses += 1;
                }
                self.tracking = false;
            }
            VioOutput::Initializing | VioOutput::Pending => {}
        }
    }

    /// Fuse a VIO pose (from the attached VIO or from an external source).
    pub fn push_vio_pose(&mut self, pose: &VioPose) {
        let finite = pose.p_BinW.iter().all(|v| v.is_finite())
            && pose.q_WB.coords.iter().all(|v| v.is_finite());
        if !finite || pose.support < self.cfg.fusion.min_support {
            self.stats.vio_poses_rejected += 1;
            return;
        }
        self.tracking = true;
        self.stats.vio_poses += 1;
        let t0 = Instant::now();
        let now = self.latest.t_ns;
        // Shift a slightly old pose to now with the current velocity estimate. (A frame
        // stamped at mid-exposure, a few ms after the newest IMU sample, is not shifted back:
        // doing so raised the ATE of the closed-loop square frame logs by 2 %.)
        let lag = ns_to_s(now - pose.t_ns).clamp(0.0, 0.2);
        let v = self.latest.v_BinW;
        if self.cfg.fusion.fuse_position {
            let (ox, oy) = self.horizontal.update(
                pose.p_BinW.x + v.x * lag,
                pose.p_BinW.y + v.y * lag,
                pose.sigma_p,
            );
            if matches!(ox, MeasOutcome::Rejected(_)) || matches!(oy, MeasOutcome::Rejected(_)) {
                self.stats.vio_poses_rejected += 1;
            }
            let range_stale = match self.last_valid_range_ns {
                None => true,
                Some(t) => ns_to_s(now - t) > self.cfg.fusion.vio_height_after_s,
            };
            if range_stale {
                self.height
                    .kf
                    .update_position(pose.p_BinW.z + v.z * lag, pose.sigma_p);
            }
        }
        if self.cfg.fusion.fuse_yaw {
            self.cf.fuse_yaw(ns_to_s(pose.t_ns), yaw_of(&pose.q_WB));
        }
        self.refresh_latest(now, self.latest.omega_B);
        self.stats.filters_s += t0.elapsed().as_secs_f64();
    }

    fn refresh_latest(&mut self, t_ns: Nanos, omega: Vector3<f64>) {
        let h = self.height.kf.state();
        let x = self.horizontal.x.state();
        let y = self.horizontal.y.state();
        self.latest = StateEstimate {
            t_ns,
            p_BinW: Vector3::new(x[0], y[0], h[0]),
            q_WB: self.cf.attitude(),
            v_BinW: Vector3::new(x[1], y[1], h[1]),
            omega_B: omega,
        };
    }

    /// Feed an IMU sample (as [`Estimator::push`] does for `SensorMsg::Imu`).
    pub fn push_imu(&mut self, s: &ImuSample) -> Result<(), EstimatorError> {
        if let Some(last) = self.last_imu_ns
            && s.t_ns <= last
        {
            self.stats.ignored += 1;
            return Err(EstimatorError::OutOfOrder {
                stream: "imu",
                t_ns: s.t_ns,
                last_ns: last,
            });
        }
        if !(s.acc.iter().chain(s.gyro.iter()).all(|v| v.is_finite())) {
            self.stats.ignored += 1;
            return Err(EstimatorError::NonFinite {
                stream: "imu",
                t_ns: s.t_ns,
            });
        }
        let mut lap = crate::timing::Lap::start();
        let dt = self.last_imu_ns.map(|l| ns_to_s(s.t_ns - l));
        self.last_imu_ns = Some(s.t_ns);
        self.first_imu_ns.get_or_insert(s.t_ns);
        self.stats.imu_samples += 1;
        let out = self.cf.update(ns_to_s(s.t_ns), &s.acc, &s.gyro);
        if let Some(dt) = dt {
            let dt = dt.min(0.1);
            let a_w = out.q_wb.transform_vector(&out.f_cg_b) - Vector3::new(0.0, 0.0, G0);
            self.height.kf.predict(a_w.z, dt);
            self.horizontal.predict(a_w.x, a_w.y, dt);
        }
        self.refresh_latest(s.t_ns, out.omega_b);
        self.have_estimate = true;
        self.stats.filters_s += lap.split();
        if let Some(vio) = self.vio.as_mut() {
            vio.push_imu(s);
            self.stats.vio_s += lap.split();
        }
        Ok(())
    }

    /// Feed a range reading (as [`Estimator::push`] does for `SensorMsg::Range`).
    pub fn push_range(&mut self, r: &RangeSample) -> Result<(), EstimatorError> {
        if let Some(last) = self.last_range_ns
            && r.t_ns < last
        {
            self.stats.ignored += 1;
            return Err(EstimatorError::OutOfOrder {
                stream: "range",
                t_ns: r.t_ns,
                last_ns: last,
            });
        }
        self.last_range_ns = Some(r.t_ns);
        if let Some(vio) = self.vio.as_mut() {
            vio.push_range(r);
        }
        let Some(range) = r.range_m else {
            self.stats.ranges_invalid += 1;
            return Ok(());
        };
        if !range.is_finite() {
            self.stats.ignored += 1;
            return Err(EstimatorError::NonFinite {
                stream: "range",
                t_ns: r.t_ns,
            });
        }
        let t0 = Instant::now();
        // Attitude at the reading's time (readings and IMU are close in time).
        let q = self.estimate_at(r.t_ns).q_WB;
        match self.height.update_range(range, &q) {
            MeasOutcome::Accepted(_) | MeasOutcome::Reset => {
                self.stats.ranges_accepted += 1;
                self.last_valid_range_ns = Some(r.t_ns);
            }
            MeasOutcome::Rejected(_) => self.stats.ranges_rejected += 1,
            MeasOutcome::Invalid => self.stats.ranges_invalid += 1,
        }
        let omega = self.latest.omega_B;
        let t = self.latest.t_ns;
        self.refresh_latest(t, omega);
        self.stats.filters_s += t0.elapsed().as_secs_f64();
        Ok(())
    }
}
