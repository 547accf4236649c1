//! Front-ends on synthetic 20 rad/s yaw: a real EuRoC image is laid on the ground as texture
//! and rendered through the reference cameras of DESIGN.md (radtan frame camera, fisheye event
//! camera) while the vehicle spins about its vertical axis at 20 rad/s, 1.5 m above the ground.
//! The camera sits at the reference lever arm (7 cm off the spin axis), so the image motion is
//! not a pure rotation: about 5 px per frame of it is parallax the gyro does not predict.
//!
//! Frames at 500 lux (2 ms exposure) are rendered with motion blur (8 sub-exposures) and
//! Gaussian noise; events are generated ESIM-style from the log intensity sampled finely in time.
//! Ground truth: each track's ground point (from the pixel where it was detected and the true
//! pose) projected with the true pose of every later frame.

use ftq_core::camera::{AnyCamera, Camera, reference_event_camera, reference_frame_camera};
use ftq_core::msg::{CameraInfo, Event, Image, ImuSample};
use ftq_core::rng::Rng;
use ftq_core::so3;
use ftq_frontends::GrayImage;
use ftq_frontends::frontend::{
    EventFrontend, EventFrontendParams, FrameFrontend, Frontend, FrontendInput,
};
use ftq_frontends::tracker::{FrameObservations, TrackerParams};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::collections::HashMap;

const TEXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/kimera_vio_euroc/MicroEurocDataset_V1_01/mav0/cam0/data/1403715273262142976.png"
);
const HEIGHT: f64 = 1.5;
const YAW_RATE: f64 = 20.0;
const TEXEL_M: f64 = 0.004;
const FRAME_DT_NS: i64 = 20_000_000;

struct World {
    tex: GrayImage,
}

impl World {
    fn new() -> Self {
        World {
            tex: GrayImage::load(TEXTURE).unwrap(),
        }
    }
    /// Ground intensity at world (x, y), bilinear, texture mirrored beyond its edges.
    fn radiance(&self, x: f64, y: f64) -> f64 {
        let (w, h) = (self.tex.width() as f64, self.tex.height() as f64);
        let u = x / TEXEL_M + w / 2.0;
        let v = y / TEXEL_M + h / 2.0;
        let m = |a: f64, n: f64| {
            let p = 2.0 * (n - 1.0);
            let r = a.rem_euclid(p);
            if r > n - 1.0 { p - r } else { r }
        };
        let (u, v) = (m(u, w), m(v, h));
        let (fu, fv) = (u.floor(), v.floor());
        let (a, b) = (u - fu, v - fv);
        let (iu, iv) = (fu as usize, fv as usize);
        let iu1 = (iu + 1).min(self.tex.width() - 1);
        let iv1 = (iv + 1).min(self.tex.height() - 1);
        let g = |x, y| self.tex.get(x, y) as f64;
        (1.0 - b) * ((1.0 - a) * g(iu, iv) + a * g(iu1, iv))
            + b * ((1.0 - a) * g(iu, iv1) + a * g(iu1, iv1))
    }
}

/// Body attitude and position at time t (seconds).
fn pose(t: f64) -> (Matrix3<f64>, Vector3<f64>) {
    (
        so3::exp(&Vector3::new(0.0, 0.0, YAW_RATE * t)),
        Vector3::new(0.0, 0.0, HEIGHT),
    )
}

struct Rig {
    cam: AnyCamera,
    info: CameraInfo,
    rays: Vec<Option<Vector3<f64>>>,
}

