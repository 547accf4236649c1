//! Tests of the preintegration: closed forms, bias Jacobians, covariance, real trajectories.

use super::euroc::*;
use super::preint::*;
use ftq_core::rng::Rng;
use ftq_core::so3;
use nalgebra::{Matrix3, SMatrix, Vector3};

fn params(scheme: Scheme) -> PreintegrationParams {
    PreintegrationParams {
        scheme,
        ..Default::default()
    }
}

/// Closed form of the zero-order-hold recursion under constant `w`, `a` (the rule is exact for
/// the rotation): `Delta R_n = Q^n` with `Q = Exp(w dt)`, `Delta v_n = dt sum_{m<n} Q^m a`,
/// `Delta p_n = dt sum_{k<n} Delta v_k + dt^2/2 sum_{m<n} Q^m a`, summed as complex geometric
/// series in the plane orthogonal to `w`.
fn closed_form(
    w: &Vector3<f64>,
    a: &Vector3<f64>,
    dt: f64,
    n: usize,
) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let nf = n as f64;
    let phi = w.norm() * dt;
    let u = w.normalize();
    let a_par = u * u.dot(a);
    let a_perp = a - a_par;
    let e1 = a_perp.normalize();
    let e2 = u.cross(&e1);
    let amp = a_perp.norm();
    // complex helpers (re, im)
    let mul = |x: (f64, f64), y: (f64, f64)| (x.0 * y.0 - x.1 * y.1, x.0 * y.1 + x.1 * y.0);
    let div = |x: (f64, f64), y: (f64, f64)| {
        let d = y.0 * y.0 + y.1 * y.1;
        ((x.0 * y.0 + x.1 * y.1) / d, (x.1 * y.0 - x.0 * y.1) / d)
    };
    let zn = ((nf * phi).cos(), (nf * phi).sin());
    let one_minus_z = (1.0 - phi.cos(), -phi.sin());
    let g1 = div((1.0 - zn.0, -zn.1), one_minus_z); // sum_{m<n} z^m
    let g2 = div((nf - g1.0, -g1.1), one_minus_z); // sum_{k<n} sum_{m<k} z^m
    let _ = mul;
    let plane = |g: (f64, f64)| amp * (g.0 * e1 + g.1 * e2);
    let s1 = nf * a_par + plane(g1);
    let s2 = 0.5 * nf * (nf - 1.0) * a_par + plane(g2);
    let r = so3::exp(&(w * (nf * dt)));
    (r, s1 * dt * dt * 0.5 + s2 * dt * dt, s1 * dt)
}

#[test]
fn closed_form_constant_rate_and_body_acceleration() {
    let cases = [
        (Vector3::new(0.3, -0.7, 1.1), Vector3::new(1.5, 0.2, 9.0)),
        (Vector3::new(0.0, 0.0, 20.0), Vector3::new(0.5, -0.3, 9.81)),
        (Vector3::new(2.0, 1.0, -3.0), Vector3::new(-2.0, 4.0, 1.0)),
    ];
    for scheme in [Scheme::Tangent, Scheme::Manifold] {
        for (w, a) in cases {
            let dt = 0.005;
            let n = 400;
            let mut pim = Preintegrated::new(params(scheme), ImuBias::default());
            for _ in 0..n {
                pim.integrate(&a, &w, dt).unwrap();
            }
            let (r, p, v) = closed_form(&w, &a, dt, n);
            assert!((pim.delta_R() - r).norm() < 1e-9, "{scheme:?} R");
            assert!(
                (pim.delta_v() - v).norm() < 1e-9,
                "{scheme:?} v {:?} {v:?}",
                pim.delta_v()
            );
            assert!(
                (pim.delta_p() - p).norm() < 1e-9,
                "{scheme:?} p {:?} {p:?}",
                pim.delta_p()
            );
            assert!((pim.dt() - n as f64 * dt).abs() < 1e-12);
        }
    }
}

#[test]
fn closed_form_axis_parallel_is_continuous_time_exact() {
    // a parallel to w: the continuous-time motion is Delta v = a t, Delta p = a t^2 / 2 exactly.
    let w = Vector3::new(1.0, 2.0, -2.0) * 3.0;
    let a = Vector3::new(1.0, 2.0, -2.0) * 0.7;
    for scheme in [Scheme::Tangent, Scheme::Manifold] {
        let mut pim = Preintegrated::new(params(scheme), ImuBias::default());
        for _ in 0..1000 {
            pim.integrate(&a, &w, 0.001).unwrap();
        }
        let t = pim.dt();
        assert!((pim.delta_v() - a * t).norm() < 1e-9);
        assert!((pim.delta_p() - 0.5 * a * t * t).norm() < 1e-9);
        assert!((pim.delta_R() - so3::exp(&(w * t))).norm() < 1e-9);
    }
}

