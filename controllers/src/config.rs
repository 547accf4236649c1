//! Controller configuration: one serde enum, so an experiment swaps NDI for LQR with one line.
//!
//! ```toml
//! [controller]
//! type = "lqr"                 # or "ndi"
//! [controller.attitude]        # optional: NdiGains for "ndi", LqrWeights for "lqr"
//! q_attitude = 4e4
//! [controller.common.position] # optional: the shared cascade (CommonConfig)
//! kp = [1.0, 1.0, 10.0]
//! ```
//!
//! Every struct denies unknown keys and every field has a documented default, so `type = "ndi"`
//! alone is a complete configuration (the paper's controller). [`build`] validates the whole
//! configuration and returns a boxed [`Controller`].

use crate::controller::Controller;
use crate::ftc::{CommonConfig, FaultTolerant};
use crate::lqr::{LqrLaw, LqrWeights};
use crate::ndi::{NdiGains, NdiLaw};
use ftq_core::vehicle::VehicleParams;
use serde::{Deserialize, Serialize};

/// Which controller, with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControllerConfig {
    /// Fault-tolerant NDI (Sun et al. 2021).
    Ndi {
        #[serde(default)]
        attitude: NdiGains,
        #[serde(default)]
        common: CommonConfig,
    },
    /// LQR about the relaxed hover (Mueller & D'Andrea 2014).
    Lqr {
        #[serde(default)]
        attitude: LqrWeights,
        #[serde(default)]
        common: CommonConfig,
    },
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig::Ndi {
            attitude: NdiGains::default(),
            common: CommonConfig::default(),
        }
    }
}

impl ControllerConfig {
    /// The default NDI configuration.
    pub fn ndi() -> Self {
        Self::default()
    }

    /// The default LQR configuration.
    pub fn lqr() -> Self {
        ControllerConfig::Lqr {
            attitude: LqrWeights::default(),
            common: CommonConfig::default(),
        }
    }

    /// The shared part.
    pub fn common(&self) -> &CommonConfig {
        match self {
            ControllerConfig::Ndi { common, .. } | ControllerConfig::Lqr { common, .. } => common,
        }
    }

    /// The shared part, mutable.
    pub fn common_mut(&mut self) -> &mut CommonConfig {
        match self {
            ControllerConfig::Ndi { common, .. } | ControllerConfig::Lqr { common, .. } => common,
        }
    }

    /// Check every value; the error names the first bad one.
    pub fn validate(&self, vehicle: &VehicleParams) -> Result<(), ConfigError> {
        let bad = ConfigError::Invalid;
        let c = self.common();
        c.airframe.model(vehicle.clone()).validate().map_err(bad)?;
        c.position.validate("common.position").map_err(bad)?;
        c.nominal
            .position
            .validate("common.nominal.position")
            .map_err(bad)?;
        for (n, v) in [
            ("common.nominal.attitude_kp", c.nominal.attitude_kp),
            ("common.nominal.attitude_kd", c.nominal.attitude_kd),
        ] {
            if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(bad(format!("{n} must be finite and >= 0, got {v:?}")));
            }
        }
        let pa = &c.primary_axis;
        if !(pa.horizontal.is_finite() && (0.0..0.9).contains(&pa.horizontal)) {
            return Err(bad(format!(
                "common.primary_axis.horizontal must be in [0, 0.9), got {}",
                pa.horizontal
            )));
        }
        for (n, v) in [
            ("hold_vertical_s", pa.hold_vertical_s),
            ("ramp_s", pa.ramp_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!(
                    "common.primary_axis.{n} must be >= 0, got {v}"
                )));
            }
        }
        if !(c.thrust_tilt_floor.is_finite() && (0.0..=1.0).contains(&c.thrust_tilt_floor)) {
            return Err(bad(format!(
                "common.thrust_tilt_floor must be in [0, 1], got {}",
                c.thrust_tilt_floor
            )));
        }
        if let crate::allocation::AllocationMethod::Qp(w) = c.allocation {
            for (n, v) in [
                ("thrust", w.thrust),
                ("roll_pitch", w.roll_pitch),
                ("yaw", w.yaw),
                ("regularization", w.regularization),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(format!("common.allocation.{n} must be > 0, got {v}")));
                }
            }
        }
        if let Some(d) = &c.detection {
            d.validate().map_err(bad)?;
        }
        if let Some(f) = &c.setpoint_filter
            && !(f.duration_s.is_finite()
                && f.duration_s > 0.0
                && f.steepness.is_finite()
                && f.steepness > 0.0)
        {
            return Err(bad(format!(
                "common.setpoint_filter: duration_s and steepness must be > 0, got {f:?}"
            )));
        }
        if !(c.max_dt_s.is_finite() && c.max_dt_s > 0.0) {
            return Err(bad(format!(
                "common.max_dt_s must be > 0, got {}",
                c.max_dt_s
            )));
        }
        match self {
            ControllerConfig::Ndi { attitude, .. } => attitude.validate().map_err(bad),
            ControllerConfig::Lqr { attitude, .. } => attitude.validate().map_err(bad),
        }
    }
}

