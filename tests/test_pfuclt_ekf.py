"""Joint EKF baseline checked against independent computations.

- The observation Jacobian against central finite differences of the observation function.
- One stacked update against the information form of the same Gaussian problem,
  ``P+ = (P^-1 + H^T R^-1 H)^-1`` and ``x+ = x + P+ H^T R^-1 (z - h(x))``: algebraically equal
  to the Kalman-gain/Joseph form used by the filter, computed along a different path (with the
  finite-difference Jacobian).
- The odometry prediction's mean and covariance against Monte Carlo propagation of the same
  sampler the particle filters use, in a small-noise (nearly linear) case.
- A closed form: a robot with an exactly known pose watching a static object; the posterior mean
  is the precision-weighted average of the prior and the observations mapped to the world.
"""

import numpy as np
import pytest

from occtrack.pfuclt.baselines.ekf import EKFSettings, JointEKF, observation_model
from occtrack.pfuclt.dataset import DatasetMeta
from occtrack.pfuclt.filter import StepInput
from occtrack.pfuclt.motion import apply_rtr, noisy_increment

LANDMARKS = {0: (2.0, 1.0), 1: (-1.0, 3.0)}


def _meta(n=2, alphas=(1e-4, 1e-3, 1e-2, 1e-5), pose_std=(0.1, 0.1, 0.05), object_std=(0.3, 0.3, 0.2), accel=5.0):
    ids = tuple(range(1, n + 1))
    return DatasetMeta(
        robots=ids,
        field=(-6, 6, -4.5, 4.5),
        odometry_noise={r: alphas for r in ids},
        initial_poses={r: (0.5 * r, -0.3 * r, 0.2 * r) for r in ids},
        initial_pose_std=pose_std,
        initial_object=(1.0, 1.5, 0.3),
        initial_object_std=object_std,
        object_accel_std=accel,
    )


def _inputs():
    return StepInput(
        t=0.0,
        landmark_observer=np.array([0, 1, 1]),
        landmark_id=np.array([0, 0, 1]),
        landmark_z=np.array([[1.4, 1.3], [0.9, 1.8], [-2.2, 3.1]]),
        landmark_cov=np.array([[0.01, 0.02, 0.003], [0.02, 0.01, -0.004], [0.015, 0.015, 0.0]]),
        object_observer=np.array([0, 1]),
        object_z=np.array([[0.4, 1.2, 0.35], [-0.2, 1.9, 0.25]]),
        object_var=np.array([[0.01, 0.02, 0.005], [0.03, 0.01, 0.004]]),
    )


def test_observation_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    x = rng.normal(size=9)
    inp = _inputs()
    lm = np.array([LANDMARKS[int(i)] for i in inp.landmark_id])
    h, H = observation_model(x, 2, lm, inp.landmark_observer, inp.object_observer)
    eps = 1e-6
    observers = (inp.landmark_observer, inp.object_observer)
    H_fd = np.column_stack(
        [
            (
                observation_model(x + eps * e, 2, lm, *observers)[0]
                - observation_model(x - eps * e, 2, lm, *observers)[0]
            )
            / (2 * eps)
            for e in np.eye(9)
        ]
    )
    np.testing.assert_allclose(H, H_fd, atol=1e-7)


