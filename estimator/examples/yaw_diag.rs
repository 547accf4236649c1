//! Where the yaw error comes from, per stage (issue 6): replay one log and print, every
//! `EVERY` seconds, the fused yaw error, the VIO yaw error, the VIO's accumulated relative yaw
//! error (the sum over consecutive VIO poses of `(psi_k - psi_{k-1})_vio - (...)_truth`: a VIO
//! that drifts by itself), the same for the complementary filter's prior between frames (the
//! gyro's integration error), the CF's yaw-gyro bias, the smoother's gyro-z bias, the log's
//! true gyro-z bias (mean `gyro_z - omega_z` over the last second) and tracking losses; for the
//! smoother back-end also `int_dbz`, the yaw error its gyro-z bias error would integrate to
//! (`int (b_true - b_z) dt`, `b_true` the log's mean), and where its yaw error comes from: the
//! oldest (fixed) frame's ZYX yaw error moving while it is the oldest (`anc_mov`) and jumping
//! when the next frame becomes the oldest (`anc_jmp`), and at those handovers the body-z error of
//! the window's relative rotation (`hand_est`) and of the gyro's alone (`hand_gyr`); at the end,
//! the world-z (gauge) error of the oldest frame split the same way:
//!
//! ```text
//! cargo run --release -p ftq-estimator --example yaw_diag -- LOG.mcap frames|events [--every S] [--duration S] [CONFIG.toml|-]
//! ```
use ftq_core::msg::{ImuSample, RangeSample, StateEstimate};
use ftq_estimator::cf::{wrap_pi, yaw_of};
use ftq_estimator::pipeline::VioPipeline;
use ftq_estimator::replay::{feed_in_time_order, gt_at};
use ftq_estimator::{Estimator, VioOutput, VisualOdometry};
use std::sync::{Arc, Mutex};

mod common;

#[derive(Clone)]
struct Row {
    t_ns: i64,
    yaw_vio: f64,
    yaw_prior: f64,
    bias_z: Option<f64>,
    /// The smoother's oldest frame: time and yaw.
    oldest: Option<(i64, f64)>,
    /// The smoother's two oldest frames: time and rotation (IMU body).
    first_two: Vec<(i64, nalgebra::Matrix3<f64>)>,
}

struct Rec {
    inner: VioPipeline,
    rows: Arc<Mutex<Vec<Row>>>,
    losses: Arc<Mutex<Vec<i64>>>,
}

impl Rec {
    fn note(&self, out: &VioOutput, prior: &StateEstimate, t: i64) {
        match out {
            VioOutput::Pose(p) => self.rows.lock().unwrap().push(Row {
                t_ns: p.t_ns,
                yaw_vio: yaw_of(&p.q_WB),
                yaw_prior: yaw_of(&prior.q_WB),
                bias_z: self.inner.smoother_gyro_bias().map(|b| b.z),
                first_two: self
                    .inner
                    .smoother_window()
                    .map(|w| w.iter().take(2).map(|(t, s, _, _)| (*t, s.R_WB)).collect())
                    .unwrap_or_default(),
                oldest: self.inner.smoother_window().and_then(|w| {
                    w.first()
                        .map(|(t, s, _, _)| (*t, s.R_WB[(1, 0)].atan2(s.R_WB[(0, 0)])))
                }),
            }),
            VioOutput::Lost => self.losses.lock().unwrap().push(t),
            _ => {}
        }
    }
}

