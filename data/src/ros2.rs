//! ROS 2 message types used in ftq logs: their `ros2msg` schema text (with dependent types after
//! `====...` / `MSG: pkg/Name` separator lines, as rosbag2 writes them) and their CDR encoding.
//!
//! | ftq type | ROS 2 type | notes |
//! | --- | --- | --- |
//! | [`ImuSample`] | `sensor_msgs/msg/Imu` | orientation unknown: `orientation_covariance[0] = -1` |
//! | [`RangeSample`] | `sensor_msgs/msg/Range` | `INFRARED`; no return is written as `+inf` (REP 117), any non-finite range reads back as `None` |
//! | [`Image`] | `sensor_msgs/msg/Image` | `mono8`, `step = width`; exposure and gain go to `ftq_msgs/msg/Exposure` |
//! | [`EventPacket`] | `event_camera_msgs/msg/EventPacket` | `mono` encoding, see [`crate::event_codec`] |
//! | [`GroundTruth`], [`StateEstimate`] | `nav_msgs/msg/Odometry` | pose in `world`, twist in the body frame (`child_frame_id`) |
//! | [`CameraInfo`] | `sensor_msgs/msg/CameraInfo` + `tf2_msgs/msg/TFMessage` | intrinsics in CameraInfo, `T_BC` on `/tf_static` |
//! | [`RotorCommand`], `GroundTruth::thrust` | `ftq_msgs/msg/RotorThrust` | ftq's own: `float64[4] thrust` (N) |
//! | [`FailureEvent`] | `ftq_msgs/msg/RotorFailure` | ftq's own: `uint8 rotor` |
//!
//! Time stamps: `builtin_interfaces/Time {int32 sec, uint32 nanosec}` with
//! `t_ns = sec * 1e9 + nanosec` (nanosec in `[0, 1e9)`, so negative times have negative `sec`).

use crate::cdr::{CdrError, CdrReader, CdrWriter};
use ftq_core::msg::{
    CameraInfo, CameraModel, FailureEvent, GroundTruth, Image, ImuSample, RangeSample,
    RotorCommand, StateEstimate,
};
use ftq_core::time::Nanos;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

const SEP: &str =
    "================================================================================\n";

const TIME: &str =
    "# ROS time: seconds and nanoseconds (nanosec in [0, 1e9)).\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "# Standard metadata for higher-level stamped data types.\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const POSE: &str = "Point position\nQuaternion orientation\n";
const POSE_COV: &str = "Pose pose\nfloat64[36] covariance\n";
const TWIST: &str = "Vector3  linear\nVector3  angular\n";
const TWIST_COV: &str = "Twist twist\nfloat64[36] covariance\n";
const TRANSFORM: &str = "Vector3 translation\nQuaternion rotation\n";
const TRANSFORM_STAMPED: &str =
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n";
const ROI: &str =
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n";

