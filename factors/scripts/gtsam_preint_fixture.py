#!/usr/bin/env python3
"""Write the GTSAM reference fixture for ftq-factors' IMU preintegration.

Command (from the repository root, with `pip install gtsam==4.3.0 numpy`):

    python3 factors/scripts/gtsam_preint_fixture.py > factors/tests/fixtures/gtsam_preint.json

The output is a JSON document holding only numbers produced by GTSAM (no GTSAM code):

- `samples`: a deterministic sequence of 400 piecewise-constant IMU samples `[ax, ay, az, wx,
  wy, wz, dt]` (specific force m/s^2, angular rate rad/s up to ~25 rad/s about a changing axis,
  dt between 2.5 and 7.5 ms), written with Python's shortest round-trip float repr;
- `params`: gravity (`MakeSharedU(9.81)`: z-up world, gravity (0, 0, -9.81), ftq's convention),
  the continuous noise densities of ftq's `ImuNoise` defaults and an integration sigma, the
  linearization bias `bias_hat`;
- for each of GTSAM's schemes (`tangent`: `PreintegratedImuMeasurements`, GTSAM's default
  `TangentPreintegration`; `manifold`: `PreintegratedImuMeasurementsManifold`) a list of
  snapshots after every 25 samples (`samples` = the count so far), each with:
  `deltaTij`, `preintegrated` (the 9-vector, tangent only), `deltaRij` (3x3 row-major),
  `deltaPij`, `deltaVij`, `preintMeasCov` (9x9 row-major, GTSAM order [rot, pos, vel]) and
  `predict` of a state `(R_i, p_i, v_i)` at the linearization bias and at a perturbed bias;
- `imu_factor`: with the first 100 samples, for a pair of states, GTSAM's `ImuFactor` (Legacy error mode: the 9-vector
  `state_j.localCoordinates(predict(state_i, bias_i))`) error and its unwhitened Jacobians
  `[pose_i (6, GTSAM's [rot, trans]), vel_i (3), pose_j (6), vel_j (3), bias (6, [acc, gyro])]`
  (9x24 row-major).

Re-run it only to regenerate the fixture; the Rust test (factors/tests/gtsam_preint.rs) reads
the JSON and needs no Python.
"""

import json
import math
import sys

import gtsam
import numpy as np

N = 400
ACC_DENSITY = 2.0e-3  # ftq ImuNoise::acc_noise_density default (m/s^2/sqrt(Hz))
GYRO_DENSITY = 1.6968e-4  # ftq ImuNoise::gyro_noise_density default (rad/s/sqrt(Hz))
INTEGRATION_SIGMA = 1.0e-3  # exercises GTSAM's integrationCovariance (ftq: integration_sigma)
BIAS_HAT = [0.05, -0.03, 0.02, 0.002, -0.001, 0.003]  # [acc; gyro]
BIAS_PERTURBED = [0.07, -0.045, 0.01, 0.0035, -0.0025, 0.0045]
CHECKPOINT = 25  # snapshots after every 25 samples
FACTOR_SAMPLES = 100  # the ImuFactor check uses the first 100 samples (0.5 s)


def samples():
    out = []
    for k in range(N):
        t = float(k)
        acc = [
            1.5 * math.sin(0.021 * t) + 0.3 * math.cos(0.17 * t),
            -0.8 * math.cos(0.045 * t) + 0.2 * math.sin(0.31 * t),
            9.81 + 2.0 * math.sin(0.013 * t),
        ]
        gyro = [
            3.0 * math.sin(0.05 * t),
            -2.0 * math.cos(0.033 * t),
            22.0 * math.cos(0.011 * t) - 2.5 * math.sin(0.002 * t * t / 40.0),
        ]
        dt = 0.005 + 0.0025 * math.sin(0.37 * t)
        out.append(acc + gyro + [dt])
    return out


def rot(rpy):
    return gtsam.Rot3.RzRyRx(rpy[0], rpy[1], rpy[2])


def nav(r, p, v):
    return gtsam.NavState(r, np.array(p, dtype=float), np.array(v, dtype=float))


def nav_json(s):
    return {
        "R": s.attitude().matrix().flatten().tolist(),
        "p": np.asarray(s.position()).flatten().tolist(),
        "v": np.asarray(s.velocity()).flatten().tolist(),
    }


def bias(b):
    return gtsam.imuBias.ConstantBias(np.array(b[:3]), np.array(b[3:]))


def make_params():
    p = gtsam.PreintegrationParams.MakeSharedU(9.81)
    p.setAccelerometerCovariance(np.eye(3) * ACC_DENSITY**2)
    p.setGyroscopeCovariance(np.eye(3) * GYRO_DENSITY**2)
    p.setIntegrationCovariance(np.eye(3) * INTEGRATION_SIGMA**2)
    return p


STATE_I = {"rpy": [0.3, -0.2, 1.1], "p": [1.0, -2.0, 3.0], "v": [0.5, -0.4, 0.3]}


