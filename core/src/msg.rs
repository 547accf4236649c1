//! Messages that flow between the simulator, logs, dataset readers, the estimator and the
//! controllers, and [`Streams`], the in-memory form of a whole recording.
//!
//! Conventions (DESIGN.md): world W has z up; body B is x forward, y left, z up; the IMU axes are
//! the body axes (the IMU sits at the lever arm `d_ba` from the centre of gravity); the camera C has
//! z along the optical axis, x right, y down. Timestamps are nanoseconds (`t_ns`). Names carry
//! their frames: `p_BinW` is the body origin in world coordinates, `q_WB` rotates body vectors into
//! the world, `omega_B` is the body rate in body axes.

use crate::time::Nanos;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// One IMU sample: specific force and angular rate in IMU (= body) axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    pub t_ns: Nanos,
    /// Specific force (m/s^2): `a - g` in IMU axes, about +9.81 on z when level and at rest.
    pub acc: Vector3<f64>,
    /// Angular rate (rad/s).
    pub gyro: Vector3<f64>,
}

/// One range-sensor reading along the body's downward axis (-z_B).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeSample {
    pub t_ns: Nanos,
    /// Measured slant range (m); `None` when the sensor reported no valid return (dropout,
    /// out of range).
    pub range_m: Option<f64>,
}

/// One grayscale image (mono8, row-major, `width * height` bytes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Mid-exposure time.
    pub t_ns: Nanos,
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
    /// Exposure time (s); 0 when unknown (real datasets).
    pub exposure_s: f64,
    /// Analogue gain (dB); 0 when unknown.
    pub gain_db: f64,
}

impl Image {
    /// Pixel value at integer coordinates (no bounds check beyond the slice's).
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> u8 {
        self.data[(y * self.width + x) as usize]
    }
}

/// One event: a log-intensity change of one contrast threshold at pixel (x, y).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Event {
    pub t_ns: Nanos,
    pub x: u16,
    pub y: u16,
    /// true = ON (brighter), false = OFF (darker).
    pub polarity: bool,
}

/// A time-ordered batch of events from one sensor of `width x height` pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventPacket {
    /// Time of the packet (the time of its last event, or of the packet's end when empty).
    pub t_ns: Nanos,
    pub width: u32,
    pub height: u32,
    pub events: Vec<Event>,
}

/// Ground-truth state of the vehicle (centre of gravity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct GroundTruth {
    pub t_ns: Nanos,
    pub p_BinW: Vector3<f64>,
    pub q_WB: UnitQuaternion<f64>,
    pub v_BinW: Vector3<f64>,
    pub omega_B: Vector3<f64>,
    /// Actual rotor thrusts (N) after motor lag and failure, rotor order of DESIGN.md.
    pub thrust: [f64; 4],
}

/// A state estimate (what the estimator gives the controller); same frames as [`GroundTruth`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct StateEstimate {
    pub t_ns: Nanos,
    pub p_BinW: Vector3<f64>,
    pub q_WB: UnitQuaternion<f64>,
    pub v_BinW: Vector3<f64>,
    pub omega_B: Vector3<f64>,
}

/// Rotor thrust commands (N) sent by the controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotorCommand {
    pub t_ns: Nanos,
    pub thrust: [f64; 4],
}

/// A rotor failure: from `t_ns` on, rotor `rotor` produces no thrust and no torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FailureEvent {
    pub t_ns: Nanos,
    pub rotor: u8,
}

/// Camera projection model and its parameters (the math lives in `ftq_core::camera`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum CameraModel {
    /// Pinhole with radial-tangential (plumb bob) distortion `k1, k2, p1, p2`.
    PinholeRadtan {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        k1: f64,
        k2: f64,
        p1: f64,
        p2: f64,
    },
    /// Equidistant fisheye (Kannala-Brandt) with `k1..k4`.
    Equidistant {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        k1: f64,
        k2: f64,
        k3: f64,
        k4: f64,
    },
}

