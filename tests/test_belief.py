"""Joint EKF (paper Eq. 5) against closed forms and independent computations."""

import casadi as ca
import numpy as np
import pytest

from occtrack.belief import (
    belief_step,
    initial_covariance,
    predict,
    target_cov_trace,
    update,
    update_all,
    update_all_information,
)
from occtrack.visibility import availabilities
from tests.conftest import random_spd


def _batch_information_update(mean, cov, Hs, zs, variances):
    """Batch posterior of independent linear measurements, in information form."""
    info = np.linalg.inv(cov)
    vector = info @ mean
    for H, z, var in zip(Hs, zs, variances, strict=True):
        info = info + H.T @ H / var
        vector = vector + H.T @ z / var
    post = np.linalg.inv(info)
    return post @ vector, post


def _plain_kalman(mean, cov, H, z, var):
    S = H @ cov @ H.T + var * np.eye(3)
    K = cov @ H.T @ np.linalg.inv(S)
    return mean + K @ (z - H @ mean), (np.eye(len(mean)) - K @ H) @ cov


@pytest.mark.parametrize("joseph", [True, False])
def test_sequential_update_equals_batch_information_form(model, joseph):
    rng = np.random.default_rng(1)
    dim = model.layout.dim
    mean, cov = rng.normal(size=dim), random_spd(rng, dim)
    chosen = [model.measurements[i] for i in (0, 3, 5, 9, 11)]
    zs = [rng.normal(size=3) for _ in chosen]
    variances = rng.uniform(0.01, 0.5, size=len(chosen))
    m, P = mean, cov
    for meas, z, var in zip(chosen, zs, variances, strict=True):
        m, P = update(model, m, P, meas, 1.0, z, noise_variance=var, joseph=joseph)
    ref_mean, ref_cov = _batch_information_update(mean, cov, [c.H for c in chosen], zs, variances)
    np.testing.assert_allclose(m, ref_mean, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(P, ref_cov, rtol=1e-9, atol=1e-12)


def test_zero_availability_leaves_belief_unchanged(model):
    rng = np.random.default_rng(2)
    dim = model.layout.dim
    mean, cov = rng.normal(size=dim), random_spd(rng, dim)
    for joseph in (True, False):
        m, P = update(
            model, mean, cov, model.measurements[4], 0.0, rng.normal(size=3), noise_variance=0.1, joseph=joseph
        )
        np.testing.assert_array_equal(m, mean)
        np.testing.assert_allclose(P, cov, rtol=0, atol=1e-15)


def test_unit_availability_is_plain_kalman_update(model):
    rng = np.random.default_rng(3)
    dim = model.layout.dim
    mean, cov = rng.normal(size=dim), random_spd(rng, dim)
    meas, z = model.measurements[10], rng.normal(size=3)
    m, P = update(model, mean, cov, meas, 1.0, z, noise_variance=0.05)
    ref_m, ref_P = _plain_kalman(mean, cov, meas.H, z, 0.05)
    np.testing.assert_allclose(m, ref_m, rtol=1e-10)
    np.testing.assert_allclose(P, ref_P, rtol=1e-9, atol=1e-13)


def test_soft_availability_is_kalman_update_with_inflated_noise(model):
    """Eq. 5c with delta in (0, 1) equals the optimal update with noise R / delta^2."""
    rng = np.random.default_rng(4)
    dim = model.layout.dim
    mean, cov = rng.normal(size=dim), random_spd(rng, dim)
    meas, z, delta = model.measurements[2], rng.normal(size=3), 0.37
    m, P = update(model, mean, cov, meas, delta, z, noise_variance=0.02)
    # Eq. 5c transcribed literally with Delta = delta I.
    D, R, H = delta * np.eye(3), 0.02 * np.eye(3), meas.H
    K = cov @ H.T @ D @ np.linalg.inv(D @ H @ cov @ H.T @ D + R) @ D
    np.testing.assert_allclose(m, mean + K @ (z - H @ mean), rtol=1e-10)
    np.testing.assert_allclose(P, (np.eye(dim) - K @ H) @ cov, rtol=1e-9, atol=1e-13)
    ref_m, ref_P = _plain_kalman(mean, cov, H, z, 0.02 / delta**2)
    np.testing.assert_allclose(P, ref_P, rtol=1e-9, atol=1e-13)


def test_predict_matches_constant_velocity_closed_form(model):
    rng = np.random.default_rng(5)
    dim, n = model.layout.dim, model.layout.n_quads
    mean, cov, u = rng.normal(size=dim), random_spd(rng, dim), rng.uniform(-1, 1, 3 * n)
    m, P = predict(model, mean, cov, u)
    t, dt = model.layout.target.start, model.dt
    np.testing.assert_allclose(m[: 3 * n], mean[: 3 * n] + dt * u)
    np.testing.assert_allclose(m[t : t + 2], mean[t : t + 2] + dt * mean[t + 2 : t + 4])
    np.testing.assert_allclose(m[t + 2 :], mean[t + 2 :])
    # A quadrotor's variance grows by (0.1 m/s * dt)^2 per axis (paper Sec. IV).
    np.testing.assert_allclose(P[0, 0] - cov[0, 0], (0.1 * dt) ** 2)


def test_covariance_stays_symmetric_positive_definite_over_long_random_runs(model):
    rng = np.random.default_rng(6)
    dim, n = model.layout.dim, model.layout.n_quads
    mean, cov = rng.normal(size=dim), 1e-4 * np.eye(dim)
    worst = np.inf
    for _ in range(1500):
        deltas = rng.choice([0.0, 1.0, rng.uniform()], size=len(model.measurements))
        zs = [meas.H @ mean + rng.normal(0, 0.05, 3) for meas in model.measurements]
        mean, cov = belief_step(model, mean, cov, rng.uniform(-1, 1, 3 * n), deltas, zs)
        assert np.array_equal(cov, cov.T)
        worst = min(worst, np.linalg.eigvalsh(cov).min())
    assert worst > 0.0


def test_numeric_and_symbolic_belief_step_agree(model, scenario):
    """The planner's CasADi belief dynamics are the estimator's numbers (one formulation)."""
    rng = np.random.default_rng(7)
    dim, n = model.layout.dim, model.layout.n_quads
    mean = np.zeros(dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).reshape(-1)
    cov = initial_covariance(model, scenario) + random_spd(rng, dim, 1e-4)
    u = rng.uniform(-1, 1, 3 * n)

    x_sym, u_sym, cov_sym = ca.SX.sym("x", dim), ca.SX.sym("u", 3 * n), ca.SX.sym("P", dim, dim)
    m_pred, _ = predict(model, x_sym, cov_sym, u_sym)
    deltas_sym = availabilities(model, m_pred, 20.0)
    m_sym, P_sym = belief_step(model, x_sym, cov_sym, u_sym, deltas_sym, joseph=False)
    step = ca.Function("step", [x_sym, cov_sym, u_sym], [m_sym, P_sym, target_cov_trace(model, P_sym)])
    m_ca, P_ca, trace_ca = (np.asarray(v) for v in step(mean, cov, u))

    m_pred_np, _ = predict(model, mean, cov, u)
    deltas_np = availabilities(model, m_pred_np, 20.0)
    for joseph in (True, False):
        m_np, P_np = belief_step(model, mean, cov, u, deltas_np, joseph=joseph)
        np.testing.assert_allclose(m_ca.reshape(-1), m_np, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(P_ca, P_np, rtol=1e-8, atol=1e-14)
        assert trace_ca.item() == pytest.approx(float(target_cov_trace(model, P_np)), rel=1e-9)


def test_update_all_skips_exact_zeros_only(model):
    rng = np.random.default_rng(8)
    dim = model.layout.dim
    mean, cov = rng.normal(size=dim), random_spd(rng, dim, 0.01)
    deltas = np.zeros(len(model.measurements))
    m, P = update_all(model, mean, cov, deltas)
    np.testing.assert_array_equal(P, cov)
    deltas[0] = 1e-3
    _, P = update_all(model, mean, cov, deltas)
    assert np.trace(P) < np.trace(cov)


def test_batch_information_form_equals_sequential_fusion_for_planning(model, scenario):
    """The planner's one-solve form is the sequential Eq. 5 update with ML observations."""
    rng = np.random.default_rng(9)
    dim, n = model.layout.dim, model.layout.n_quads
    mean = np.zeros(dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).reshape(-1) + rng.normal(0, 0.2, 3 * n)
    cov = initial_covariance(model, scenario) + random_spd(rng, dim, 1e-3)
    deltas = rng.uniform(0, 1, len(model.measurements))
    deltas[[1, 4]] = 0.0
    _, sequential = update_all(model, mean, cov, deltas, joseph=False)
    batch = update_all_information(model, mean, cov, deltas)
    np.testing.assert_allclose(batch, sequential, rtol=1e-8, atol=1e-14)
    x_sym, P_sym, d_sym = ca.SX.sym("x", dim), ca.SX.sym("P", dim, dim), ca.SX.sym("d", len(deltas))
    f = ca.Function(
        "f",
        [x_sym, P_sym, d_sym],
        [update_all_information(model, x_sym, P_sym, [d_sym[i] for i in range(len(deltas))])],
    )
    np.testing.assert_allclose(np.asarray(f(mean, cov, deltas)), sequential, rtol=1e-8, atol=1e-14)