fn schema(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = String::from(main);
    for (name, text) in deps {
        s.push('\n');
        s.push_str(SEP);
        s.push_str("MSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(text);
    }
    s
}

/// Message type names and their full `ros2msg` schema text.
pub mod schemas {
    use super::*;

    pub const IMU: &str = "sensor_msgs/msg/Imu";
    pub const RANGE: &str = "sensor_msgs/msg/Range";
    pub const IMAGE: &str = "sensor_msgs/msg/Image";
    pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
    pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
    pub const EVENT_PACKET: &str = "event_camera_msgs/msg/EventPacket";
    pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
    pub const ROTOR_THRUST: &str = "ftq_msgs/msg/RotorThrust";
    pub const ROTOR_FAILURE: &str = "ftq_msgs/msg/RotorFailure";
    pub const EXPOSURE: &str = "ftq_msgs/msg/Exposure";

    /// The `ros2msg` schema text of one of the type names above.
    pub fn text(name: &str) -> Option<String> {
        let hdr = [
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
        ];
        Some(match name {
            IMU => schema(
                "std_msgs/Header header\n\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
                &[
                    hdr[0],
                    hdr[1],
                    ("geometry_msgs/Quaternion", QUATERNION),
                    ("geometry_msgs/Vector3", VECTOR3),
                ],
            ),
            RANGE => schema(
                "uint8 ULTRASOUND=0\nuint8 INFRARED=1\n\nstd_msgs/Header header\nuint8 radiation_type\nfloat32 field_of_view\nfloat32 min_range\nfloat32 max_range\nfloat32 range\n",
                &hdr,
            ),
            IMAGE => schema(
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
                &hdr,
            ),
            CAMERA_INFO => schema(
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
                &[hdr[0], hdr[1], ("sensor_msgs/RegionOfInterest", ROI)],
            ),
            ODOMETRY => schema(
                "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
                &[
                    ("geometry_msgs/PoseWithCovariance", POSE_COV),
                    ("geometry_msgs/Pose", POSE),
                    ("geometry_msgs/Point", POINT),
                    ("geometry_msgs/Quaternion", QUATERNION),
                    ("geometry_msgs/TwistWithCovariance", TWIST_COV),
                    ("geometry_msgs/Twist", TWIST),
                    ("geometry_msgs/Vector3", VECTOR3),
                    hdr[0],
                    hdr[1],
                ],
            ),
            EVENT_PACKET => schema(
                "# This message contains a packet of camera events\nstd_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\nstring encoding\nbool is_bigendian\nuint8[] events\n",
                &hdr,
            ),
            TF_MESSAGE => schema(
                "geometry_msgs/TransformStamped[] transforms\n",
                &[
                    ("geometry_msgs/TransformStamped", TRANSFORM_STAMPED),
                    ("geometry_msgs/Transform", TRANSFORM),
                    ("geometry_msgs/Quaternion", QUATERNION),
                    ("geometry_msgs/Vector3", VECTOR3),
                    hdr[0],
                    hdr[1],
                ],
            ),
            ROTOR_THRUST => schema(
                "# Thrust of each rotor (N); rotor 0 front-left, 1 front-right, 2 rear-right, 3 rear-left.\nstd_msgs/Header header\nfloat64[4] thrust\n",
                &hdr,
            ),
            ROTOR_FAILURE => schema(
                "# From header.stamp on, rotor `rotor` (0..3, order as in RotorThrust) gives no thrust.\nstd_msgs/Header header\nuint8 rotor\n",
                &hdr,
            ),
            EXPOSURE => schema(
                "# Exposure time (s) and analogue gain (dB) of the image with the same stamp.\nstd_msgs/Header header\nfloat64 exposure_s\nfloat64 gain_db\n",
                &hdr,
            ),
            _ => return None,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Header

/// Split nanoseconds into ROS `(sec, nanosec)`.
pub fn stamp_from_ns(t: Nanos) -> (i32, u32) {
    let sec = t.div_euclid(1_000_000_000);
    let ns = t.rem_euclid(1_000_000_000);
    (
        sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
        ns as u32,
    )
}

/// Join ROS `(sec, nanosec)` into nanoseconds.
pub fn ns_from_stamp(sec: i32, nanosec: u32) -> Nanos {
    sec as i64 * 1_000_000_000 + nanosec as i64
}

pub fn write_header(w: &mut CdrWriter, t: Nanos, frame: &str) {
    let (s, ns) = stamp_from_ns(t);
    w.i32(s);
    w.u32(ns);
    w.string(frame);
}

/// Read a `std_msgs/Header`: `(t_ns, frame_id)`.
pub fn read_header<'a>(r: &mut CdrReader<'a>) -> Result<(Nanos, &'a str), CdrError> {
    let s = r.i32()?;
    let ns = r.u32()?;
    let frame = r.string()?;
    Ok((ns_from_stamp(s, ns), frame))
}

fn write_quat(w: &mut CdrWriter, q: &UnitQuaternion<f64>) {
    w.f64(q.i);
    w.f64(q.j);
    w.f64(q.k);
    w.f64(q.w);
}

fn read_quat(r: &mut CdrReader) -> Result<Quaternion<f64>, CdrError> {
    let x = r.f64()?;
    let y = r.f64()?;
    let z = r.f64()?;
    let w = r.f64()?;
    Ok(Quaternion::new(w, x, y, z))
}

fn unit(q: Quaternion<f64>, field: &'static str) -> Result<UnitQuaternion<f64>, CdrError> {
    let n = q.norm();
    if !n.is_finite() || n < 1e-6 {
        return Err(CdrError::Invalid {
            field,
            msg: format!("quaternion of norm {n}"),
        });
    }
    // Keep written unit quaternions bit-exact; normalize only what is visibly off.
    if (n - 1.0).abs() < 1e-12 {
        Ok(UnitQuaternion::new_unchecked(q))
    } else {
        Ok(UnitQuaternion::from_quaternion(q))
    }
}

fn write_vec3(w: &mut CdrWriter, v: &Vector3<f64>) {
    w.f64(v.x);
    w.f64(v.y);
    w.f64(v.z);
}

fn read_vec3(r: &mut CdrReader) -> Result<Vector3<f64>, CdrError> {
    Ok(Vector3::new(r.f64()?, r.f64()?, r.f64()?))
}

// ---------------------------------------------------------------------------------------------
// Imu

pub fn write_imu(w: &mut CdrWriter, m: &ImuSample, frame: &str) {
    write_header(w, m.t_ns, frame);
    write_quat(w, &UnitQuaternion::identity());
    let mut cov = [0.0; 9];
    cov[0] = -1.0; // orientation not provided (sensor_msgs/Imu convention)
    w.f64_array(&cov);
    write_vec3(w, &m.gyro);
    w.f64_array(&[0.0; 9]);
    write_vec3(w, &m.acc);
    w.f64_array(&[0.0; 9]);
}

pub fn read_imu(data: &[u8]) -> Result<ImuSample, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t_ns, _) = read_header(&mut r)?;
    read_quat(&mut r)?;
    r.f64_array::<9>()?;
    let gyro = read_vec3(&mut r)?;
    r.f64_array::<9>()?;
    let acc = read_vec3(&mut r)?;
    r.f64_array::<9>()?;
    Ok(ImuSample { t_ns, acc, gyro })
}

// ---------------------------------------------------------------------------------------------
// Range

/// Field of view (rad) and limits (m) written for the TeraRanger One.
pub const RANGE_FOV_RAD: f32 = 0.052;
pub const RANGE_MIN_M: f32 = 0.2;
pub const RANGE_MAX_M: f32 = 14.0;

pub fn write_range(w: &mut CdrWriter, m: &RangeSample, frame: &str) {
    write_header(w, m.t_ns, frame);
    w.u8(1); // INFRARED
    w.f32(RANGE_FOV_RAD);
    w.f32(RANGE_MIN_M);
    w.f32(RANGE_MAX_M);
    w.f32(m.range_m.map(|r| r as f32).unwrap_or(f32::INFINITY));
}

pub fn read_range(data: &[u8]) -> Result<RangeSample, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t_ns, _) = read_header(&mut r)?;
    r.u8()?;
    r.f32()?;
    r.f32()?;
    r.f32()?;
    let range = r.f32()?;
    Ok(RangeSample {
        t_ns,
        range_m: range.is_finite().then_some(range as f64),
    })
}

