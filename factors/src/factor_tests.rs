//! Finite-difference Jacobian checks of every factor, and consistency checks.

use std::sync::Arc;

use crate::imu::factor::*;
use crate::imu::preint::*;
use crate::priors::*;
use crate::range_height::*;
use crate::reprojection::*;
use ftq_core::camera::{AnyCamera, Extrinsic, reference_event_camera, reference_frame_camera};
use ftq_core::rng::Rng;
use ftq_core::so3;
use ftq_solver::testing::check_factor_jacobians;
use ftq_solver::{Factor, Key, SE3, Values, VectorN};
use nalgebra::{Vector2, Vector3, Vector6};

fn random_pose(rng: &mut Rng) -> SE3 {
    SE3::new(so3::exp(&rng.normal3(1.0)), rng.normal3(2.0))
}

#[allow(clippy::type_complexity)]
fn imu_setup(
    scheme: Scheme,
    seed: u64,
) -> (
    ImuSegment,
    Values,
    [Key<SE3>; 2],
    [Key<VectorN<3>>; 2],
    [Key<VectorN<6>>; 2],
) {
    let mut rng = Rng::new(seed);
    let bias_hat = ImuBias::new(rng.normal3(0.1), rng.normal3(0.01));
    let mut seg = ImuSegment::new(
        PreintegrationParams {
            scheme,
            ..Default::default()
        },
        bias_hat,
    );
    for k in 0..60 {
        let t = k as f64 * 0.005;
        seg.push(ImuInterval {
            acc: Vector3::new(0.5 * t.sin(), -0.3, 9.81) + rng.normal3(0.3),
            gyro: Vector3::new(0.2, -0.4 * t.cos(), 1.5) + rng.normal3(0.2),
            dt: 0.005,
        })
        .unwrap();
    }
    let xs = [Key::new('x', 0), Key::new('x', 1)];
    let vs = [Key::new('v', 0), Key::new('v', 1)];
    let bs = [Key::new('b', 0), Key::new('b', 1)];
    let mut values = Values::new();
    for k in 0..2 {
        values.insert(xs[k], random_pose(&mut rng));
        values.insert(vs[k], rng.normal3(1.0));
        let b = bias_hat.to_vector() + Vector6::from_fn(|_, _| 0.02 * rng.normal());
        values.insert(bs[k], b);
    }
    (seg, values, xs, vs, bs)
}

/// The IMU factor between the two frames of [`imu_setup`]'s keys.
fn imu_factor(
    xs: [Key<SE3>; 2],
    vs: [Key<VectorN<3>>; 2],
    bs: [Key<VectorN<6>>; 2],
    pim: &Preintegrated,
) -> ImuFactor {
    ImuFactor::new(xs[0], vs[0], bs[0], xs[1], vs[1], bs[1], Arc::new(pim.clone()))
}

#[test]
fn imu_factor_jacobians() {
    for (scheme, seed) in [
        (Scheme::Tangent, 1),
        (Scheme::Manifold, 2),
        (Scheme::Tangent, 3),
    ] {
        let (seg, values, xs, vs, bs) = imu_setup(scheme, seed);
        let f = imu_factor(xs, vs, bs, seg.preintegrated());
        check_factor_jacobians(&f, &values, 1e-6, 1e-5)
            .unwrap_or_else(|e| panic!("{scheme:?}: {e}"));
        assert!(ImuFactor::noise_model(f.preintegrated()).is_ok());
    }
}

#[test]
fn imu_factor_is_zero_at_the_predicted_state() {
    let (seg, mut values, xs, vs, bs) = imu_setup(Scheme::Tangent, 4);
    let pim = seg.preintegrated();
    let ti = *values.get(xs[0]).unwrap();
    let vi = *values.get(vs[0]).unwrap();
    let bi = *values.get(bs[0]).unwrap();
    let s = pim.predict(
        &NavState {
            R_WB: ti.r,
            p_BinW: ti.p,
            v_BinW: vi,
        },
        &ImuBias::from_vector(&bi),
    );
    values.insert(xs[1], SE3::new(s.R_WB, s.p_BinW));
    values.insert(vs[1], s.v_BinW);
    values.insert(bs[1], bi);
    let f = imu_factor(xs, vs, bs, pim);
    assert!(f.residual(&values).norm() < 1e-9, "{}", f.residual(&values));
}

#[test]
fn reintegration_moves_the_linearization_point() {
    let (mut seg, _, _, _, _) = imu_setup(Scheme::Manifold, 5);
    let b = ImuBias::new(Vector3::new(0.3, 0.0, 0.0), Vector3::new(0.0, 0.02, 0.0));
    let th = ReintegrationThresholds::default();
    assert!(needs_reintegration(&seg, &b, &th));
    let first_order = seg.preintegrated().bias_corrected(&b);
    seg.reintegrate(b);
    assert!(!needs_reintegration(&seg, &b, &th));
    assert_eq!(seg.preintegrated().bias_hat(), &b);
    // the first-order correction was close to, but not exactly, the re-integration
    let dp = (first_order.delta_p - seg.preintegrated().delta_p()).norm();
    assert!(dp > 0.0 && dp < 1e-3, "{dp}");
}

