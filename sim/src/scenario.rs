//! Scenario description (TOML): start, take-off, setpoints, rotor failure, lighting, ground,
//! sensors and seed. Unknown keys are rejected by serde (`deny_unknown_fields`) and
//! [`Scenario::validate`] rejects impossible values with a message naming them.
//!
//! ```toml
//! name = "hover-failure"
//! seed = 7
//! duration_s = 12.0
//!
//! [start]
//! position = [0.0, 0.0, 0.0]   # on the ground (z = landing-gear clearance is added)
//! yaw_deg = 0.0
//! hovering = false             # true: start in the air at `position` with hover thrust
//!
//! [takeoff]                    # optional: a vertical ramp from the start to `height_m`
//! height_m = 2.0
//! duration_s = 3.0
//!
//! [[setpoints]]                # optional: from t_s on, hold `position`
//! t_s = 5.0
//! position = [0.0, 0.0, 2.0]
//!
//! [failure]                    # optional: complete failure of `rotor` at `time_s`
//! time_s = 6.0
//! rotor = 2
//!
//! [lighting]
//! env_lux = 500.0
//!
//! [sensors]
//! camera = "frames"            # "frames", "events", "both" or "none"
//!
//! [sensors.imu]                # any ImuParams field, e.g. rate_hz = 200.0
//! [sensors.range]
//! [sensors.frame_camera]
//! [sensors.event_camera]      # e.g. sampling = "adaptive" (default) or "uniform"
//! [ground]                     # TextureSpec: kind = "procedural" (seed, size, texel_m,
//!                              # mean_reflectance) or "png" (path, texel_m, mean_reflectance)
//! [dynamics]                   # DynamicsParams (vehicle, motor_time_constant_s, ...)
//! ```

use crate::dynamics::DynamicsParams;
use crate::error::{SimError, invalid, non_negative, positive};
use crate::event_camera::EventCameraParams;
use crate::frame_camera::FrameCameraParams;
use crate::imu::ImuParams;
use crate::range::RangeParams;
use crate::world::{Lighting, TextureSpec};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Initial condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Start {
    /// Start position of the c.g. (m); on the ground the landing-gear clearance is added to z.
    pub position: [f64; 3],
    /// Initial yaw (deg).
    pub yaw_deg: f64,
    /// Start hovering in the air (hover thrust, level) instead of at rest on the ground.
    pub hovering: bool,
    /// Height of the c.g. above the ground when resting on the landing gear (m).
    pub ground_clearance_m: f64,
}

impl Default for Start {
    fn default() -> Self {
        Start {
            position: [0.0; 3],
            yaw_deg: 0.0,
            hovering: false,
            ground_clearance_m: 0.08,
        }
    }
}

/// A vertical take-off ramp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Takeoff {
    /// Target height of the c.g. (m).
    pub height_m: f64,
    /// Ramp duration (s).
    pub duration_s: f64,
}

/// Hold `position` from `t_s` on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setpoint {
    pub t_s: f64,
    pub position: [f64; 3],
}

/// A scripted complete rotor failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    pub time_s: f64,
    pub rotor: usize,
}

/// Which camera is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CameraChoice {
    #[default]
    Frames,
    Events,
    Both,
    None,
}

impl CameraChoice {
    /// Frames are rendered.
    pub fn frames(self) -> bool {
        matches!(self, CameraChoice::Frames | CameraChoice::Both)
    }
    /// Events are rendered.
    pub fn events(self) -> bool {
        matches!(self, CameraChoice::Events | CameraChoice::Both)
    }
}

/// Sensor suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    pub camera: CameraChoice,
    pub imu: ImuParams,
    pub range: RangeParams,
    pub frame_camera: FrameCameraParams,
    pub event_camera: EventCameraParams,
    /// Period of the event packets (s).
    pub event_packet_period_s: f64,
}