/// Calibration of one camera: resolution, model, and extrinsic `T_BC` (camera to body).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct CameraInfo {
    pub width: u32,
    pub height: u32,
    pub model: CameraModel,
    /// Rotation taking camera vectors into the body frame.
    pub q_BC: UnitQuaternion<f64>,
    /// Camera origin in body coordinates (m).
    pub p_CinB: Vector3<f64>,
}

/// Any message of a recording, for time-ordered merging.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SensorMsg {
    Imu(ImuSample),
    Range(RangeSample),
    Image(Image),
    Events(EventPacket),
    GroundTruth(GroundTruth),
    Estimate(StateEstimate),
    Command(RotorCommand),
    Failure(FailureEvent),
}

impl SensorMsg {
    /// Timestamp of the message.
    pub fn t_ns(&self) -> Nanos {
        match self {
            SensorMsg::Imu(m) => m.t_ns,
            SensorMsg::Range(m) => m.t_ns,
            SensorMsg::Image(m) => m.t_ns,
            SensorMsg::Events(m) => m.t_ns,
            SensorMsg::GroundTruth(m) => m.t_ns,
            SensorMsg::Estimate(m) => m.t_ns,
            SensorMsg::Command(m) => m.t_ns,
            SensorMsg::Failure(m) => m.t_ns,
        }
    }
}

/// A whole recording in memory, one time-ordered vector per stream. Dataset readers, the MCAP
/// reader and the simulator all produce this; the estimator's replay consumes it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Streams {
    pub imu: Vec<ImuSample>,
    pub range: Vec<RangeSample>,
    pub images: Vec<Image>,
    pub events: Vec<EventPacket>,
    pub ground_truth: Vec<GroundTruth>,
    pub estimates: Vec<StateEstimate>,
    pub commands: Vec<RotorCommand>,
    pub failures: Vec<FailureEvent>,
    /// Frame-camera calibration, when the recording has images.
    pub camera: Option<CameraInfo>,
    /// Event-camera calibration, when the recording has events.
    pub event_camera: Option<CameraInfo>,
    /// Range-sensor position in the body (c.g.) frame, `p_SinB`, when the recording knows it
    /// (ftq logs: the `body -> range` transform on `/tf_static`). The sensor measures along
    /// `-z_B`. `None` for datasets without a range sensor or without its mount.
    #[serde(default)]
    pub range_mount: Option<Vector3<f64>>,
}

/// A problem found by [`Streams::validate`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StreamError {
    #[error(
        "stream `{stream}`: timestamp goes backwards at index {index} ({prev_ns} ns -> {t_ns} ns)"
    )]
    OutOfOrder {
        stream: &'static str,
        index: usize,
        prev_ns: Nanos,
        t_ns: Nanos,
    },
    #[error("stream `{stream}`: non-finite value at index {index} (t = {t_ns} ns)")]
    NonFinite {
        stream: &'static str,
        index: usize,
        t_ns: Nanos,
    },
    #[error("stream `{stream}`: image at index {index} has {got} bytes, expected {width}x{height}")]
    BadImage {
        stream: &'static str,
        index: usize,
        got: usize,
        width: u32,
        height: u32,
    },
}

