//! The fused estimate (CF + Kalman filters) with a VIO test double on a spinning flight:
//! accuracy, a tracking loss with self re-initialization, range outliers, bad input.
mod common;
use common::*;
use ftq_core::msg::{
    EventPacket, Image, ImuSample, RangeSample, SensorMsg, StateEstimate, Streams,
};
use ftq_core::rng::Rng;
use ftq_core::time::{Nanos, ns_to_s, s_to_ns};
use ftq_estimator::cf::yaw_of;
use ftq_estimator::replay::{ReplayOptions, gt_at, replay};
use ftq_estimator::{Estimator, EstimatorConfig, VioOutput, VioPose, VisualOdometry};
use nalgebra::{UnitQuaternion, Vector3};

/// A VIO double: ground-truth poses plus noise, lost in `[lost_from, lost_to)`; on
/// re-initialization its world frame is anchored at the fused prior (as the real pipeline does),
/// so the position drift accumulated during the outage stays as an offset.
struct OracleVio {
    gt: Vec<ftq_core::msg::GroundTruth>,
    rng: Rng,
    lost: (f64, f64),
    offset: Option<Vector3<f64>>,
    sigma: f64,
    /// Also anchor the yaw at the fused prior's on (re-)initialization, as the real pipeline's
    /// map does (then a yaw error of the fusion at that moment stays in the VIO's world).
    anchor_yaw: bool,
    yaw_offset: Option<f64>,
}

impl VisualOdometry for OracleVio {
    fn name(&self) -> &str {
        "oracle"
    }
    fn push_imu(&mut self, _: &ImuSample) {}
    fn push_range(&mut self, _: &RangeSample) {}
    fn push_image(&mut self, im: &Image, prior: &StateEstimate) -> VioOutput {
        let t = ns_to_s(im.t_ns);
        if t >= self.lost.0 && t < self.lost.1 {
            self.offset = None;
            self.yaw_offset = None;
            return VioOutput::Lost;
        }
        let Some((p, q)) = gt_at(&self.gt, im.t_ns) else {
            return VioOutput::Initializing;
        };
        let off = *self.offset.get_or_insert(prior.p_BinW - p);
        let yaw_off = if self.anchor_yaw {
            *self
                .yaw_offset
                .get_or_insert(yaw_of(&prior.q_WB) - yaw_of(&q))
        } else {
            0.0
        };
        let noise = self.rng.normal3(self.sigma);
        let dq = UnitQuaternion::from_scaled_axis(self.rng.normal3(0.005));
        VioOutput::Pose(VioPose {
            t_ns: im.t_ns,
            p_BinW: p + off + noise,
            q_WB: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_off) * q * dq,
            sigma_p: None,
            support: 50,
        })
    }
    fn push_events(&mut self, _: &EventPacket, _: &StateEstimate) -> VioOutput {
        VioOutput::Pending
    }
}

fn with_frames(s: Streams, hz: f64) -> Streams {
    let first = s_to_ns(0.5 / hz);
    with_frames_from(s, hz, first)
}

/// Empty frames at `hz`, the first `first_ns` after the first IMU sample.
fn with_frames_from(mut s: Streams, hz: f64, first_ns: Nanos) -> Streams {
    let (t0, t1) = (s.imu[0].t_ns, s.imu.last().unwrap().t_ns);
    let step = s_to_ns(1.0 / hz);
    let mut t = t0 + first_ns;
    while t < t1 {
        s.images.push(Image {
            t_ns: t,
            width: 0,
            height: 0,
            data: vec![],
            exposure_s: 0.0,
            gain_db: 0.0,
        });
        t += step;
    }
    s
}

fn config_for(spec: &FlightSpec) -> EstimatorConfig {
    let mut cfg = EstimatorConfig {
        d_ba: spec.vehicle.d_ba,
        ..EstimatorConfig::default()
    };
    cfg.height.p_rinb = spec.range.p_SinB;
    cfg
}

#[test]
fn spinning_flight_with_a_tracking_loss() {
    let spec = FlightSpec {
        duration_s: 30.0,
        ..FlightSpec::default()
    };
    let mut s = with_frames(spinning_flight(&spec), 50.0);
    // Range outliers: 3 % of readings 1 m short (an object under the vehicle).
    let mut r = Rng::new(9);
    let mut outliers = 0;
    for m in s.range.iter_mut() {
        if let Some(x) = m.range_m.as_mut()
            && r.chance(0.03)
        {
            *x -= 1.0;
            outliers += 1;
        }
    }
    let vio = OracleVio {
        gt: s.ground_truth.clone(),
        rng: Rng::new(4),
        lost: (12.0, 13.0),
        offset: None,
        sigma: 0.01,
        anchor_yaw: false,
        yaw_offset: None,
    };
    let est = Estimator::new(config_for(&spec))
        .unwrap()
        .with_vio(Box::new(vio));
    let rep = replay(&s, est, &ReplayOptions::default()).unwrap();
    let sc = rep.score.unwrap();
    eprintln!("{sc:?}\n{:?}", rep.stats);
    assert_eq!(rep.stats.tracking_losses, 1);
    assert!(rep.stats.ranges_rejected as f64 >= 0.8 * outliers as f64);
    assert!(sc.ate_m < 0.10, "ATE {}", sc.ate_m);
    assert!(sc.yaw_err_max_deg < 10.0, "yaw {}", sc.yaw_err_max_deg);
    assert!(sc.tilt_err_deg < 1.5, "tilt {}", sc.tilt_err_deg);
    // Height stays on the range sensor through the VIO outage.
    let gt = &s.ground_truth;
    let zerr = rep
        .trajectory
        .iter()
        .filter_map(|e| gt_at(gt, e.t_ns).map(|(p, _)| ((e.p_BinW.z - p.z).abs(), e.t_ns)))
        .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
    eprintln!("max height error {zerr:?}");
    let zerr = zerr.0;
    assert!(zerr < 0.15, "max height error {zerr}");
}