impl VisualOdometry for Rec {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn push_imu(&mut self, imu: &ImuSample) {
        self.inner.push_imu(imu)
    }
    fn push_range(&mut self, r: &RangeSample) {
        self.inner.push_range(r)
    }
    fn push_image(&mut self, im: &ftq_core::msg::Image, prior: &StateEstimate) -> VioOutput {
        let o = self.inner.push_image(im, prior);
        self.note(&o, prior, im.t_ns);
        o
    }
    fn push_events(&mut self, ev: &ftq_core::msg::EventPacket, prior: &StateEstimate) -> VioOutput {
        let o = self.inner.push_events(ev, prior);
        self.note(&o, prior, ev.t_ns);
        o
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err(
            "usage: yaw_diag LOG.mcap frames|events [--every S] [--duration S] [CONFIG]".into(),
        );
    }
    let frontend = args[2].parse()?;
    let (mut every, mut duration, mut config) = (2.0, f64::INFINITY, "-".to_string());
    let mut it = args[3..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--every" => every = it.next().ok_or("--every S")?.parse()?,
            "--duration" => duration = it.next().ok_or("--duration S")?.parse()?,
            _ => config = a.clone(),
        }
    }
    let log = ftq_data::read_mcap(&args[1], &Default::default())?;
    let s = &log.streams;
    let cfg = common::config(&config, frontend, false)?.with_range_mount(s.range_mount);
    let rows = Arc::new(Mutex::new(Vec::new()));
    let losses = Arc::new(Mutex::new(Vec::new()));
    let vio = common::vio_pipeline(&cfg, s)?;
    let mut est = Estimator::new(cfg)?.with_vio(Box::new(Rec {
        inner: vio,
        rows: rows.clone(),
        losses: losses.clone(),
    }));
    let gt = &s.ground_truth;
    let g0 = gt.iter().find(|g| g.t_ns >= s.imu[0].t_ns).ok_or("no gt")?;
    est.initialize(&StateEstimate {
        t_ns: g0.t_ns,
        p_BinW: g0.p_BinW,
        q_WB: g0.q_WB,
        v_BinW: g0.v_BinW,
        omega_B: g0.omega_B,
    });
    let t_first = s.imu[0].t_ns;
    let t_stop = t_first.saturating_add((duration.min(1e6) * 1e9) as i64);
    // Per IMU sample: (t, fused yaw error, CF bias z, gyro_z - omega_z).
    let mut imu_rows: Vec<(i64, f64, f64, f64)> = Vec::new();
    feed_in_time_order(&mut est, s, i64::MIN, t_stop, |est, m, accepted| {
        if accepted
            && let Some(g) = gt.get(gt.partition_point(|g| g.t_ns < m.t_ns))
            && let Some((_, q)) = gt_at(gt, m.t_ns)
        {
            let ye = wrap_pi(yaw_of(&est.latest().q_WB) - yaw_of(&q));
            let bz = est.complementary_filter().gyro_bias().z;
            imu_rows.push((m.t_ns, ye, bz, m.gyro.z - g.omega_B.z));
        }
    });
    let rows = rows.lock().unwrap().clone();
    let losses = losses.lock().unwrap().clone();
    println!(
        "{:>6} {:>8} {:>8} {:>9} {:>9} {:>9} {:>10} {:>10} {:>10} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6}",
        "t_s",
        "fused",
        "vio",
        "vio_rel",
        "prior_rel",
        "vio-prior",
        "cf_bz",
        "sm_bz",
        "true_bz",
        "losses",
        "int_dbz",
        "anc_mov",
        "anc_jmp",
        "hand_est",
        "hand_gyr",
        "n_hand"
    );
    // the log's gyro-z bias (mean gyro_z - omega_z) and the smoother's yaw error it implies:
    // the integral of (true - estimated bias) over time (deg)
    let true_b = imu_rows.iter().map(|x| x.3).sum::<f64>() / imu_rows.len().max(1) as f64;
    let mut acc_b = 0.0;
    let (mut anchor_moves, mut anchor_jumps) = (0.0, 0.0);
    let mut prev_anchor: Option<(i64, f64)> = None;
    let (mut hand_est, mut hand_gyro, mut handovers) = (0.0, 0.0, 0usize);
    let mut jump_matched = 0.0;
    let mut world_moves = 0.0;
    let mut prev_wz: Option<(i64, f64)> = None;
    let (mut hand_world_z, mut hand_world_xy) = (0.0, 0.0);
    let mean_bias = {
        let mut b = nalgebra::Vector3::zeros();
        let mut n = 0.0_f64;
        for m in &s.imu {
            if let Some(g) = gt.get(gt.partition_point(|g| g.t_ns < m.t_ns)) {
                b += m.gyro - g.omega_B;
                n += 1.0;
            }
        }
        b / n.max(1.0)
    };
    let (mut acc_vio, mut acc_prior) = (0.0, 0.0);
    let mut prev: Option<(&Row, f64)> = None;
    let mut next = 0.0;
    let mut k_imu = 0;
    for row in &rows {
        let Some((_, q)) = gt_at(gt, row.t_ns) else {
            continue;
        };
        let yt = yaw_of(&q);
        if let Some((p, ytp)) = prev {
            if let Some(b) = p.bias_z {
                acc_b += (true_b - b) * (row.t_ns - p.t_ns) as f64 * 1e-9;
            }
            let d_true = wrap_pi(yt - ytp);
            acc_vio += wrap_pi(wrap_pi(row.yaw_vio - p.yaw_vio) - d_true);
            acc_prior += wrap_pi(wrap_pi(row.yaw_prior - p.yaw_vio) - d_true);
        }
        // the oldest frame's yaw error, split into its moves while it is the oldest and the
        // jumps when a new frame becomes the oldest
        let anchor_err = row
            .oldest
            .and_then(|(t, y)| gt_at(gt, t).map(|(_, q)| (t, wrap_pi(y - yaw_of(&q)))));
        if let (Some((t, e)), Some((tp, ep))) = (anchor_err, prev_anchor) {
            if t == tp {
                anchor_moves += wrap_pi(e - ep);
            } else {
                anchor_jumps += wrap_pi(e - ep);
                // the handover A -> B: the window's relative rotation and the log's gyro
                // integrated with its mean bias, each against the truth (body-z component)
                let pr = prev.map(|(p, _)| p).expect("a previous row");
                if let (Some(pa), Some(pb)) = (pr.first_two.first(), pr.first_two.get(1))
                    && pa.0 == tp
                    && pb.0 == t
                    && let (Some((_, qa)), Some((_, qb))) = (gt_at(gt, tp), gt_at(gt, t))
                {
                    let d_true = (qa.inverse() * qb).to_rotation_matrix().into_inner();
                    let d_est = pa.1.transpose() * pb.1;
                    let d_gyro = integrate_gyro(&s.imu, tp, t, &mean_bias);
                    hand_est += ftq_core::so3::log(&(d_true.transpose() * d_est)).z;
                    let (ra, rb) = (
                        qa.to_rotation_matrix().into_inner(),
                        qb.to_rotation_matrix().into_inner(),
                    );
                    let (ea, eb) = (pa.1 * ra.transpose(), pb.1 * rb.transpose());
                    let dw = ftq_core::so3::log(&(eb * ea.transpose()));
                    hand_world_z += dw.z;
                    hand_world_xy += dw.xy().norm();
                    jump_matched += wrap_pi(e - ep);
                    hand_gyro += ftq_core::so3::log(&(d_true.transpose() * d_gyro)).z;
                    handovers += 1;
                }
            }
        }
        prev_anchor = anchor_err;
        let wz = row.first_two.first().and_then(|(t, r)| {
            gt_at(gt, *t).map(|(_, q)| {
                (
                    *t,
                    ftq_core::so3::log(&(r * q.to_rotation_matrix().into_inner().transpose())).z,
                )
            })
        });
        if let (Some((t, e)), Some((tp, ep))) = (wz, prev_wz)
            && t == tp
        {
            world_moves += e - ep;
        }
        prev_wz = wz;
        prev = Some((row, yt));
        let t = (row.t_ns - t_first) as f64 * 1e-9;
        if t >= next {
            next += every;
            while k_imu + 1 < imu_rows.len() && imu_rows[k_imu + 1].0 <= row.t_ns {
                k_imu += 1;
            }
            let (_, fused, cf_bz, _) = imu_rows[k_imu];
            let win: Vec<f64> = imu_rows
                .iter()
                .filter(|x| x.0 <= row.t_ns && row.t_ns - x.0 < 1_000_000_000)
                .map(|x| x.3)
                .collect();
            let true_bz = win.iter().sum::<f64>() / win.len().max(1) as f64;
            let nl = losses.iter().filter(|&&l| l <= row.t_ns).count();
            println!(
                "{t:6.2} {:8.3} {:8.3} {:9.3} {:9.3} {:9.3} {:10.5} {:>10} {:10.5} {nl:6} {:8.3} {:8.3} {:8.3} {:8.3} {:8.3} {handovers:6}",
                fused.to_degrees(),
                wrap_pi(row.yaw_vio - yt).to_degrees(),
                acc_vio.to_degrees(),
                acc_prior.to_degrees(),
                wrap_pi(row.yaw_vio - row.yaw_prior).to_degrees(),
                cf_bz,
                row.bias_z.map_or("-".into(), |b| format!("{b:.5}")),
                true_bz,
                acc_b.to_degrees(),
                anchor_moves.to_degrees(),
                anchor_jumps.to_degrees(),
                hand_est.to_degrees(),
                hand_gyro.to_degrees(),
            );
        }
    }
    println!(
        "ZYX yaw jumps at the {handovers} handovers to the previous window's second frame: {:.3} deg",
        jump_matched.to_degrees()
    );
    println!(
        "world-frame error change at those handovers: z {:.3} deg, |xy| summed {:.3} deg",
        hand_world_z.to_degrees(),
        hand_world_xy.to_degrees()
    );
    println!(
        "world-z error moves of the oldest frame while it is the oldest: {:.3} deg; its world-z error at the end {:.3} deg",
        world_moves.to_degrees(),
        prev_wz.map_or(f64::NAN, |(_, e)| e.to_degrees())
    );
    Ok(())
}

/// The rotation from `t0` to `t1` by the gyro alone (bias `b` removed), each sample held from its
/// time to the next one's (the sample before `t0` covers the start), as the smoother integrates.
fn integrate_gyro(
    imu: &[ImuSample],
    t0: i64,
    t1: i64,
    b: &nalgebra::Vector3<f64>,
) -> nalgebra::Matrix3<f64> {
    let mut r = nalgebra::Matrix3::identity();
    let start = imu.partition_point(|m| m.t_ns <= t0).saturating_sub(1);
    let mut t = t0;
    for (k, m) in imu.iter().enumerate().skip(start) {
        if m.t_ns >= t1 {
            break;
        }
        let end = imu.get(k + 1).map_or(t1, |n| n.t_ns.min(t1));
        if end > t {
            r *= ftq_core::so3::exp(&((m.gyro - b) * ((end - t) as f64 * 1e-9)));
            t = end;
        }
    }
    r
}
