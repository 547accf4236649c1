//! Per-stage wall-clock timing of the estimator.
//!
//! The estimator and its VIO pipeline time their stages with one monotonic clock read at each
//! stage boundary ([`Lap`]: the time between two reads goes to the stage that just ended), so
//! the stages partition the time spent inside the estimator and cost about 20-30 ns per
//! boundary (a vDSO `clock_gettime`), a few hundred nanoseconds per frame.
//!
//! [`StageTimes`] gathers them:
//!
//! | stage | what |
//! | --- | --- |
//! | `frontend_s` | ftq-frontends: undistortion, event frame, pyramid, FAST, KLT, RANSAC |
//! | `input_s` | VIO input buffering: IMU samples, event packets (frame boundaries, newest events) |
//! | `bookkeeping_s` | track -> landmark association, outlier and map pruning, back-end input |
//! | `triangulation_s` | range triangulation of new persistent tracks (paper eq. 13) |
//! | `smoother_s` | pose back-end (`ground_pose` Gauss-Newton, or the sliding-window smoother) |
//! | `filters_s` | complementary filter and Kalman filters (every IMU sample, range, VIO pose) |
//! | `vio_other_s` | time inside the VIO outside the stages above (dispatch, glue) |
//! | `other_s` | the rest of the wall time (replay: message merge, trajectory storage) |
//!
//! The real-time factor is `sim_s / wall_s`: seconds of sensor time processed per wall second.

use crate::vio::VioTimings;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Instant;

/// A stopwatch that hands out consecutive splits: [`Lap::split`] returns the seconds since
/// the previous split (or the start) and restarts, so one clock read closes a stage and opens
/// the next.
#[derive(Debug, Clone, Copy)]
pub struct Lap(Instant);

impl Lap {
    /// Start now.
    #[inline]
    pub fn start() -> Self {
        Lap(Instant::now())
    }

    /// Seconds since the last split (or the start); restarts the lap.
    #[inline]
    pub fn split(&mut self) -> f64 {
        let now = Instant::now();
        let d = now.duration_since(self.0).as_secs_f64();
        self.0 = now;
        d
    }
}

/// Per-stage wall-clock times (s, cumulative) and the real-time factor (module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StageTimes {
    /// The VIO's stages (zero without a VIO).
    pub vio: VioTimings,
    /// Complementary filter + Kalman filters.
    pub filters_s: f64,
    /// Time inside the VIO not in one of its stages.
    pub vio_other_s: f64,
    /// Wall time outside the estimator (set by [`crate::replay::replay`]; 0 from
    /// [`crate::Estimator::timing`], which sees only its own time).
    pub other_s: f64,
    /// Wall time: the replay's wall clock, or the time spent inside the estimator.
    pub wall_s: f64,
    /// Sensor time processed (first to last IMU sample, s).
    pub sim_s: f64,
    /// IMU samples processed.
    pub imu_samples: u64,
}

