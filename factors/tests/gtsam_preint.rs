//! Agreement with GTSAM 4.3's `PreintegratedImuMeasurements` (tangent scheme, GTSAM's default),
//! `PreintegratedImuMeasurementsManifold` and `ImuFactor`, on the numbers GTSAM produced for the
//! same piecewise-constant samples (tests/fixtures/gtsam_preint.json, written by
//! `python3 factors/scripts/gtsam_preint_fixture.py > factors/tests/fixtures/gtsam_preint.json`).
//! No Python at test time.
//!
//! Convention mapping (everything else is identical by construction):
//! - gravity: GTSAM's `MakeSharedU(9.81)` is ftq's z-up world, `n_gravity = (0, 0, -9.81)`;
//! - 9-vectors and the 9x9 covariance are in GTSAM's order `[rot, pos, vel]` in both;
//!   `preintMeasCov` is in the scheme's coordinates (`theta` for tangent, the right perturbation
//!   of `Delta R` for manifold), which is what [`Preintegrated::covariance`] returns;
//! - integration rule: both of GTSAM's schemes hold each sample over its `dt` and integrate the
//!   position with `p += v dt + 1/2 R a dt^2`, the velocity with `v += R a dt` (`R` the rotation
//!   at the start of the interval): ftq's [`Scheme::Tangent`] / [`Scheme::Manifold`] do the
//!   same, so feeding one sample per GTSAM `integrateMeasurement` call matches;
//! - GTSAM's `ImuFactor` (Legacy error mode) error is `state_j.localCoordinates(predict)` =
//!   `[Log(R_j^T R_pred), R_j^T (p_pred - p_j), R_j^T (v_pred - v_j)]`, ftq's residual is
//!   `[Log(R_pred^T R_j), R_i^T (p_j - p_pred), R_i^T (v_j - v_pred)]`, so
//!   `e_gtsam = -M r` with `M = diag(I, R_j^T R_i, R_j^T R_i)`; the Jacobians map by the product
//!   rule (below). GTSAM's pose tangent is `[rot, trans]` with the translation in the body frame,
//!   ftq's `(dR, dp)` with `p + R dp`: the same to first order.

use std::sync::Arc;

use ftq_core::so3;
use ftq_factors::ImuFactor;
use ftq_factors::imu::{ImuBias, ImuNoise, NavState, Preintegrated, PreintegrationParams, Scheme};
use ftq_solver::{Factor, Key, SE3, Values, VectorN};
use nalgebra::{DMatrix, Matrix3, SMatrix, Vector3};
use serde_json::Value;

const FIXTURE: &str = include_str!("fixtures/gtsam_preint.json");

fn fixture() -> Value {
    serde_json::from_str(FIXTURE).expect("fixture is JSON")
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn vec3(v: &Value) -> Vector3<f64> {
    Vector3::from_column_slice(&nums(v))
}

fn mat3(v: &Value) -> Matrix3<f64> {
    Matrix3::from_row_slice(&nums(v))
}

fn bias(v: &Value) -> ImuBias {
    let b = nums(v);
    ImuBias::new(
        Vector3::new(b[0], b[1], b[2]),
        Vector3::new(b[3], b[4], b[5]),
    )
}

fn nav(v: &Value) -> NavState {
    NavState {
        R_WB: mat3(&v["R"]),
        p_BinW: vec3(&v["p"]),
        v_BinW: vec3(&v["v"]),
    }
}

/// Worst `|a - b| / (1 + |b|)` componentwise (absolute for small, relative for large values).
fn err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / (1.0 + y.abs()))
        .fold(0.0, f64::max)
}

fn row_major<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Vec<f64> {
    (0..R)
        .flat_map(|i| (0..C).map(move |j| m[(i, j)]))
        .collect()
}

fn params(fx: &Value, scheme: Scheme) -> PreintegrationParams {
    let p = &fx["params"];
    PreintegrationParams {
        gravity: vec3(&p["gravity"]),
        noise: ImuNoise {
            acc_noise_density: p["acc_noise_density"].as_f64().unwrap(),
            gyro_noise_density: p["gyro_noise_density"].as_f64().unwrap(),
            integration_sigma: p["integration_sigma"].as_f64().unwrap(),
            ..Default::default()
        },
        scheme,
    }
}