impl Default for Sensors {
    fn default() -> Self {
        Sensors {
            camera: CameraChoice::Frames,
            imu: ImuParams::default(),
            range: RangeParams::default(),
            frame_camera: FrameCameraParams::default(),
            event_camera: EventCameraParams::default(),
            event_packet_period_s: 0.005,
        }
    }
}

/// A complete simulation scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    /// Seed of every random draw of the run.
    pub seed: u64,
    /// Length of the run (s).
    pub duration_s: f64,
    #[serde(default)]
    pub start: Start,
    #[serde(default)]
    pub takeoff: Option<Takeoff>,
    #[serde(default)]
    pub setpoints: Vec<Setpoint>,
    #[serde(default)]
    pub failure: Option<Failure>,
    #[serde(default)]
    pub lighting: Lighting,
    #[serde(default)]
    pub ground: TextureSpec,
    #[serde(default)]
    pub sensors: Sensors,
    #[serde(default)]
    pub dynamics: DynamicsParams,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: String::new(),
            seed: 1,
            duration_s: 10.0,
            start: Start::default(),
            takeoff: None,
            setpoints: Vec::new(),
            failure: None,
            lighting: Lighting::default(),
            ground: TextureSpec::default(),
            sensors: Sensors::default(),
            dynamics: DynamicsParams::default(),
        }
    }
}

fn finite3(name: &str, v: &[f64; 3]) -> Result<(), SimError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(invalid(name, format!("must be finite, got {v:?}")))
    }
}

impl Scenario {
    /// Parse and validate a TOML scenario.
    pub fn from_toml_str(s: &str) -> Result<Self, SimError> {
        let sc: Scenario = toml::from_str(s).map_err(|e| SimError::Parse(e.to_string()))?;
        sc.validate()?;
        Ok(sc)
    }

    /// Read, parse and validate a TOML scenario file.
    pub fn from_file(path: &str) -> Result<Self, SimError> {
        let s = std::fs::read_to_string(path).map_err(|e| SimError::Io {
            path: path.to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&s)
    }

    /// The scenario as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Check every value; the error names the first impossible one.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("duration_s", self.duration_s)?;
        finite3("start.position", &self.start.position)?;
        if !self.start.yaw_deg.is_finite() {
            return Err(invalid("start.yaw_deg", "must be finite"));
        }
        positive("start.ground_clearance_m", self.start.ground_clearance_m)?;
        if self.start.position[2] < 0.0 {
            return Err(invalid(
                "start.position",
                "z must be >= 0 (the ground is z = 0)",
            ));
        }
        if let Some(t) = &self.takeoff {
            positive("takeoff.height_m", t.height_m)?;
            positive("takeoff.duration_s", t.duration_s)?;
        }
        let mut last = f64::NEG_INFINITY;
        for (i, s) in self.setpoints.iter().enumerate() {
            non_negative(&format!("setpoints[{i}].t_s"), s.t_s)?;
            finite3(&format!("setpoints[{i}].position"), &s.position)?;
            if s.t_s < last {
                return Err(invalid(
                    &format!("setpoints[{i}].t_s"),
                    "setpoint times must not decrease",
                ));
            }
            last = s.t_s;
        }
        if let Some(f) = &self.failure {
            non_negative("failure.time_s", f.time_s)?;
            if f.rotor > 3 {
                return Err(invalid(
                    "failure.rotor",
                    format!("must be 0..=3, got {}", f.rotor),
                ));
            }
        }
        positive("lighting.env_lux", self.lighting.env_lux)?;
        positive(
            "sensors.event_packet_period_s",
            self.sensors.event_packet_period_s,
        )?;
        self.sensors.imu.validate()?;
        self.sensors.range.validate()?;
        self.sensors.frame_camera.validate()?;
        self.sensors.event_camera.validate()?;
        self.dynamics.validate()?;
        match &self.ground {
            TextureSpec::Procedural {
                size,
                texel_m,
                mean_reflectance,
                ..
            } => {
                if !(size.is_power_of_two() && (64..=8192).contains(size)) {
                    return Err(invalid(
                        "ground.size",
                        "must be a power of two in 64..=8192",
                    ));
                }
                positive("ground.texel_m", *texel_m)?;
                if !(*mean_reflectance > 0.0 && *mean_reflectance < 0.8) {
                    return Err(invalid("ground.mean_reflectance", "must be in (0, 0.8)"));
                }
            }
            TextureSpec::Png {
                texel_m,
                mean_reflectance,
                ..
            } => {
                positive("ground.texel_m", *texel_m)?;
                if !(*mean_reflectance > 0.0 && *mean_reflectance <= 1.0) {
                    return Err(invalid("ground.mean_reflectance", "must be in (0, 1]"));
                }
            }
        }
        Ok(())
    }

