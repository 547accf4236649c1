//! Front-ends on real recordings from the shared data folder (never copied into the repo):
//! EuRoC V1_01 (Kimera excerpt, with its IMU and calibration), EuRoC MH_01 (5 frames) and the
//! Event Camera Dataset's slider_depth events.

use ftq_core::msg::{CameraInfo, CameraModel, Image, ImuSample};
use ftq_frontends::GrayImage;
use ftq_frontends::event_frame::{EventFrameBuilder, WindowMotion};
use ftq_frontends::fast::{BucketParams, detect, select_bucketed};
use ftq_frontends::frontend::{FrameFrontend, Frontend, FrontendInput};
use ftq_frontends::klt::{LkParams, track};
use ftq_frontends::pyramid::KltPyramid;
use ftq_frontends::tracker::{FeatureTracker, TrackerParams};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use std::collections::HashMap;

#[path = "common/ecd.rs"]
mod ecd;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data");

fn v101() -> String {
    format!("{DATA}/kimera_vio_euroc/MicroEurocDataset_V1_01/mav0")
}

/// `(timestamp, path)` of the cam0 frames listed in an EuRoC `data.csv`.
fn euroc_frames(dir: &str) -> Vec<(i64, String)> {
    std::fs::read_to_string(format!("{dir}/cam0/data.csv"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let mut f = l.split(',');
            let t: i64 = f.next().unwrap().trim().parse().unwrap();
            (t, format!("{dir}/cam0/data/{}", f.next().unwrap().trim()))
        })
        .collect()
}

fn euroc_imu(dir: &str) -> Vec<ImuSample> {
    std::fs::read_to_string(format!("{dir}/imu0/data.csv"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .skip(1)
                .map(|x| x.trim().parse().unwrap())
                .collect();
            let t: i64 = l.split(',').next().unwrap().parse().unwrap();
            ImuSample {
                t_ns: t,
                gyro: Vector3::new(v[0], v[1], v[2]),
                acc: Vector3::new(v[3], v[4], v[5]),
            }
        })
        .collect()
}

/// EuRoC cam0 calibration (values of `cam0/sensor.yaml`).
fn euroc_cam0() -> CameraInfo {
    let r = Matrix3::new(
        0.0148655429818,
        -0.999880929698,
        0.00414029679422,
        0.999557249008,
        0.0149672133247,
        0.025715529948,
        -0.0257744366974,
        0.00375618835797,
        0.999660727178,
    );
    CameraInfo {
        width: 752,
        height: 480,
        model: CameraModel::PinholeRadtan {
            fx: 458.654,
            fy: 457.296,
            cx: 367.215,
            cy: 248.375,
            k1: -0.28340811,
            k2: 0.07395907,
            p1: 0.00019359,
            p2: 1.76187114e-05,
        },
        q_BC: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
        p_CinB: Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949),
    }
}

/// FAST + OpenCV-style KLT forward and back on consecutive real frames: almost all corners
/// track and the round trip closes to a small fraction of a pixel.
fn forward_backward(a: &str, b: &str) -> (f64, f64) {
    let (i0, i1) = (GrayImage::load(a).unwrap(), GrayImage::load(b).unwrap());
    let corners = detect(&i0, 18, true);
    let chosen = select_bucketed(
        &corners,
        i0.width(),
        i0.height(),
        &[],
        &BucketParams {
            max_features: 200,
            ..Default::default()
        },
    );
    assert!(chosen.len() >= 150, "{} corners", chosen.len());
    let pts: Vec<[f32; 2]> = chosen.iter().map(|c| [c.x as f32, c.y as f32]).collect();
    let p = LkParams {
        window: 21,
        max_level: 3,
        ..Default::default()
    };
    let (p0, p1) = (
        KltPyramid::new(&i0, 3, 21, true),
        KltPyramid::new(&i1, 3, 21, true),
    );
    let fwd = track(&p0, &p1, &pts, None, &p);
    let ok: Vec<usize> = (0..pts.len()).filter(|&i| fwd[i].ok).collect();
    let back_pts: Vec<[f32; 2]> = ok.iter().map(|&i| fwd[i].pos).collect();
    let bwd = track(&p1, &p0, &back_pts, None, &p);
    let mut e: Vec<f64> = ok
        .iter()
        .zip(&bwd)
        .filter(|(_, b)| b.ok)
        .map(|(&i, b)| {
            (((b.pos[0] - pts[i][0]).powi(2) + (b.pos[1] - pts[i][1]).powi(2)) as f64).sqrt()
        })
        .collect();
    e.sort_by(|x, y| x.partial_cmp(y).unwrap());
    let frac = e.len() as f64 / pts.len() as f64;
    (e[e.len() / 2], frac)
}

#[test]
fn klt_round_trip_on_euroc() {
    let v = euroc_frames(&v101());
    let mh = euroc_frames(&format!("{DATA}/euroc_rs_MH_01_excerpt"));
    for (a, b) in [
        (&v[0].1, &v[1].1),
        (&v[50].1, &v[51].1),
        (&mh[0].1, &mh[1].1),
        (&mh[0].1, &mh[4].1),
    ] {
        let (med, frac) = forward_backward(a, b);
        eprintln!(
            "round trip {a} -> {b}: median {med:.4} px, {:.0} % tracked both ways",
            frac * 100.0
        );
        assert!(med < 0.1, "median round-trip error {med}");
        assert!(frac > 0.8, "only {frac} tracked");
    }
}

