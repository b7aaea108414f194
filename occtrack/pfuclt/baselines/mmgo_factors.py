"""The factors of MMG-O (paper Section VI-A, ref. [5]): whitened residuals and their Jacobian blocks.

Every factor kind has one vectorised function ``*_piece(factors, ..., jac)`` returning a
:class:`~occtrack.pfuclt.baselines.mmgo_linalg.Piece` (residuals, and the Jacobian blocks with
their node and local variable indices when ``jac``); :mod:`occtrack.pfuclt.baselines.mmgo`
stacks them into the cost and the normal equations. Also here: composing a robot's odometry rows
between two nodes into one factor with its first-order covariance. The observation models are
the filters': ``z = R(theta)^T (l - p)`` for landmarks, ``z = [R(theta)^T (o_xy - p), o_z]``
for the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.baselines.mmgo_linalg import Piece
from occtrack.pfuclt.choices import OdometryModel
from occtrack.pfuclt.motion import decompose, odometry_std


def increment_covariance(d: np.ndarray, alphas: np.ndarray, model: OdometryModel) -> np.ndarray:
    """(K, 3, 3) covariance of body-frame increments ``d`` (K, 3) from the (rot1, trans, rot2) noise."""
    rot1, trans, rot2 = decompose(d)
    s1, st, s2 = odometry_std(rot1, trans, rot2, alphas, model)
    c, s = np.cos(rot1), np.sin(rot1)
    J = np.zeros((len(d), 3, 3))
    J[:, 0, 0], J[:, 0, 1] = -trans * s, c
    J[:, 1, 0], J[:, 1, 1] = trans * c, s
    J[:, 2, 0], J[:, 2, 2] = 1.0, 1.0
    S = np.zeros((len(d), 3, 3))
    S[:, 0, 0], S[:, 1, 1], S[:, 2, 2] = s1**2, st**2, s2**2
    return J @ S @ J.transpose(0, 2, 1)


def compose_intervals(group: np.ndarray, d: np.ndarray, cov: np.ndarray, groups: int):
    """Compose increments ``d`` (K, 3) in order within each ``group`` (K,) id; (G, 3), (G, 3, 3).

    ``D <- D (+) d``: ``D_xy += R(D_theta) d_xy``, ``D_theta += d_theta``; covariance by first order,
    ``Sigma <- A Sigma A^T + B Sigma_d B^T``. Rows must be sorted by group then time. Vectorised
    over groups: round j composes the j-th row of every group.
    """
    D = np.zeros((groups, 3))
    C = np.zeros((groups, 3, 3))
    start = np.searchsorted(group, np.arange(groups), "left")
    pos = np.arange(len(group)) - start[group]
    for j in range(int(pos.max()) + 1 if len(pos) else 0):
        rows = np.flatnonzero(pos == j)
        g = group[rows]
        th = D[g, 2]
        c, s = np.cos(th), np.sin(th)
        dx, dy = d[rows, 0], d[rows, 1]
        A = np.tile(np.eye(3), (len(rows), 1, 1))
        A[:, 0, 2] = -s * dx - c * dy
        A[:, 1, 2] = c * dx - s * dy
        B = np.zeros((len(rows), 3, 3))
        B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1], B[:, 2, 2] = c, -s, s, c, 1.0
        C[g] = A @ C[g] @ A.transpose(0, 2, 1) + B @ cov[rows] @ B.transpose(0, 2, 1)
        D[g, 0] += c * dx - s * dy
        D[g, 1] += s * dx + c * dy
        D[g, 2] += d[rows, 2]
    return D, C


def whiten(cov: np.ndarray) -> np.ndarray:
    """Upper factors W (K, n, n) with ``W^T W = cov^-1``, so ``|W e|^2`` is the Mahalanobis norm."""
    return np.linalg.cholesky(np.linalg.inv(cov)).transpose(0, 2, 1)


@dataclass(frozen=True)
class Factors:
    """The factors of one problem: node indices, measurements and whitening (square-root information).

    ``*_robot`` and ``*_observer`` are robot indices (0-based positions in ``meta.robots``),
    ``*_node`` node indices. Odometry ``odo_*`` links node ``odo_node - 1`` to ``odo_node``;
    landmark ``lm_*`` and object ``object_*`` observations are at their node; ``rw_w`` (K-1,)
    whitens the object's random walk between consecutive nodes.
    """

    odo_robot: np.ndarray
    odo_node: np.ndarray
    odo_D: np.ndarray
    """(F, 3) composed body-frame increments (zero for the zero-motion factors)."""
    odo_W: np.ndarray
    """(F, 3, 3) upper factors, ``W^T W = Sigma^-1``."""
    lm_observer: np.ndarray
    lm_node: np.ndarray
    lm_xy: np.ndarray
    """(F, 2) map positions of the observed landmarks, m."""
    lm_z: np.ndarray
    """(F, 2) observations in the robot frame, m."""
    lm_W: np.ndarray
    object_observer: np.ndarray
    object_node: np.ndarray
    object_z: np.ndarray
    """(F, 3) object observations in the robot frame, m."""
    object_w: np.ndarray
    """(F, 3) inverse stds (the object observations' covariances are diagonal)."""
    rw_w: np.ndarray
    pose0: np.ndarray
    """(N, 3) prior mean poses (meta.json ``initial_poses``)."""
    pose_std: np.ndarray
    object0: np.ndarray
    """(3,) prior mean object position (meta.json ``initial_target``), m."""
    object_std: np.ndarray


def _rotate_into(th: np.ndarray, vx: np.ndarray, vy: np.ndarray):
    """``c, s`` of ``th`` and ``u = R(th)^T v``, the body-frame vector shared by all factors."""
    c, s = np.cos(th), np.sin(th)
    return c, s, c * vx + s * vy, -s * vx + c * vy


def _stack(rows, F: int) -> np.ndarray:
    """(F, m, p) Jacobian from m rows of p entries, each an (F,) array or a scalar."""
    return np.stack([np.stack([np.broadcast_to(v, (F,)) for v in row], axis=-1) for row in rows], axis=1)


def _pose_cols(robot_index: np.ndarray) -> np.ndarray:
    """Local indices (F, 3) of each robot's pose in a node block."""
    return 3 * robot_index[:, None] + np.arange(3)


def odometry_piece(f: Factors, poses, jac: bool) -> Piece:
    """``W [R(a_theta)^T (b_xy - a_xy) - D_xy, wrap(b_theta - a_theta - D_theta)]``, a = node k-1, b = node k.

    The wrap is ``atan2(sin, cos)``, whose derivative is 1 wherever it is smooth.
    """
    a, b = poses[f.odo_node - 1, f.odo_robot], poses[f.odo_node, f.odo_robot]
    c, s, ux, uy = _rotate_into(a[:, 2], b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    ang = b[:, 2] - a[:, 2] - f.odo_D[:, 2]
    rel = np.column_stack([ux - f.odo_D[:, 0], uy - f.odo_D[:, 1], np.arctan2(np.sin(ang), np.cos(ang))])
    r = np.einsum("fij,fj->fi", f.odo_W, rel)
    if not jac:
        return Piece(r)
    Ja = f.odo_W @ _stack([[-c, -s, uy], [s, -c, -ux], [0.0, 0.0, -1.0]], len(c))
    Jb = f.odo_W @ _stack([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], len(c))
    cols = _pose_cols(f.odo_robot)
    return Piece(r, f.odo_node - 1, cols, Ja, cols, Jb)


def landmark_piece(f: Factors, poses, jac: bool) -> Piece:
    """``W (z - R(theta)^T (l - p))`` at one node."""
    p = poses[f.lm_node, f.lm_observer]
    c, s, ux, uy = _rotate_into(p[:, 2], f.lm_xy[:, 0] - p[:, 0], f.lm_xy[:, 1] - p[:, 1])
    r = np.einsum("fij,fj->fi", f.lm_W, f.lm_z - np.column_stack([ux, uy]))
    if not jac:
        return Piece(r)
    J = f.lm_W @ _stack([[c, s, -uy], [-s, c, ux]], len(c))
    return Piece(r, f.lm_node, _pose_cols(f.lm_observer), J)


def object_piece(f: Factors, poses, object_positions, N: int, jac: bool) -> Piece:
    """``w (z - [R(theta)^T (o_xy - p), o_z])`` at one node; couples the pose and the object."""
    p, o = poses[f.object_node, f.object_observer], object_positions[f.object_node]
    c, s, ux, uy = _rotate_into(p[:, 2], o[:, 0] - p[:, 0], o[:, 1] - p[:, 1])
    r = f.object_w * (f.object_z - np.column_stack([ux, uy, o[:, 2]]))
    if not jac:
        return Piece(r)
    J = f.object_w[:, :, None] * _stack(
        [[c, s, -uy, -c, -s, 0.0], [-s, c, ux, s, -c, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, -1.0]], len(c)
    )
    object_cols = np.broadcast_to(3 * N + np.arange(3), (len(f.object_observer), 3))
    cols = np.hstack([_pose_cols(f.object_observer), object_cols])
    return Piece(r, f.object_node, cols, J)


def random_walk_piece(f: Factors, object_positions, N: int, jac: bool) -> Piece:
    """``w (o_k - o_{k-1})`` per axis."""
    r = f.rw_w[:, None] * (object_positions[1:] - object_positions[:-1])
    if not jac:
        return Piece(r)
    K1 = len(f.rw_w)
    J = f.rw_w[:, None, None] * np.eye(3)
    cols = np.broadcast_to(3 * N + np.arange(3), (K1, 3))
    return Piece(r, np.arange(K1), cols, -J, cols, J)


def prior_pieces(f: Factors, poses, object_positions, N: int, jac: bool) -> list[Piece]:
    """meta.json's priors at node 0, the heading difference wrapped."""
    d = poses[0] - f.pose0
    d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
    rp = d / f.pose_std
    ro = ((object_positions[0] - f.object0) / f.object_std)[None]
    if not jac:
        return [Piece(rp), Piece(ro)]
    zero = np.zeros(N, dtype=np.int64)
    Jp = np.broadcast_to(np.diag(1.0 / f.pose_std), (N, 3, 3))
    Jo = np.diag(1.0 / f.object_std)[None]
    return [Piece(rp, zero, _pose_cols(np.arange(N)), Jp), Piece(ro, zero[:1], (3 * N + np.arange(3))[None], Jo)]
