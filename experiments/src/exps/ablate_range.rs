//! Range-factor ablation (the study the paper motivates): how much does the range sensor carry
//! the scale and the height of the VIO?
//!
//! 1. Shared datasets: logs of the square flight (motion makes the scale observable) are recorded once per camera and seed (the controller
//!    on the true state, as `ftq record` does) into `datasets/`, and reused by every setting.
//! 2. Open loop: each log is replayed through the estimator under each setting; ATE (4-DoF
//!    aligned), unaligned position error and the scale error |s - 1| are reported, with `s` the
//!    local metric scale (median Sim(3) scale over 10 s windows, `ftq_data::metrics::scale`: a
//!    single fit over the whole log would read the estimate's slow yaw drift as scale).
//! 3. Closed loop: the same settings fly the square with the onboard estimator in the loop.
//!
//! A setting is a list of estimator-config overrides (`dotted.key = json value`), applied to the
//! serialized [`EstimatorConfig`] and parsed back, so an unknown key is an error naming it.

use super::common::{csv_table, markdown_table, mean_std};
use crate::cmd::replay::load_log;
use crate::flight::{EstimatorMode, FlightOptions, fly};
use crate::scenarios;
use crate::sweep::{CellResult, Experiment, write_atomic};
use anyhow::{Context, Result, bail};
use ftq_data::metrics::{LocalScaleOptions, local_scale};
use ftq_estimator::EstimatorConfig;
use ftq_estimator::replay::{ReplayOptions, gt_at, replay};
use ftq_sim::scenario::CameraChoice;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The settings compared: name and overrides.
pub fn settings() -> Vec<(&'static str, Vec<(&'static str, Value)>)> {
    use serde_json::json;
    // The range factor lives in the factor-graph smoother back-end, so every setting runs it.
    let smoother = || ("vio.backend", json!("smoother"));
    vec![
        ("range factor w=10 (paper)", vec![smoother()]),
        (
            "range factor off",
            vec![
                smoother(),
                ("vio.smoother.range_factor.enabled", json!(false)),
            ],
        ),
        (
            "range factor w=1",
            vec![
                smoother(),
                ("vio.smoother.range_factor.sqrt_info", json!(1.0)),
            ],
        ),
        (
            "range factor w=100",
            vec![
                smoother(),
                ("vio.smoother.range_factor.sqrt_info", json!(100.0)),
            ],
        ),
        (
            "range triangulation off",
            vec![smoother(), ("vio.use_range", json!(false))],
        ),
    ]
}

/// Apply `dotted.key = value` overrides to a config; unknown keys are errors.
pub fn apply_overrides(
    cfg: &EstimatorConfig,
    overrides: &[(&str, Value)],
) -> Result<EstimatorConfig> {
    let mut v = serde_json::to_value(cfg)?;
    for (key, val) in overrides {
        let mut node = &mut v;
        let parts: Vec<&str> = key.split('.').collect();
        for (i, p) in parts.iter().enumerate() {
            let Some(obj) = node.as_object_mut() else {
                bail!("estimator config override `{key}`: `{p}` is not inside a table");
            };
            if !obj.contains_key(*p) {
                bail!("estimator config override `{key}`: no key `{p}` in the estimator config");
            }
            if i + 1 == parts.len() {
                obj.insert(p.to_string(), val.clone());
                break;
            }
            node = obj.get_mut(*p).expect("checked above");
        }
    }
    EstimatorConfig::from_json_str(&v.to_string()).context("estimator config after overrides")
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// `replay` (open loop on a recorded log) or `closed_loop`.
    pub mode: String,
    pub setting: String,
    pub camera: String,
    pub seed: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Position RMSE after position+yaw alignment (m) (replay) or flight RMSE to the reference
    /// (closed loop).
    #[serde(with = "crate::serde_nan")]
    pub error_m: f64,
    /// Position RMSE without alignment (m).
    #[serde(with = "crate::serde_nan")]
    pub unaligned_m: f64,
    /// |s - 1| of the Sim(3) alignment of the estimate to the truth.
    #[serde(with = "crate::serde_nan")]
    pub scale_error: f64,
    pub crashed: bool,
    pub tracking_losses: u64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct AblateRange {
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Skip the closed-loop part.
    #[arg(long)]
    pub open_loop_only: bool,
}

impl Default for AblateRange {
    fn default() -> Self {
        AblateRange {
            seeds: 1,
            open_loop_only: false,
        }
    }
}

fn camera(c: &str) -> CameraChoice {
    if c == "events" {
        CameraChoice::Events
    } else {
        CameraChoice::Frames
    }
}

impl AblateRange {
    /// The shared dataset for (camera, seed): recorded on first use (the ground-truth-controlled
    /// spinning hover), reused afterwards.
    ///
    /// Cells of one sweep that share a dataset run in parallel: the first records it while the
    /// others wait on a per-dataset lock. Across processes (cluster tasks) each recorder writes
    /// its own temporary file and the atomic rename publishes one of the identical copies.
    pub fn dataset(&self, dir: &Path, cam: &str, seed: u64) -> Result<PathBuf> {
        let path = dir
            .join("datasets")
            .join(format!("square-{cam}-seed{seed}.mcap"));
        let lock = dataset_lock(&path);
        let _guard = lock.lock().unwrap_or_else(|e| e.into_inner());
        if path.exists() {
            return Ok(path);
        }
        let sc =
            scenarios::with_overrides(scenarios::square(), Some(camera(cam)), None, Some(seed))?;
        let tmp = path.with_extension(format!("mcap.{}.tmp", std::process::id()));
        let mut o = FlightOptions::new(sc);
        o.estimator = EstimatorMode::Truth;
        o.log_path = Some(tmp.clone());
        let (s, _) = fly(&o)?;
        if s.crashed {
            bail!(
                "recording {}: the flight crashed ({:?})",
                path.display(),
                s.crash_reason
            );
        }
        std::fs::rename(&tmp, &path).with_context(|| format!("renaming to {}", path.display()))?;
        Ok(path)
    }
}

/// The in-process lock of one dataset path.
fn dataset_lock(path: &Path) -> std::sync::Arc<std::sync::Mutex<()>> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    static LOCKS: OnceLock<Mutex<HashMap<PathBuf, Arc<Mutex<()>>>>> = OnceLock::new();
    let mut map = LOCKS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    map.entry(path.to_path_buf()).or_default().clone()
}

