//! Where the closed-loop position error comes from (issue 6): replay one log and print, per VIO
//! pose in `[--from S, --to S]` (log time; the estimator starts at `--start S`, initialized
//! from the truth there, as `ftq fly` starts it one second after the take-off), the VIO pose's horizontal position error to truth
//! at the pose's time, the fused estimate's error just before the pose is fused, the true
//! horizontal speed and the pose's support; at the end the mean VIO and fused errors over the
//! last half of the replayed span, from the start to the last VIO pose (an offset frozen into
//! the map shows as a constant mean; "no poses" when the VIO gave none):
//!
//! ```text
//! cargo run --release -p ftq-estimator --example pos_diag -- LOG.mcap frames|events [--start S] [--from S] [--to S] [CONFIG.toml|-]
//! ```
use ftq_core::msg::{ImuSample, RangeSample, StateEstimate};
use ftq_estimator::pipeline::VioPipeline;
use ftq_estimator::replay::feed_in_time_order;
use ftq_estimator::{Estimator, VioOutput, VisualOdometry};
use nalgebra::Vector3;
use std::sync::{Arc, Mutex};

mod common;

/// A VIO pose and the prior (fused estimate) it was computed with.
type Noted = (i64, Vector3<f64>, Vector3<f64>, usize);

struct Rec {
    inner: VioPipeline,
    rows: Arc<Mutex<Vec<Noted>>>,
}

impl Rec {
    fn note(&self, out: &VioOutput, prior: &StateEstimate) {
        if let VioOutput::Pose(p) = out {
            self.rows
                .lock()
                .unwrap()
                .push((p.t_ns, p.p_BinW, prior.p_BinW, p.support));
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
        self.note(&o, prior);
        o
    }
    fn push_events(&mut self, ev: &ftq_core::msg::EventPacket, prior: &StateEstimate) -> VioOutput {
        let o = self.inner.push_events(ev, prior);
        self.note(&o, prior);
        o
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err(
            "usage: pos_diag LOG.mcap frames|events [--start S] [--from S] [--to S] [CONFIG|-]"
                .into(),
        );
    }
    let frontend = args[2].parse()?;
    let (mut from, mut to, mut start, mut config) = (0.0, f64::INFINITY, 0.0, "-".to_string());
    let mut it = args[3..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--from" => from = it.next().ok_or("--from S")?.parse()?,
            "--to" => to = it.next().ok_or("--to S")?.parse()?,
            "--start" => start = it.next().ok_or("--start S")?.parse()?,
            _ => config = a.clone(),
        }
    }
    let s = common::read_log(&args[1])?;
    let cfg = common::config(&config, frontend, false)?.with_range_mount(s.range_mount);
    let rows = Arc::new(Mutex::new(Vec::new()));
    let vio = common::vio_pipeline(&cfg, &s)?;
    let mut est = Estimator::new(cfg)?.with_vio(Box::new(Rec {
        inner: vio,
        rows: rows.clone(),
    }));
    let gt = &s.ground_truth;
    let t0 = s.imu.first().ok_or("the log has no IMU samples")?.t_ns;
    let t_start = t0.max((start * 1e9) as i64);
    let g0 = gt.iter().find(|g| g.t_ns >= t_start).ok_or("no gt")?;
    est.initialize(&StateEstimate {
        t_ns: g0.t_ns,
        p_BinW: g0.p_BinW,
        q_WB: g0.q_WB,
        v_BinW: g0.v_BinW,
        omega_B: g0.omega_B,
    });
    // Streams merged by time (IMU first on ties, then range, frames, events).
    feed_in_time_order(&mut est, &s, t_start, i64::MAX, |_, _, _| {});
    let rows = rows.lock().unwrap().clone();
    let Some(t_end) = rows.last().map(|r| r.0) else {
        println!("no poses");
        return Ok(());
    };
    let at = |t: i64| {
        let k = gt.partition_point(|g| g.t_ns < t).min(gt.len() - 1);
        &gt[k]
    };
    println!("   t_s  vio_ex  vio_ey  pri_ex  pri_ey  speed support");
    // the midpoint of the replayed span [t_start, last pose] (the last pose always counts)
    let half = t_start + (t_end - t_start) / 2;
    let (mut sv, mut sp, mut n) = (Vector3::zeros(), Vector3::zeros(), 0.0);
    for (t, p, pr, sup) in &rows {
        let g = at(*t);
        let (ev, ep) = (p - g.p_BinW, pr - g.p_BinW);
        let ts = *t as f64 * 1e-9;
        if ts >= from && ts <= to {
            println!(
                "{ts:6.2} {:+7.3} {:+7.3} {:+7.3} {:+7.3} {:6.2} {sup:5}",
                ev.x,
                ev.y,
                ep.x,
                ep.y,
                g.v_BinW.xy().norm()
            );
        }
        if *t >= half {
            sv += ev;
            sp += ep;
            n += 1.0;
        }
    }
    println!(
        "last half: mean VIO error ({:+.3}, {:+.3}) m, mean prior error ({:+.3}, {:+.3}) m, {n} poses",
        sv.x / n,
        sv.y / n,
        sp.x / n,
        sp.y / n
    );
    Ok(())
}
