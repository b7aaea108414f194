"""The glue of :class:`solvers.structured.StructuredProblem`'s evaluation compiled with numba:
the planned means and the position table before the sensing kernels, the gathering of their
inputs, and after them the scatter of the adjoints onto the positions and the chain back to
the controls. The same arithmetic as the numpy statements they replace (which run with
``OCCTRACK_NO_NUMBA=1``; ``tests/test_covariance_numba.py`` compares the two): at 10
quadrotors these 15-20 small calls cost as much as the sensing kernels themselves.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def load_table(
    mean0: np.ndarray, transition: np.ndarray, control: np.ndarray, u: np.ndarray, table: np.ndarray, n: int
) -> None:
    """Planned means ``mean_k = A mean_{k-1} + B u_{k-1}`` written into ``table`` ``(h, rows, 3)``:
    quadrotor i's position in row i, the target's ground position in row n (height untouched)."""
    h = u.shape[0]
    mean = mean0.copy()
    for k in range(h):
        mean = transition @ mean + control @ u[k]
        for i in range(n):
            table[k, i, 0] = mean[3 * i]
            table[k, i, 1] = mean[3 * i + 1]
            table[k, i, 2] = mean[3 * i + 2]
        table[k, n, 0] = mean[3 * n]
        table[k, n, 1] = mean[3 * n + 1]


@numba.njit(cache=True)
def gather(
    flat: np.ndarray,
    cameras: np.ndarray,
    bodies: np.ndarray,
    occluders: np.ndarray,
    camera: np.ndarray,
    body: np.ndarray,
    occluder: np.ndarray,
) -> None:
    """The kernel inputs of one group: rows ``cameras``, ``bodies`` and ``occluders`` of ``flat``."""
    for m in range(cameras.shape[0]):
        for a in range(3):
            camera[m, a] = flat[cameras[m], a]
            body[m, a] = flat[bodies[m], a]
        for s in range(occluders.shape[1]):
            row = occluders[m, s]
            for a in range(3):
                occluder[m, s, a] = flat[row, a]


@numba.njit(cache=True)
def scatter(
    adjoint: np.ndarray,
    seed: np.ndarray,
    cameras: np.ndarray,
    bodies: np.ndarray,
    occluders: np.ndarray,
    d_camera: np.ndarray,
    d_body: np.ndarray,
    d_occluders: np.ndarray,
) -> None:
    """Add each weight's adjoint ``seed[m]`` times its gradients onto the rows of ``adjoint``."""
    for m in range(cameras.shape[0]):
        s = seed[m]
        if s == 0.0:
            continue
        for a in range(3):
            adjoint[cameras[m], a] += s * d_camera[m, a]
            adjoint[bodies[m], a] += s * d_body[m, a]
        for slot in range(occluders.shape[1]):
            row = occluders[m, slot]
            for a in range(3):
                adjoint[row, a] += s * d_occluders[m, slot, a]


@numba.njit(cache=True)
def control_gradient(
    adjoint: np.ndarray,
    n: int,
    penalty_grad: np.ndarray,
    transition: np.ndarray,
    control: np.ndarray,
    u: np.ndarray,
    gamma: float,
) -> np.ndarray:
    """The cost's gradient in the controls from the positions' adjoint ``(h, rows, 3)`` plus
    ``penalty_grad`` ``(h, n, 3)`` (collision and altitude), back through the means, plus
    the effort term's ``2 gamma u``."""
    h, dim = u.shape[0], transition.shape[0]
    grad = np.empty((h, u.shape[1]))
    carry = np.zeros(dim)
    for k in range(h - 1, -1, -1):
        for i in range(n):
            for a in range(3):
                carry[3 * i + a] += adjoint[k, i, a] + penalty_grad[k, i, a]
        carry[3 * n] += adjoint[k, n, 0]
        carry[3 * n + 1] += adjoint[k, n, 1]
        grad[k] = control.T @ carry + 2.0 * gamma * u[k]
        carry = transition.T @ carry
    return grad.ravel()
