"""The covariance recursion of Eq. 6 in numpy, with its exact adjoint in low-rank form.

Each step predicts ``S = sym(A F A^T + Q)`` (Eq. 5d) and fuses every measurement with ML
observations in batch (:func:`occtrack.belief.information_update`):

    F = sym((I + S Lambda)^-1 S),   Lambda = sum_m w_m H_m^T H_m.

With ``M = (I + S Lambda)^-1``, ``dF = M dS M^T - F dLambda F``, so an adjoint ``G`` of ``F``
gives ``S_bar = M^T G M`` and ``Lambda_bar = -F G F``, and ``w_bar_m = <Lambda_bar, H_m^T H_m>``.

Structure used here (issue 12, item 2):

* The cost needs only the target block ``T F_k T^T`` of each step, so the adjoint of the last
  step is ``alpha T^T T`` (rank 2) and each earlier step adds rank 2: ``G_k = V_k S_k V_k^T`` with
  ``V_k`` of ``2 (h - k + 1)`` columns. The backward pass costs triangular solves with a few
  right-hand sides, no dense products.
* The last step needs ``F_h T^T`` only: one LU and a two-column solve.
* ``Lambda`` is assembled from the active measurements only (:class:`InformationPattern`); its
  entries are ``w`` at the body's and the camera's indices and ``-w`` between them.

Dense LU and products run in LAPACK/BLAS: at 50 quadrotors (dim 154) they are the only
``O(dim^3)`` work left, one product, two factorisations and one full solve per plan evaluation
for ``h = 2``.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg.lapack import dgetrf, dgetrs

from occtrack.models import GLOBAL_CAMERA, TARGET, TeamModel


@dataclass(frozen=True, eq=False)
class InformationPattern:
    """State indices ``beta`` (body) and ``kappa`` (camera) of each axis of each measurement,
    ``(count, 3)``; ``H_m``'s row ``a`` is ``e_beta - e_kappa``, and index ``dim`` stands for a
    missing term (the global camera, the target's height)."""

    beta: np.ndarray
    kappa: np.ndarray
    dim: int

    @classmethod
    def of(cls, model: TeamModel, indices: np.ndarray) -> InformationPattern:
        beta_all, kappa_all = _all_indices(model)
        indices = np.asarray(indices, dtype=int)
        return cls(beta_all[indices], kappa_all[indices], model.layout.dim)

    @cached_property
    def _flat(self) -> np.ndarray:
        size = self.dim + 1
        b, k = self.beta.ravel(), self.kappa.ravel()
        return np.concatenate([b * size + b, k * size + k, b * size + k, k * size + b])

    def information(self, weights: np.ndarray) -> np.ndarray:
        """``Lambda = sum_m w_m H_m^T H_m`` (dim x dim)."""
        size = self.dim + 1
        w = np.repeat(np.asarray(weights, float), 3)
        values = np.concatenate([w, w, -w, -w])
        full = np.bincount(self._flat, weights=values, minlength=size * size).reshape(size, size)
        return full[: self.dim, : self.dim]

    def weight_adjoint(self, FV: np.ndarray, S: np.ndarray) -> np.ndarray:
        """``<Lambda_bar, H_m^T H_m>`` for ``Lambda_bar = -(F V) S (F V)^T``, per measurement."""
        padded = np.vstack([FV, np.zeros((1, FV.shape[1]))])
        D = padded[self.beta] - padded[self.kappa]  # (count, 3, r): H_m F V
        return -np.einsum("mar,mar->m", D @ S, D)


def _factor(matrix: np.ndarray):
    # LAPACK directly: scipy.linalg's wrappers cost more than the factorisation at dim 34.
    lu, piv, info = dgetrf(matrix)
    if info < 0:
        raise ValueError(f"dgetrf: illegal argument {-info}")
    return lu, piv


def _solve(factor, rhs: np.ndarray, trans: int = 0) -> np.ndarray:
    x, info = dgetrs(factor[0], factor[1], rhs, trans=trans)
    return x


@functools.lru_cache(maxsize=32)
def _all_indices(model: TeamModel) -> tuple[np.ndarray, np.ndarray]:
    """``beta`` and ``kappa`` of every measurement of ``model`` (see :class:`InformationPattern`)."""
    layout, dim = model.layout, model.layout.dim
    t = layout.target.start
    count = len(model.measurements)
    beta, kappa = np.full((count, 3), dim), np.full((count, 3), dim)
    for row, m in enumerate(model.measurements):
        beta[row] = [t, t + 1, dim] if m.body == TARGET else range(3 * m.body, 3 * m.body + 3)
        if m.camera != GLOBAL_CAMERA:
            kappa[row] = range(3 * m.camera, 3 * m.camera + 3)
    return beta, kappa


@dataclass
class Forward:
    """What the backward pass needs from the forward pass of :func:`covariance_forward`."""

    predicted: list  # S_k
    factors: list  # LU of I + S_k Lambda_k
    traces: np.ndarray  # tr(T F_k T^T), k = 1..h


@functools.lru_cache(maxsize=32)
def _target_transition(model: TeamModel) -> tuple[slice, np.ndarray]:
    """``(block, D)`` with ``A = I + P D P^T``, ``P`` the target's block of the state."""
    block = model.layout.target
    D = model.transition[block, block] - np.eye(block.stop - block.start)
    off = model.transition - np.eye(model.layout.dim)
    off[block, block] = 0.0
    if np.any(off):
        raise ValueError("transition: expected the identity outside the target's block")
    return block, D


def covariance_forward(
    model: TeamModel, cov: np.ndarray, informations: list[np.ndarray], target_rows: np.ndarray
) -> Forward:
    """Run the recursion from ``cov`` with ``Lambda_k`` = ``informations[k]``; see the module doc."""
    Q = model.process_noise
    dim = model.layout.dim
    block, D = _target_transition(model)
    F = np.asarray(cov, float)
    predicted, factors, traces = [], [], []
    h = len(informations)
    for k, information in enumerate(informations):
        # A F A^T with A = I + P D P^T (D acts on the target's block only): O(dim) row and column
        # updates instead of two dense products.
        S = F.copy()
        S[block, :] += D @ F[block, :]
        S[:, block] += S[:, block] @ D.T
        S += Q
        S = 0.5 * (S + S.T)
        product = S @ information
        product.flat[:: dim + 1] += 1.0
        lu = _factor(product)
        predicted.append(S)
        factors.append(lu)
        if k < h - 1:
            F = _solve(lu, S)
            F = 0.5 * (F + F.T)
            traces.append(F[target_rows, target_rows].sum())
        else:
            X = _solve(lu, S[:, target_rows])
            traces.append(X[target_rows, np.arange(len(target_rows))].sum())
    return Forward(predicted, factors, np.array(traces))


def covariance_backward(
    model: TeamModel, forward: Forward, patterns: list[InformationPattern], alpha: float, target_rows: np.ndarray
) -> list[np.ndarray]:
    """Adjoint of ``alpha sum_k tr(T F_k T^T)`` with respect to every step's weights."""
    A = model.transition
    dim = model.layout.dim
    T = np.zeros((dim, len(target_rows)))
    T[target_rows, np.arange(len(target_rows))] = 1.0
    V, S = T, alpha * np.eye(len(target_rows))
    adjoints = [None] * len(forward.factors)
    for k in range(len(forward.factors) - 1, -1, -1):
        lu, Sk = forward.factors[k], forward.predicted[k]
        FV = _solve(lu, Sk @ V)
        adjoints[k] = patterns[k].weight_adjoint(FV, S)
        if k > 0:
            MtV = _solve(lu, V, trans=1)
            V = np.hstack([T, A.T @ MtV])
            r, grown = len(target_rows), np.zeros((len(S) + len(target_rows),) * 2)
            grown[:r, :r] = alpha * np.eye(r)
            grown[r:, r:] = S
            S = grown
    return adjoints


_compiled = None  # solvers.covariance_numba, or False once numba was found missing or disabled


def numba_module():
    """:mod:`solvers.covariance_numba`, or None without numba or with ``OCCTRACK_NO_NUMBA`` set."""
    global _compiled
    if _compiled is None:
        _compiled = False
        if not os.environ.get("OCCTRACK_NO_NUMBA"):
            try:
                from solvers import covariance_numba
            except ImportError:
                pass
            else:
                _compiled = covariance_numba
    return _compiled or None


def structured_numba():
    """:mod:`solvers.structured_numba` under the same condition as :func:`numba_module`."""
    if numba_module() is None:
        return None
    from solvers import structured_numba as module

    return module


class Recursion:
    """Traces ``tr(T F_k T^T)`` and the weights' adjoints for one belief and one pattern: the
    compiled :mod:`solvers.covariance_numba` where numba is there (and ``OCCTRACK_NO_NUMBA``
    is unset), else :func:`covariance_forward` and :func:`covariance_backward` (the same values
    to rounding, ``tests/test_covariance_numba.py``)."""

    def __init__(self, model: TeamModel, cov: np.ndarray, pattern: InformationPattern, target_rows, alpha: float):
        self.model, self.pattern, self.alpha = model, pattern, float(alpha)
        self.cov = np.ascontiguousarray(cov, dtype=np.float64)
        self.target_rows = np.ascontiguousarray(target_rows, dtype=np.int64)
        self._numba = numba_module()
        if self._numba is not None:
            block, D = _target_transition(model)
            self._arguments = (
                self.cov,
                np.ascontiguousarray(model.process_noise, dtype=np.float64),
                block.start,
                np.ascontiguousarray(D, dtype=np.float64),
                np.ascontiguousarray(pattern.beta, dtype=np.int64),
                np.ascontiguousarray(pattern.kappa, dtype=np.int64),
            )

    def __call__(self, weights: np.ndarray, gradient: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """``(traces (h,), seeds (h, count) or None)`` for ``weights`` ``(h, count)``."""
        if self._numba is not None:
            weights = np.ascontiguousarray(weights, dtype=np.float64)
            traces, seeds = self._numba.covariance_cost_and_seeds(
                *self._arguments, weights, self.target_rows, self.alpha, gradient
            )
            return traces, (seeds if gradient else None)
        h = len(weights)
        informations = [self.pattern.information(weights[k]) for k in range(h)]
        forward = covariance_forward(self.model, self.cov, informations, self.target_rows)
        if not gradient:
            return forward.traces, None
        seeds = covariance_backward(self.model, forward, [self.pattern] * h, self.alpha, self.target_rows)
        return forward.traces, np.stack(seeds)