impl StageTimes {
    /// `sim_s / wall_s` (infinite when nothing was timed).
    pub fn realtime_factor(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.sim_s / self.wall_s
        } else {
            f64::INFINITY
        }
    }

    /// The rows of the breakdown: `(stage, seconds)`, the top-level stages summing to `wall_s`
    /// (smoother sub-stages are reported by [`StageTimes::smoother_rows`]).
    pub fn rows(&self) -> [(&'static str, f64); 8] {
        let v = &self.vio;
        [
            ("front-end (ftq-frontends)", v.frontend_s),
            ("VIO input buffering", v.input_s),
            ("track bookkeeping", v.bookkeeping_s),
            ("triangulation", v.triangulation_s),
            ("back-end (pose / smoother)", v.smoother_s),
            ("filters (CF + KF)", self.filters_s),
            ("VIO glue", self.vio_other_s),
            ("other (replay loop)", self.other_s),
        ]
    }

    /// The smoother back-end's split of `smoother_s` (zero with `ground_pose`).
    pub fn smoother_rows(&self) -> [(&'static str, f64); 3] {
        let v = &self.vio;
        [
            ("  smoother: prepare", v.smoother_prepare_s),
            ("  smoother: solve", v.smoother_solve_s),
            ("  smoother: cull", v.smoother_post_s),
        ]
    }
}

impl fmt::Display for StageTimes {
    /// A plain-text table: stage, total ms, ms per frame, share of the wall time; then the
    /// real-time factor.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let frames = self.vio.frames.max(1) as f64;
        let wall = if self.wall_s > 0.0 { self.wall_s } else { 1.0 };
        writeln!(
            f,
            "{:<28} {:>10} {:>12} {:>7}",
            "stage", "total ms", "ms / frame", "share"
        )?;
        let smoother =
            self.vio.smoother_prepare_s + self.vio.smoother_solve_s + self.vio.smoother_post_s
                > 0.0;
        let line = |f: &mut fmt::Formatter<'_>, name: &str, s: f64| {
            writeln!(
                f,
                "{:<28} {:>10.3} {:>12.4} {:>6.1}%",
                name,
                1e3 * s,
                1e3 * s / frames,
                100.0 * s / wall
            )
        };
        for (name, s) in self.rows() {
            line(f, name, s)?;
            if smoother && name.starts_with("back-end") {
                for (n2, s2) in self.smoother_rows() {
                    line(f, n2, s2)?;
                }
            }
        }
        line(f, "wall", self.wall_s)?;
        let w = &self.vio.smoother_work;
        if w.updates > 0 {
            let m = |x: u64| w.mean(x as f64);
            let ms = |x: f64| 1e3 * w.mean(x);
            writeln!(
                f,
                "smoother per update ({} updates, {:.0}% keyframes): {:.1} frames, {:.1} landmarks, \
                 {:.1} reprojection + {:.1} range residuals, {:.2} iterations; solve ms: \
                 linearize {:.3}, schur {:.3}, factorize {:.3}, dogleg {:.3}, trial cost {:.3}",
                w.updates,
                100.0 * m(w.keyframes),
                m(w.window_frames),
                m(w.landmarks),
                m(w.reprojection_factors),
                m(w.range_factors),
                m(w.iterations),
                ms(w.linearize_s),
                ms(w.schur_s),
                ms(w.factorize_s),
                ms(w.dogleg_s),
                ms(w.cost_s),
            )?;
            if w.unsolved > 0 {
                writeln!(
                    f,
                    "smoother: {} more frames without a window solve (motion-only pose)",
                    w.unsolved
                )?;
            }
        }
        write!(
            f,
            "{} frames, {:.3} s of sensor time in {:.3} s wall: {:.1}x real time",
            self.vio.frames,
            self.sim_s,
            self.wall_s,
            self.realtime_factor()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_partition_the_elapsed_time() {
        let t0 = Instant::now();
        let mut lap = Lap::start();
        let mut sum = 0.0;
        for _ in 0..3 {
            std::hint::black_box((0..10_000u64).sum::<u64>());
            sum += lap.split();
        }
        let total = t0.elapsed().as_secs_f64();
        assert!(sum > 0.0 && sum <= total, "{sum} vs {total}");
    }

    #[test]
    fn table_lists_every_stage_and_the_factor() {
        let t = StageTimes {
            vio: VioTimings {
                frontend_s: 0.5,
                smoother_s: 0.2,
                smoother_solve_s: 0.15,
                smoother_prepare_s: 0.05,
                frames: 100,
                ..VioTimings::default()
            },
            filters_s: 0.1,
            other_s: 0.2,
            wall_s: 1.0,
            sim_s: 2.0,
            ..StageTimes::default()
        };
        assert_eq!(t.realtime_factor(), 2.0);
        let s = t.to_string();
        for name in [
            "front-end",
            "bookkeeping",
            "triangulation",
            "smoother: solve",
            "filters",
        ] {
            assert!(s.contains(name), "{name} missing in\n{s}");
        }
        assert!(s.contains("2.0x real time"), "{s}");
        assert!(!s.contains("smoother per update"), "{s}");
        let mut t2 = t;
        t2.vio.smoother_work = crate::vio::SmootherWork {
            updates: 4,
            keyframes: 1,
            window_frames: 40,
            iterations: 8,
            factorize_s: 0.004,
            ..Default::default()
        };
        let s2 = t2.to_string();
        assert!(
            s2.contains("(4 updates, 25% keyframes): 10.0 frames")
                && s2.contains("2.00 iterations")
                && s2.contains("factorize 1.000"),
            "{s2}"
        );
        // 0.5 s over 100 frames = 5 ms per frame, 50 % of the wall.
        assert!(s.contains("5.0000") && s.contains("50.0%"), "{s}");
        assert_eq!(StageTimes::default().realtime_factor(), f64::INFINITY);
    }
}