    /// Initial c.g. position (with the landing-gear clearance when starting on the ground).
    pub fn start_position(&self) -> Vector3<f64> {
        let p = Vector3::from(self.start.position);
        if self.start.hovering {
            p
        } else {
            p + Vector3::new(0.0, 0.0, self.start.ground_clearance_m)
        }
    }

    /// Position setpoint at time `t_s`: the start position, then the take-off ramp, then the
    /// last setpoint whose time has come (setpoints override the take-off from their time on).
    pub fn setpoint_at(&self, t_s: f64) -> Vector3<f64> {
        let p0 = self.start_position();
        let mut sp = p0;
        if let Some(t) = &self.takeoff {
            let s = (t_s / t.duration_s).clamp(0.0, 1.0);
            sp = Vector3::new(p0.x, p0.y, p0.z + (t.height_m - p0.z) * s);
        }
        for s in &self.setpoints {
            if s.t_s <= t_s {
                sp = Vector3::from(s.position);
            }
        }
        sp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
name = "t"
seed = 7
duration_s = 12.0
[takeoff]
height_m = 2.0
duration_s = 3.0
[[setpoints]]
t_s = 5.0
position = [1.0, 0.0, 2.0]
[failure]
time_s = 6.0
rotor = 2
[lighting]
env_lux = 100.0
[sensors]
camera = "events"
[sensors.imu]
rate_hz = 400.0
"#;

    #[test]
    fn parses_and_interpolates() {
        let s = Scenario::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(s.failure.as_ref().unwrap().rotor, 2);
        assert_eq!(s.sensors.imu.rate_hz, 400.0);
        assert!(s.sensors.camera.events() && !s.sensors.camera.frames());
        assert!((s.setpoint_at(1.5).z - (0.08 + (2.0 - 0.08) * 0.5)).abs() < 1e-12);
        assert_eq!(s.setpoint_at(5.5), Vector3::new(1.0, 0.0, 2.0));
        // Round trip.
        let again = Scenario::from_toml_str(&s.to_toml_string()).unwrap();
        assert_eq!(again, s);
    }

    #[test]
    fn rejects_unknown_keys_and_impossible_values() {
        let e = Scenario::from_toml_str(&format!("{EXAMPLE}\n[sensors.range]\nbogus = 1\n"))
            .unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = Scenario::from_toml_str(&EXAMPLE.replace("rotor = 2", "rotor = 5")).unwrap_err();
        assert!(e.to_string().contains("failure.rotor"), "{e}");
        let e = Scenario::from_toml_str(&EXAMPLE.replace("env_lux = 100.0", "env_lux = -3.0"))
            .unwrap_err();
        assert!(e.to_string().contains("lighting.env_lux"), "{e}");
        let e = Scenario::from_toml_str(&EXAMPLE.replace("rate_hz = 400.0", "rate_hz = nan"))
            .unwrap_err();
        assert!(e.to_string().contains("imu.rate_hz"), "{e}");
        let e = Scenario::from_toml_str("seed = 1").unwrap_err();
        assert!(e.to_string().contains("duration_s"), "{e}");
        assert!(
            Scenario::from_file("/no/such/file.toml")
                .unwrap_err()
                .to_string()
                .contains("/no/such")
        );
    }
}