#[test]
fn converges_to_continuous_time_closed_form() {
    // Continuous time: Delta v = T J_l(wT) a, Delta p = T^2 G2(wT) a with
    // G2(phi) = I/2 + (t - sin t)/t^3 [phi]x + (t^2 + 2 cos t - 2)/(2 t^4) [phi]x^2.
    let w = Vector3::new(0.4, -0.2, 1.0);
    let a = Vector3::new(0.3, 1.0, 9.0);
    let tt = 1.0;
    let phi = w * tt;
    let t = phi.norm();
    let k = so3::hat(&phi);
    let jl = so3::left_jacobian(&phi);
    let g2 = Matrix3::identity() * 0.5
        + k * ((t - t.sin()) / t.powi(3))
        + k * k * ((t * t + 2.0 * t.cos() - 2.0) / (2.0 * t.powi(4)));
    let v_true = tt * jl * a;
    let p_true = tt * tt * g2 * a;
    let mut errs = vec![];
    for n in [100usize, 1000] {
        let mut pim = Preintegrated::new(params(Scheme::Manifold), ImuBias::default());
        for _ in 0..n {
            pim.integrate(&a, &w, tt / n as f64).unwrap();
        }
        errs.push((
            (pim.delta_v() - v_true).norm(),
            (pim.delta_p() - p_true).norm(),
        ));
    }
    // first order in dt: ten times finer, ten times smaller
    for (c, f) in [(errs[0].0, errs[1].0), (errs[0].1, errs[1].1)] {
        assert!(c > 0.0 && (c / f - 10.0).abs() < 0.3, "{errs:?}");
    }
}

fn random_samples(rng: &mut Rng, n: usize) -> Vec<(Vector3<f64>, Vector3<f64>, f64)> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.005;
            (
                Vector3::new(1.0 + (3.0 * t).sin(), -0.5 * t, 9.81) + rng.normal3(0.2),
                Vector3::new(0.5 * (2.0 * t).cos(), -0.3, 1.0 + t) + rng.normal3(0.1),
                0.005 + 0.001 * rng.uniform(),
            )
        })
        .collect()
}

fn integrate_all(
    scheme: Scheme,
    bias: ImuBias,
    s: &[(Vector3<f64>, Vector3<f64>, f64)],
) -> Preintegrated {
    let mut pim = Preintegrated::new(params(scheme), bias);
    for (a, w, dt) in s {
        pim.integrate(a, w, *dt).unwrap();
    }
    pim
}

#[test]
fn bias_jacobians_match_finite_differences() {
    let mut rng = Rng::new(11);
    let s = random_samples(&mut rng, 200);
    let b0 = ImuBias::new(
        Vector3::new(0.1, -0.05, 0.2),
        Vector3::new(0.01, 0.02, -0.03),
    );
    for scheme in [Scheme::Tangent, Scheme::Manifold] {
        let pim = integrate_all(scheme, b0, &s);
        let c0 = pim.bias_corrected(&b0);
        let h = 1e-6;
        for k in 0..6 {
            let mut bv = b0.to_vector();
            bv[k] += h;
            let re = integrate_all(scheme, ImuBias::from_vector(&bv), &s);
            let fd_r = so3::log(&(c0.delta_R.transpose() * re.delta_R())) / h;
            let fd_p = (re.delta_p() - c0.delta_p) / h;
            let fd_v = (re.delta_v() - c0.delta_v) / h;
            assert!(
                (fd_r - c0.dR_db.column(k)).norm() < 1e-4,
                "{scheme:?} R {k}"
            );
            assert!(
                (fd_p - c0.dp_db.column(k)).norm() < 1e-4 * (1.0 + fd_p.norm()),
                "{scheme:?} p {k}"
            );
            assert!(
                (fd_v - c0.dv_db.column(k)).norm() < 1e-4 * (1.0 + fd_v.norm()),
                "{scheme:?} v {k}"
            );
            // first-order correction approximates the re-integration
            let cb = pim.bias_corrected(&ImuBias::from_vector(&bv));
            assert!((cb.delta_p - re.delta_p()).norm() < 1e-10);
        }
    }
}

