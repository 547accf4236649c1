//! Fidelity checks of the simulator (used by tests and by `ftq sim-check`).
//!
//! - [`blur_check`]: a bright dot at radius `R` from the yaw axis, the body yawing at `omega`
//!   during an exposure `T`: the streak's pixels, back-projected to the ground with the
//!   mid-exposure pose, spread the dot's light along an arc; the arc length is
//!   `R sqrt(12 (var_blur - var_static))` from the brightness-weighted angular variances of the
//!   blurred and of a static render (convolution adds variances, a uniform arc of angle `A`
//!   has variance `A^2 / 12`), and must equal `omega R T`.
//! - [`event_sampling_check`]: the event count of a spinning scene with the default sampling
//!   and with twice the sampling rate (each [`EventRun`] names its `max_px_per_sample`).
//! - [`lux_row`]: at a scene illuminance, the frame camera's auto-exposure, gain, mean level and
//!   SNR, and the event camera's event rate under a yaw spin and its noise rate in a static
//!   scene.
//! - [`spin_check`]: the relaxed-hover spin rate after the failure of each rotor.

use crate::dynamics::{DynamicsParams, paper_primary_axis, relaxed_hover};
use crate::error::SimError;
use crate::event_camera::{EventCamera, EventCameraParams};
use crate::frame_camera::{FrameCamera, FrameCameraParams};
use crate::render::{BodyPose, PoseHistory, ground_hit};
use crate::world::{Texture, World};
use ftq_core::camera::{reference_event_camera, reference_frame_camera};
use ftq_core::rng::Rng;
use nalgebra::{UnitQuaternion, Vector3};

/// A hovering body at `p` yawing at `yaw_rate` (rad/s), recorded every ms for `ms` ms.
pub fn yaw_history(p: Vector3<f64>, yaw_rate: f64, ms: i64) -> PoseHistory {
    let mut h = PoseHistory::new((ms + 1) * 1_000_000);
    for k in 0..=ms {
        h.push(BodyPose {
            t_ns: k * 1_000_000,
            p_BinW: p,
            q_WB: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rate * k as f64 * 1e-3),
        });
    }
    h
}

/// Result of [`blur_check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlurCheck {
    pub omega: f64,
    pub exposure_s: f64,
    pub radius_m: f64,
    /// Measured arc length of the streak on the ground (m).
    pub measured_m: f64,
    /// `omega R T` (m).
    pub expected_m: f64,
    /// Temporal samples used.
    pub samples: usize,
    /// Largest image motion over the exposure (px).
    pub motion_px: f64,
}

/// Blur length of a rendered frame against `omega R T` (see the module docs), with the default
/// frame camera.
pub fn blur_check(omega: f64, exposure_s: f64, radius_m: f64) -> Result<BlurCheck, SimError> {
    blur_check_with(&FrameCameraParams::default(), omega, exposure_s, radius_m)
}

/// [`blur_check`] with the frame-camera parameters `base` (exposure fixed at `exposure_s`).
pub fn blur_check_with(
    base: &FrameCameraParams,
    omega: f64,
    exposure_s: f64,
    radius_m: f64,
) -> Result<BlurCheck, SimError> {
    let n = 1024;
    let texel = 0.004;
    let axis: (f64, f64) = (0.3, -0.2);
    let period = n as f64 * texel;
    let mut data = vec![0.05f32; n * n];
    let cx = ((axis.0 + radius_m).rem_euclid(period) / texel) as usize;
    let cy = (axis.1.rem_euclid(period) / texel) as usize;
    for dy in 0..3 {
        for dx in 0..3 {
            data[((cy + dy + n - 1) % n) * n + (cx + dx + n - 1) % n] = 0.8;
        }
    }
    let tex = Texture::from_reflectance(n, n, data, texel)?;
    let world = World::new(tex, 500.0)?;
    let p = FrameCameraParams {
        auto_exposure: false,
        fixed_exposure_s: exposure_s,
        ..base.clone()
    };
    p.validate()?;
    let mut cam = FrameCamera::new(&reference_frame_camera(), p, Rng::new(1))?;
    let t_end = 50_000_000;
    let ay = axis.1.rem_euclid(period);
    // Weighted angular variance (about the yaw axis, on the ground, mid-exposure pose) of the
    // dot's excess brightness times the pixel's ground area; convolution adds variances, and a uniform arc of angle A has
    // variance A^2 / 12.
    let mut moments = |w: f64| -> Result<(f64, usize, f64), SimError> {
        let h = yaw_history(Vector3::new(axis.0, axis.1, 2.0), w, 100);
        let (img, stats) = cam.render_reflectance(t_end, exposure_s, &h, &world)?;
        let g = cam.geometry();
        let mid = h
            .at(t_end - (exposure_s * 0.5e9) as i64)
            .unwrap_or(h.at(t_end).expect("history"));
        let rp = g.ray_pose(&mid, (period, period));
        let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for (i, &v) in img.iter().enumerate() {
            let e = (v - 0.05) as f64;
            if e > 1e-5 {
                if let Some((x, y, t, cos)) = ground_hit(&g.bearings[i], &rp) {
                    // Weight by the pixel's ground area so the sum is a ground integral.
                    let e = e * ((t * g.pixel_angle[i]).powi(2) / cos) as f64;
                    let a = (y as f64 - ay).atan2(x as f64 - axis.0);
                    s0 += e;
                    s1 += e * a;
                    s2 += e * a * a;
                }
            }
        }
        if s0 <= 0.0 {
            return Err(SimError::NoConvergence("blur check (dot not in view)"));
        }
        let m = s1 / s0;
        Ok((s2 / s0 - m * m, stats.blur_samples, stats.motion_px))
    };
    let (var_static, _, _) = moments(0.0)?;
    let (var_blur, samples, motion) = moments(omega)?;
    let measured = radius_m * (12.0 * (var_blur - var_static).max(0.0)).sqrt();
    let stats = crate::frame_camera::FrameStats {
        blur_samples: samples,
        mean_samples: 0.0,
        motion_px: motion,
        mean_dn: 0.0,
    };
    Ok(BlurCheck {
        omega,
        exposure_s,
        radius_m,
        measured_m: measured,
        expected_m: omega * radius_m * exposure_s,
        samples: stats.blur_samples,
        motion_px: stats.motion_px,
    })
}