impl Rig {
    fn new(info: CameraInfo) -> Self {
        let cam = AnyCamera::from_info(&info).unwrap();
        let (w, h) = (cam.width() as usize, cam.height() as usize);
        let rays = (0..w * h)
            .map(|i| cam.unproject(&Vector2::new((i % w) as f64, (i / w) as f64)))
            .collect();
        Rig { cam, info, rays }
    }
    fn r_bc(&self) -> Matrix3<f64> {
        self.info.q_BC.to_rotation_matrix().into_inner()
    }
    /// Camera rotation (camera to world) and centre at time t.
    fn cam_pose(&self, t: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let (r, p) = pose(t);
        (r * self.r_bc(), p + r * self.info.p_CinB)
    }
    /// Ground point seen at pixel px at time t.
    fn ground_point(&self, px: &Vector2<f64>, t: f64) -> Option<Vector3<f64>> {
        let b = self.cam.unproject(px)?;
        let (r, c) = self.cam_pose(t);
        let d = r * b;
        (d.z < 0.0).then(|| c + d * (-c.z / d.z))
    }
    fn project(&self, p: &Vector3<f64>, t: f64) -> Option<Vector2<f64>> {
        let (r, c) = self.cam_pose(t);
        self.cam.project(&(r.transpose() * (p - c)))
    }
    /// Ideal (unblurred) radiance image at time t, f64 per pixel.
    fn render(&self, world: &World, t: f64) -> Vec<f64> {
        let (r, c) = self.cam_pose(t);
        self.rays
            .iter()
            .map(|ray| match ray {
                Some(b) => {
                    let d = r * b;
                    if d.z >= -1e-6 {
                        return 0.0;
                    }
                    let g = c + d * (-c.z / d.z);
                    world.radiance(g.x, g.y)
                }
                None => 0.0,
            })
            .collect()
    }
}

fn gyro_samples(t0_ns: i64, t1_ns: i64, rng: &mut Rng) -> Vec<ImuSample> {
    // 200 Hz gyro with white noise (0.005 rad/s) and a small bias.
    let mut out = vec![];
    let mut t = (t0_ns / 5_000_000 + 1) * 5_000_000;
    while t <= t1_ns {
        out.push(ImuSample {
            t_ns: t,
            acc: Vector3::new(0.0, 0.0, 9.81),
            gyro: Vector3::new(0.002, -0.003, YAW_RATE + 0.01) + rng.normal3(0.005),
        });
        t += 5_000_000;
    }
    out
}

/// Statistics of a run: per-observation errors against ground truth and 3-frame survival.
struct Eval {
    errors: Vec<f64>,
    born: usize,
    survived3: usize,
}

fn evaluate(rig: &Rig, frames: &[FrameObservations]) -> Eval {
    let mut birth: HashMap<u64, (usize, Vector3<f64>)> = HashMap::new();
    let mut errors = vec![];
    for (k, f) in frames.iter().enumerate() {
        let t = f.t_ns as f64 * 1e-9;
        for o in &f.observations {
            if o.length == 1 {
                if let Some(g) = rig.ground_point(&o.px, t) {
                    birth.insert(o.track_id, (k, g));
                }
                continue;
            }
            if let Some((_, g)) = birth.get(&o.track_id)
                && let Some(p) = rig.project(g, t)
            {
                errors.push((p - o.px).norm());
            }
        }
    }
    // Survival: tracks born in frames that have two successors.
    let (mut born, mut survived3) = (0, 0);
    for (id, (k, _)) in &birth {
        if k + 2 < frames.len() {
            born += 1;
            if frames[k + 2].observations.iter().any(|o| o.track_id == *id) {
                survived3 += 1;
            }
        }
    }
    errors.sort_by(|a, b| a.partial_cmp(b).unwrap());
    Eval {
        errors,
        born,
        survived3,
    }
}

fn median(v: &[f64]) -> f64 {
    v[v.len() / 2]
}

/// The frame front-end with `params` over 8 blurred, noisy frames of the spinning rig.
fn run_frames(rig: &Rig, params: TrackerParams) -> Vec<FrameObservations> {
    let world = World::new();
    let mut rng = Rng::new(11);
    let mut fe = FrameFrontend::new(&rig.info, params).unwrap();
    let (w, h) = (376usize, 240usize);
    let exposure = 0.002;
    let mut frames = vec![];
    let mut last_t = 0i64;
    for k in 0..8 {
        let t_ns = 1_000_000_000 + k * FRAME_DT_NS;
        let t = t_ns as f64 * 1e-9;
        // Motion blur: mean of 8 renders over the exposure centred at t.
        let mut acc = vec![0.0; w * h];
        for s in 0..8 {
            let ts = t + exposure * ((s as f64 + 0.5) / 8.0 - 0.5);
            for (a, v) in acc.iter_mut().zip(rig.render(&world, ts)) {
                *a += v / 8.0;
            }
        }
        let data: Vec<u8> = acc
            .iter()
            .map(|v| (v + rng.gauss(0.0, 2.0)).clamp(0.0, 255.0).round() as u8)
            .collect();
        let img = Image {
            t_ns,
            width: w as u32,
            height: h as u32,
            data,
            exposure_s: exposure,
            gain_db: 0.0,
        };
        let imu = gyro_samples(
            if k == 0 { t_ns - FRAME_DT_NS } else { last_t },
            t_ns,
            &mut rng,
        );
        let obs = fe
            .process(FrontendInput {
                image: Some(&img),
                ..FrontendInput::new(t_ns, &imu)
            })
            .unwrap();
        last_t = t_ns;
        frames.push(obs);
    }
    frames
}