#[test]
fn bias_corrected_jacobian_away_from_linearization_point() {
    let mut rng = Rng::new(5);
    let s = random_samples(&mut rng, 100);
    let b0 = ImuBias::default();
    for scheme in [Scheme::Tangent, Scheme::Manifold] {
        let pim = integrate_all(scheme, b0, &s);
        let b1 = ImuBias::new(
            Vector3::new(0.2, 0.1, -0.1),
            Vector3::new(0.05, -0.04, 0.03),
        );
        let c1 = pim.bias_corrected(&b1);
        for k in 0..6 {
            let mut bv = b1.to_vector();
            bv[k] += 1e-6;
            let c2 = pim.bias_corrected(&ImuBias::from_vector(&bv));
            let fd_r = so3::log(&(c1.delta_R.transpose() * c2.delta_R)) / 1e-6;
            assert!((fd_r - c1.dR_db.column(k)).norm() < 1e-6, "{scheme:?} {k}");
        }
    }
}

#[test]
fn d_right_jacobian_times_matches_finite_differences() {
    // core's J_r loses precision for tiny angles ((1 - cos t)/t^2), so finite differences are
    // taken at moderate angles; near zero the series branch is checked against its limit
    // 0.5 [c]x and for continuity across the series / closed-form switch at |theta| = 0.1.
    let c = Vector3::new(0.3, -1.2, 0.7);
    for th in [
        Vector3::new(0.05, 0.02, -0.06),
        Vector3::new(0.3, -0.5, 0.9),
        Vector3::new(2.0, 0.4, -1.0),
    ] {
        let h = d_right_jacobian_times(&th, &c);
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = 1e-6;
            let fd =
                (so3::right_jacobian(&(th + d)) * c - so3::right_jacobian(&(th - d)) * c) / 2e-6;
            assert!((fd - h.column(k)).norm() < 1e-8, "{th:?} {k}");
        }
    }
    assert!((d_right_jacobian_times(&Vector3::zeros(), &c) - 0.5 * so3::hat(&c)).norm() < 1e-15);
    let u = Vector3::new(0.6, -0.8, 0.0);
    let lo = d_right_jacobian_times(&(u * (0.1 - 1e-9)), &c);
    let hi = d_right_jacobian_times(&(u * (0.1 + 1e-9)), &c);
    // a jump would show as an O(1e-3) difference; the smooth change over 2e-9 is O(1e-9)
    assert!((lo - hi).norm() < 1e-8, "{}", (lo - hi).norm());
}

#[test]
fn covariance_matches_monte_carlo() {
    let sg = 0.02;
    let sa = 0.1;
    let dt = 0.005;
    let n = 100;
    let w = |k: usize| Vector3::new(0.5, -0.2 * (k as f64 * 0.05).cos(), 1.5);
    let a = |k: usize| Vector3::new(1.0, -0.5 * (k as f64 * 0.03).sin(), 9.81);
    for scheme in [Scheme::Tangent, Scheme::Manifold] {
        let mut p = params(scheme);
        p.noise.gyro_noise_density = sg;
        p.noise.acc_noise_density = sa;
        let mut clean = Preintegrated::new(p, ImuBias::default());
        for k in 0..n {
            clean.integrate(&a(k), &w(k), dt).unwrap();
        }
        let cov = clean.covariance_manifold();
        let info = cov.try_inverse().unwrap();
        let mut rng = Rng::new(2024);
        let runs = 1000;
        let mut emp = SMatrix::<f64, 9, 9>::zeros();
        let mut nees = 0.0;
        for _ in 0..runs {
            let mut noisy = Preintegrated::new(p, ImuBias::default());
            for k in 0..n {
                let an = a(k) + rng.normal3(sa / dt.sqrt());
                let wn = w(k) + rng.normal3(sg / dt.sqrt());
                noisy.integrate(&an, &wn, dt).unwrap();
            }
            let mut e = SMatrix::<f64, 9, 1>::zeros();
            e.fixed_rows_mut::<3>(0)
                .copy_from(&so3::log(&(clean.delta_R().transpose() * noisy.delta_R())));
            e.fixed_rows_mut::<3>(3)
                .copy_from(&(noisy.delta_p() - clean.delta_p()));
            e.fixed_rows_mut::<3>(6)
                .copy_from(&(noisy.delta_v() - clean.delta_v()));
            emp += e * e.transpose();
            nees += (e.transpose() * info * e)[0];
        }
        emp /= runs as f64;
        nees /= runs as f64;
        assert!((nees / 9.0 - 1.0).abs() < 0.1, "{scheme:?} NEES {nees}");
        for blk in 0..3 {
            let tp = cov.fixed_view::<3, 3>(3 * blk, 3 * blk).trace();
            let te = emp.fixed_view::<3, 3>(3 * blk, 3 * blk).trace();
            assert!(
                (te / tp - 1.0).abs() < 0.1,
                "{scheme:?} block {blk}: {te} vs {tp}"
            );
        }
        let rel = (emp - cov).norm() / cov.norm();
        assert!(rel < 0.1, "{scheme:?} relative Frobenius error {rel}");
    }
}