/// Result of an event-camera run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EventRun {
    /// The schedule's largest image motion per sample (px).
    pub max_px_per_sample: f64,
    pub events: usize,
    pub noise_events: usize,
    pub dropped_events: usize,
    pub samples: usize,
    pub duration_s: f64,
    pub pixels: usize,
}

impl EventRun {
    /// Events per second.
    pub fn rate(&self) -> f64 {
        self.events as f64 / self.duration_s
    }
    /// Events per second per pixel.
    pub fn rate_per_px(&self) -> f64 {
        self.rate() / self.pixels as f64
    }
}

/// Run the reference event camera over `texture` at `env_lux` while hovering at 2 m and
/// yawing at `yaw_rate`, for `ms` milliseconds in 5 ms packets.
pub fn event_run(
    texture: &Texture,
    params: EventCameraParams,
    env_lux: f64,
    yaw_rate: f64,
    ms: i64,
) -> Result<EventRun, SimError> {
    let world = World::new(texture.clone(), env_lux)?;
    let max_px_per_sample = params.max_px_per_sample;
    let mut cam = EventCamera::new(&reference_event_camera(), params, Rng::new(9))?;
    let h = yaw_history(Vector3::new(0.3, -0.2, 2.0), yaw_rate, ms);
    cam.advance(0, &h, &world)?;
    let mut r = EventRun {
        max_px_per_sample,
        duration_s: ms as f64 * 1e-3,
        pixels: cam.geometry().width() * cam.geometry().height(),
        ..Default::default()
    };
    for k in 1..=(ms / 5) {
        r.events += cam.advance(k * 5_000_000, &h, &world)?.len();
        let s = cam.last_stats();
        r.samples += s.samples;
        r.noise_events += s.noise_events;
        r.dropped_events += s.dropped_events;
    }
    Ok(r)
}

/// The default ground texture (procedural, seed 1, 2048 texels of 5 mm, mean 0.16).
pub fn default_texture() -> Result<Texture, SimError> {
    Texture::procedural(1, 2048, 0.005, 0.16)
}

/// Event count at the default sampling and at twice its rate (noise-free pixels, no readout
/// limit, so only the sampling differs).
pub fn event_sampling_check(
    texture: &Texture,
    yaw_rate: f64,
    ms: i64,
) -> Result<(EventRun, EventRun), SimError> {
    let base = EventCameraParams::noise_free();
    let fine = EventCameraParams {
        max_px_per_sample: base.max_px_per_sample / 2.0,
        ..base.clone()
    };
    Ok((
        event_run(texture, base, 500.0, yaw_rate, ms)?,
        event_run(texture, fine, 500.0, yaw_rate, ms)?,
    ))
}

/// One row of the illuminance table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LuxRow {
    pub env_lux: f64,
    /// Mean camera-side illuminance `rho_mean E_env` (lux).
    pub cam_lux: f64,
    /// Auto-exposure after convergence (s) and gain (dB).
    pub exposure_s: f64,
    pub gain_db: f64,
    /// Mean image level (DN) and the SNR of a mid-grey pixel (mean / std of shot + read noise).
    pub mean_dn: f64,
    pub snr: f64,
    /// Event rate under the yaw spin (events/s) and the fraction dropped by the readout limit.
    pub event_rate: f64,
    pub dropped_fraction: f64,
    /// Noise-event rate in a static scene (events/s/pixel).
    pub noise_rate_per_px: f64,
}