// ---------------------------------------------------------------------------------------------
// Image

pub fn write_image(w: &mut CdrWriter, m: &Image, frame: &str) {
    w.reserve(48 + frame.len() + m.data.len());
    write_header(w, m.t_ns, frame);
    w.u32(m.height);
    w.u32(m.width);
    w.string("mono8");
    w.u8(0);
    w.u32(m.width);
    w.bytes(&m.data);
}

/// Decode an image to mono8. Accepts `mono8`, `8UC1`, `mono16` / `16UC1` (high byte kept),
/// `rgb8`, `bgr8`, `rgba8`, `bgra8` (luma `0.299 R + 0.587 G + 0.114 B`); honours `step`.
pub fn read_image(data: &[u8]) -> Result<Image, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t_ns, _) = read_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    let encoding = r.string()?;
    let big = r.u8()? != 0;
    let step = r.u32()? as usize;
    let px = r.bytes()?;
    let (w, h) = (width as usize, height as usize);
    let bpp = match encoding {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        other => {
            return Err(CdrError::Invalid {
                field: "encoding",
                msg: format!("unsupported image encoding `{other}`"),
            });
        }
    };
    let need_step = w.checked_mul(bpp).ok_or(CdrError::Invalid {
        field: "width",
        msg: "too large".into(),
    })?;
    if step < need_step || step.checked_mul(h).is_none_or(|n| n > px.len()) {
        return Err(CdrError::Invalid {
            field: "data",
            msg: format!(
                "{} bytes for {width}x{height} {encoding} with step {step}",
                px.len()
            ),
        });
    }
    let mut out = Vec::with_capacity(w * h);
    for row in 0..h {
        let line = &px[row * step..row * step + need_step];
        match encoding {
            "mono8" | "8UC1" => out.extend_from_slice(line),
            "mono16" | "16UC1" => {
                out.extend(line.chunks_exact(2).map(|c| if big { c[0] } else { c[1] }))
            }
            _ => {
                let rgb = encoding.starts_with("rgb");
                out.extend(line.chunks_exact(bpp).map(|c| {
                    let (rr, bb) = if rgb { (c[0], c[2]) } else { (c[2], c[0]) };
                    ((299 * rr as u32 + 587 * c[1] as u32 + 114 * bb as u32 + 500) / 1000) as u8
                }))
            }
        }
    }
    Ok(Image {
        t_ns,
        width,
        height,
        data: out,
        exposure_s: 0.0,
        gain_db: 0.0,
    })
}

