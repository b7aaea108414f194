"""``mmgo``: offline nonlinear least squares over the whole trajectory (the paper's MMG-O, ref. [5]).

MMG-O "performs nonlinear least squares minimization" and "employs an iterative local
linearization technique for the least squares error minimization over the whole dataset, and in
every such iteration it improves the estimate of the complete trajectory of all the robots and
the ball" (paper Sections I and VI-A). Our version, a factor graph solved by Levenberg-Marquardt:

- **Variables.** One pose (x, y, theta) per robot and one object position (x, y, z) per *node
  time*. To keep the problem tractable, nodes are the observation time stamps (16.5 Hz on
  generated data, every second odometry step), optionally only every ``stride``-th of them,
  plus the start time and the last time stamp. Observations at time stamps that are not nodes
  are left out (with ``stride`` 1 none are).
- **Odometry factors.** The odometry rows of a robot between two nodes are composed into one
  relative pose with its covariance propagated to first order from the per-row motion model
  of :mod:`occtrack.pfuclt.motion`, plus a floor ``min_odometry_std`` (the variance model gives
  near-zero lateral variance, which would make the normal equations ill-conditioned).
  A robot with no odometry between two nodes (e.g. under ``--drop-comm``) gets a weak
  zero-motion factor with std ``robot_max_speed x dt`` and ``robot_max_turn_rate x dt``.
- **Observation factors.** Landmark and object observations with their covariances, the same
  models as the filters: ``z = R(theta)^T (l - p)`` and ``z = [R(theta)^T (o_xy - p), o_z]``.
- **Object motion.** The filters' random-acceleration model without velocity is a position
  random walk: per filter iteration of length dt its std is ``1/2 sigma_a dt^2`` per axis, so
  between nodes ``delta`` apart the variance is ``(delta / dt) (1/2 sigma_a dt^2)^2``.
- **Priors.** meta.json's initial poses and object position at the start node.

Each Levenberg-Marquardt iteration solves ``(J^T J + lambda diag(J^T J)) dx = -J^T r``. The
residuals and their Jacobians are analytic and vectorised in numpy (rotations and their
derivatives). Since every factor couples one node or two consecutive ones, ``J^T J`` in node order
is block tridiagonal and is solved in O(K (3N+3)^3) by block cyclic reduction
(:mod:`occtrack.pfuclt.baselines.mmgo_linalg`). The earlier CasADi formulation's sparse LU on the
poses-then-objects order filled in the whole object block: 833 s per iteration on a 360 s,
4-robot problem, against 0.15 s now (docs/pfuclt.md). It is kept as an independent reference in
``tests/test_pfuclt_mmgo.py``. The
start point is dead reckoning from the prior, with the object placed by the first observation
each node has. Estimates at the other time stamps are interpolated linearly between nodes. The
summary reports the whole solve time (offline: there is no per-iteration time; ``seconds`` per
time stamp is the solve time spread evenly) and the final gradient norm.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.baselines.mmgo_linalg import Piece, accumulate, solve_block_tridiagonal
from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.filter import AUTHORS_LINEAR_STD_ALPHAS
from occtrack.pfuclt.motion import ODOMETRY_MODELS, decompose, odometry_std, wrap_angle


@dataclass(frozen=True)
class MMGOSettings:
    """MMG-O settings (SI units)."""

    stride: int = 1
    """Use every ``stride``-th observation time stamp as a node (1: all of them)."""
    max_iterations: int = 50
    """Levenberg-Marquardt iterations at most."""
    tolerance: float = 1e-10
    """Stop when the relative cost decrease of an accepted step falls below this."""
    odometry_model: str = "variance"
    odometry_alphas: tuple[float, float, float, float] | None = None
    accel_std: float | None = None
    """Object acceleration std, m/s^2, of the random walk; ``None`` uses meta.json's."""
    min_odometry_std: float = 1e-3
    """Floor std added to each composed odometry factor, m and rad."""
    robot_max_speed: float = 0.5
    """Std per second, m/s, of the zero-motion factor when a robot's odometry is missing."""
    robot_max_turn_rate: float = 1.0
    """Std per second, rad/s, of that factor's heading."""

    def __post_init__(self):
        if self.stride < 1:
            raise ValueError("stride must be >= 1")
        if self.max_iterations < 0:
            raise ValueError("max_iterations must be >= 0")
        if self.odometry_model not in ODOMETRY_MODELS:
            raise ValueError(f"unknown odometry model {self.odometry_model!r}; choose one of {ODOMETRY_MODELS}")


