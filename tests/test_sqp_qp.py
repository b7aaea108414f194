"""The box QP of the SQP (OSQP plus an exact polish) against an independent bound-constrained
solver, for well and badly conditioned quasi-Newton matrices."""

import numpy as np
import pytest
from scipy.optimize import minimize

from solvers.sqp import BoxQP, _badly_conditioned


def _reference(B, g, lower, upper):
    result = minimize(
        lambda x: g @ x + 0.5 * x @ B @ x,
        np.zeros(len(g)),
        jac=lambda x: g + B @ x,
        bounds=list(zip(lower, upper, strict=True)),
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 20000},
    )
    return result.fun


@pytest.mark.parametrize("decades", [2, 8, 14.8])
def test_the_box_qp_reaches_the_optimum_whatever_the_conditioning(decades):
    rng = np.random.default_rng(int(decades * 10))
    size = 18
    Q, _ = np.linalg.qr(rng.normal(size=(size, size)))
    B = Q @ np.diag(np.logspace(-8, -8 + decades, size)) @ Q.T
    B = 0.5 * (B + B.T)
    g = rng.normal(size=size) * 10 ** (decades / 2 - 4)
    lower, upper = -np.ones(size), np.ones(size)
    assert _badly_conditioned(B) == (decades > 10)
    d, _, ok = BoxQP(size, 1e-4, 2000).solve(B, g, lower, upper)
    assert ok and np.all(d >= lower - 1e-12) and np.all(d <= upper + 1e-12)
    value, best = g @ d + 0.5 * d @ B @ d, _reference(B, g, lower, upper)
    assert value <= best + 1e-5 * abs(best) + 1e-12


def _trust_region_qp(rng, size, decades, radius):
    """A QP like the SQP's: B with eigenvalues over ``decades``, the box the trust region
    ``[-radius, radius]`` clipped by control bounds, a gradient that pushes most of it out."""
    Q, _ = np.linalg.qr(rng.normal(size=(size, size)))
    B = Q @ np.diag(np.logspace(0, decades, size)) @ Q.T
    B = 0.5 * (B + B.T)
    g = rng.normal(size=size) * 10 ** (decades / 2) * rng.uniform(0.01, 10.0, size)
    w = rng.uniform(-1, 1, size)
    lower, upper = np.maximum(-1 - w, -radius), np.minimum(1 - w, radius)
    return B, g, lower, upper


@pytest.mark.parametrize(("size", "decades", "radius"), [(60, 2, 0.03), (60, 6, 0.3), (90, 4, 1.0), (12, 8, 0.1)])
def test_projected_newton_reaches_the_kkt_point_daqp_finds(size, decades, radius):
    """The projected Newton method (solvers/box_qp_numba.py) ends at the exact minimiser: the
    KKT residual at its tolerance, the same point as DAQP (dual active set, exact)."""
    from solvers.box_qp_numba import kkt_residual, solve_box_qp
    from solvers.sqp import DaqpBoxQP

    rng = np.random.default_rng(size + int(10 * decades))
    for _ in range(20):
        B, g, lower, upper = _trust_region_qp(rng, size, decades, radius)
        tolerance = 1e-10 * (1 + np.abs(g).max())
        d, iterations, converged = solve_box_qp(B, g, lower, upper, np.zeros(size), tolerance, 60)
        assert converged and kkt_residual(B, g, lower, upper, d) <= tolerance
        assert np.all(d >= lower) and np.all(d <= upper)
        exact, _, ok = DaqpBoxQP(size, 1e-4).solve(B, g, lower, upper)
        assert ok
        value, best = g @ d + 0.5 * d @ B @ d, g @ exact + 0.5 * exact @ B @ exact
        assert value == pytest.approx(best, rel=1e-9, abs=1e-12)


def test_newton_box_qp_hands_what_it_cannot_solve_to_daqp(monkeypatch):
    import solvers.sqp as sqp

    rng = np.random.default_rng(7)
    B, g, lower, upper = _trust_region_qp(rng, 60, 3, 0.1)
    qp = sqp.box_qp(60, sqp.SQPSettings())
    assert isinstance(qp, sqp.NewtonBoxQP)  # the default from 60 variables
    d, _, ok = qp.solve(B, g, lower, upper)
    assert ok and qp.fallbacks == 0
    monkeypatch.setattr(sqp, "NEWTON_MAX_ITERATIONS", 0)  # nothing converges: DAQP answers
    fallback, _, ok = qp.solve(B, g, lower, upper)
    assert ok and qp.fallbacks == 1
    np.testing.assert_allclose(fallback, d, rtol=0, atol=1e-8)
    assert isinstance(sqp.box_qp(60, sqp.SQPSettings(qp_solver="daqp")), sqp.DaqpBoxQP)
    assert isinstance(sqp.box_qp(150, sqp.SQPSettings()), sqp.DaqpBoxQP)
    assert isinstance(sqp.box_qp(18, sqp.SQPSettings()), sqp.BoxQP)


def test_compiled_damped_bfgs_equals_the_numpy_update():
    from solvers.box_qp_numba import damped_bfgs

    rng = np.random.default_rng(8)
    A = rng.normal(size=(60, 60))
    B = A @ A.T + np.eye(60)
    s = rng.normal(size=60)
    for y in (B @ s + 0.1 * rng.normal(size=60), -s):  # curvature condition held, then damped
        Bs = B @ s
        sBs, sy = s @ Bs, s @ y
        r = y if sy >= 0.2 * sBs else (0.8 * sBs / (sBs - sy)) * y + (1 - 0.8 * sBs / (sBs - sy)) * Bs
        expected = B + np.outer(r, r) / (s @ r) - np.outer(Bs, Bs) / sBs
        np.testing.assert_allclose(damped_bfgs(B, s, y), expected, rtol=1e-12, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(damped_bfgs(B, s, y)) > 0)