/// `ftq_msgs/msg/Exposure`.
pub fn write_exposure(w: &mut CdrWriter, t: Nanos, exposure_s: f64, gain_db: f64, frame: &str) {
    write_header(w, t, frame);
    w.f64(exposure_s);
    w.f64(gain_db);
}

/// `(t_ns, exposure_s, gain_db)`.
pub fn read_exposure(data: &[u8]) -> Result<(Nanos, f64, f64), CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t, _) = read_header(&mut r)?;
    Ok((t, r.f64()?, r.f64()?))
}

// ---------------------------------------------------------------------------------------------
// Odometry

/// A pose + twist as carried by `nav_msgs/msg/Odometry` (twist in the child / body frame).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odom {
    pub t_ns: Nanos,
    pub p_BinW: Vector3<f64>,
    pub q_WB: UnitQuaternion<f64>,
    /// Linear velocity in body axes.
    pub v_B: Vector3<f64>,
    pub omega_B: Vector3<f64>,
}

impl Odom {
    pub fn from_truth(g: &GroundTruth) -> Self {
        Odom {
            t_ns: g.t_ns,
            p_BinW: g.p_BinW,
            q_WB: g.q_WB,
            v_B: g.q_WB.inverse_transform_vector(&g.v_BinW),
            omega_B: g.omega_B,
        }
    }
    pub fn from_estimate(g: &StateEstimate) -> Self {
        Odom {
            t_ns: g.t_ns,
            p_BinW: g.p_BinW,
            q_WB: g.q_WB,
            v_B: g.q_WB.inverse_transform_vector(&g.v_BinW),
            omega_B: g.omega_B,
        }
    }
    /// Velocity in world axes.
    #[allow(non_snake_case)]
    pub fn v_BinW(&self) -> Vector3<f64> {
        self.q_WB.transform_vector(&self.v_B)
    }
}

pub fn write_odometry(w: &mut CdrWriter, m: &Odom, frame: &str, child: &str) {
    write_header(w, m.t_ns, frame);
    w.string(child);
    write_vec3(w, &m.p_BinW);
    write_quat(w, &m.q_WB);
    w.f64_array(&[0.0; 36]);
    write_vec3(w, &m.v_B);
    write_vec3(w, &m.omega_B);
    w.f64_array(&[0.0; 36]);
}