fn overrides_of(name: &str) -> Result<Vec<(&'static str, Value)>> {
    settings()
        .into_iter()
        .find(|(n, _)| *n == name)
        .map(|(_, o)| o)
        .with_context(|| format!("unknown setting `{name}`"))
}

impl Experiment for AblateRange {
    type Cell = Cell;
    type Row = Row;
    fn name(&self) -> &'static str {
        "ablate_range"
    }
    fn cells(&self) -> Vec<Cell> {
        let mut v = Vec::new();
        let modes: &[&str] = if self.open_loop_only {
            &["replay"]
        } else {
            &["replay", "closed_loop"]
        };
        for mode in modes {
            for (setting, _) in settings() {
                for cam in ["frames", "events"] {
                    for seed in 1..=self.seeds {
                        v.push(Cell {
                            mode: mode.to_string(),
                            setting: setting.into(),
                            camera: cam.into(),
                            seed,
                        });
                    }
                }
            }
        }
        v
    }
    fn run_cell(&self, c: &Cell, dir: &Path) -> Result<Row> {
        let mut cfg = apply_overrides(&EstimatorConfig::default(), &overrides_of(&c.setting)?)?;
        if c.mode == "closed_loop" {
            let sc = scenarios::with_overrides(
                scenarios::square(),
                Some(camera(&c.camera)),
                None,
                Some(c.seed),
            )?;
            let mut o = FlightOptions::new(sc);
            o.estimator = EstimatorMode::Onboard;
            o.estimator_config = cfg;
            let (s, rec) = fly(&o)?;
            let scale = scale_error(&rec.t_s, &rec.p_est, &rec.p_true);
            return Ok(Row {
                error_m: s.rmse_m,
                unaligned_m: s.ate_m,
                scale_error: scale,
                crashed: s.crashed,
                tracking_losses: s.tracking_losses,
            });
        }
        let log = self.dataset(dir, &c.camera, c.seed)?;
        let streams = load_log(&log)?;
        // The range sensor's mount: from the log (`body -> range` on /tf_static), as `ftq replay`
        // takes it (`build_estimator`); logs recorded before the mount was logged keep the
        // scenario's, the one the datasets are recorded from (not marked as set, so that the
        // log's mount replaces it).
        cfg.height.p_rinb = scenarios::square().sensors.range.p_SinB;
        cfg.height.p_rinb_set = false;
        cfg.vio.frontend = if c.camera == "events" {
            ftq_estimator::FrontendKind::Events
        } else {
            ftq_estimator::FrontendKind::Frames
        };
        let est = ftq_estimator::build_estimator(&cfg, &streams)?;
        let rep = replay(&streams, est, &ReplayOptions::default())?;
        let score = rep
            .score
            .context("the log has no ground truth to score against")?;
        let (mut t, mut pe, mut pt) = (Vec::new(), Vec::new(), Vec::new());
        for s in rep.trajectory.iter().step_by(10) {
            if let Some((p, _)) = gt_at(&streams.ground_truth, s.t_ns) {
                t.push(ftq_core::time::ns_to_s(s.t_ns));
                pe.push(s.p_BinW);
                pt.push(p);
            }
        }
        Ok(Row {
            error_m: score.ate_m,
            unaligned_m: score.ate_unaligned_m,
            scale_error: scale_error(&t, &pe, &pt),
            crashed: false,
            tracking_losses: rep.stats.tracking_losses,
        })
    }
    fn report(&self, results: &[CellResult<Cell, Row>], dir: &Path) -> Result<()> {
        let header = [
            "mode",
            "setting",
            "camera",
            "error (m)",
            "unaligned (m)",
            "scale error",
            "crashes",
            "tracking losses",
            "failed cells",
        ];
        let mut rows = Vec::new();
        for mode in ["replay", "closed_loop"] {
            for (setting, _) in settings() {
                for cam in ["frames", "events"] {
                    let sel: Vec<&CellResult<Cell, Row>> = results
                        .iter()
                        .filter(|r| {
                            r.cell.mode == mode && r.cell.setting == setting && r.cell.camera == cam
                        })
                        .collect();
                    if sel.is_empty() {
                        continue;
                    }
                    let ok: Vec<&Row> = sel.iter().filter_map(|r| r.row.as_ref()).collect();
                    let f = |g: fn(&Row) -> f64| {
                        let v: Vec<f64> = ok
                            .iter()
                            .filter(|r| !r.crashed)
                            .map(|r| g(r))
                            .filter(|x| x.is_finite())
                            .collect();
                        let (m, s) = mean_std(&v);
                        if v.is_empty() {
                            "-".to_string()
                        } else {
                            format!("{m:.3} +- {s:.3}")
                        }
                    };
                    let errors: Vec<String> = sel.iter().filter_map(|r| r.error.clone()).collect();
                    rows.push(vec![
                        mode.to_string(),
                        setting.to_string(),
                        cam.to_string(),
                        f(|r| r.error_m),
                        f(|r| r.unaligned_m),
                        f(|r| r.scale_error),
                        format!("{}/{}", ok.iter().filter(|r| r.crashed).count(), ok.len()),
                        format!("{}", ok.iter().map(|r| r.tracking_losses).sum::<u64>()),
                        if errors.is_empty() {
                            "0".into()
                        } else {
                            format!("{}: {}", errors.len(), errors[0].replace('|', "/"))
                        },
                    ]);
                }
            }
        }
        let md = format!(
            "# Range-factor ablation\n\n`replay`: open loop on the shared recorded logs (error = ATE after position+yaw alignment); \
             `closed_loop`: the onboard estimator in the loop (error = position RMSE to the setpoint). \
             Scale error: |s - 1| for the estimate's local metric scale s (median Sim(3) scale over 10 s windows; \
             one fit over the whole log would read the slow yaw drift as scale).\n\n{}",
            markdown_table(&header, &rows)
        );
        write_atomic(&dir.join("ablate_range.md"), md.as_bytes())?;
        write_atomic(
            &dir.join("ablate_range.csv"),
            csv_table(&header, &rows).as_bytes(),
        )
    }
}

/// `|s - 1|` for the local metric scale `s` of the estimate (median Sim(3) scale over 10 s
/// windows, see `ftq_data::metrics::scale`); NaN when no window moved enough to measure it.
pub fn scale_error(
    t: &[f64],
    est: &[nalgebra::Vector3<f64>],
    truth: &[nalgebra::Vector3<f64>],
) -> f64 {
    match local_scale(t, est, truth, &LocalScaleOptions::default()) {
        Ok(s) => (s.median - 1.0).abs(),
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_setting_is_a_valid_config_and_unknown_keys_fail() {
        for (name, o) in settings() {
            apply_overrides(&EstimatorConfig::default(), &o)
                .unwrap_or_else(|e| panic!("{name}: {e:#}"));
        }
        let e = apply_overrides(
            &EstimatorConfig::default(),
            &[("vio.no_such_key", serde_json::json!(1))],
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("no_such_key"), "{e:#}");
    }
}