fn samples(fx: &Value) -> Vec<[f64; 7]> {
    fx["samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| nums(s).try_into().expect("7 numbers"))
        .collect()
}

fn integrate(fx: &Value, scheme: Scheme, n: usize) -> Preintegrated {
    let mut pim = Preintegrated::new(params(fx, scheme), bias(&fx["params"]["bias_hat"]));
    for s in &samples(fx)[..n] {
        pim.integrate(
            &Vector3::new(s[0], s[1], s[2]),
            &Vector3::new(s[3], s[4], s[5]),
            s[6],
        )
        .unwrap();
    }
    pim
}

const TOL: f64 = 1e-9;
/// Snapshots up to this many samples are compared to 1e-9 in the tangent scheme.
const WELL_CONDITIONED: usize = 275;

/// Worst errors at one snapshot: dt, deltaRij, deltaPij, deltaVij, preintMeasCov, predict,
/// preintegrated (tangent only, else 0).
fn compare(fx: &Value, g: &Value, pim: &Preintegrated) -> [f64; 7] {
    let e_dt = (pim.dt() - g["deltaTij"].as_f64().unwrap()).abs();
    let e_r = err(&row_major(pim.delta_R()), &nums(&g["deltaRij"]));
    let e_p = err(pim.delta_p().as_slice(), &nums(&g["deltaPij"]));
    let e_v = err(pim.delta_v().as_slice(), &nums(&g["deltaVij"]));
    // GTSAM's manifold scheme keeps its covariance in NavState's local coordinates, where the
    // position and velocity perturbations are in the frame of Delta R_ij (p + Delta R dp);
    // ftq's are in frame i (p + dp, the IMU factor's residual): Sigma_gtsam = T Sigma T^T with
    // T = diag(I, Delta R^T, Delta R^T). The tangent scheme's 9-vector is additive in both.
    let cov = match pim.params().scheme {
        Scheme::Tangent => *pim.covariance(),
        Scheme::Manifold => {
            let mut t = SMatrix::<f64, 9, 9>::identity();
            let rt = pim.delta_R().transpose();
            t.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
            t.fixed_view_mut::<3, 3>(6, 6).copy_from(&rt);
            t * pim.covariance() * t.transpose()
        }
    };
    // covariance: relative to its largest entry (the entries span several decades)
    let gc = nums(&g["preintMeasCov"]);
    let scale = gc.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let e_cov = row_major(&cov)
        .iter()
        .zip(&gc)
        .map(|(a, b)| (a - b).abs() / scale)
        .fold(0.0, f64::max);
    let si = nav(&fx["params"]["state_i"]);
    let mut e_pred = 0.0f64;
    for (key, b) in [
        ("predict_at_bias_hat", "bias_hat"),
        ("predict_at_perturbed_bias", "bias_perturbed"),
    ] {
        let ours = pim.predict(&si, &bias(&fx["params"][b]));
        let theirs = nav(&g[key]);
        e_pred = e_pred
            .max(err(&row_major(&ours.R_WB), &row_major(&theirs.R_WB)))
            .max(err(ours.p_BinW.as_slice(), theirs.p_BinW.as_slice()))
            .max(err(ours.v_BinW.as_slice(), theirs.v_BinW.as_slice()));
    }
    let e_vec = match pim.params().scheme {
        Scheme::Tangent => err(pim.vector().as_slice(), &nums(&g["preintegrated"])),
        Scheme::Manifold => 0.0,
    };
    [e_dt, e_r, e_p, e_v, e_cov, e_pred, e_vec]
}

/// Compare every snapshot; returns the worst errors over the snapshots with at most
/// `well_conditioned` samples and prints all of them.
fn check_scheme(name: &str, scheme: Scheme, well_conditioned: usize) -> [f64; 7] {
    let fx = fixture();
    let mut worst = [0.0f64; 7];
    for g in fx[name].as_array().unwrap() {
        let n = g["samples"].as_u64().unwrap() as usize;
        let pim = integrate(&fx, scheme, n);
        let e = compare(&fx, g, &pim);
        let theta = match scheme {
            Scheme::Tangent => pim.vector().fixed_rows::<3>(0).norm(),
            Scheme::Manifold => f64::NAN,
        };
        eprintln!(
            "{name} n={n:3} |theta|={theta:5.2}: dt {:.0e} R {:.0e} p {:.0e} v {:.0e} cov {:.0e} \
             predict {:.0e} preintegrated {:.0e} (largest cov entry {:.1e})",
            e[0],
            e[1],
            e[2],
            e[3],
            e[4],
            e[5],
            e[6],
            pim.covariance().abs().max()
        );
        if n <= well_conditioned {
            for (w, x) in worst.iter_mut().zip(e) {
                *w = w.max(x);
            }
        }
    }
    eprintln!(
        "{name}: worst over n <= {well_conditioned}: {:?}",
        worst.map(|e| format!("{e:.1e}"))
    );
    worst
}

#[test]
fn tangent_scheme_matches_gtsam_preintegrated_imu_measurements() {
    // GTSAM's default scheme keeps theta, coordinates that grow without bound with the rotation
    // angle. When |theta| passes close to a pole of J_r^-1(theta) (|theta| = 2 pi k; here
    // between 275 and 300 samples, |theta| from 12.2 to 19.3 rad, past 4 pi) the update
    // J_r^-1(theta) w dt, the covariance (up to 6e6 here) and the bias Jacobians amplify
    // rounding differences of 1e-16 by 1e5..1e10, so two correct implementations drift apart
    // (ftq vs GTSAM at 400 samples: 1e-11 on Delta R, 4e-11 of the largest covariance entry,
    // 3e-7 on predict with a bias correction through the huge bias Jacobian; ftq writes J_r^-1
    // without the `1 + cos t` cancellation, which took these from 1e-10, 6e-10 and 4e-6). The 1e-9 requirement is asserted up to
    // 275 samples (1.4 s, |theta| up to 12.2 rad, agreement ~1e-14); all snapshots are printed.
    // The manifold scheme has no such poles and agrees to ~1e-14 over all 400 samples.
    let worst = check_scheme("tangent", Scheme::Tangent, WELL_CONDITIONED);
    for (i, e) in worst.iter().enumerate() {
        assert!(*e < TOL, "quantity {i}: {e}");
    }
}

#[test]
fn manifold_scheme_matches_gtsam_manifold_preintegration() {
    let worst = check_scheme("manifold", Scheme::Manifold, usize::MAX);
    for (i, e) in worst.iter().enumerate() {
        assert!(*e < TOL, "quantity {i}: {e}");
    }
}

#[test]
fn imu_factor_matches_gtsam_imu_factor_error_and_jacobians() {
    let fx = fixture();
    let f = &fx["imu_factor"];
    let pim = integrate(
        &fx,
        Scheme::Tangent,
        f["samples"].as_u64().unwrap() as usize,
    );
    let si = nav(&fx["params"]["state_i"]);
    let sj = nav(&f["state_j"]);
    let bi = bias(&f["bias_i"]).to_vector();
    let (xi, vi, bki, xj, vj, bkj) = (
        Key::<SE3>::new('x', 0),
        Key::<VectorN<3>>::new('v', 0),
        Key::<VectorN<6>>::new('b', 0),
        Key::<SE3>::new('x', 1),
        Key::<VectorN<3>>::new('v', 1),
        Key::<VectorN<6>>::new('b', 1),
    );
    let mut values = Values::new();
    values.insert(xi, SE3::new(si.R_WB, si.p_BinW));
    values.insert(vi, si.v_BinW);
    values.insert(bki, bi);
    values.insert(xj, SE3::new(sj.R_WB, sj.p_BinW));
    values.insert(vj, sj.v_BinW);
    values.insert(bkj, bi);
    let factor = ImuFactor::new(xi, vi, bki, xj, vj, bkj, Arc::new(pim));
    let (r, js) = factor.linearize(&values);
    // e_gtsam = -M r, M = diag(I, R_j^T R_i, R_j^T R_i)
    let m = sj.R_WB.transpose() * si.R_WB;
    let part = |k: usize| Vector3::new(r[3 * k], r[3 * k + 1], r[3 * k + 2]);
    let (r_r, r_p, r_v) = (part(0), part(1), part(2));
    let mut e = Vec::with_capacity(9);
    e.extend((-r_r).iter());
    e.extend((-(m * r_p)).iter());
    e.extend((-(m * r_v)).iter());
    let e_err = err(&e, &nums(&f["error"]));
    // Jacobians: rows [rot, pos, vel], columns pose_i(6) vel_i(3) pose_j(6) vel_j(3) bias(6)
    let blk = |j: &DMatrix<f64>, r0: usize, c0: usize| Matrix3::from_fn(|a, b| j[(r0 + a, c0 + b)]);
    let mut ours = DMatrix::<f64>::zeros(9, 24);
    let mut put = |r0: usize, c0: usize, b: &Matrix3<f64>| {
        ours.view_mut((r0, c0), (3, 3)).copy_from(b);
    };
    // column groups: (GTSAM column, our block index, our column)
    let cols = [
        (0, 0, 0),  // rot_i
        (3, 0, 3),  // trans_i
        (6, 1, 0),  // vel_i
        (9, 3, 0),  // rot_j
        (12, 3, 3), // trans_j
        (15, 4, 0), // vel_j
        (18, 2, 0), // bias acc
        (21, 2, 3), // bias gyro
    ];
    for (gc, jb, jc) in cols {
        let j = &js[jb];
        put(0, gc, &-blk(j, 0, jc));
        for (row, rk) in [(3, r_p), (6, r_v)] {
            let jr = blk(j, row, jc);
            let mapped = match gc {
                0 => m * (so3::hat(&rk) - jr),
                9 => -so3::hat(&(m * rk)) - m * jr,
                _ => -(m * jr),
            };
            put(row, gc, &mapped);
        }
    }
    let gj = DMatrix::from_row_slice(9, 24, &nums(&f["jacobian"]));
    let scale = gj.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let j_err = (&ours - &gj).abs().max() / scale;
    eprintln!(
        "ImuFactor: error {e_err:.1e}, Jacobians {j_err:.1e} (of the largest entry {scale:.2e})"
    );
    assert!(e_err < TOL, "error {e_err}");
    assert!(j_err < TOL, "jacobians {j_err}");
}