pub fn read_odometry(data: &[u8]) -> Result<Odom, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t_ns, _) = read_header(&mut r)?;
    r.string()?;
    let p = read_vec3(&mut r)?;
    let q = unit(read_quat(&mut r)?, "pose.orientation")?;
    r.f64_array::<36>()?;
    let v = read_vec3(&mut r)?;
    let om = read_vec3(&mut r)?;
    r.f64_array::<36>()?;
    Ok(Odom {
        t_ns,
        p_BinW: p,
        q_WB: q,
        v_B: v,
        omega_B: om,
    })
}

// ---------------------------------------------------------------------------------------------
// Rotor thrust / failure

pub fn write_thrust(w: &mut CdrWriter, t: Nanos, thrust: &[f64; 4], frame: &str) {
    write_header(w, t, frame);
    w.f64_array(thrust);
}

pub fn read_thrust(data: &[u8]) -> Result<RotorCommand, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t_ns, _) = read_header(&mut r)?;
    Ok(RotorCommand {
        t_ns,
        thrust: r.f64_array::<4>()?,
    })
}

pub fn write_failure(w: &mut CdrWriter, m: &FailureEvent, frame: &str) {
    write_header(w, m.t_ns, frame);
    w.u8(m.rotor);
}

pub fn read_failure(data: &[u8]) -> Result<FailureEvent, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t_ns, _) = read_header(&mut r)?;
    let rotor = r.u8()?;
    if rotor > 3 {
        return Err(CdrError::Invalid {
            field: "rotor",
            msg: format!("rotor {rotor} not in 0..3"),
        });
    }
    Ok(FailureEvent { t_ns, rotor })
}

// ---------------------------------------------------------------------------------------------
// CameraInfo + static transform

