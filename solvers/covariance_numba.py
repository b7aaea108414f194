"""The covariance recursion of Eq. 6 and its adjoint, compiled with numba (one call per plan evaluation).

The same algebra as :mod:`solvers.covariance_adjoint` (which remains the reference, and runs
with ``OCCTRACK_NO_NUMBA=1``), fused so that the 20-40 small numpy calls per evaluation
become one: for 10 quadrotors (state dimension 34) their dispatch, not their arithmetic,
was most of the recursion's time. Per step ``k``:

    S_k = sym(A F_{k-1} A^T + Q)                       (Eq. 5d)
    M_k = (I + S_k Lambda_k)^-1,  Lambda_k = sum_m w_km H_m^T H_m
    F_k = sym(M_k S_k)                                  (the information update)

and the cost term ``alpha sum_k tr(T F_k T^T)``; the backward pass carries the adjoint as
``V S V^T`` (rank ``2 (h - k + 1)``) and gives ``w_bar_km = -<H_m F_k V, S H_m F_k V>``.
``M_k`` is formed explicitly: ``I + S Lambda`` has every eigenvalue >= 1 (``S`` and ``Lambda``
positive semi-definite), so its inverse is as well conditioned as the LU solves it replaces.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _information(beta: np.ndarray, kappa: np.ndarray, weights: np.ndarray, dim: int) -> np.ndarray:
    """``Lambda = sum_m w_m H_m^T H_m``; index ``dim`` in ``beta``/``kappa`` is a missing term."""
    full = np.zeros((dim + 1, dim + 1))
    for m in range(beta.shape[0]):
        w = weights[m]
        for a in range(3):
            b, k = beta[m, a], kappa[m, a]
            full[b, b] += w
            full[k, k] += w
            full[b, k] -= w
            full[k, b] -= w
    return full[:dim, :dim].copy()


@numba.njit(cache=True)
def _predict(F: np.ndarray, Q: np.ndarray, start: int, D: np.ndarray) -> np.ndarray:
    """``sym(A F A^T + Q)`` with ``A = I + P D P^T`` (``D`` on the target's block at ``start``)."""
    dim, size = F.shape[0], D.shape[0]
    S = F.copy()
    rows = D @ np.ascontiguousarray(F[start : start + size, :])
    S[start : start + size, :] += rows
    cols = np.ascontiguousarray(S[:, start : start + size]) @ np.ascontiguousarray(D.T)
    S[:, start : start + size] += cols
    S += Q
    for i in range(dim):
        for j in range(i + 1, dim):
            mean = 0.5 * (S[i, j] + S[j, i])
            S[i, j] = mean
            S[j, i] = mean
    return S


@numba.njit(cache=True)
def covariance_cost_and_seeds(
    cov: np.ndarray,
    Q: np.ndarray,
    start: int,
    D: np.ndarray,
    beta: np.ndarray,
    kappa: np.ndarray,
    weights: np.ndarray,
    target_rows: np.ndarray,
    alpha: float,
    gradient: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """``(traces, seeds)``: ``tr(T F_k T^T)`` for k = 1..h and, with ``gradient``, the adjoint of
    ``alpha sum_k`` of them with respect to every weight ``weights[k, m]`` (zeros otherwise)."""
    h, count = weights.shape
    dim = cov.shape[0]
    r = target_rows.shape[0]
    size = D.shape[0]
    predicted = np.empty((h, dim, dim))
    inverses = np.empty((h, dim, dim))
    traces = np.zeros(h)
    F = cov.copy()
    for k in range(h):
        S = _predict(F, Q, start, D)
        information = _information(beta, kappa, weights[k], dim)
        product = S @ information
        for i in range(dim):
            product[i, i] += 1.0
        M = np.linalg.inv(product)
        predicted[k] = S
        inverses[k] = M
        F = M @ S
        for i in range(dim):
            for j in range(i + 1, dim):
                mean = 0.5 * (F[i, j] + F[j, i])
                F[i, j] = mean
                F[j, i] = mean
        total = 0.0
        for i in range(r):
            total += F[target_rows[i], target_rows[i]]
        traces[k] = total
    seeds = np.zeros((h, count))
    if not gradient:
        return traces, seeds
    T = np.zeros((dim, r))
    for i in range(r):
        T[target_rows[i], i] = 1.0
    V = T
    C = alpha * np.eye(r)  # the adjoint's core: G_k = V C V^T
    padded = np.zeros((dim + 1, h * r))
    for k in range(h - 1, -1, -1):
        M, S = inverses[k], predicted[k]
        cols = V.shape[1]
        FV = M @ (S @ V)
        padded[:dim, :cols] = FV
        for m in range(count):
            value = 0.0
            for a in range(3):
                b, q = beta[m, a], kappa[m, a]
                if b == q:
                    continue
                for i in range(cols):
                    di = padded[b, i] - padded[q, i]
                    if di == 0.0:
                        continue
                    row = 0.0
                    for j in range(cols):
                        row += C[i, j] * (padded[b, j] - padded[q, j])
                    value += di * row
            seeds[k, m] = -value
        if k > 0:
            MtV = np.ascontiguousarray(M.T) @ V
            # A^T MtV with A = I + P D P^T: the target block's rows gain D^T times themselves.
            grown = np.zeros((dim, r + cols))
            grown[:, :r] = T
            grown[:, r:] = MtV
            grown[start : start + size, r:] += np.ascontiguousarray(D.T) @ np.ascontiguousarray(
                MtV[start : start + size, :]
            )
            V = grown
            core = np.zeros((r + cols, r + cols))
            for i in range(r):
                core[i, i] = alpha
            core[r:, r:] = C
            C = core
    return traces, seeds


@numba.njit(cache=True)
def collision_and_altitude(
    quads: np.ndarray, d_max: float, floor: float, ceiling: float
) -> tuple[float, np.ndarray, float, np.ndarray]:
    """The collision term of Eq. 6, ``sum_k sum_{i<j} max(d_max - |x_j - x_i|^2, 0)``, and the
    altitude penalty (:func:`occtrack.objective.altitude_penalty`) over ``quads`` ``(h, n, 3)``,
    each with its gradient with respect to every position (as ``solvers.structured``'s numpy forms)."""
    h, n = quads.shape[0], quads.shape[1]
    collision = 0.0
    collision_grad = np.zeros((h, n, 3))
    altitude = 0.0
    altitude_grad = np.zeros((h, n))
    for k in range(h):
        for i in range(n):
            for j in range(i + 1, n):
                g0 = quads[k, j, 0] - quads[k, i, 0]
                g1 = quads[k, j, 1] - quads[k, i, 1]
                g2 = quads[k, j, 2] - quads[k, i, 2]
                d2 = g0 * g0 + g1 * g1 + g2 * g2
                if d2 < d_max:
                    collision += d_max - d2
                    collision_grad[k, i, 0] += 2.0 * g0
                    collision_grad[k, i, 1] += 2.0 * g1
                    collision_grad[k, i, 2] += 2.0 * g2
                    collision_grad[k, j, 0] -= 2.0 * g0
                    collision_grad[k, j, 1] -= 2.0 * g1
                    collision_grad[k, j, 2] -= 2.0 * g2
            z = quads[k, i, 2]
            if z < floor:
                altitude += (floor - z) * (floor - z)
                altitude_grad[k, i] = -2.0 * (floor - z)
            elif z > ceiling:
                altitude += (z - ceiling) * (z - ceiling)
                altitude_grad[k, i] = 2.0 * (z - ceiling)
    return collision, collision_grad, altitude, altitude_grad