fn reprojection_setup(
    cam: AnyCamera,
    ext: Extrinsic,
    seed: u64,
) -> (Values, ReprojectionFactor<AnyCamera>) {
    let mut rng = Rng::new(seed);
    let x = Key::<SE3>::new('x', 0);
    let l = Key::<VectorN<3>>::new('l', 7);
    // body 2 m above the ground, slightly tilted; landmark on the ground in view
    let pose = SE3::new(
        so3::exp(&(Vector3::new(0.0, 0.0, 2.0) + rng.normal3(0.1))),
        Vector3::new(0.3, -0.2, 2.0),
    );
    let lm = pose.p + Vector3::new(rng.gauss(0.0, 0.4), rng.gauss(0.0, 0.4), -2.0);
    let mut values = Values::new();
    values.insert(x, pose);
    values.insert(l, lm);
    let f = ReprojectionFactor::new(x, l, Arc::new(cam), ext, Vector2::new(150.0, 100.0));
    (values, f)
}

#[test]
fn reprojection_factor_jacobians_both_cameras() {
    for info in [reference_frame_camera(), reference_event_camera()] {
        let cam = AnyCamera::from_info(&info).unwrap();
        let ext = Extrinsic::from_info(&info).unwrap();
        for seed in 0..5 {
            let (values, f) = reprojection_setup(cam, ext, seed);
            assert!(!f.is_behind(&values));
            check_factor_jacobians(&f, &values, 1e-6, 1e-5)
                .unwrap_or_else(|e| panic!("{info:?}: {e}"));
        }
    }
}

#[test]
fn reprojection_factor_is_zero_at_the_true_pixel() {
    let info = reference_frame_camera();
    let cam = AnyCamera::from_info(&info).unwrap();
    let ext = Extrinsic::from_info(&info).unwrap();
    let (values, f) = reprojection_setup(cam, ext, 9);
    let pc = f.point_in_camera(&values);
    use ftq_core::camera::Camera;
    let z = cam.project(&pc).unwrap();
    let x = Key::<SE3>::new('x', 0);
    let l = Key::<VectorN<3>>::new('l', 7);
    let f2 = ReprojectionFactor::new(x, l, Arc::new(cam), ext, z);
    assert!(f2.residual(&values).norm() < 1e-12);
}

#[test]
fn reprojection_behind_camera_is_explicit() {
    let info = reference_frame_camera();
    let cam = AnyCamera::from_info(&info).unwrap();
    let ext = Extrinsic::from_info(&info).unwrap();
    let (mut values, f) = reprojection_setup(cam, ext, 3);
    let l = Key::<VectorN<3>>::new('l', 7);
    // a landmark above the (downward-looking) camera
    values.insert(l, Vector3::new(0.3, -0.2, 5.0));
    assert!(f.is_behind(&values));
    let (r, j) = f.linearize(&values);
    assert_eq!(r[0], DEFAULT_BEHIND_PENALTY_PX);
    assert!(j.iter().all(|b| b.iter().all(|v| *v == 0.0)));
    assert_eq!(f.residual(&values), r);
}

#[test]
fn range_height_factor_jacobians_and_value() {
    let mut rng = Rng::new(8);
    let x = Key::<SE3>::new('x', 0);
    let l = Key::<VectorN<3>>::new('l', 0);
    for k in 0..5 {
        let mut values = Values::new();
        values.insert(x, random_pose(&mut rng));
        values.insert(l, rng.normal3(1.0));
        let offset = if k % 2 == 0 {
            Vector3::zeros()
        } else {
            Vector3::new(-0.0062, -0.0712, -0.0515)
        };
        let f = RangeHeightFactor::new(x, l, 1.3).with_offset(offset);
        check_factor_jacobians(&f, &values, 1e-6, 1e-6).unwrap();
    }
    // level body 1.5 m above a ground landmark: h = r cos cos
    let mut values = Values::new();
    values.insert(
        x,
        SE3::new(nalgebra::Matrix3::identity(), Vector3::new(0.0, 0.0, 1.5)),
    );
    values.insert(l, Vector3::new(0.4, 0.1, 0.0));
    let (roll, pitch) = (0.1f64, -0.05f64);
    let h = height_from_range(1.5 / (roll.cos() * pitch.cos()), roll, pitch);
    let f = RangeHeightFactor::new(x, l, h);
    assert!(f.residual(&values)[0].abs() < 1e-12);
}

#[test]
fn prior_factor_jacobians() {
    let mut rng = Rng::new(12);
    let x = Key::<SE3>::new('x', 0);
    for _ in 0..5 {
        let mut values = Values::new();
        let pose = random_pose(&mut rng);
        values.insert(x, pose);
        let f = PositionYawFactor::new(x, rng.normal3(1.0), rng.gauss(0.0, 2.0));
        check_factor_jacobians(&f, &values, 1e-6, 1e-6).unwrap();
        let f0 = PositionYawFactor::at(x, &pose);
        assert!(f0.residual(&values).norm() < 1e-12);
        let w = PositionWorldYawFactor::new(x, rng.normal3(1.0), random_pose(&mut rng).r);
        check_factor_jacobians(&w, &values, 1e-6, 1e-6).unwrap();
        let w0 = PositionWorldYawFactor::at(x, &pose);
        assert!(w0.residual(&values).norm() < 1e-12);
        let g = GravityDirectionFactor::new(x, rng.gauss(0.0, 0.3), rng.gauss(0.0, 0.3));
        check_factor_jacobians(&g, &values, 1e-6, 1e-6).unwrap();
        let (roll, pitch) = roll_pitch_of(&pose.r);
        let g0 = GravityDirectionFactor::new(x, roll, pitch);
        assert!(g0.residual(&values).norm() < 1e-12);
    }
}
