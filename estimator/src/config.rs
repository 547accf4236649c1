//! The estimator's configuration: one serde struct (TOML or JSON), unknown keys rejected, every
//! field optional (defaults are the paper's values, DESIGN.md).
//!
//! ```toml
//! d_ba = [0.0102, -0.0053, -0.0021]
//! [cf]
//! mode = "rotation_corrected"   # or "standard"
//! kp = 0.05
//! [height.kf]
//! gate_chi2 = 16.0
//! [vio]
//! frontend = "frames"           # or "events"
//! ```

use crate::cf::CfConfig;
use crate::error::EstimatorError;
use crate::kf::{HeightKfConfig, HorizontalKfConfig};
use serde::{Deserialize, Serialize};

/// Which visual front-end the VIO uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrontendKind {
    Frames,
    Events,
}

impl std::str::FromStr for FrontendKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "frames" => Ok(FrontendKind::Frames),
            "events" => Ok(FrontendKind::Events),
            other => Err(format!(
                "unknown front-end `{other}` (expected `frames` or `events`)"
            )),
        }
    }
}

/// How the fusion uses VIO poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Feed VIO x, y into the horizontal Kalman filter.
    pub fuse_position: bool,
    /// Feed VIO yaw into the complementary filter.
    pub fuse_yaw: bool,
    /// Feed VIO z into the height filter when there is no range sensor reading for this long (s).
    pub vio_height_after_s: f64,
    /// VIO poses supported by fewer tracks are ignored.
    pub min_support: usize,
}

impl Default for FusionConfig {
    fn default() -> Self {
        FusionConfig {
            fuse_position: true,
            fuse_yaw: true,
            vio_height_after_s: 0.5,
            min_support: 0,
        }
    }
}

/// The whole estimator configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// IMU position relative to the c.g., body axes (m).
    pub d_ba: [f64; 3],
    pub cf: CfConfig,
    pub height: HeightKfConfig,
    pub horizontal: HorizontalKfConfig,
    pub fusion: FusionConfig,
    pub vio: crate::pipeline::VioConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            d_ba: ftq_core::vehicle::VehicleParams::default().d_ba,
            cf: CfConfig::default(),
            height: HeightKfConfig::default(),
            horizontal: HorizontalKfConfig::default(),
            fusion: FusionConfig::default(),
            vio: crate::pipeline::VioConfig::default(),
        }
    }
}

