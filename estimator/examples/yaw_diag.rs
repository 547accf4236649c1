//! Where the yaw error comes from, per stage (issue 6): replay one log and print, every
//! `EVERY` seconds, the fused yaw error, the VIO yaw error, the VIO's accumulated relative yaw
//! error (the sum over consecutive VIO poses of `(psi_k - psi_{k-1})_vio - (...)_truth`: a VIO
//! that drifts by itself), the same for the complementary filter's prior between frames (the
//! gyro's integration error), the CF's yaw-gyro bias, the smoother's gyro-z bias, the log's
//! true gyro-z bias (mean `gyro_z - omega_z` over the last second) and tracking losses:
//!
//! ```text
//! cargo run --release -p ftq-estimator --example yaw_diag -- LOG.mcap frames|events [--every S] [--duration S] [CONFIG.toml|-]
//! ```
use ftq_core::msg::{ImuSample, RangeSample, StateEstimate};
use ftq_estimator::cf::{wrap_pi, yaw_of};
use ftq_estimator::pipeline::VioPipeline;
use ftq_estimator::replay::gt_at;
use ftq_estimator::{Estimator, VioOutput, VisualOdometry};
use std::sync::{Arc, Mutex};

mod common;

#[derive(Clone, Copy)]
struct Row {
    t_ns: i64,
    yaw_vio: f64,
    yaw_prior: f64,
    bias_z: Option<f64>,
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
    let mut cfg = common::config(&config, frontend, false)?;
    if let Some(p) = s.range_mount {
        cfg.height.p_rinb = p.into();
    }
    let info = match frontend {
        ftq_estimator::FrontendKind::Frames => s.camera.as_ref(),
        ftq_estimator::FrontendKind::Events => s.event_camera.as_ref(),
    }
    .ok_or("no camera")?;
    let rows = Arc::new(Mutex::new(Vec::new()));
    let losses = Arc::new(Mutex::new(Vec::new()));
    let vio = VioPipeline::new(
        cfg.vio.clone(),
        info,
        cfg.d_ba.into(),
        cfg.height.p_rinb.into(),
    )?;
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
    let (mut i, mut r, mut f, mut e) = (0, 0, 0, 0);
    let big = i64::MAX;
    loop {
        let ti = s.imu.get(i).map_or(big, |m| m.t_ns);
        let tr = s.range.get(r).map_or(big, |m| m.t_ns);
        let tf = s.images.get(f).map_or(big, |m| m.t_ns);
        let te = s.events.get(e).map_or(big, |m| m.t_ns);
        let tmin = ti.min(tr).min(tf).min(te);
        if tmin == big || tmin > t_stop {
            break;
        }
        if ti == tmin {
            let m = &s.imu[i];
            if est.push_imu(m).is_ok()
                && let Some(g) = gt.get(gt.partition_point(|g| g.t_ns < m.t_ns))
                && let Some((_, q)) = gt_at(gt, m.t_ns)
            {
                let ye = wrap_pi(yaw_of(&est.latest().q_WB) - yaw_of(&q));
                let bz = est.complementary_filter().gyro_bias().z;
                imu_rows.push((m.t_ns, ye, bz, m.gyro.z - g.omega_B.z));
            }
            i += 1;
        } else if tr == tmin {
            let _ = est.push_range(&s.range[r]);
            r += 1;
        } else if tf == tmin {
            est.push_image(&s.images[f]);
            f += 1;
        } else {
            est.push_events(&s.events[e]);
            e += 1;
        }
    }
    let rows = rows.lock().unwrap().clone();
    let losses = losses.lock().unwrap().clone();
    println!(
        "{:>6} {:>8} {:>8} {:>9} {:>9} {:>9} {:>10} {:>10} {:>10} {:>6}",
        "t_s",
        "fused",
        "vio",
        "vio_rel",
        "prior_rel",
        "vio-prior",
        "cf_bz",
        "sm_bz",
        "true_bz",
        "losses"
    );
    let (mut acc_vio, mut acc_prior) = (0.0, 0.0);
    let mut prev: Option<(Row, f64)> = None;
    let mut next = 0.0;
    let mut k_imu = 0;
    for row in &rows {
        let Some((_, q)) = gt_at(gt, row.t_ns) else {
            continue;
        };
        let yt = yaw_of(&q);
        if let Some((p, ytp)) = prev {
            let d_true = wrap_pi(yt - ytp);
            acc_vio += wrap_pi(wrap_pi(row.yaw_vio - p.yaw_vio) - d_true);
            acc_prior += wrap_pi(wrap_pi(row.yaw_prior - p.yaw_vio) - d_true);
        }
        prev = Some((*row, yt));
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
                "{t:6.2} {:8.3} {:8.3} {:9.3} {:9.3} {:9.3} {:10.5} {:>10} {:10.5} {nl:6}",
                fused.to_degrees(),
                wrap_pi(row.yaw_vio - yt).to_degrees(),
                acc_vio.to_degrees(),
                acc_prior.to_degrees(),
                wrap_pi(row.yaw_vio - row.yaw_prior).to_degrees(),
                cf_bz,
                row.bias_z.map_or("-".into(), |b| format!("{b:.5}")),
                true_bz,
            );
        }
    }
    Ok(())
}
