//! Synthetic recordings for tests, benchmarks and fuzzing: every stream filled with plausible,
//! seeded values (a slow circle in the air, a spinning body, random images and events). Not a
//! simulator: the values are not physically consistent, only well-formed.

use ftq_core::msg::{
    CameraInfo, CameraModel, Event, EventPacket, FailureEvent, GroundTruth, Image, ImuSample,
    RangeSample, RotorCommand, SensorMsg, StateEstimate, Streams,
};
use ftq_core::rng::Rng;
use ftq_core::time::Nanos;
use nalgebra::{UnitQuaternion, Vector3};

/// Sizes of a synthetic recording.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSpec {
    pub duration_s: f64,
    pub image_width: u32,
    pub image_height: u32,
    pub image_hz: f64,
    pub events_per_s: f64,
    /// Event packets per second.
    pub packet_hz: f64,
    pub seed: u64,
}

impl Default for SynthSpec {
    fn default() -> Self {
        Self {
            duration_s: 1.0,
            image_width: 32,
            image_height: 24,
            image_hz: 50.0,
            events_per_s: 20_000.0,
            packet_hz: 100.0,
            seed: 1,
        }
    }
}

/// The calibration used by synthetic recordings (the reference frame camera of DESIGN.md).
pub fn camera(width: u32, height: u32) -> CameraInfo {
    CameraInfo {
        width,
        height,
        model: CameraModel::PinholeRadtan {
            fx: 241.35,
            fy: 241.21,
            cx: 192.09,
            cy: 124.72,
            k1: -0.3729,
            k2: 0.1226,
            p1: 3.5e-7,
            p2: 4.3e-4,
        },
        q_BC: UnitQuaternion::from_euler_angles(
            std::f64::consts::PI,
            0.0,
            -std::f64::consts::FRAC_PI_2,
        ),
        p_CinB: Vector3::new(-0.0062, -0.0712, -0.0515),
    }
}

fn pose(t: f64) -> (Vector3<f64>, UnitQuaternion<f64>, Vector3<f64>) {
    let p = Vector3::new((0.5 * t).cos(), (0.5 * t).sin(), 1.0 + 0.1 * t.sin());
    let v = Vector3::new(-0.5 * (0.5 * t).sin(), 0.5 * (0.5 * t).cos(), 0.1 * t.cos());
    let q = UnitQuaternion::from_euler_angles(0.1 * t.sin(), 0.05 * t.cos(), 3.0 * t);
    (p, q, v)
}

/// One image of `w x h` random bytes (deterministic in `rng`).
pub fn image(rng: &mut Rng, t_ns: Nanos, w: u32, h: u32) -> Image {
    let mut data = vec![0u8; (w * h) as usize];
    for chunk in data.chunks_mut(8) {
        let r = rng.next_u64().to_le_bytes();
        chunk.copy_from_slice(&r[..chunk.len()]);
    }
    Image {
        t_ns,
        width: w,
        height: h,
        data,
        exposure_s: 0.002,
        gain_db: 6.0,
    }
}

/// A packet of `n` events uniformly in `(t0, t1]` over `w x h` pixels.
pub fn events(rng: &mut Rng, t0: Nanos, t1: Nanos, n: usize, w: u32, h: u32) -> EventPacket {
    let mut events = Vec::with_capacity(n);
    let span = (t1 - t0).max(1) as f64;
    for i in 0..n {
        let t = t0 + 1 + ((i as f64 + rng.uniform()) / n as f64 * (span - 1.0)) as Nanos;
        let r = rng.next_u64();
        events.push(Event {
            t_ns: t,
            x: ((r & 0xFFFF) % w as u64) as u16,
            y: (((r >> 16) & 0xFFFF) % h as u64) as u16,
            polarity: r >> 63 != 0,
        });
    }
    EventPacket {
        t_ns: t1,
        width: w,
        height: h,
        events,
    }
}

/// Every message of a synthetic recording in time order (calibration separately).
pub fn messages(spec: &SynthSpec) -> Vec<SensorMsg> {
    let mut rng = Rng::new(spec.seed);
    let mut out = Vec::new();
    let end = (spec.duration_s * 1e9) as Nanos;
    let step = 5_000_000; // 200 Hz base clock
    let img_period = (1e9 / spec.image_hz) as Nanos;
    let pkt_period = (1e9 / spec.packet_hz) as Nanos;
    let per_packet = (spec.events_per_s / spec.packet_hz).round() as usize;
    let mut t = 0;
    let mut next_img = 0;
    let mut next_pkt = pkt_period;
    while t <= end {
        let ts = t as f64 * 1e-9;
        let (p, q, v) = pose(ts);
        let thrust = [2.4 + 0.1 * rng.normal(), 2.4, 2.4, 2.4];
        out.push(SensorMsg::GroundTruth(GroundTruth {
            t_ns: t,
            p_BinW: p,
            q_WB: q,
            v_BinW: v,
            omega_B: Vector3::new(0.0, 0.0, 3.0),
            thrust,
        }));
        out.push(SensorMsg::Imu(ImuSample {
            t_ns: t,
            acc: Vector3::new(0.0, 0.0, 9.81) + rng.normal3(0.05),
            gyro: Vector3::new(0.0, 0.0, 3.0) + rng.normal3(0.01),
        }));
        if t % 10_000_000 == 0 {
            let range = (!rng.chance(0.05)).then(|| p.z + 0.01 * rng.normal());
            out.push(SensorMsg::Range(RangeSample {
                t_ns: t,
                range_m: range,
            }));
            out.push(SensorMsg::Estimate(StateEstimate {
                t_ns: t,
                p_BinW: p + rng.normal3(0.01),
                q_WB: q,
                v_BinW: v,
                omega_B: Vector3::new(0.0, 0.0, 3.0),
            }));
        }
        out.push(SensorMsg::Command(RotorCommand { t_ns: t, thrust }));
        if t >= next_img {
            out.push(SensorMsg::Image(image(
                &mut rng,
                t,
                spec.image_width,
                spec.image_height,
            )));
            next_img += img_period;
        }
        while next_pkt <= t {
            out.push(SensorMsg::Events(events(
                &mut rng,
                next_pkt - pkt_period,
                next_pkt,
                per_packet,
                346,
                260,
            )));
            next_pkt += pkt_period;
        }
        if t == end / 2 {
            out.push(SensorMsg::Failure(FailureEvent { t_ns: t, rotor: 2 }));
        }
        t += step;
    }
    out
}

/// The same recording as [`Streams`].
pub fn streams(spec: &SynthSpec) -> Streams {
    let mut s = Streams {
        camera: Some(camera(spec.image_width, spec.image_height)),
        event_camera: Some(CameraInfo {
            width: 346,
            height: 260,
            ..camera(346, 260)
        }),
        // The synthetic ranges are the c.g. height (level flight): the sensor is at the c.g.
        range_mount: Some(Vector3::zeros()),
        ..Default::default()
    };
    for m in messages(spec) {
        match m {
            SensorMsg::Imu(m) => s.imu.push(m),
            SensorMsg::Range(m) => s.range.push(m),
            SensorMsg::Image(m) => s.images.push(m),
            SensorMsg::Events(m) => s.events.push(m),
            SensorMsg::GroundTruth(m) => s.ground_truth.push(m),
            SensorMsg::Estimate(m) => s.estimates.push(m),
            SensorMsg::Command(m) => s.commands.push(m),
            SensorMsg::Failure(m) => s.failures.push(m),
        }
    }
    s
}