#[test]
fn bad_samples_are_errors() {
    let mut pim = Preintegrated::new(PreintegrationParams::default(), ImuBias::default());
    let z = Vector3::zeros();
    assert!(matches!(
        pim.integrate(&z, &z, 0.0),
        Err(PreintError::BadDt { .. })
    ));
    assert!(matches!(
        pim.integrate(&z, &z, f64::NAN),
        Err(PreintError::BadDt { .. })
    ));
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        pim.integrate(&nan, &z, 0.01),
        Err(PreintError::NonFinite { .. })
    ));
    assert!(pim.is_empty());
}

#[test]
fn predict_at_rest() {
    // Level and at rest: the accelerometer reads +g on z; the state must not move.
    let pim = {
        let mut p = Preintegrated::new(PreintegrationParams::default(), ImuBias::default());
        for _ in 0..200 {
            p.integrate(&Vector3::new(0.0, 0.0, 9.81), &Vector3::zeros(), 0.005)
                .unwrap();
        }
        p
    };
    let s0 = NavState {
        R_WB: Matrix3::identity(),
        p_BinW: Vector3::new(1.0, 2.0, 3.0),
        v_BinW: Vector3::zeros(),
    };
    let s1 = pim.predict(&s0, &ImuBias::default());
    assert!((s1.p_BinW - s0.p_BinW).norm() < 1e-12);
    assert!(s1.v_BinW.norm() < 1e-12);
}

const V102_GT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/evo_test_data/V102_groundtruth.csv"
);

/// IMU samples synthesized from the V1_02 ground truth (the shared data holds no real IMU stream
/// with matching ground truth): over each ground-truth interval `[t_k, t_k+1]` the gyro is
/// `Log(R_k^T R_k+1)/dt + b_g` and the accelerometer `R_k^T ((v_k+1 - v_k)/dt - g) + b_a`, with
/// the row's biases. Under the manifold rule this reproduces rotation and velocity exactly, so
/// the position error measures the consistency of the recorded positions and velocities.
fn synth_imu(gt: &[GroundTruthRow]) -> Vec<ftq_core::msg::ImuSample> {
    let g = gravity();
    gt.windows(2)
        .map(|w| {
            let dt = (w[1].t_ns - w[0].t_ns) as f64 * 1e-9;
            let (s0, s1) = (&w[0].state, &w[1].state);
            ftq_core::msg::ImuSample {
                t_ns: w[0].t_ns,
                gyro: so3::log(&(s0.R_WB.transpose() * s1.R_WB)) / dt + w[0].bias.gyro,
                acc: s0.R_WB.transpose() * ((s1.v_BinW - s0.v_BinW) / dt - g) + w[0].bias.acc,
            }
        })
        .collect()
}

#[test]
fn euroc_v102_predictions_from_ground_truth() {
    let gt = read_ground_truth_csv(std::path::Path::new(V102_GT)).unwrap();
    assert!(gt.len() > 16000);
    let imu = synth_imu(&gt);
    let mut worst = [(0.0f64, 0.0f64, 0.0f64); 2];
    for (h, span) in [(0usize, 40usize), (1, 200)] {
        for start in (100..gt.len() - 300).step_by(500) {
            let (r0, r1) = (&gt[start], &gt[start + span]);
            let s = predict_euroc(&imu, &gt, r0.t_ns, r1.t_ns, params(Scheme::Manifold)).unwrap();
            let ep = (s.p_BinW - r1.state.p_BinW).norm();
            let ev = (s.v_BinW - r1.state.v_BinW).norm();
            let er = so3::log(&(s.R_WB.transpose() * r1.state.R_WB)).norm();
            worst[h] = (worst[h].0.max(ep), worst[h].1.max(ev), worst[h].2.max(er));
            // GTSAM's default tangent rule differs only at second order over 5 ms intervals.
            let st = predict_euroc(&imu, &gt, r0.t_ns, r1.t_ns, params(Scheme::Tangent)).unwrap();
            assert!((st.p_BinW - s.p_BinW).norm() < 1e-2);
        }
    }
    eprintln!(
        "V1_02 worst errors (p m, v m/s, R rad): 0.2 s {:?}, 1.0 s {:?}",
        worst[0], worst[1]
    );
    assert!(worst[0].0 < 5e-3, "0.2 s position {:?}", worst[0]);
    assert!(worst[1].0 < 3e-2, "1.0 s position {:?}", worst[1]);
    assert!(worst[1].1 < 1e-4 && worst[1].2 < 1e-5, "{:?}", worst[1]);
}