def test_update_equals_information_form():
    ekf = JointEKF(_meta(), LANDMARKS, EKFSettings(object_model="random-acceleration"))
    rng = np.random.default_rng(1)
    A = rng.normal(size=(9, 9))
    ekf.P = 0.01 * (A @ A.T) + 0.01 * np.eye(9)  # correlated prior
    x0, P0 = ekf.x.copy(), ekf.P.copy()
    inp = _inputs()
    ekf.update(inp)

    lm = np.array([LANDMARKS[int(i)] for i in inp.landmark_id])
    h0 = observation_model(x0, 2, lm, inp.landmark_observer, inp.object_observer)[0]
    eps = 1e-6
    observers = (inp.landmark_observer, inp.object_observer)
    H = np.column_stack(
        [
            (
                observation_model(x0 + eps * e, 2, lm, *observers)[0]
                - observation_model(x0 - eps * e, 2, lm, *observers)[0]
            )
            / (2 * eps)
            for e in np.eye(9)
        ]
    )
    R = np.zeros((12, 12))
    for k, (vx, vy, c) in enumerate(inp.landmark_cov):
        R[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = [[vx, c], [c, vy]]
    for j, v in enumerate(inp.object_var):
        R[6 + 3 * j : 9 + 3 * j, 6 + 3 * j : 9 + 3 * j] = np.diag(v)
    z = np.concatenate([inp.landmark_z.ravel(), inp.object_z.ravel()])
    Rinv = np.linalg.inv(R)
    P_post = np.linalg.inv(np.linalg.inv(P0) + H.T @ Rinv @ H)
    x_post = x0 + P_post @ H.T @ Rinv @ (z - h0)
    np.testing.assert_allclose(ekf.P, P_post, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(ekf.x, x_post, rtol=1e-6, atol=1e-8)


def test_prediction_matches_monte_carlo():
    """Small odometry noise: the linearised covariance equals the sampled one within MC error."""
    meta = _meta(n=1, alphas=(1e-3, 1e-3, 4e-3, 1e-4))
    ekf = JointEKF(meta, {}, EKFSettings(object_model="random-acceleration"))
    ekf.P[:3, :3] = np.diag([1e-4, 1e-4, 1e-4])
    x0 = ekf.x[:3].copy()
    d = np.array([0.05, 0.01, 0.1])
    ekf.step(StepInput(t=0.03, odometry=[(0, d)]))
    rng = np.random.default_rng(2)
    S = 200_000
    poses = x0 + rng.normal(size=(S, 3)) * 1e-2
    rtr = noisy_increment(d[None], np.array([[1e-3, 1e-3, 4e-3, 1e-4]]), "variance", rng, size=(S,))[:, 0]
    out = apply_rtr(poses, rtr)
    np.testing.assert_allclose(ekf.x[:3], out.mean(axis=0), atol=3e-4)
    cov = np.cov(out.T)
    # Standard error of a sample covariance entry is about sqrt(C_ii C_jj / S): allow 4 of them.
    tol = 4.0 * np.sqrt(np.outer(np.diag(cov), np.diag(cov)) / S)
    assert np.all(np.abs(ekf.P[:3, :3] - cov) <= tol), (ekf.P[:3, :3], cov)


def test_known_pose_static_object_closed_form():
    meta = _meta(n=1, pose_std=(1e-6, 1e-6, 1e-6), object_std=(0.5, 0.5, 0.5), accel=0.0)
    ekf = JointEKF(meta, {}, EKFSettings(object_lost_after=1e9, object_model="random-acceleration"))
    x, y, th = meta.initial_poses[1]
    c, s = np.cos(th), np.sin(th)
    rng = np.random.default_rng(3)
    var = np.array([0.04, 0.01, 0.02])
    world = []
    for k in range(5):
        zr = np.array([0.8, 0.4, 0.2]) + rng.normal(size=3) * 0.1
        ekf.step(StepInput(t=0.1 * (k + 1), object_observer=np.array([0]), object_z=zr[None], object_var=var[None]))
        world.append([x + c * zr[0] - s * zr[1], y + s * zr[0] + c * zr[1], zr[2]])
    # Information-weighted mean: world-frame observation covariance is R(th) diag(var_xy) R(th)^T.
    Rt = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    info_obs = np.linalg.inv(Rt @ np.diag(var) @ Rt.T)
    info0 = np.eye(3) / 0.25
    mean = np.linalg.solve(info0 + 5 * info_obs, info0 @ np.array(meta.initial_object) + info_obs @ np.sum(world, 0))
    np.testing.assert_allclose(ekf.x[3:6], mean, atol=1e-5)
    np.testing.assert_allclose(ekf.P[3:6, 3:6], np.linalg.inv(info0 + 5 * info_obs), atol=1e-8)


def test_unknown_ekf_object_model():
    with pytest.raises(ValueError, match="object model"):
        EKFSettings(object_model="jerk")
    with pytest.raises(ValueError, match="EKF object model 'regressed-velocity'"):
        EKFSettings(object_model="regressed-velocity")  # a PF-only model