/// A configuration that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("controller config: {0}")]
    Invalid(String),
}

/// Build the configured controller for `vehicle` (validated first).
pub fn build(
    config: &ControllerConfig,
    vehicle: &VehicleParams,
) -> Result<Box<dyn Controller>, ConfigError> {
    config.validate(vehicle)?;
    let common = config.common().clone();
    let model = common.airframe.model(vehicle.clone());
    Ok(match config {
        ControllerConfig::Ndi { attitude, .. } => {
            Box::new(FaultTolerant::new(model, common, NdiLaw::new(*attitude)))
        }
        ControllerConfig::Lqr { attitude, .. } => {
            Box::new(FaultTolerant::new(model, common, LqrLaw::new(*attitude)))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_selects_the_controller() {
        let v = VehicleParams::default();
        let c: ControllerConfig = toml::from_str("type = \"lqr\"").unwrap();
        assert_eq!(c, ControllerConfig::lqr());
        assert_eq!(build(&c, &v).unwrap().name(), "lqr");
        let c: ControllerConfig = toml::from_str("type = \"ndi\"").unwrap();
        assert_eq!(build(&c, &v).unwrap().name(), "ndi");
    }

    #[test]
    fn nested_overrides_and_round_trip() {
        let text = r#"
type = "ndi"
[attitude]
kp = 150.0
[common.position]
kp = [2.0, 2.0, 8.0]
[common.allocation]
method = "exact"
[common.detection]
threshold = 0.08
"#;
        let c: ControllerConfig = toml::from_str(text).unwrap();
        match &c {
            ControllerConfig::Ndi { attitude, common } => {
                assert_eq!(attitude.kp, 150.0);
                assert_eq!(attitude.kd, 30.0);
                assert_eq!(common.position.kp, [2.0, 2.0, 8.0]);
                assert_eq!(common.position.kd, [2.0, 2.0, 8.0]);
                assert_eq!(
                    common.allocation,
                    crate::allocation::AllocationMethod::Exact
                );
                assert_eq!(common.detection.unwrap().threshold, 0.08);
            }
            _ => panic!("wrong variant"),
        }
        let back: ControllerConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        for text in [
            "type = \"ndi\"\nkpp = 1.0",
            "type = \"ndi\"\n[attitude]\nkpp = 1.0",
            "type = \"lqr\"\n[common.position]\nfoo = 1",
            "type = \"pid\"",
        ] {
            let e = toml::from_str::<ControllerConfig>(text)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("kpp") || e.contains("foo") || e.contains("pid"),
                "{e}"
            );
        }
        let mut c = ControllerConfig::lqr();
        c.common_mut().position.kp[0] = f64::NAN;
        let e = build(&c, &VehicleParams::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("common.position.kp"), "{e}");
        let mut c = ControllerConfig::ndi();
        c.common_mut().primary_axis.horizontal = 2.0;
        assert!(
            build(&c, &VehicleParams::default())
                .unwrap_err()
                .to_string()
                .contains("horizontal")
        );
    }
}
