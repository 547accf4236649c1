//! Open-loop replay: run an [`Estimator`] over a recorded [`Streams`] in time order and score
//! the 200 Hz trajectory against the log's ground truth.
//!
//! Streams are merged by timestamp (IMU first on ties, then range, frames, events, so that a
//! camera input sees the IMU up to its own time). The estimate after every IMU sample is the
//! trajectory. Scoring interpolates ground truth at each estimate time and aligns the estimate
//! by a rotation about the vertical and a translation (the 4 degrees of freedom a VIO cannot
//! observe), then reports the position RMSE (ATE) and the yaw error (unaligned: the replay
//! starts the estimator at the true pose, so a yaw error is drift).

use crate::cf::{wrap_pi, yaw_of};
use crate::error::EstimatorError;
use crate::estimator::{Estimator, EstimatorStats};
use crate::timing::StageTimes;
use crate::vio::VioTimings;
use ftq_core::msg::{GroundTruth, ImuSample, StateEstimate, Streams};
use ftq_core::time::{Nanos, ns_to_s};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::time::Instant;

/// Options of a replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayOptions {
    /// Initialize the estimator from the first ground-truth sample (when present).
    pub init_from_ground_truth: bool,
    /// Ignore the first seconds of the trajectory when scoring.
    pub skip_s: f64,
    /// Replay only this many seconds from the first IMU sample (`None`: everything).
    pub duration_s: Option<f64>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            init_from_ground_truth: true,
            skip_s: 0.0,
            duration_s: None,
        }
    }
}

/// Scores of a trajectory against ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryScore {
    /// Position RMSE after 4-DoF (yaw + translation) alignment (m).
    pub ate_m: f64,
    /// Position RMSE without alignment (m).
    pub ate_unaligned_m: f64,
    /// RMS yaw error in the estimator's world frame (deg); replays start at the true pose, so
    /// this is the yaw drift.
    pub yaw_err_deg: f64,
    /// Largest absolute yaw error (deg).
    pub yaw_err_max_deg: f64,
    /// RMS roll/pitch (tilt) error (deg).
    pub tilt_err_deg: f64,
    /// Number of poses scored.
    pub poses: usize,
}

/// Result of a replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayReport {
    /// The 200 Hz estimate (one per IMU sample).
    pub trajectory: Vec<StateEstimate>,
    /// Scores, when the log has ground truth overlapping the trajectory.
    pub score: Option<TrajectoryScore>,
    pub stats: EstimatorStats,
    pub vio_timings: Option<VioTimings>,
    /// Per-stage times of the whole replay (`wall_s` is the replay's wall clock, `other_s` the
    /// time outside the estimator, `sim_s` the replayed sensor time).
    #[serde(default)]
    pub timing: StageTimes,
    /// Wall-clock time of the replay (s).
    pub wall_s: f64,
    /// Duration of the log's IMU stream (s).
    pub duration_s: f64,
}

/// Run `est` over `streams`. Messages the estimator rejects (out of order, non-finite) are
/// counted in the stats and skipped; a log that fails [`Streams::validate`] is an error.
pub fn replay(
    streams: &Streams,
    mut est: Estimator,
    opts: &ReplayOptions,
) -> Result<ReplayReport, EstimatorError> {
    streams
        .validate()
        .map_err(|e| EstimatorError::InvalidLog(e.to_string()))?;
    if streams.imu.is_empty() {
        return Err(EstimatorError::NotEnoughData(
            "the log has no IMU samples".into(),
        ));
    }
    if opts.init_from_ground_truth
        && let Some(g) = first_gt_at_or_after(&streams.ground_truth, streams.imu[0].t_ns)
    {
        est.initialize(&StateEstimate {
            t_ns: g.t_ns,
            p_BinW: g.p_BinW,
            q_WB: g.q_WB,
            v_BinW: g.v_BinW,
            omega_B: g.omega_B,
        });
    }
    let t0 = Instant::now();
    let mut traj = Vec::with_capacity(streams.imu.len());
    let t_stop = opts
        .duration_s
        .filter(|d| d.is_finite() && *d >= 0.0)
        .map_or(Nanos::MAX, |d| {
            streams.imu[0].t_ns.saturating_add((d * 1e9) as Nanos)
        });
    feed_in_time_order(&mut est, streams, Nanos::MIN, t_stop, |est, _, accepted| {
        if accepted {
            traj.push(*est.latest());
        }
    });
    let wall_s = t0.elapsed().as_secs_f64();
    let duration_s =
        ns_to_s(traj.last().map_or(streams.imu[0].t_ns, |s| s.t_ns) - streams.imu[0].t_ns);
    let score = score_trajectory(&traj, &streams.ground_truth, opts.skip_s);
    let mut timing = est.timing();
    timing.other_s = (wall_s - timing.wall_s).max(0.0);
    timing.wall_s = wall_s;
    timing.sim_s = duration_s;
    Ok(ReplayReport {
        trajectory: traj,
        score,
        stats: est.stats(),
        vio_timings: est.vio_timings(),
        timing,
        wall_s,
        duration_s,
    })
}