#[test]
fn frame_frontend_at_20_rad_s() {
    let rig = Rig::new(reference_frame_camera());
    let frames = run_frames(&rig, TrackerParams::default());
    let e = evaluate(&rig, &frames);
    let med = median(&e.errors);
    let surv = e.survived3 as f64 / e.born as f64;
    eprintln!(
        "frames @20 rad/s: {} errors, median {med:.3} px, p90 {:.3} px, survival(3) {}/{} = {surv:.2}; stats {:?}",
        e.errors.len(),
        e.errors[e.errors.len() * 9 / 10],
        e.survived3,
        e.born,
        frames.iter().map(|f| f.stats).collect::<Vec<_>>()
    );
    assert!(e.errors.len() > 200);
    assert!(med < 0.3, "median tracking error {med} px");
    assert!(surv >= 0.6, "3-frame survival {surv}");
    // Persistent flags appear from the third frame on.
    assert!(frames[2].observations.iter().any(|o| o.persistent));
    assert!(!frames[1].observations.iter().any(|o| o.persistent));
}

/// The default backward pass (VINS-Mono style: from the forward start, level 0 only) against
/// the independent one (inverse-gyro start, all levels): the kept tracks' positions are the
/// forward results either way, so every track that both keep has the same pixel, bit for bit,
/// and the decisions differ at most for a few borderline round trips.
#[test]
fn backward_pass_from_start_agrees_with_the_independent_one() {
    use ftq_frontends::tracker::BackwardPass;
    let rig = Rig::new(reference_frame_camera());
    // Forward passes that depend on the track alone (not on the median residual flow of the
    // other tracks, nor on the previous frame's prediction error), so that a track with the
    // same history has the same forward result in both runs; every track takes the backward
    // pass (no skip near the prediction), so the comparison covers all of them.
    let base = TrackerParams {
        flow_prior: false,
        coarse_on_demand_px: None,
        fb_skip_below_px: None,
        ..TrackerParams::default()
    };
    let fast = run_frames(&rig, base.clone());
    let slow = run_frames(
        &rig,
        TrackerParams {
            backward: BackwardPass::Independent,
            ..base
        },
    );
    // Where each track was detected: after the two runs' decisions differ, re-detection may
    // give one id to different corners, so a track is the same in both runs when its id and
    // its first pixel agree.
    let born = |v: &[FrameObservations]| {
        let mut m = std::collections::HashMap::new();
        for o in v.iter().flat_map(|f| &f.observations) {
            m.entry(o.track_id).or_insert(o.px);
        }
        m
    };
    let (born_fast, born_slow) = (born(&fast), born(&slow));
    let (mut same, mut total) = (0usize, 0usize);
    for (a, b) in fast.iter().zip(&slow) {
        for o in &b.observations {
            total += 1;
            if let Some(f) = a.observations.iter().find(|f| f.track_id == o.track_id) {
                // The same track, observed in as many frames: the pixel matches.
                if f.length == o.length && born_fast[&f.track_id] == born_slow[&o.track_id] {
                    assert_eq!(f.px, o.px, "track {}", o.track_id);
                    same += 1;
                }
            }
        }
    }
    let kept = |v: &[FrameObservations]| v.iter().map(|f| f.observations.len()).sum::<usize>();
    eprintln!(
        "backward from start: {} observations, independent: {}; {same} of {total} identical",
        kept(&fast),
        kept(&slow)
    );
    // One borderline decision changes the later re-detections, whose tracks then count as
    // different here: 706 of 706 identical with the template of before 2026-12-14, 670 of 729
    // with the warped-patch template, 648 of 729 with the backward pass's tolerance
    // `fb_epsilon_px` 0.05 px.
    assert!(same as f64 >= 0.85 * total as f64, "{same} of {total}");
    let (ef, es) = (evaluate(&rig, &fast), evaluate(&rig, &slow));
    assert!(median(&ef.errors) < 0.3 && median(&ef.errors) <= median(&es.errors) + 0.02);
}