fn check_order<T>(
    stream: &'static str,
    v: &[T],
    t: impl Fn(&T) -> Nanos,
) -> Result<(), StreamError> {
    for (i, w) in v.windows(2).enumerate() {
        let (a, b) = (t(&w[0]), t(&w[1]));
        if b < a {
            return Err(StreamError::OutOfOrder {
                stream,
                index: i + 1,
                prev_ns: a,
                t_ns: b,
            });
        }
    }
    Ok(())
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn finite_q(q: &UnitQuaternion<f64>) -> bool {
    q.coords.iter().all(|x| x.is_finite())
}

fn check_finite<T>(
    stream: &'static str,
    v: &[T],
    t: impl Fn(&T) -> Nanos,
    ok: impl Fn(&T) -> bool,
) -> Result<(), StreamError> {
    match v.iter().position(|m| !ok(m)) {
        Some(index) => Err(StreamError::NonFinite {
            stream,
            index,
            t_ns: t(&v[index]),
        }),
        None => Ok(()),
    }
}

impl Streams {
    /// Check every stream for time order, finite values and consistent image sizes; the error
    /// names the stream and the index of the first bad message.
    pub fn validate(&self) -> Result<(), StreamError> {
        check_order("imu", &self.imu, |m| m.t_ns)?;
        check_finite(
            "imu",
            &self.imu,
            |m| m.t_ns,
            |m| finite3(&m.acc) && finite3(&m.gyro),
        )?;
        check_order("range", &self.range, |m| m.t_ns)?;
        check_finite(
            "range",
            &self.range,
            |m| m.t_ns,
            |m| m.range_m.is_none_or(|r| r.is_finite()),
        )?;
        check_order("images", &self.images, |m| m.t_ns)?;
        for (index, im) in self.images.iter().enumerate() {
            if im.data.len() != (im.width as usize) * (im.height as usize) {
                return Err(StreamError::BadImage {
                    stream: "images",
                    index,
                    got: im.data.len(),
                    width: im.width,
                    height: im.height,
                });
            }
        }
        check_order("events", &self.events, |m| m.t_ns)?;
        for (index, p) in self.events.iter().enumerate() {
            check_order("events", &p.events, |e| e.t_ns).map_err(|e| match e {
                StreamError::OutOfOrder { prev_ns, t_ns, .. } => StreamError::OutOfOrder {
                    stream: "events (within packet)",
                    index,
                    prev_ns,
                    t_ns,
                },
                other => other,
            })?;
        }
        check_order("ground_truth", &self.ground_truth, |m| m.t_ns)?;
        check_finite(
            "ground_truth",
            &self.ground_truth,
            |m| m.t_ns,
            |m| {
                finite3(&m.p_BinW) && finite_q(&m.q_WB) && finite3(&m.v_BinW) && finite3(&m.omega_B)
            },
        )?;
        check_order("estimates", &self.estimates, |m| m.t_ns)?;
        check_finite(
            "estimates",
            &self.estimates,
            |m| m.t_ns,
            |m| finite3(&m.p_BinW) && finite_q(&m.q_WB) && finite3(&m.v_BinW),
        )?;
        check_order("commands", &self.commands, |m| m.t_ns)?;
        check_finite(
            "commands",
            &self.commands,
            |m| m.t_ns,
            |m| m.thrust.iter().all(|u| u.is_finite()),
        )?;
        check_order("failures", &self.failures, |m| m.t_ns)?;
        Ok(())
    }

    /// Time span `(first, last)` over all streams, or `None` when empty.
    pub fn time_span(&self) -> Option<(Nanos, Nanos)> {
        let firsts = [
            self.imu.first().map(|m| m.t_ns),
            self.range.first().map(|m| m.t_ns),
            self.images.first().map(|m| m.t_ns),
            self.events
                .first()
                .and_then(|p| p.events.first())
                .map(|e| e.t_ns),
            self.ground_truth.first().map(|m| m.t_ns),
        ];
        let lasts = [
            self.imu.last().map(|m| m.t_ns),
            self.range.last().map(|m| m.t_ns),
            self.images.last().map(|m| m.t_ns),
            self.events.last().map(|p| p.t_ns),
            self.ground_truth.last().map(|m| m.t_ns),
        ];
        let lo = firsts.iter().flatten().min()?;
        let hi = lasts.iter().flatten().max()?;
        Some((*lo, *hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_problem() {
        let mut s = Streams::default();
        let imu = |t| ImuSample {
            t_ns: t,
            acc: Vector3::new(0.0, 0.0, 9.81),
            gyro: Vector3::zeros(),
        };
        s.imu = vec![imu(0), imu(5), imu(10)];
        assert!(s.validate().is_ok());
        s.imu[2].t_ns = 3;
        let e = s.validate().unwrap_err();
        assert!(
            e.to_string().contains("imu") && e.to_string().contains("index 2"),
            "{e}"
        );
        s.imu[2].t_ns = 10;
        s.imu[1].gyro.x = f64::NAN;
        assert!(matches!(
            s.validate(),
            Err(StreamError::NonFinite { index: 1, .. })
        ));
    }
}