def snapshot(pim):
    si = nav(rot(STATE_I["rpy"]), STATE_I["p"], STATE_I["v"])
    out = {
        "deltaTij": pim.deltaTij(),
        "deltaRij": pim.deltaRij().matrix().flatten().tolist(),
        "deltaPij": np.asarray(pim.deltaPij()).flatten().tolist(),
        "deltaVij": np.asarray(pim.deltaVij()).flatten().tolist(),
        "preintMeasCov": np.asarray(pim.preintMeasCov()).flatten().tolist(),
        "predict_at_bias_hat": nav_json(pim.predict(si, bias(BIAS_HAT))),
        "predict_at_perturbed_bias": nav_json(pim.predict(si, bias(BIAS_PERTURBED))),
    }
    if hasattr(pim, "preintegrated"):
        out["preintegrated"] = np.asarray(pim.preintegrated()).flatten().tolist()
    return out


def preintegrate(cls, params, data):
    """The state after every CHECKPOINT samples: a list of (sample count, snapshot)."""
    pim = cls(params, bias(BIAS_HAT))
    checkpoints = []
    for k, s in enumerate(data):
        pim.integrateMeasurement(np.array(s[0:3]), np.array(s[3:6]), s[6])
        if (k + 1) % CHECKPOINT == 0:
            snap = snapshot(pim)
            snap["samples"] = k + 1
            checkpoints.append(snap)
    return pim, checkpoints


def imu_factor(pim):
    """Error and unwhitened Jacobians of GTSAM's ImuFactor (Legacy error mode)."""
    si = nav(rot(STATE_I["rpy"]), STATE_I["p"], STATE_I["v"])
    pred = pim.predict(si, bias(BIAS_PERTURBED))
    # state j: the prediction moved a little, so that the error is not zero
    rj = pred.attitude().compose(gtsam.Rot3.Expmap(np.array([0.01, -0.02, 0.015])))
    pj = np.asarray(pred.position()).flatten() + np.array([0.03, -0.01, 0.02])
    vj = np.asarray(pred.velocity()).flatten() + np.array([-0.02, 0.04, 0.01])
    pose_i = gtsam.Pose3(si.attitude(), np.asarray(si.position()).flatten())
    pose_j = gtsam.Pose3(rj, pj)
    factor = gtsam.ImuFactor(0, 1, 2, 3, 4, pim)
    values = gtsam.Values()
    values.insert(0, pose_i)
    values.insert(1, np.asarray(si.velocity()).flatten())
    values.insert(2, pose_j)
    values.insert(3, vj)
    values.insert(4, bias(BIAS_PERTURBED))
    err = np.asarray(factor.unwhitenedError(values)).flatten()
    lin = factor.linearize(values)
    aw, bw = lin.jacobian()  # whitened: R A, R b with the factor's square-root information R
    r = np.asarray(factor.noiseModel().R())
    a = np.linalg.solve(r, aw)
    b = np.linalg.solve(r, bw)
    # GTSAM linearizes as A dx = b with b = -error
    assert np.allclose(-b, err, rtol=1e-9, atol=1e-12), (b, err)
    return {
        "samples": FACTOR_SAMPLES,
        "state_j": {
            "R": rj.matrix().flatten().tolist(),
            "p": pj.tolist(),
            "v": vj.tolist(),
        },
        "bias_i": BIAS_PERTURBED,
        "error": err.tolist(),
        "jacobian": np.asarray(a).flatten().tolist(),
        "jacobian_columns": "pose_i[rot,trans] vel_i pose_j[rot,trans] vel_j bias[acc,gyro]",
    }


def main():
    data = samples()
    params = make_params()
    params.setImuFactorErrorMode(gtsam.ImuFactorErrorMode.Legacy)
    _, tangent = preintegrate(gtsam.PreintegratedImuMeasurements, params, data)
    pim_t, _ = preintegrate(gtsam.PreintegratedImuMeasurements, params, data[:FACTOR_SAMPLES])
    _, tangent_cls = preintegrate(gtsam.PreintegratedImuMeasurementsTangent, params, data)
    # the default class is the tangent scheme
    assert tangent == tangent_cls
    _, manifold = preintegrate(gtsam.PreintegratedImuMeasurementsManifold, params, data)
    doc = {
        "generator": "python3 factors/scripts/gtsam_preint_fixture.py > factors/tests/fixtures/gtsam_preint.json",
        "gtsam_version": getattr(gtsam, "__version__", "4.3.0"),
        "params": {
            "gravity": np.asarray(params.n_gravity).flatten().tolist(),
            "acc_noise_density": ACC_DENSITY,
            "gyro_noise_density": GYRO_DENSITY,
            "integration_sigma": INTEGRATION_SIGMA,
            "bias_hat": BIAS_HAT,
            "bias_perturbed": BIAS_PERTURBED,
            "state_i": {
                "R": rot(STATE_I["rpy"]).matrix().flatten().tolist(),
                "p": STATE_I["p"],
                "v": STATE_I["v"],
            },
        },
        "samples": data,
        "tangent": tangent,
        "manifold": manifold,
        "imu_factor": imu_factor(pim_t),
    }
    json.dump(doc, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