/// Frames stamped at mid-exposure, 3.5 ms after an IMU sample (as ftq-sim's frame camera
/// stamps them: 2.5-4.5 ms on the square logs), while spinning at 22 rad/s with the gyro-z
/// error of those logs (scale 0.99982, bias -0.001 rad/s), a VIO double that anchors its yaw at
/// the fused prior on (re-)initialization, and a tracking loss. The fused yaw stays within
/// a degree of the truth. Before the CF propagated its yaw to the pose's time (it held the
/// newest sample's), the fusion settled `w_z dt` = 4.4 deg behind, and each re-initialization
/// from that prior kept the offset in the VIO's world (~ 4.4 deg more per loss).
#[test]
fn mid_exposure_frames_keep_the_yaw_while_spinning() {
    let spec = FlightSpec {
        duration_s: 20.0,
        ..FlightSpec::default()
    };
    let mut s = with_frames_from(spinning_flight(&spec), 50.0, 3_500_000);
    for m in s.imu.iter_mut() {
        m.gyro.z = m.gyro.z * 0.99982 - 0.001;
    }
    let vio = OracleVio {
        gt: s.ground_truth.clone(),
        rng: Rng::new(5),
        lost: (8.0, 8.3),
        offset: None,
        sigma: 0.005,
        anchor_yaw: true,
        yaw_offset: None,
    };
    let est = Estimator::new(config_for(&spec))
        .unwrap()
        .with_vio(Box::new(vio));
    let opts = ReplayOptions {
        skip_s: 3.0,
        ..ReplayOptions::default()
    };
    let rep = replay(&s, est, &opts).unwrap();
    let sc = rep.score.unwrap();
    eprintln!("{sc:?}\n{:?}", rep.stats);
    assert_eq!(rep.stats.tracking_losses, 1);
    assert!(sc.yaw_err_deg < 0.5, "yaw rms {} deg", sc.yaw_err_deg);
    assert!(
        sc.yaw_err_max_deg < 1.5,
        "yaw max {} deg",
        sc.yaw_err_max_deg
    );
    assert!(sc.ate_m < 0.05, "ATE {}", sc.ate_m);
}

#[test]
fn estimate_at_extrapolates_and_bad_messages_do_not_hurt() {
    let spec = FlightSpec {
        duration_s: 3.0,
        ..FlightSpec::default()
    };
    let s = spinning_flight(&spec);
    let mut est = Estimator::new(config_for(&spec)).unwrap();
    assert!(!est.is_ready());
    let _ = est.estimate_at(123); // before any data: zero state, no panic
    for m in &s.imu[..300] {
        est.push(&SensorMsg::Imu(*m)).unwrap();
    }
    let before = *est.latest();
    // Out of order and NaN samples are reported and ignored.
    assert!(est.push(&SensorMsg::Imu(s.imu[100])).is_err());
    let mut bad = s.imu[300];
    bad.acc.x = f64::NAN;
    assert!(est.push(&SensorMsg::Imu(bad)).is_err());
    assert_eq!(*est.latest(), before);
    let nan_range = RangeSample {
        t_ns: s.imu[299].t_ns,
        range_m: Some(f64::NAN),
    };
    assert!(est.push(&SensorMsg::Range(nan_range)).is_err());
    assert!(est.push_vio_pose_checked(f64::NAN));
    // Extrapolation: one IMU period ahead rotates by omega dt.
    let t: Nanos = before.t_ns + 5_000_000;
    let e = est.estimate_at(t);
    let expect = before.q_WB * UnitQuaternion::from_scaled_axis(before.omega_B * 0.005);
    assert!(e.q_WB.angle_to(&expect) < 1e-12);
    assert!((e.p_BinW - (before.p_BinW + before.v_BinW * 0.005)).norm() < 1e-12);
    assert_eq!(est.stats().ignored, 3);
}

/// Helper trait so the test above can push a NaN pose through the public API.
trait NanPose {
    fn push_vio_pose_checked(&mut self, x: f64) -> bool;
}
impl NanPose for Estimator {
    fn push_vio_pose_checked(&mut self, x: f64) -> bool {
        let before = self.stats().vio_poses_rejected;
        self.push_vio_pose(&VioPose {
            t_ns: self.latest().t_ns,
            p_BinW: Vector3::new(x, 0.0, 0.0),
            q_WB: UnitQuaternion::identity(),
            sigma_p: None,
            support: 10,
        });
        self.stats().vio_poses_rejected == before + 1
    }
}
