"""The SQP's box-constrained QP, ``min g^T d + 1/2 d^T B d`` over ``lower <= d <= upper``
(``B`` symmetric positive definite), by a projected Newton method compiled with numba.

Bertsekas's projected Newton method (SIAM J. Control Optim. 20(2), 1982), in the two-metric
form: variables at a bound whose gradient pushes them outwards form the binding set; the
others take the Newton step of the QP restricted to them (one Cholesky solve of ``B_FF``),
the binding ones a diagonally scaled gradient step; the step is projected onto the box and
backtracked until the Armijo condition along the projection arc holds. Once the binding set
is the optimal active set, the next full step lands on the exact minimiser of that face, so
the method ends at the exact solution, checked by the KKT conditions (``kkt_residual``).

Why not DAQP alone: the SQP's trust-region QPs have most of their bounds active (the step
runs to the trust box), which a dual active-set method reaches one bound at a time (30-60
iterations of rank-one updates for 60 variables), while the binding set here changes by
many bounds per iteration (a handful of iterations). ``solvers.sqp`` falls back to DAQP
whenever this method does not reach a KKT point.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _quadratic(B: np.ndarray, g: np.ndarray, x: np.ndarray) -> float:
    return float(g @ x + 0.5 * x @ (B @ x))


@numba.njit(cache=True)
def kkt_residual(B: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray, x: np.ndarray) -> float:
    """``max_i |x_i - clip(x_i - grad_i, lower_i, upper_i)|``: zero exactly at the minimiser."""
    grad = g + B @ x
    worst = 0.0
    for i in range(x.shape[0]):
        projected = min(max(x[i] - grad[i], lower[i]), upper[i])
        worst = max(worst, abs(x[i] - projected))
    return worst


@numba.njit(cache=True)
def _armijo_arc(B, g, lower, upper, x, grad, direction, f0: float, sigma: float, trial) -> bool:
    """Backtrack along the projection arc ``clip(x + alpha direction)`` from ``alpha = 1`` until
    the Armijo condition holds; the accepted point is left in ``trial``."""
    n = x.shape[0]
    alpha = 1.0
    while alpha > 1e-12:
        for i in range(n):
            trial[i] = min(max(x[i] + alpha * direction[i], lower[i]), upper[i])
        change = 0.0
        for i in range(n):
            change += grad[i] * (trial[i] - x[i])
        if change < 0.0 and _quadratic(B, g, trial) <= f0 + sigma * change:
            return True
        alpha *= 0.5
    return False


@numba.njit(cache=True)
def solve_box_qp(
    B: np.ndarray,
    g: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    start: np.ndarray,
    tolerance: float,
    max_iterations: int,
) -> tuple[np.ndarray, int, bool]:
    """``(d, iterations, converged)`` from ``start`` (clipped into the box); ``converged`` when
    :func:`kkt_residual` is at most ``tolerance``."""
    n = g.shape[0]
    x = np.minimum(np.maximum(start, lower), upper)
    sigma = 1e-4
    for iteration in range(max_iterations):
        grad = g + B @ x
        residual = 0.0
        for i in range(n):
            residual = max(residual, abs(x[i] - min(max(x[i] - grad[i], lower[i]), upper[i])))
        if residual <= tolerance:
            return x, iteration, True
        # The binding set, with a tolerance that shrinks with the residual (Bertsekas's epsilon).
        eps = min(residual, 1e-3 * (1.0 + np.max(upper - lower)))
        free = np.ones(n, dtype=np.bool_)
        count = 0
        for i in range(n):
            if (x[i] <= lower[i] + eps and grad[i] > 0.0) or (x[i] >= upper[i] - eps and grad[i] < 0.0):
                free[i] = False
            else:
                count += 1
        p = np.zeros(n)
        for i in range(n):
            if not free[i]:
                p[i] = -grad[i] / max(B[i, i], 1e-300)
        if count > 0:
            index = np.empty(count, dtype=np.int64)
            c = 0
            for i in range(n):
                if free[i]:
                    index[c] = i
                    c += 1
            reduced = np.empty((count, count))
            rhs = np.empty(count)
            for a in range(count):
                rhs[a] = -grad[index[a]]
                for b in range(count):
                    reduced[a, b] = B[index[a], index[b]]
            step = np.linalg.solve(reduced, rhs)
            for a in range(count):
                p[index[a]] = step[a]
        f0 = _quadratic(B, g, x)
        trial = x.copy()
        accepted = _armijo_arc(B, g, lower, upper, x, grad, p, f0, sigma, trial)
        if not accepted:  # no descent along this arc: a projected gradient step instead
            scale = 1.0 / max(np.max(np.abs(np.diag(B))), 1e-300)
            accepted = _armijo_arc(B, g, lower, upper, x, grad, -scale * grad, f0, sigma, trial)
            if not accepted:
                return x, iteration + 1, False
        x = trial.copy()
    return x, max_iterations, kkt_residual(B, g, lower, upper, x) <= tolerance


@numba.njit(cache=True)
def damped_bfgs(B: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`solvers.sqp.damped_bfgs` (Powell's damping) in one pass over ``B``; a new matrix."""
    n = s.shape[0]
    Bs = B @ s
    sBs = 0.0
    sy = 0.0
    for i in range(n):
        sBs += s[i] * Bs[i]
        sy += s[i] * y[i]
    if sBs <= 1e-300:
        return B.copy()
    r = y.copy()
    if sy < 0.2 * sBs:
        theta = 0.8 * sBs / (sBs - sy)
        for i in range(n):
            r[i] = theta * y[i] + (1.0 - theta) * Bs[i]
        sy = 0.0
        for i in range(n):
            sy += s[i] * r[i]
    out = np.empty((n, n))
    for i in range(n):
        ri, bi = r[i] / sy, Bs[i] / sBs
        for j in range(n):
            out[i, j] = B[i, j] + ri * r[j] - bi * Bs[j]
    return out