def _increment_covariance(d: np.ndarray, alphas: np.ndarray, model: str) -> np.ndarray:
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


def _whiten(cov: np.ndarray) -> np.ndarray:
    """Upper factors W (K, n, n) with ``W^T W = cov^-1``, so ``|W e|^2`` is the Mahalanobis norm."""
    return np.linalg.cholesky(np.linalg.inv(cov)).transpose(0, 2, 1)


@dataclass(frozen=True)
class Factors:
    """The factors of one problem: node indices, measurements and whitening (square-root information).

    Robots are indices into ``meta.robots``, ``k`` node indices. Odometry ``odo_*`` links node
    ``k - 1`` to ``k``; landmark ``lm_*`` and object ``tg_*`` observations are at node ``k``;
    ``rw_w`` (K-1,) whitens the object's random walk between consecutive nodes.
    """

    odo_n: np.ndarray
    odo_k: np.ndarray
    odo_D: np.ndarray
    """(F, 3) composed body-frame increments (zero for the zero-motion factors)."""
    odo_W: np.ndarray
    """(F, 3, 3) upper factors, ``W^T W = Sigma^-1``."""
    lm_n: np.ndarray
    lm_k: np.ndarray
    lm_xy: np.ndarray
    lm_z: np.ndarray
    lm_W: np.ndarray
    tg_n: np.ndarray
    tg_k: np.ndarray
    tg_z: np.ndarray
    tg_w: np.ndarray
    """(F, 3) inverse stds (the object observations' covariances are diagonal)."""
    rw_w: np.ndarray
    pose0: np.ndarray
    pose_std: np.ndarray
    target0: np.ndarray
    target_std: np.ndarray


def _index_of(keys, values, what: str = "robot") -> np.ndarray:
    """Index into ``keys`` of every entry of ``values`` (a vectorised dict lookup)."""
    keys, values = np.asarray(keys), np.asarray(values)
    if not len(values):
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(keys)
    idx = order[np.minimum(np.searchsorted(keys[order], values), len(keys) - 1)]
    bad = keys[idx] != values
    if np.any(bad):
        raise KeyError(f"unknown {what} ids {sorted(set(values[bad].tolist()))}")
    return idx.astype(np.int64)


def _rotate_into(th: np.ndarray, vx: np.ndarray, vy: np.ndarray):
    """``c, s`` of ``th`` and ``u = R(th)^T v``, the body-frame vector shared by all factors."""
    c, s = np.cos(th), np.sin(th)
    return c, s, c * vx + s * vy, -s * vx + c * vy


def _stack(rows, F: int) -> np.ndarray:
    """(F, m, p) Jacobian from m rows of p entries, each an (F,) array or a scalar."""
    return np.stack([np.stack([np.broadcast_to(v, (F,)) for v in row], axis=-1) for row in rows], axis=1)


def _pose_cols(n: np.ndarray) -> np.ndarray:
    """Local indices (F, 3) of robot ``n``'s pose in a node block."""
    return 3 * n[:, None] + np.arange(3)