impl LuxRow {
    /// Header of the Markdown table whose rows [`LuxRow::markdown_row`] writes.
    pub const MARKDOWN_HEADER: &'static str = "| env lux | cam lux | exposure (ms) | gain (dB) | \
        mean DN | SNR | events/s | dropped by readout | noise (ev/s/px) |\n\
        | --- | --- | --- | --- | --- | --- | --- | --- | --- |";

    /// This row as one line of the Markdown table of [`LuxRow::MARKDOWN_HEADER`].
    pub fn markdown_row(&self) -> String {
        format!(
            "| {} | {:.1} | {:.2} | {:.1} | {:.0} | {:.1} | {:.2e} | {:.0} % | {:.3} |",
            self.env_lux,
            self.cam_lux,
            self.exposure_s * 1e3,
            self.gain_db,
            self.mean_dn,
            self.snr,
            self.event_rate,
            100.0 * self.dropped_fraction,
            self.noise_rate_per_px
        )
    }
}

/// Frame and event statistics at `env_lux` (see [`LuxRow`]).
pub fn lux_row(
    texture: &Texture,
    env_lux: f64,
    yaw_rate: f64,
    ms: i64,
    noise_ms: i64,
) -> Result<LuxRow, SimError> {
    let world = World::new(texture.clone(), env_lux)?;
    let p = FrameCameraParams::default();
    let mut cam = FrameCamera::new(&reference_frame_camera(), p.clone(), Rng::new(5))?;
    let h = yaw_history(Vector3::new(0.3, -0.2, 2.0), 0.0, 60);
    for _ in 0..30 {
        cam.capture(50_000_000, &h, &world)?;
    }
    let (t, g) = cam.exposure();
    let img = cam.capture(50_000_000, &h, &world)?;
    let mean_dn = img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len() as f64;
    // SNR of a pixel at the mean level: n_e = mean signal electrons.
    let gain = 10f64.powf(img.gain_db / 20.0);
    let n_e = mean_dn * p.full_scale_e / (255.0 * gain);
    let snr = n_e / (n_e + p.read_noise_e * p.read_noise_e).sqrt();
    let moving = event_run(texture, EventCameraParams::default(), env_lux, yaw_rate, ms)?;
    let still = event_run(
        texture,
        EventCameraParams::default(),
        env_lux,
        0.0,
        noise_ms,
    )?;
    let _ = (t, g);
    Ok(LuxRow {
        env_lux,
        cam_lux: world.camera_side_lux(),
        exposure_s: img.exposure_s,
        gain_db: img.gain_db,
        mean_dn,
        snr,
        event_rate: moving.rate(),
        dropped_fraction: moving.dropped_events as f64
            / (moving.events + moving.dropped_events).max(1) as f64,
        noise_rate_per_px: still.rate_per_px(),
    })
}

/// Relaxed-hover spin after the failure of each rotor, with the paper's primary axis.
pub fn spin_check(params: &DynamicsParams) -> Result<Vec<crate::dynamics::RelaxedHover>, SimError> {
    (0..4)
        .map(|f| relaxed_hover(params, f, paper_primary_axis(&params.vehicle, f, 0.15)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lux_rows_fit_the_table_header() {
        let r = LuxRow {
            env_lux: 50.0,
            cam_lux: 7.3,
            exposure_s: 0.012,
            gain_db: 4.3,
            mean_dn: 100.0,
            snr: 58.0,
            event_rate: 1.2e7,
            dropped_fraction: 0.36,
            noise_rate_per_px: 0.999,
        };
        let cols = |l: &str| l.matches('|').count();
        let row = r.markdown_row();
        for line in LuxRow::MARKDOWN_HEADER.lines() {
            assert_eq!(cols(line), cols(&row), "{line} / {row}");
        }
        assert_eq!(
            row,
            "| 50 | 7.3 | 12.00 | 4.3 | 100 | 58.0 | 1.20e7 | 36 % | 0.999 |"
        );
    }

    #[test]
    fn blur_within_ten_percent() {
        for (omega, t) in [(20.0, 0.011), (10.0, 0.008)] {
            let b = blur_check(omega, t, 0.5).unwrap();
            let rel = b.measured_m / b.expected_m - 1.0;
            assert!(rel.abs() < 0.1, "{b:?}");
            assert!(b.samples as f64 >= b.motion_px);
        }
    }

    #[test]
    fn spin_after_failure_in_range() {
        for eq in spin_check(&DynamicsParams::default()).unwrap() {
            assert!((20.0..=25.0).contains(&eq.spin_rate.abs()));
        }
    }
}
