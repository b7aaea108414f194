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
