//! A synthetic spinning-hover scenario for tests and benchmarks of the smoother: landmarks on a
//! flat ground (`z = 0`), a body hovering at about 1.5 m while spinning about its vertical axis
//! (20 rad/s by default, as after a rotor failure), with a slow wobble of roll and pitch and a
//! slow drift of position; a noisy biased IMU at 200 Hz, frames at 50 Hz with pixel noise, a
//! range reading and a roll/pitch "filter" output per frame.
//!
//! Truth (ZYX attitude `R = Rz(psi) Ry(theta) Rx(phi)`):
//! ```text
//! p(t)     = (A sin(0.4 t), A (cos(0.3 t) - 1), h0 + B sin(0.5 t))
//! psi      = yaw_rate t,   theta = T0 + T cos(0.9 t),   phi = T sin(1.1 t)
//! omega_B  = (phi' - psi' sin theta, theta' cos phi + psi' sin phi cos theta,
//!             -theta' sin phi + psi' cos phi cos theta)
//! f_B      = R^T (p'' - g)
//! ```
//! The IMU reads `f_B + b_a + n_a`, `omega_B + b_g + n_g` with discrete noise
//! `sigma_c / sqrt(dt)`; every frame sees up to `max_features` landmarks (the lowest ids in
//! view, so tracks persist), with Gaussian pixel noise.

use ftq_core::camera::{Camera, Extrinsic};
use ftq_core::msg::ImuSample;
use ftq_core::rng::Rng;
use ftq_core::time::Nanos;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

use crate::imu::{ImuBias, ImuNoise, NavState, gravity};
use crate::smoother::FrameInput;

/// Parameters of the scenario.
#[derive(Debug, Clone, Copy)]
pub struct SpinScenario {
    pub duration_s: f64,
    pub frame_rate_hz: f64,
    /// IMU samples per frame (IMU rate = frame rate x this).
    pub imu_per_frame: usize,
    pub yaw_rate: f64,
    pub height_m: f64,
    /// Horizontal drift amplitude A (m) and vertical amplitude B (m).
    pub drift_m: f64,
    pub bob_m: f64,
    /// Roll / pitch wobble amplitude T (rad).
    pub tilt_rad: f64,
    /// Constant pitch T0 (rad) under the spin (a tilted spinning vehicle). Default 0.
    pub pitch_offset_rad: f64,
    pub n_landmarks: usize,
    /// Landmarks are uniform in [-half, half]^2 on z = 0.
    pub area_half_m: f64,
    pub max_features: usize,
    pub pixel_sigma: f64,
    pub range_sigma_m: f64,
    pub roll_pitch_sigma_rad: f64,
    pub imu_noise: ImuNoise,
    pub bias: ImuBias,
    pub seed: u64,
}

impl Default for SpinScenario {
    fn default() -> Self {
        SpinScenario {
            duration_s: 30.0,
            frame_rate_hz: 50.0,
            imu_per_frame: 4,
            yaw_rate: 20.0,
            height_m: 1.5,
            drift_m: 0.5,
            bob_m: 0.2,
            tilt_rad: 0.05,
            pitch_offset_rad: 0.0,
            n_landmarks: 1500,
            area_half_m: 3.0,
            max_features: 100,
            pixel_sigma: 0.5,
            range_sigma_m: 0.01,
            roll_pitch_sigma_rad: 0.005,
            imu_noise: ImuNoise::default(),
            bias: ImuBias::new(
                Vector3::new(0.05, -0.03, 0.02),
                Vector3::new(0.002, -0.001, 0.003),
            ),
            seed: 1,
        }
    }
}

/// One frame of the scenario, ready for [`FrameInput`] ([`SyntheticFrame::input`]).
#[derive(Debug, Clone)]
pub struct SyntheticFrame {
    pub t_ns: Nanos,
    /// IMU samples in `(previous frame, this frame]` (the first frame: the sample at its time).
    pub imu: Vec<ImuSample>,
    pub observations: Vec<(u64, Vector2<f64>)>,
    pub range_m: Option<f64>,
    pub roll_pitch: Option<(f64, f64)>,
    /// True state at the frame time.
    pub truth: NavState,
}

impl SyntheticFrame {
    /// The frame as the smoother's input (borrowing its samples and observations).
    pub fn input(&self) -> FrameInput<'_> {
        FrameInput {
            t_ns: self.t_ns,
            imu: &self.imu,
            observations: &self.observations,
            range_m: self.range_m,
            roll_pitch: self.roll_pitch,
        }
    }
}

/// The generated data.
#[derive(Debug, Clone)]
pub struct SyntheticRun {
    pub frames: Vec<SyntheticFrame>,
    pub landmarks: Vec<Vector3<f64>>,
}

struct Truth {
    p: Vector3<f64>,
    v: Vector3<f64>,
    a: Vector3<f64>,
    r: Matrix3<f64>,
    w_b: Vector3<f64>,
    roll: f64,
    pitch: f64,
}