/// Feed the messages of `streams` stamped in `[t_from, t_stop]` to `est`, merged by timestamp
/// (IMU first on ties, then range, frames, events, so that a camera input sees the IMU up to
/// its own time); after each IMU sample, `after_imu(est, sample, accepted)` (`accepted`: the
/// estimator took it). Rejected messages are counted in the estimator's stats and skipped.
/// [`replay`] runs on it; diagnostics that record more than the trajectory call it directly.
pub fn feed_in_time_order(
    est: &mut Estimator,
    streams: &Streams,
    t_from: Nanos,
    t_stop: Nanos,
    mut after_imu: impl FnMut(&Estimator, &ImuSample, bool),
) {
    let (mut i, mut r, mut f, mut e) = (
        streams.imu.partition_point(|m| m.t_ns < t_from),
        streams.range.partition_point(|m| m.t_ns < t_from),
        streams.images.partition_point(|m| m.t_ns < t_from),
        streams.events.partition_point(|m| m.t_ns < t_from),
    );
    let big = Nanos::MAX;
    loop {
        let ti = streams.imu.get(i).map_or(big, |m| m.t_ns);
        let tr = streams.range.get(r).map_or(big, |m| m.t_ns);
        let tf = streams.images.get(f).map_or(big, |m| m.t_ns);
        let te = streams.events.get(e).map_or(big, |m| m.t_ns);
        let tmin = ti.min(tr).min(tf).min(te);
        if tmin == big || tmin > t_stop {
            break;
        }
        if ti == tmin {
            let m = &streams.imu[i];
            let accepted = est.push_imu(m).is_ok();
            after_imu(est, m, accepted);
            i += 1;
        } else if tr == tmin {
            let _ = est.push_range(&streams.range[r]);
            r += 1;
        } else if tf == tmin {
            est.push_image(&streams.images[f]);
            f += 1;
        } else {
            est.push_events(&streams.events[e]);
            e += 1;
        }
    }
}

fn first_gt_at_or_after(gt: &[GroundTruth], t: Nanos) -> Option<&GroundTruth> {
    let i = gt.partition_point(|g| g.t_ns < t);
    gt.get(i).or(gt.last())
}

/// Ground-truth pose interpolated at `t` (linear position, slerp attitude), when inside.
pub fn gt_at(gt: &[GroundTruth], t: Nanos) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
    let n = gt.len();
    if n == 0 || t < gt[0].t_ns || t > gt[n - 1].t_ns {
        return None;
    }
    let i = gt.partition_point(|g| g.t_ns <= t);
    if i == 0 {
        return Some((gt[0].p_BinW, gt[0].q_WB));
    }
    if i >= n {
        return Some((gt[n - 1].p_BinW, gt[n - 1].q_WB));
    }
    let (a, b) = (&gt[i - 1], &gt[i]);
    let span = (b.t_ns - a.t_ns) as f64;
    let s = if span > 0.0 {
        (t - a.t_ns) as f64 / span
    } else {
        0.0
    };
    let p = a.p_BinW * (1.0 - s) + b.p_BinW * s;
    let q = a.q_WB.try_slerp(&b.q_WB, s, 1e-12).unwrap_or(a.q_WB);
    Some((p, q))
}

/// Score a trajectory (see the module docs); `None` without overlapping ground truth.
pub fn score_trajectory(
    traj: &[StateEstimate],
    gt: &[GroundTruth],
    skip_s: f64,
) -> Option<TrajectoryScore> {
    let t_start = traj.first()?.t_ns + (skip_s.max(0.0) * 1e9) as Nanos;
    let pairs: Vec<(&StateEstimate, Vector3<f64>, UnitQuaternion<f64>)> = traj
        .iter()
        .filter(|s| s.t_ns >= t_start)
        .filter_map(|s| gt_at(gt, s.t_ns).map(|(p, q)| (s, p, q)))
        .collect();
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let mean_e = pairs.iter().map(|(s, _, _)| s.p_BinW).sum::<Vector3<f64>>() / n;
    let mean_g = pairs.iter().map(|(_, p, _)| *p).sum::<Vector3<f64>>() / n;
    // Yaw-only Procrustes in the horizontal plane.
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (s, p, _) in &pairs {
        let a = s.p_BinW - mean_e;
        let b = p - mean_g;
        sxx += a.x * b.x + a.y * b.y;
        sxy += a.x * b.y - a.y * b.x;
    }
    let theta = if sxx.abs() + sxy.abs() > 1e-9 {
        sxy.atan2(sxx)
    } else {
        0.0
    };
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta);
    let t = mean_g - rz.transform_vector(&mean_e);
    let (mut se, mut se_un, mut sy, mut ymax, mut st) = (0.0, 0.0, 0.0, 0.0_f64, 0.0);
    for (s, p, q) in &pairs {
        let pa = rz.transform_vector(&s.p_BinW) + t;
        se += (pa - p).norm_squared();
        se_un += (s.p_BinW - p).norm_squared();
        // Yaw is compared in the estimator's own world frame (not rotated by the position
        // alignment, which is ill-conditioned when hovering): replays start at the true pose,
        // so this is the yaw drift.
        let ye = wrap_pi(yaw_of(&s.q_WB) - yaw_of(q));
        sy += ye * ye;
        ymax = ymax.max(ye.abs());
        let up_e = s.q_WB.transform_vector(&Vector3::z());
        let up_g = q.transform_vector(&Vector3::z());
        let tilt = up_e.angle(&up_g);
        st += tilt * tilt;
    }
    Some(TrajectoryScore {
        ate_m: (se / n).sqrt(),
        ate_unaligned_m: (se_un / n).sqrt(),
        yaw_err_deg: (sy / n).sqrt().to_degrees(),
        yaw_err_max_deg: ymax.to_degrees(),
        tilt_err_deg: (st / n).sqrt().to_degrees(),
        poses: pairs.len(),
    })
}

/// Write a trajectory in TUM format (`t x y z qx qy qz qw`, seconds).
pub fn write_tum<W: Write>(w: &mut W, traj: &[StateEstimate]) -> std::io::Result<()> {
    for s in traj {
        let q = s.q_WB.quaternion();
        writeln!(
            w,
            "{:.9} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
            ns_to_s(s.t_ns),
            s.p_BinW.x,
            s.p_BinW.y,
            s.p_BinW.z,
            q.i,
            q.j,
            q.k,
            q.w
        )?;
    }
    Ok(())
}