/// Write the intrinsics of `c` as `sensor_msgs/msg/CameraInfo` (`plumb_bob` with
/// `d = [k1, k2, p1, p2, 0]`, or `equidistant` with `d = [k1, k2, k3, k4]`; `r = I`,
/// `p = [K | 0]`).
pub fn write_camera_info(w: &mut CdrWriter, t: Nanos, c: &CameraInfo, frame: &str) {
    write_header(w, t, frame);
    w.u32(c.height);
    w.u32(c.width);
    let (fx, fy, cx, cy) = match c.model {
        CameraModel::PinholeRadtan {
            fx,
            fy,
            cx,
            cy,
            k1,
            k2,
            p1,
            p2,
        } => {
            w.string("plumb_bob");
            w.f64_seq(&[k1, k2, p1, p2, 0.0]);
            (fx, fy, cx, cy)
        }
        CameraModel::Equidistant {
            fx,
            fy,
            cx,
            cy,
            k1,
            k2,
            k3,
            k4,
        } => {
            w.string("equidistant");
            w.f64_seq(&[k1, k2, k3, k4]);
            (fx, fy, cx, cy)
        }
    };
    w.f64_array(&[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]);
    w.f64_array(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    w.f64_array(&[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]);
    w.u32(0);
    w.u32(0);
    for _ in 0..4 {
        w.u32(0);
    }
    w.bool(false);
}

/// Read intrinsics; the extrinsic is left at identity (it comes from `/tf_static`).
pub fn read_camera_info(data: &[u8]) -> Result<(Nanos, String, CameraInfo), CdrError> {
    let mut r = CdrReader::new(data)?;
    let (t, frame) = read_header(&mut r)?;
    let frame = frame.to_string();
    let height = r.u32()?;
    let width = r.u32()?;
    let model = r.string()?.to_string();
    let d = r.f64_seq()?;
    let k = r.f64_array::<9>()?;
    let get = |i: usize| d.get(i).copied().unwrap_or(0.0);
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let model = match model.as_str() {
        "plumb_bob" | "radtan" | "rational_polynomial" | "" => CameraModel::PinholeRadtan {
            fx,
            fy,
            cx,
            cy,
            k1: get(0),
            k2: get(1),
            p1: get(2),
            p2: get(3),
        },
        "equidistant" | "fisheye" => CameraModel::Equidistant {
            fx,
            fy,
            cx,
            cy,
            k1: get(0),
            k2: get(1),
            k3: get(2),
            k4: get(3),
        },
        other => {
            return Err(CdrError::Invalid {
                field: "distortion_model",
                msg: format!("unsupported distortion model `{other}`"),
            });
        }
    };
    Ok((
        t,
        frame,
        CameraInfo {
            width,
            height,
            model,
            q_BC: UnitQuaternion::identity(),
            p_CinB: Vector3::zeros(),
        },
    ))
}

/// One transform of a `tf2_msgs/msg/TFMessage`: `parent -> child` maps child coordinates into the
/// parent frame (`T_parent_child`).
#[derive(Debug, Clone, PartialEq)]
pub struct Tf {
    pub t_ns: Nanos,
    pub parent: String,
    pub child: String,
    pub translation: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

pub fn write_tf_message(w: &mut CdrWriter, tfs: &[Tf]) {
    w.u32(tfs.len() as u32);
    for tf in tfs {
        write_header(w, tf.t_ns, &tf.parent);
        w.string(&tf.child);
        write_vec3(w, &tf.translation);
        write_quat(w, &tf.rotation);
    }
}

pub fn read_tf_message(data: &[u8]) -> Result<Vec<Tf>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let n = r.u32()? as usize;
    if n > data.len() {
        return Err(CdrError::Short {
            offset: 4,
            need: n,
            len: data.len(),
        });
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let (t_ns, parent) = read_header(&mut r)?;
        let parent = parent.to_string();
        let child = r.string()?.to_string();
        let translation = read_vec3(&mut r)?;
        let rotation = unit(read_quat(&mut r)?, "transform.rotation")?;
        out.push(Tf {
            t_ns,
            parent,
            child,
            translation,
            rotation,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_split_and_join() {
        for t in [
            0i64,
            1,
            999_999_999,
            1_000_000_000,
            -1,
            -1_500_000_000,
            1_403_715_273_262_142_976,
        ] {
            let (s, ns) = stamp_from_ns(t);
            assert!(ns < 1_000_000_000);
            assert_eq!(ns_from_stamp(s, ns), t);
        }
        assert_eq!(stamp_from_ns(-1_700_000_000), (-2, 300_000_000));
    }

    #[test]
    fn schemas_have_all_dependencies() {
        for name in [
            schemas::IMU,
            schemas::RANGE,
            schemas::IMAGE,
            schemas::CAMERA_INFO,
            schemas::ODOMETRY,
            schemas::EVENT_PACKET,
            schemas::TF_MESSAGE,
            schemas::ROTOR_THRUST,
            schemas::ROTOR_FAILURE,
            schemas::EXPOSURE,
        ] {
            let text = schemas::text(name).unwrap();
            assert!(text.contains("MSG: std_msgs/Header"), "{name}");
            assert!(text.contains("MSG: builtin_interfaces/Time"), "{name}");
        }
        assert!(schemas::text("foo/msg/Bar").is_none());
    }

    #[test]
    fn odometry_round_trip_rotates_velocity_into_body() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.3);
        let g = GroundTruth {
            t_ns: 123,
            p_BinW: Vector3::new(1.0, 2.0, 3.0),
            q_WB: q,
            v_BinW: Vector3::new(0.5, -0.25, 0.125),
            omega_B: Vector3::new(0.0, 0.0, 20.0),
            thrust: [0.0; 4],
        };
        let mut w = CdrWriter::new();
        let o = Odom::from_truth(&g);
        write_odometry(&mut w, &o, "world", "body");
        let back = read_odometry(w.as_bytes()).unwrap();
        assert_eq!(back.t_ns, 123);
        assert!((back.v_BinW() - g.v_BinW).norm() < 1e-12);
        assert!((back.q_WB.coords - q.coords).norm() < 1e-15);
    }

    #[test]
    fn color_images_become_luma() {
        let mut w = CdrWriter::new();
        write_header(&mut w, 5, "cam");
        w.u32(1);
        w.u32(2);
        w.string("rgb8");
        w.u8(0);
        w.u32(8); // padded step
        w.bytes(&[255, 0, 0, 0, 0, 255, 9, 9]);
        let im = read_image(w.as_bytes()).unwrap();
        assert_eq!(im.data, vec![76, 29]);
    }
}