fn truth(s: &SpinScenario, t: f64) -> Truth {
    let (a, b) = (s.drift_m, s.bob_m);
    let p = Vector3::new(
        a * (0.4 * t).sin(),
        a * ((0.3 * t).cos() - 1.0),
        s.height_m + b * (0.5 * t).sin(),
    );
    let v = Vector3::new(
        0.4 * a * (0.4 * t).cos(),
        -0.3 * a * (0.3 * t).sin(),
        0.5 * b * (0.5 * t).cos(),
    );
    let acc = Vector3::new(
        -0.16 * a * (0.4 * t).sin(),
        -0.09 * a * (0.3 * t).cos(),
        -0.25 * b * (0.5 * t).sin(),
    );
    let psi = s.yaw_rate * t;
    let th = s.pitch_offset_rad + s.tilt_rad * (0.9 * t).cos();
    let ph = s.tilt_rad * (1.1 * t).sin();
    let dpsi = s.yaw_rate;
    let dth = -0.9 * s.tilt_rad * (0.9 * t).sin();
    let dph = 1.1 * s.tilt_rad * (1.1 * t).cos();
    let r = (Rotation3::from_axis_angle(&Vector3::z_axis(), psi)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), th)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), ph))
    .into_inner();
    let w_b = Vector3::new(
        dph - dpsi * th.sin(),
        dth * ph.cos() + dpsi * ph.sin() * th.cos(),
        -dth * ph.sin() + dpsi * ph.cos() * th.cos(),
    );
    Truth {
        p,
        v,
        a: acc,
        r,
        w_b,
        roll: ph,
        pitch: th,
    }
}

/// Generate the scenario as seen by `camera` mounted at `extrinsic`.
pub fn generate<C: Camera>(s: &SpinScenario, camera: &C, extrinsic: &Extrinsic) -> SyntheticRun {
    let rng = Rng::new(s.seed);
    let mut lm_rng = rng.fork(1);
    let mut imu_rng = rng.fork(2);
    let mut px_rng = rng.fork(3);
    let landmarks: Vec<Vector3<f64>> = (0..s.n_landmarks)
        .map(|_| {
            Vector3::new(
                lm_rng.uniform_range(-s.area_half_m, s.area_half_m),
                lm_rng.uniform_range(-s.area_half_m, s.area_half_m),
                0.0,
            )
        })
        .collect();
    let n_frames = (s.duration_s * s.frame_rate_hz).round() as usize + 1;
    let imu_dt = 1.0 / (s.frame_rate_hz * s.imu_per_frame as f64);
    let g = gravity();
    let sa = s.imu_noise.acc_noise_density / imu_dt.sqrt();
    let sg = s.imu_noise.gyro_noise_density / imu_dt.sqrt();
    let sample = |k: usize, rng: &mut Rng| {
        let t = k as f64 * imu_dt;
        let tr = truth(s, t);
        ImuSample {
            t_ns: (t * 1e9).round() as Nanos,
            acc: tr.r.transpose() * (tr.a - g) + s.bias.acc + rng.normal3(sa),
            gyro: tr.w_b + s.bias.gyro + rng.normal3(sg),
        }
    };
    let mut frames = Vec::with_capacity(n_frames);
    for j in 0..n_frames {
        let t = j as f64 / s.frame_rate_hz;
        let tr = truth(s, t);
        let imu = if j == 0 {
            vec![sample(0, &mut imu_rng)]
        } else {
            ((j - 1) * s.imu_per_frame + 1..=j * s.imu_per_frame)
                .map(|k| sample(k, &mut imu_rng))
                .collect()
        };
        let mut observations = Vec::new();
        for (id, l) in landmarks.iter().enumerate() {
            if observations.len() >= s.max_features {
                break;
            }
            let pc = extrinsic.body_to_camera(&(tr.r.transpose() * (l - tr.p)));
            if let Some(px) = camera.project(&pc)
                && camera.in_image_margin(&px, 2.0)
            {
                let noisy = px
                    + Vector2::new(
                        px_rng.gauss(0.0, s.pixel_sigma),
                        px_rng.gauss(0.0, s.pixel_sigma),
                    );
                observations.push((id as u64, noisy));
            }
        }
        let tilt = tr.roll.cos() * tr.pitch.cos();
        frames.push(SyntheticFrame {
            t_ns: (t * 1e9).round() as Nanos,
            imu,
            observations,
            range_m: Some(tr.p.z / tilt + px_rng.gauss(0.0, s.range_sigma_m)),
            roll_pitch: Some((
                tr.roll + px_rng.gauss(0.0, s.roll_pitch_sigma_rad),
                tr.pitch + px_rng.gauss(0.0, s.roll_pitch_sigma_rad),
            )),
            truth: NavState {
                R_WB: tr.r,
                p_BinW: tr.p,
                v_BinW: tr.v,
            },
        });
    }
    SyntheticRun { frames, landmarks }
}