/// ESIM-style events in `[t_end - span, t_end]`: log intensity `ln(1 + I)` sampled every
/// `dt`; a pixel fires one event per contrast threshold `c` crossed, at a time interpolated
/// linearly between samples. The reference level starts at the window's first sample.
fn events(rig: &Rig, world: &World, t_end: f64, span: f64, dt: f64, c: f64) -> Vec<Event> {
    let w = rig.cam.width() as usize;
    let n = (span / dt).round() as usize;
    let t0 = t_end - span;
    let mut prev: Vec<f64> = rig
        .render(world, t0)
        .iter()
        .map(|v| (1.0 + v).ln())
        .collect();
    let mut reference = prev.clone();
    let mut out = vec![];
    for s in 1..=n {
        let (ta, tb) = (t0 + (s - 1) as f64 * dt, t0 + s as f64 * dt);
        let cur: Vec<f64> = rig
            .render(world, tb)
            .iter()
            .map(|v| (1.0 + v).ln())
            .collect();
        let mut step = vec![];
        for i in 0..cur.len() {
            let (la, lb) = (prev[i], cur[i]);
            loop {
                let up = reference[i] + c;
                let down = reference[i] - c;
                let (target, pol) = if lb >= up {
                    (up, true)
                } else if lb <= down {
                    (down, false)
                } else {
                    break;
                };
                let f = ((target - la) / (lb - la)).clamp(0.0, 1.0);
                let t = ta + f * (tb - ta);
                step.push(Event {
                    t_ns: (t * 1e9).round() as i64,
                    x: (i % w) as u16,
                    y: (i / w) as u16,
                    polarity: pol,
                });
                reference[i] = target;
            }
        }
        step.sort_by_key(|e| e.t_ns);
        out.extend(step);
        prev = cur;
    }
    out
}

#[test]
fn event_frontend_at_20_rad_s() {
    let world = World::new();
    let rig = Rig::new(reference_event_camera());
    let mut rng = Rng::new(12);
    let mut fe = EventFrontend::new(
        &rig.info,
        EventFrontendParams {
            default_depth_m: HEIGHT,
            ..EventFrontendParams::default()
        },
    )
    .unwrap();
    let mut frames = vec![];
    let mut last_t = 0i64;
    let mut sharp = vec![];
    for k in 0..6 {
        let t_ns = 1_000_000_000 + k * FRAME_DT_NS;
        let t = t_ns as f64 * 1e-9;
        let ev = events(&rig, &world, t, 0.005, 0.0001, 0.45);
        let imu = gyro_samples(
            if k == 0 { t_ns - FRAME_DT_NS } else { last_t },
            t_ns,
            &mut rng,
        );
        let input = FrontendInput {
            events: &ev,
            range_m: Some(HEIGHT),
            ..FrontendInput::new(t_ns, &imu)
        };
        let obs = fe.process(input).unwrap();
        // Sharpness of this frame with and without motion compensation (same events).
        let with = fe.event_frame(t_ns, Some(HEIGHT), None).unwrap();
        let mut plain = ftq_frontends::event_frame::EventFrameBuilder::new(rig.cam);
        let n = with.events;
        let without = plain.build(&ev[ev.len() - n..], t_ns, None).unwrap();
        sharp.push((
            with.variance(),
            without.variance(),
            n,
            ev.len(),
            (ev[ev.len() - 1].t_ns - ev[ev.len() - n].t_ns) as f64 * 1e-6,
        ));
        last_t = t_ns;
        frames.push(obs);
    }
    eprintln!("event windows (var with, var without, used, generated, span ms): {sharp:?}");
    for (with, without, n, _, _) in &sharp {
        assert_eq!(*n, 15000);
        assert!(
            with > &(1.1 * without),
            "compensated {with} vs plain {without}"
        );
    }
    let e = evaluate(&rig, &frames);
    let med = median(&e.errors);
    let surv = e.survived3 as f64 / e.born as f64;
    eprintln!(
        "events @20 rad/s: {} errors, median {med:.3} px, p90 {:.3} px, survival(3) {}/{} = {surv:.2}; stats {:?}",
        e.errors.len(),
        e.errors[e.errors.len() * 9 / 10],
        e.survived3,
        e.born,
        frames.iter().map(|f| f.stats).collect::<Vec<_>>()
    );
    assert!(e.errors.len() > 100);
    assert!(med < 0.3, "median tracking error {med} px");
    assert!(surv >= 0.6, "3-frame survival {surv}");
}