impl EstimatorConfig {
    /// Check every value; the error names the first bad one.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let err = EstimatorError::Config;
        if self.d_ba.iter().any(|v| !v.is_finite()) {
            return Err(err(format!("d_ba must be finite, got {:?}", self.d_ba)));
        }
        self.cf.validate().map_err(err)?;
        self.height.kf.validate("height.kf").map_err(err)?;
        self.horizontal.kf.validate("horizontal.kf").map_err(err)?;
        if !(self.height.max_tilt_deg > 0.0 && self.height.max_tilt_deg < 90.0) {
            return Err(err(format!(
                "height.max_tilt_deg must be in (0, 90), got {}",
                self.height.max_tilt_deg
            )));
        }
        if !(self.fusion.vio_height_after_s.is_finite() && self.fusion.vio_height_after_s >= 0.0) {
            return Err(err("fusion.vio_height_after_s must be >= 0".into()));
        }
        self.vio.validate().map_err(err)?;
        Ok(())
    }

    /// Parse a TOML configuration (unknown keys are errors) and validate it.
    /// The configuration for a log whose `body -> range` mount is `log_mount` (`p_SinB`, body
    /// axes; `None` when the log does not carry one): the log's mount replaces `height.p_rinb`
    /// unless the configuration set it explicitly ([`HeightKfConfig::p_rinb_set`]: the
    /// document gave it), which then wins. The one place of this rule
    /// ([`crate::build_estimator`] applies it).
    pub fn with_range_mount(&self, log_mount: Option<nalgebra::Vector3<f64>>) -> EstimatorConfig {
        let mut c = self.clone();
        if let (Some(p), false) = (log_mount, self.height.p_rinb_set) {
            c.height.p_rinb = p.into();
        }
        c
    }

    pub fn from_toml_str(s: &str) -> Result<Self, EstimatorError> {
        let cfg: EstimatorConfig =
            toml::from_str(s).map_err(|e| EstimatorError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parse a JSON configuration (unknown keys are errors) and validate it.
    pub fn from_json_str(s: &str) -> Result<Self, EstimatorError> {
        let cfg: EstimatorConfig =
            serde_json::from_str(s).map_err(|e| EstimatorError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_unknown_keys_fail() {
        let c = EstimatorConfig::default();
        c.validate().unwrap();
        let s = toml::to_string(&c).unwrap();
        assert_eq!(EstimatorConfig::from_toml_str(&s).unwrap(), c);
        let partial = EstimatorConfig::from_toml_str("[cf]\nmode = \"standard\"\n").unwrap();
        assert_eq!(partial.cf.mode, crate::cf::CfMode::Standard);
        let e = EstimatorConfig::from_toml_str("[cf]\nkpp = 1.0\n").unwrap_err();
        assert!(e.to_string().contains("kpp"), "{e}");
        let e = EstimatorConfig::from_toml_str("[cf]\nkp = -1.0\n").unwrap_err();
        assert!(e.to_string().contains("cf.kp"), "{e}");
    }

    #[test]
    fn the_logs_range_mount_is_used_unless_the_config_sets_it() {
        let log = Some(nalgebra::Vector3::new(0.0, 0.0, -0.03));
        let plain = EstimatorConfig::from_toml_str("[vio]\n").unwrap();
        assert!(!plain.height.p_rinb_set);
        assert_eq!(plain.with_range_mount(log).height.p_rinb, [0.0, 0.0, -0.03]);
        // a log without a mount leaves the configuration's value
        assert_eq!(plain.with_range_mount(None).height.p_rinb, [0.0; 3]);
        let toml =
            EstimatorConfig::from_toml_str("[height]\np_rinb = [0.0, 0.0, -0.05]\n").unwrap();
        let json =
            EstimatorConfig::from_json_str(r#"{"height": {"p_rinb": [0.0, 0.0, -0.05]}}"#).unwrap();
        for c in [toml, json] {
            assert!(c.height.p_rinb_set);
            assert_eq!(c.with_range_mount(log).height.p_rinb, [0.0, 0.0, -0.05]);
        }
        // other height keys do not count as setting the mount; unknown keys stay errors
        let c = EstimatorConfig::from_toml_str("[height]\nmax_tilt_deg = 45.0\n").unwrap();
        assert!(!c.height.p_rinb_set);
        assert_eq!(c.with_range_mount(log).height.p_rinb, [0.0, 0.0, -0.03]);
        let e = EstimatorConfig::from_toml_str("[height]\np_rin = [0.0, 0.0, 0.0]\n").unwrap_err();
        assert!(e.to_string().contains("p_rin"), "{e}");
        // a mount chosen in code wins when marked so
        let mut coded = EstimatorConfig::default();
        coded.height.p_rinb = [0.01, 0.0, -0.02];
        coded.height.p_rinb_set = true;
        assert_eq!(
            coded.with_range_mount(log).height.p_rinb,
            [0.01, 0.0, -0.02]
        );
    }

    #[test]
    fn partial_smoother_tables_keep_the_estimator_defaults() {
        let d = crate::pipeline::default_smoother_config();
        assert_ne!(d, ftq_factors::smoother::SmootherConfig::default());
        let c = EstimatorConfig::from_toml_str(
            "[vio.smoother.range_factor]\nenabled = false\n[vio.smoother.window]\nkeyframes = 7\n",
        )
        .unwrap();
        let s = &c.vio.smoother;
        assert!(!s.range_factor.enabled);
        assert_eq!(s.window.keyframes, 7);
        assert_eq!(s.window.recent_frames, d.window.recent_frames);
        assert_eq!(s.solver, d.solver);
        assert_eq!(
            s.range_factor.max_landmarks_per_frame,
            d.range_factor.max_landmarks_per_frame
        );
        let j = EstimatorConfig::from_json_str(
            r#"{"vio": {"smoother": {"solver": {"max_iterations": 3}}}}"#,
        )
        .unwrap();
        assert_eq!(j.vio.smoother.solver.max_iterations, 3);
        assert_eq!(j.vio.smoother.window, d.window);
        for bad in [
            "[vio.smoother.solver]\nmax_iteration = 2\n",
            "[vio.smoother]\nwindoww = 1\n",
        ] {
            let e = EstimatorConfig::from_toml_str(bad).unwrap_err().to_string();
            assert!(e.contains("max_iteration") || e.contains("windoww"), "{e}");
        }
        let e = EstimatorConfig::from_toml_str("[vio.smoother.solver]\nmax_iterations = 1.5\n")
            .unwrap_err();
        assert!(e.to_string().contains("vio.smoother"), "{e}");
    }

    #[test]
    fn smoother_solve_schedule_and_unsolved_pose_parse() {
        use crate::pipeline::UnsolvedPose;
        use ftq_factors::smoother::SolveSchedule;
        let d = EstimatorConfig::default();
        assert_eq!(d.vio.smoother.solve, SolveSchedule::Keyframes);
        assert_eq!(d.vio.unsolved_pose, UnsolvedPose::MotionOnly);
        let c = EstimatorConfig::from_toml_str(
            "[vio]\nbackend = \"smoother\"\nunsolved_pose = \"prediction\"\n\
             [vio.smoother]\nsolve = \"every_frame\"\nmax_unsolved_frames = 2\n",
        )
        .unwrap();
        assert_eq!(c.vio.smoother.solve, SolveSchedule::EveryFrame);
        assert_eq!(c.vio.smoother.max_unsolved_frames, 2);
        assert_eq!(c.vio.unsolved_pose, UnsolvedPose::Prediction);
        // the rest of the smoother table keeps the estimator's defaults
        assert_eq!(
            c.vio.smoother.solver,
            crate::pipeline::default_smoother_config().solver
        );
        for (bad, word) in [
            ("[vio.smoother]\nsolve = \"sometimes\"\n", "sometimes"),
            ("[vio]\nunsolved_pose = \"guess\"\n", "guess"),
            ("[vio.smoother]\nsolve = 3\n", "vio.smoother"),
        ] {
            let e = EstimatorConfig::from_toml_str(bad).unwrap_err().to_string();
            assert!(e.contains(word), "{bad}: {e}");
        }
    }

    /// A bad `[vio.smoother]` table is an error at load time naming its key(s) (the smoother
    /// itself is built only at the first frame, where the error would be a lost VIO).
    #[test]
    fn bad_smoother_tables_are_load_errors_naming_the_key() {
        crate::pipeline::default_smoother_config()
            .validate()
            .unwrap();
        for (bad, words) in [
            (
                "[vio.smoother]\nmin_solve_interval_frames = 0\n",
                &["vio.smoother.min_solve_interval_frames"][..],
            ),
            (
                "[vio.smoother.window]\nkeyframes = 1\n",
                &["vio.smoother.window.keyframes"],
            ),
            (
                "[vio.smoother.solver]\nmax_iterations = 0\n",
                &["vio.smoother.solver.max_iterations"],
            ),
            // the estimator's max_unsolved_frames = 9: an interval of 11 could never act
            (
                "[vio.smoother]\nmin_solve_interval_frames = 11\n",
                &["min_solve_interval_frames", "max_unsolved_frames"],
            ),
            (
                "[vio.smoother.landmarks]\nmax_solved = 5\n",
                &["vio.smoother.landmarks.max_solved", "keyframe.min_tracked"],
            ),
        ] {
            let e = EstimatorConfig::from_toml_str(bad).unwrap_err().to_string();
            assert!(words.iter().all(|w| e.contains(w)), "{bad}: {e}");
        }
        // the longest interval that still acts, and a cap at keyframe.min_tracked, are fine
        EstimatorConfig::from_toml_str(
            "[vio.smoother]\nmin_solve_interval_frames = 10\n[vio.smoother.landmarks]\nmax_solved = 20\n",
        )
        .unwrap();
    }

    /// The tracker keys of `[vio]` parse, default to ftq-frontends' own values (so the default
    /// front-end is unchanged), turn off at 0 and reject bad values.
    #[test]
    fn tracker_keys_parse_with_the_front_end_defaults() {
        use ftq_frontends::tracker::TrackerParams;
        let d = EstimatorConfig::default().vio;
        let t = d.tracker_params();
        let f = TrackerParams::default();
        assert_eq!(t.flow_prior, f.flow_prior);
        assert_eq!(t.coarse_on_demand_px, f.coarse_on_demand_px);
        assert_eq!(t.fb_skip_below_px, f.fb_skip_below_px);
        let c = EstimatorConfig::from_toml_str(
            "[vio]\nflow_prior = false\ncoarse_on_demand_px = 0.0\nfb_skip_below_px = 0.5\n",
        )
        .unwrap();
        let t = c.vio.tracker_params();
        assert!(!t.flow_prior);
        assert_eq!(t.coarse_on_demand_px, None);
        assert_eq!(t.fb_skip_below_px, Some(0.5));
        let j = EstimatorConfig::from_json_str(r#"{"vio": {"fb_skip_below_px": 0}}"#).unwrap();
        assert_eq!(j.vio.tracker_params().fb_skip_below_px, None);
        for (bad, word) in [
            (
                "[vio]\ncoarse_on_demand_px = -1.0\n",
                "vio.coarse_on_demand_px",
            ),
            ("[vio]\nfb_skip_below_px = nan\n", "vio.fb_skip_below_px"),
            ("[vio]\nflow_priors = true\n", "flow_priors"),
        ] {
            let e = EstimatorConfig::from_toml_str(bad).unwrap_err().to_string();
            assert!(e.contains(word), "{bad}: {e}");
        }
    }
}