#[test]
fn euroc_errors_name_the_problem() {
    let dir = std::env::temp_dir().join(format!("ftq_factors_euroc_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let imu = dir.join("imu.csv");
    let gt = dir.join("gt.csv");
    std::fs::write(
        &imu,
        "#t,wx,wy,wz,ax,ay,az\n0,0,0,0,0,0,9.81\n5000000,0,0,0,0,0,9.81\n10000000,0,0,0,0,0,9.81\n",
    )
    .unwrap();
    std::fs::write(&gt, "#h\n0,0,0,1,1,0,0,0,0,0,0,0,0,0,0,0,0\n").unwrap();
    let p = PreintegrationParams::default();
    let s = predict_euroc_files(&imu, &gt, 0, 10_000_000, p).unwrap();
    assert!((s.p_BinW - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    let e = predict_euroc_files(&dir.join("missing.csv"), &gt, 0, 1, p).unwrap_err();
    assert!(e.to_string().contains("missing.csv"), "{e}");
    let e = predict_euroc_files(&imu, &gt, 1, 2, p).unwrap_err();
    assert!(
        matches!(e, EurocError::NoGroundTruthAt { t0: 1, .. }),
        "{e}"
    );
    let e = predict_euroc_files(&imu, &gt, 0, 20_000_000, p).unwrap_err();
    assert!(matches!(e, EurocError::NotCovered { .. }), "{e}");
    std::fs::write(&imu, "0,0,0,0,0,0,9.81\n5000000,0,x,0,0,0,9.81\n").unwrap();
    let e = predict_euroc_files(&imu, &gt, 0, 1, p).unwrap_err();
    assert!(
        e.to_string().contains(":2:") && e.to_string().contains("`x`"),
        "{e}"
    );
    std::fs::write(&imu, "0,0,0,0,0,0,9.81\n0,0,0,0,0,0,9.81\n").unwrap();
    let e = predict_euroc_files(&imu, &gt, 0, 1, p).unwrap_err();
    assert!(matches!(e, EurocError::OutOfOrder { line: 2, .. }), "{e}");
    std::fs::write(&imu, "0,0,0,0,0,0\n").unwrap();
    let e = predict_euroc_files(&imu, &gt, 0, 1, p).unwrap_err();
    assert!(e.to_string().contains("expected 7 fields"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tangent_scheme_so3_helpers_match_core_and_invert() {
    // the preintegration's own Exp, J_r and J_r^-1 (cancellation-free forms) against ftq_core's,
    // including angles near odd multiples of pi and past 2 pi, where the tangent scheme's theta goes
    let axis = Vector3::new(0.3, -0.5, 0.81).normalize();
    for t in [
        1e-5,
        0.2,
        2.0,
        3.0 * std::f64::consts::PI - 1e-4,
        2.0 * std::f64::consts::PI + 0.3,
        19.3,
    ] {
        let th = axis * t;
        assert!(
            (exp_rodrigues(&th) - so3::exp(&th)).norm() < 1e-12,
            "exp {t}"
        );
        assert!(
            (right_jacobian(&th) - so3::right_jacobian(&th)).norm() < 1e-9,
            "J_r {t}"
        );
        let prod = right_jacobian_inv(&th) * right_jacobian(&th);
        assert!(
            (prod - Matrix3::identity()).norm() < 1e-9,
            "J_r^-1 J_r at {t}: {prod}"
        );
    }
}

#[test]
fn block_sqrt_information_matches_the_full_inverse_and_cholesky() {
    let mut rng = Rng::new(11);
    for scheme in [Scheme::Tangent, Scheme::Manifold] {
        let pim = integrate_all(scheme, ImuBias::default(), &random_samples(&mut rng, 40));
        let w = super::factor::ImuFactor::sqrt_information(&pim).unwrap();
        let c = super::factor::ImuFactor::covariance(&pim);
        let inv = c.try_inverse().unwrap();
        let full = nalgebra::Cholesky::new((inv + inv.transpose()) * 0.5)
            .unwrap()
            .l()
            .transpose();
        let rel = (w - full).amax() / full.amax();
        assert!(rel < 1e-12, "{rel}");
        // W^T W C = I, W upper triangular
        let e = (w.transpose() * w * c - SMatrix::<f64, 15, 15>::identity()).amax();
        assert!(e < 1e-6, "{e}");
        assert_eq!(
            w.lower_triangle() - SMatrix::<f64, 15, 15>::from_diagonal(&w.diagonal()),
            SMatrix::<f64, 15, 15>::zeros()
        );
    }
}