def _odometry_piece(f: Factors, poses, jac: bool) -> Piece:
    """``W [R(a_theta)^T (b_xy - a_xy) - D_xy, wrap(b_theta - a_theta - D_theta)]``, a = node k-1, b = node k.

    The wrap is ``atan2(sin, cos)``, whose derivative is 1 wherever it is smooth.
    """
    a, b = poses[f.odo_k - 1, f.odo_n], poses[f.odo_k, f.odo_n]
    c, s, ux, uy = _rotate_into(a[:, 2], b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    ang = b[:, 2] - a[:, 2] - f.odo_D[:, 2]
    rel = np.column_stack([ux - f.odo_D[:, 0], uy - f.odo_D[:, 1], np.arctan2(np.sin(ang), np.cos(ang))])
    r = np.einsum("fij,fj->fi", f.odo_W, rel)
    if not jac:
        return Piece(r)
    Ja = f.odo_W @ _stack([[-c, -s, uy], [s, -c, -ux], [0.0, 0.0, -1.0]], len(c))
    Jb = f.odo_W @ _stack([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], len(c))
    cols = _pose_cols(f.odo_n)
    return Piece(r, f.odo_k - 1, cols, Ja, cols, Jb)


def _landmark_piece(f: Factors, poses, jac: bool) -> Piece:
    """``W (z - R(theta)^T (l - p))`` at one node."""
    p = poses[f.lm_k, f.lm_n]
    c, s, ux, uy = _rotate_into(p[:, 2], f.lm_xy[:, 0] - p[:, 0], f.lm_xy[:, 1] - p[:, 1])
    r = np.einsum("fij,fj->fi", f.lm_W, f.lm_z - np.column_stack([ux, uy]))
    if not jac:
        return Piece(r)
    J = f.lm_W @ _stack([[c, s, -uy], [-s, c, ux]], len(c))
    return Piece(r, f.lm_k, _pose_cols(f.lm_n), J)


def _target_piece(f: Factors, poses, obj, N: int, jac: bool) -> Piece:
    """``w (z - [R(theta)^T (o_xy - p), o_z])`` at one node; couples the pose and the object."""
    p, o = poses[f.tg_k, f.tg_n], obj[f.tg_k]
    c, s, ux, uy = _rotate_into(p[:, 2], o[:, 0] - p[:, 0], o[:, 1] - p[:, 1])
    r = f.tg_w * (f.tg_z - np.column_stack([ux, uy, o[:, 2]]))
    if not jac:
        return Piece(r)
    J = f.tg_w[:, :, None] * _stack([[c, s, -uy, -c, -s, 0.0], [-s, c, ux, s, -c, 0.0],
                                     [0.0, 0.0, 0.0, 0.0, 0.0, -1.0]], len(c))
    cols = np.hstack([_pose_cols(f.tg_n), np.broadcast_to(3 * N + np.arange(3), (len(f.tg_n), 3))])
    return Piece(r, f.tg_k, cols, J)


def _random_walk_piece(f: Factors, obj, N: int, jac: bool) -> Piece:
    """``w (o_k - o_{k-1})`` per axis."""
    r = f.rw_w[:, None] * (obj[1:] - obj[:-1])
    if not jac:
        return Piece(r)
    K1 = len(f.rw_w)
    J = f.rw_w[:, None, None] * np.eye(3)
    cols = np.broadcast_to(3 * N + np.arange(3), (K1, 3))
    return Piece(r, np.arange(K1), cols, -J, cols, J)


def _prior_pieces(f: Factors, poses, obj, N: int, jac: bool) -> list[Piece]:
    """meta.json's priors at node 0, the heading difference wrapped."""
    d = poses[0] - f.pose0
    d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
    rp = d / f.pose_std
    ro = ((obj[0] - f.target0) / f.target_std)[None]
    if not jac:
        return [Piece(rp), Piece(ro)]
    zero = np.zeros(N, dtype=np.int64)
    Jp = np.broadcast_to(np.diag(1.0 / f.pose_std), (N, 3, 3))
    Jo = np.diag(1.0 / f.target_std)[None]
    return [Piece(rp, zero, _pose_cols(np.arange(N)), Jp),
            Piece(ro, zero[:1], (3 * N + np.arange(3))[None], Jo)]


def pose_from_landmarks(world: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """The pose ``(x, y, theta)`` with ``world_i = p + R(theta) observed_i`` in least squares.

    ``world`` (L, 2) landmark map positions, ``observed`` (L, 2) the same landmarks in the robot
    frame, L >= 2: the 2-D Kabsch / Procrustes fit (rotation from the centred cross and dot
    products, then the translation of the centroids)."""
    cw, co = world.mean(axis=0), observed.mean(axis=0)
    a, b = observed - co, world - cw
    theta = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    c, s = np.cos(theta), np.sin(theta)
    return np.array([cw[0] - (c * co[0] - s * co[1]), cw[1] - (s * co[0] + c * co[1]), theta])


class MMGOProblem:
    """The least-squares problem of one dataset: residuals, normal equations, start point, unpacking.

    ``x`` is ordered all poses (K, N, 3) then all object positions (K, 3); the linear algebra
    works on the node order (node k's N poses then its object, blocks of ``b = 3N + 3``), in
    which ``J^T J`` is block tridiagonal (:mod:`occtrack.pfuclt.baselines.mmgo_linalg`).
    """

    def __init__(self, ds: Dataset, settings: MMGOSettings):
        from occtrack.pfuclt.runner import start_time, step_times

        self.settings = s = settings
        meta = ds.meta
        ids = np.asarray(meta.robots)
        N = self.N = len(ids)
        self.times = step_times(ds)
        obs_t = np.unique(np.concatenate([ds.landmark_obs["t"], ds.target_obs["t"]]))[::s.stride]
        t0 = start_time(ds)
        last = [self.times[-1]] if len(self.times) else []
        nodes = self.nodes = np.unique(np.concatenate([[t0], obs_t, last]))
        K = self.K = len(nodes)
        self.b = 3 * N + 3
        self.n_pose = 3 * N * K
        self.n = self.n_pose + 3 * K
        if s.odometry_alphas is not None:
            alphas = np.tile(np.asarray(s.odometry_alphas, dtype=float), (N, 1))
        elif s.odometry_model == "linear-std":
            alphas = np.tile(np.asarray(AUTHORS_LINEAR_STD_ALPHAS), (N, 1))
        else:
            alphas = np.asarray([meta.odometry_noise[int(r)] for r in ids], dtype=float)

        # Odometry: row at time t moves the robot into t, so it belongs to interval k with
        # nodes[k-1] < t <= nodes[k]; groups are (robot, k).
        od = ds.odometry
        on = _index_of(ids, od["robot"])
        ok = np.searchsorted(nodes, od["t"], "left")
        keep = (ok >= 1) & (ok < K)
        on, ok = on[keep], ok[keep]
        d = np.column_stack([od["dx"], od["dy"], od["dtheta"]])[keep]
        order = np.lexsort((od["t"][keep], ok, on))
        on, ok, d = on[order], ok[order], d[order]
        gid = on * K + ok
        uniq, group = np.unique(gid, return_inverse=True)
        cov = _increment_covariance(d, alphas[on], s.odometry_model)
        D, C = compose_intervals(group, d, cov, len(uniq))
        C += np.eye(3) * s.min_odometry_std**2
        g_n, g_k = uniq // K, uniq % K
        self.dead_reckoning_increments = (g_n, g_k, D)
        # Intervals without any odometry row: a weak zero-motion factor (no singular system).
        have = np.zeros((N, K), dtype=bool)
        have[g_n, g_k] = True
        have[:, 0] = True
        miss_n, miss_k = np.nonzero(~have)
        self.odometry_present = have
        dt_miss = nodes[miss_k] - nodes[miss_k - 1]
        miss_std = np.column_stack([s.robot_max_speed * dt_miss, s.robot_max_speed * dt_miss,
                                    s.robot_max_turn_rate * dt_miss]) + s.min_odometry_std
        miss_W = np.zeros((len(miss_n), 3, 3))
        miss_W[:, [0, 1, 2], [0, 1, 2]] = 1.0 / miss_std

        def at_nodes(t):
            k = np.searchsorted(nodes, t)
            k = np.minimum(k, K - 1)
            return k, np.abs(nodes[k] - t) <= 1e-9

        lo = ds.landmark_obs
        lk, lm_ok = at_nodes(lo["t"])
        lpos = _index_of(ds.landmarks["id"], lo["landmark"][lm_ok], "landmark")
        l_cov = np.zeros((int(lm_ok.sum()), 2, 2))
        l_cov[:, 0, 0], l_cov[:, 1, 1] = lo["var_x"][lm_ok], lo["var_y"][lm_ok]
        l_cov[:, 0, 1] = l_cov[:, 1, 0] = lo["cov_xy"][lm_ok]
        to = ds.target_obs
        tk, tg_ok = at_nodes(to["t"])

        accel = meta.target_accel_std if s.accel_std is None else float(s.accel_std)
        dt_it = float(np.median(np.diff(self.times))) if len(self.times) > 1 else 1.0
        rw_var = np.maximum(np.diff(nodes) / dt_it, 1.0) * (0.5 * accel * dt_it**2) ** 2

        self.factors = Factors(
            odo_n=np.concatenate([g_n, miss_n]).astype(np.int64),
            odo_k=np.concatenate([g_k, miss_k]).astype(np.int64),
            odo_D=np.vstack([D, np.zeros((len(miss_n), 3))]),
            odo_W=np.concatenate([_whiten(C), miss_W]),
            lm_n=_index_of(ids, lo["robot"][lm_ok]), lm_k=lk[lm_ok].astype(np.int64),
            lm_xy=np.column_stack([np.asarray(ds.landmarks["x"], dtype=float)[lpos],
                                   np.asarray(ds.landmarks["y"], dtype=float)[lpos]]).reshape(-1, 2),
            lm_z=np.column_stack([lo["x"], lo["y"]])[lm_ok], lm_W=_whiten(l_cov),
            tg_n=_index_of(ids, to["robot"][tg_ok]), tg_k=tk[tg_ok].astype(np.int64),
            tg_z=np.column_stack([to["x"], to["y"], to["z"]])[tg_ok],
            tg_w=1.0 / np.sqrt(np.column_stack([to["var_x"], to["var_y"], to["var_z"]])[tg_ok]),
            rw_w=1.0 / np.sqrt(rw_var),
            pose0=np.asarray([meta.initial_poses[int(r)] for r in ids], dtype=float),
            pose_std=np.asarray(meta.initial_pose_std, dtype=float),
            target0=np.asarray(meta.initial_target, dtype=float),
            target_std=np.asarray(meta.initial_target_std, dtype=float))
        f = self.factors
        self.m = 3 * len(f.odo_n) + 2 * len(f.lm_n) + 3 * len(f.tg_n) + 3 * len(f.rw_w) + 3 * N + 3

    # ------------------------------------------------------------------ residuals

    def pieces(self, x: np.ndarray, jacobian: bool = True) -> list[Piece]:
        """Whitened residuals of every factor at ``x``, with their Jacobian blocks if asked."""
        poses, obj = self.unpack(x)
        f, N = self.factors, self.N
        return [_odometry_piece(f, poses, jacobian), _landmark_piece(f, poses, jacobian),
                _target_piece(f, poses, obj, N, jacobian), _random_walk_piece(f, obj, N, jacobian),
                *_prior_pieces(f, poses, obj, N, jacobian)]

    def cost(self, x: np.ndarray) -> float:
        """Sum of squared whitened residuals (twice the negative log posterior, up to a constant)."""
        return float(sum(np.sum(p.r**2) for p in self.pieces(x, jacobian=False)))

    def normal_equations(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Cost and, in node order, ``J^T J`` as blocks D (K, b, b), U (K-1, b, b) and ``J^T r`` (K, b)."""
        return accumulate(self.pieces(x), self.K, self.b)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`cost`: ``2 J^T r``, in the order of ``x``."""
        return 2.0 * self.from_nodes(self.normal_equations(x)[3])

    def to_nodes(self, x: np.ndarray) -> np.ndarray:
        """(K, b) node-ordered view of a vector in the order of ``x``: node k's poses, then its object."""
        x = np.asarray(x)
        return np.hstack([x[:self.n_pose].reshape(self.K, 3 * self.N), x[self.n_pose:].reshape(self.K, 3)])

    def from_nodes(self, z: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_nodes`."""
        z = np.asarray(z)
        return np.concatenate([z[:, :3 * self.N].ravel(), z[:, 3 * self.N:].ravel()])

    def node_order(self) -> np.ndarray:
        """Permutation ``p`` with ``x[p]`` the node-ordered vector (``to_nodes(x).ravel()``)."""
        return self.to_nodes(np.arange(self.n)).ravel()

    # ------------------------------------------------------------------ helpers

    def dead_reckoning(self) -> np.ndarray:
        """Start point: poses by composing odometry from the prior; object from observations.

        Over an interval with no odometry (a communication gap) dead reckoning cannot move the
        robot, which then restarts far from its true pose and costs LM tens of iterations. So
        at the first node after a gap where the robot sees two or more landmarks, its pose is
        re-anchored by fitting the seen landmarks to the map (:func:`pose_from_landmarks`): the
        poses dead-reckoned since the gap are moved rigidly onto that fit and the gap's nodes
        interpolated. Only the start point changes, not the problem.
        """
        N, K, f = self.N, self.K, self.factors
        poses = np.zeros((K, N, 3))
        poses[0] = f.pose0
        inc = np.zeros((K, N, 3))
        g_n, g_k, D = self.dead_reckoning_increments
        inc[g_k, g_n] = D
        for k in range(1, K):
            p = poses[k - 1]
            c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
            poses[k, :, 0] = p[:, 0] + c * inc[k, :, 0] - s * inc[k, :, 1]
            poses[k, :, 1] = p[:, 1] + s * inc[k, :, 0] + c * inc[k, :, 1]
            poses[k, :, 2] = wrap_angle(p[:, 2] + inc[k, :, 2])
        for n in range(N):
            self._reanchor_after_gaps(poses[:, n], n)
        obj = np.full((K, 3), np.nan)
        obj[0] = f.target0
        tn, tk, tz = f.tg_n, f.tg_k, f.tg_z
        first = np.unique(tk[::-1], return_index=True)[1]      # reversed: keep the first row per node
        rows = len(tk) - 1 - first
        for k, n, z in zip(tk[rows], tn[rows], tz[rows]):
            x, y, th = poses[k, n]
            c, s = np.cos(th), np.sin(th)
            obj[k] = (x + c * z[0] - s * z[1], y + s * z[0] + c * z[1], z[2])
        for k in range(1, K):                                   # unseen nodes keep the last value
            if np.isnan(obj[k, 0]):
                obj[k] = obj[k - 1]
        return self.pack(poses, obj)

    def _reanchor_after_gaps(self, track: np.ndarray, n: int) -> None:
        """Re-anchor robot ``n``'s dead-reckoned ``track`` (K, 3) after each odometry gap, in place."""
        f = self.factors
        missing = ~self.odometry_present[n]
        mine = f.lm_n == n
        k = 1
        while k < self.K:
            if not missing[k]:
                k += 1
                continue
            gap_start = k - 1                                   # the last pose before the gap
            while k < self.K and missing[k]:
                k += 1
            anchor = next((j for j in range(k - 1, self.K) if np.count_nonzero(mine & (f.lm_k == j)) >= 2), None)
            if anchor is None:
                return
            rows = mine & (f.lm_k == anchor)
            fit = pose_from_landmarks(f.lm_xy[rows], f.lm_z[rows])
            # The rigid motion taking the dead-reckoned anchor pose onto the fit, applied to every
            # pose dead-reckoned after the gap (their relative motion is right).
            dth = wrap_angle(fit[2] - track[anchor, 2])
            c, s = np.cos(dth), np.sin(dth)
            rel = track[k - 1:, :2] - track[anchor, :2]
            track[k - 1:, 0] = fit[0] + c * rel[:, 0] - s * rel[:, 1]
            track[k - 1:, 1] = fit[1] + s * rel[:, 0] + c * rel[:, 1]
            track[k - 1:, 2] = wrap_angle(track[k - 1:, 2] + dth)
            # Across the gap, move linearly from the last pose before it to the first after it.
            a, b = track[gap_start], track[k - 1]
            w = (self.nodes[gap_start + 1:k - 1] - self.nodes[gap_start]) / (self.nodes[k - 1] - self.nodes[gap_start])
            track[gap_start + 1:k - 1, :2] = a[:2] + w[:, None] * (b[:2] - a[:2])
            track[gap_start + 1:k - 1, 2] = wrap_angle(a[2] + w * wrap_angle(b[2] - a[2]))
            k = anchor + 1

    def pack(self, poses: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """x from poses (K, N, 3) and object positions (K, 3): their C-order flattenings, concatenated."""
        return np.concatenate([np.asarray(poses, dtype=float).reshape(-1), np.asarray(obj, dtype=float).reshape(-1)])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses (K, N, 3) and object positions (K, 3) from x."""
        poses = np.asarray(x[:self.n_pose]).reshape(self.K, self.N, 3)
        obj = np.asarray(x[self.n_pose:]).reshape(self.K, 3)
        return poses, obj

    # ------------------------------------------------------------------ solve

    def damped_step(self, D: np.ndarray, U: np.ndarray, g: np.ndarray, lam: float) -> np.ndarray | None:
        """``dx = -(J^T J + lam (diag J^T J + 1e-9)) ^-1 J^T r`` in the order of x; ``None`` if singular."""
        Dd = D.copy()
        i = np.arange(self.b)
        Dd[:, i, i] += lam * (D[:, i, i] + 1e-9)
        try:
            return -self.from_nodes(solve_block_tridiagonal(Dd, U, g))
        except np.linalg.LinAlgError:
            return None

    def solve(self, x0: np.ndarray | None = None, progress: bool = False) -> dict:
        """Levenberg-Marquardt from ``x0`` (dead reckoning by default).

        A step is accepted if it lowers the cost (then lambda /= 3), else lambda *= 5; stop after
        ``max_iterations``, when an accepted step lowers the cost by less than ``tolerance``
        relatively, or when lambda exceeds 1e12.
        """
        x = self.dead_reckoning() if x0 is None else np.asarray(x0, dtype=float).copy()
        lam = 1e-4
        t = time.perf_counter()
        cost, D, U, g = self.normal_equations(x)
        seconds = {"linearise": time.perf_counter() - t, "linear_solve": 0.0, "cost_eval": 0.0}
        history = [cost]
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=self.settings.max_iterations, file=sys.stderr, desc="mmgo", unit="it", mininterval=0.5)
        it = 0
        try:
            while it < self.settings.max_iterations:
                it += 1
                t = time.perf_counter()
                step = self.damped_step(D, U, g, lam)
                seconds["linear_solve"] += time.perf_counter() - t
                t = time.perf_counter()
                new = self.cost(x + step) if step is not None else np.inf
                seconds["cost_eval"] += time.perf_counter() - t
                if bar is not None:
                    bar.update(1)
                if new < cost:
                    x = x + step
                    rel = (cost - new) / max(cost, 1e-300)
                    cost = new
                    history.append(cost)
                    lam = max(lam / 3.0, 1e-12)
                    t = time.perf_counter()
                    _, D, U, g = self.normal_equations(x)
                    seconds["linearise"] += time.perf_counter() - t
                    if rel < self.settings.tolerance:
                        break
                else:
                    lam *= 5.0
                    if lam > 1e12:
                        break
        finally:
            if bar is not None:
                bar.close()
        x[2:self.n_pose:3] = wrap_angle(x[2:self.n_pose:3])
        grad = 2.0 * g.ravel()
        return {"x": x, "cost": cost, "iterations": it, "gradient_norm": float(np.linalg.norm(grad)),
                "gradient_max": float(np.max(np.abs(grad))) if len(grad) else 0.0, "cost_history": history,
                "seconds": seconds}


def _interpolate(nodes: np.ndarray, values: np.ndarray, t: np.ndarray, angle: bool = False) -> np.ndarray:
    if angle:
        return wrap_angle(np.interp(t, nodes, np.unwrap(values)))
    return np.interp(t, nodes, values)


def run_mmgo(ds: Dataset, settings: MMGOSettings, *, progress: bool = False):
    """Solve MMG-O on ``ds`` and return estimates at every time stamp (a runner ``RunResult``)."""
    from occtrack.pfuclt.runner import RunResult

    start = time.perf_counter()
    problem = MMGOProblem(ds, settings)
    build = time.perf_counter() - start
    sol = problem.solve(progress=progress)
    total = time.perf_counter() - start
    poses, obj = problem.unpack(sol["x"])
    t = problem.times
    T, N = len(t), problem.N
    robots = np.empty((T, N, 3))
    for n in range(N):
        for j in range(3):
            robots[:, n, j] = _interpolate(problem.nodes, poses[:, n, j], t, angle=(j == 2))
    target = np.column_stack([_interpolate(problem.nodes, obj[:, j], t) for j in range(3)])
    updated = np.isin(t, problem.nodes)
    info = {"solve_seconds": total, "build_seconds": build, "lm_iterations": sol["iterations"],
            "cost": sol["cost"], "gradient_norm": sol["gradient_norm"], "variables": problem.n,
            "residuals": problem.m, "nodes": problem.K, "stride": settings.stride,
            **{f"{k}_seconds": v for k, v in sol["seconds"].items()}}
    return RunResult(tuple(ds.meta.robots), t, robots, target, updated, np.full(T, total / max(T, 1)), info)