#[test]
fn frame_frontend_on_euroc_with_real_gyro() {
    let dir = v101();
    let frames = euroc_frames(&dir);
    let imu = euroc_imu(&dir);
    let mut fe = FrameFrontend::new(&euroc_cam0(), TrackerParams::default()).unwrap();
    let mut k_imu = 0;
    let mut history: Vec<Vec<(u64, u32)>> = vec![];
    for (t, path) in frames.iter().take(40) {
        let g = GrayImage::load(path).unwrap();
        let img = Image {
            t_ns: *t,
            width: 752,
            height: 480,
            data: g.into_data(),
            exposure_s: 0.0,
            gain_db: 0.0,
        };
        let start = k_imu;
        while k_imu < imu.len() && imu[k_imu].t_ns <= *t {
            k_imu += 1;
        }
        let obs = fe
            .process(FrontendInput {
                image: Some(&img),
                ..FrontendInput::new(*t, &imu[start..k_imu])
            })
            .unwrap();
        history.push(
            obs.observations
                .iter()
                .map(|o| (o.track_id, o.length))
                .collect(),
        );
        // Ids are unique within a frame.
        let mut ids: Vec<u64> = obs.observations.iter().map(|o| o.track_id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), obs.observations.len());
        assert!(obs.observations.len() <= 100);
    }
    // Survival over three frames of the tracks born in each frame.
    let (mut born, mut kept) = (0, 0);
    for k in 0..history.len() - 2 {
        let later: HashMap<u64, u32> = history[k + 2].iter().copied().collect();
        for &(id, len) in &history[k] {
            if len == 1 {
                born += 1;
                if later.get(&id) == Some(&3) {
                    kept += 1;
                }
            }
        }
    }
    let persistent_last = history
        .last()
        .unwrap()
        .iter()
        .filter(|(_, l)| *l >= 3)
        .count();
    eprintln!(
        "EuRoC V1_01 40 frames: {kept}/{born} tracks survive 3 frames, {persistent_last} persistent at the end"
    );
    assert!(kept as f64 >= 0.6 * born as f64);
    assert!(persistent_last >= 50);
    // A frame out of order is an error, not a panic.
    let g = GrayImage::load(&frames[0].1).unwrap();
    let img = Image {
        t_ns: frames[0].0,
        width: 752,
        height: 480,
        data: g.into_data(),
        exposure_s: 0.0,
        gain_db: 0.0,
    };
    assert!(
        fe.process(FrontendInput {
            image: Some(&img),
            ..FrontendInput::new(frames[0].0, &[])
        })
        .is_err()
    );
    // A wrong-size image is an error.
    let small = Image {
        t_ns: frames[45].0,
        width: 10,
        height: 10,
        data: vec![0; 100],
        exposure_s: 0.0,
        gain_db: 0.0,
    };
    assert!(
        fe.process(FrontendInput {
            image: Some(&small),
            ..FrontendInput::new(frames[45].0, &[])
        })
        .is_err()
    );
}

#[test]
fn ecd_slider_event_frames_sharpen_and_track() {
    let ev = ecd::events();
    assert_eq!(ev.len(), 50_000);
    let cam = ecd::davis240();
    let mut b = EventFrameBuilder::new(cam);
    // The slider moves the camera along +x at ~0.318 m/s (groundtruth.txt: 0.1117 m at
    // 0.0223 s to 1.0624 m at 3.0218 s). Translation compensation needs a depth: the scene
    // of slider_depth is mostly about 1 m away (variance peaks for depths of 0.8 - 1.2 m); there
    // is no range sensor in this recording, so use 1 m.
    let v = Vector3::new(
        (1.06235416667 - 0.1116875) / (3.021834684 - 0.022291582),
        0.0,
        0.0,
    );
    let motion = WindowMotion {
        omega_c: Vector3::zeros(),
        velocity_c: Some(v),
        depth_m: 1.0,
    };
    let reversed = WindowMotion {
        velocity_c: Some(-v),
        ..motion
    };
    let mut frames = vec![];
    let mut gains = vec![];
    for end in (15000..=50000).step_by(5000) {
        let win = &ev[end - 15000..end];
        let t_ref = win[win.len() - 1].t_ns;
        let comp = b.build(win, t_ref, Some(&motion)).unwrap();
        let plain = b.build(win, t_ref, None).unwrap();
        let wrong = b.build(win, t_ref, Some(&reversed)).unwrap();
        gains.push(comp.variance() / plain.variance());
        // Compensating the opposite motion blurs more than not compensating.
        assert!(wrong.variance() < plain.variance());
        frames.push(comp);
    }
    eprintln!("slider_depth: variance ratio compensated / plain per window: {gains:.2?}");
    assert!(gains.iter().all(|&g| g > 1.25), "{gains:?}");
    // Track features across the compensated event frames (no IMU: identity rotation).
    let mut tr = FeatureTracker::new(
        cam,
        TrackerParams {
            ransac: None,
            ..TrackerParams::default()
        },
    )
    .unwrap();
    let mut prev: HashMap<u64, Vector2<f64>> = HashMap::new();
    let mut dx = vec![];
    let mut last = None;
    for f in &frames {
        let obs = tr.process(&f.image, f.t_ns, None).unwrap();
        for o in &obs.observations {
            if let Some(p) = prev.get(&o.track_id) {
                dx.push((o.px - p).x);
            }
        }
        prev = obs
            .observations
            .iter()
            .map(|o| (o.track_id, o.px))
            .collect();
        last = Some(obs);
    }
    let last = last.unwrap();
    let persistent = last.observations.iter().filter(|o| o.persistent).count();
    dx.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let med_dx = dx[dx.len() / 2];
    eprintln!(
        "slider_depth: {persistent} persistent tracks after {} event frames, median x step {med_dx:.2} px",
        frames.len()
    );
    assert!(persistent >= 20);
    // The camera moves right, so the scene moves left in the image.
    assert!(med_dx < -0.5, "median x step {med_dx}");
}
