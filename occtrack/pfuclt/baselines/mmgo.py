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
- **Object motion.** A position random walk (there is no velocity state). By default its std
  between nodes ``delta`` apart is ``object_speed x delta`` per axis: an object moving at about
  ``object_speed`` (1 m/s) covers that much. meta.json's ``target_accel_std`` is a physical
  acceleration, which a model without velocity cannot use. With ``accel_std`` given, the walk
  is the PFs' random-acceleration model: per filter iteration of length dt its std is
  ``1/2 sigma_a dt^2`` per axis, so between nodes the variance is ``(delta / dt) (1/2 sigma_a dt^2)^2``.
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

This module builds the problem from a dataset and runs it; the parts live beside it:
:mod:`~occtrack.pfuclt.baselines.mmgo_factors` (residuals and Jacobians of each factor kind),
:mod:`~occtrack.pfuclt.baselines.mmgo_start` (the start point),
:mod:`~occtrack.pfuclt.baselines.mmgo_solve` (Levenberg-Marquardt) and
:mod:`~occtrack.pfuclt.baselines.mmgo_linalg` (the block-tridiagonal normal equations).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.baselines.mmgo_factors import (
    Factors,
    compose_intervals,
    increment_covariance,
    landmark_piece,
    object_piece,
    odometry_piece,
    prior_pieces,
    random_walk_piece,
    whiten,
)
from occtrack.pfuclt.baselines.mmgo_linalg import Piece, accumulate, solve_block_tridiagonal
from occtrack.pfuclt.baselines.mmgo_solve import levenberg_marquardt
from occtrack.pfuclt.baselines.mmgo_start import dead_reckoning, pose_from_landmarks
from occtrack.pfuclt.choices import OdometryModel, parse_choice
from occtrack.pfuclt.dataset import Dataset
from occtrack.pfuclt.motion import team_alphas, wrap_angle
from occtrack.pfuclt.stepping import RunResult, start_time, step_times

__all__ = ["MMGOProblem", "MMGOSettings", "compose_intervals", "pose_from_landmarks", "run_mmgo"]


@dataclass(frozen=True)
class MMGOSettings:
    """MMG-O settings (SI units)."""

    stride: int = 1
    """Use every ``stride``-th observation time stamp as a node (1: all of them)."""
    max_iterations: int = 50
    """Levenberg-Marquardt iterations at most."""
    tolerance: float = 1e-10
    """Stop when the relative cost decrease of an accepted step falls below this."""
    odometry_model: OdometryModel = OdometryModel.VARIANCE
    odometry_alphas: tuple[float, float, float, float] | None = None
    accel_std: float | None = None
    """Object random-acceleration std, m/s^2, of the random walk; ``None``: ``object_speed``'s walk."""
    object_speed: float = 1.0
    """The object's typical speed, m/s: the random walk's std is this times the time between nodes."""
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
        object.__setattr__(self, "odometry_model", parse_choice(OdometryModel, self.odometry_model, "odometry model"))


def _index_of(keys, values, what: str = "robot") -> np.ndarray:
    """Index into ``keys`` of every entry of ``values`` (a vectorised dict lookup, e.g. robot id -> index)."""
    keys, values = np.asarray(keys), np.asarray(values)
    if not len(values):
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(keys)
    idx = order[np.minimum(np.searchsorted(keys[order], values), len(keys) - 1)]
    bad = keys[idx] != values
    if np.any(bad):
        raise KeyError(f"unknown {what} ids {sorted(set(values[bad].tolist()))}")
    return idx.astype(np.int64)


class MMGOProblem:
    """The least-squares problem of one dataset: residuals, normal equations, start point, unpacking.

    ``x`` is ordered all poses (K, N, 3) then all object positions (K, 3); the linear algebra
    works on the node order (node k's N poses then its object, blocks of ``b = 3N + 3``), in
    which ``J^T J`` is block tridiagonal (:mod:`occtrack.pfuclt.baselines.mmgo_linalg`).
    """

    def __init__(self, ds: Dataset, settings: MMGOSettings):
        self.settings = s = settings
        meta = ds.meta
        robot_ids = np.asarray(meta.robots)
        N = self.N = len(robot_ids)
        self.times = step_times(ds)
        obs_t = np.unique(np.concatenate([ds.landmark_obs["t"], ds.object_obs["t"]]))[:: s.stride]
        t0 = start_time(ds)
        last = [self.times[-1]] if len(self.times) else []
        nodes = self.nodes = np.unique(np.concatenate([[t0], obs_t, last]))
        K = self.K = len(nodes)
        self.b = 3 * N + 3
        self.n_pose = 3 * N * K
        self.n = self.n_pose + 3 * K
        alphas = team_alphas(meta, robot_ids, s.odometry_model, s.odometry_alphas)

        # Odometry: row at time t moves the robot into t, so it belongs to interval k with
        # nodes[k-1] < t <= nodes[k]; groups are (robot index, k).
        od = ds.odometry
        on = _index_of(robot_ids, od["robot"])
        ok = np.searchsorted(nodes, od["t"], "left")
        keep = (ok >= 1) & (ok < K)
        on, ok = on[keep], ok[keep]
        d = np.column_stack([od["dx"], od["dy"], od["dtheta"]])[keep]
        order = np.lexsort((od["t"][keep], ok, on))
        on, ok, d = on[order], ok[order], d[order]
        gid = on * K + ok
        uniq, group = np.unique(gid, return_inverse=True)
        cov = increment_covariance(d, alphas[on], s.odometry_model)
        D, C = compose_intervals(group, d, cov, len(uniq))
        C += np.eye(3) * s.min_odometry_std**2
        g_robot, g_node = uniq // K, uniq % K
        self.dead_reckoning_increments = (g_robot, g_node, D)
        """(robot index, node, composed increment) of every composed odometry factor."""
        # Intervals without any odometry row: a weak zero-motion factor (no singular system).
        have = np.zeros((N, K), dtype=bool)
        have[g_robot, g_node] = True
        have[:, 0] = True
        miss_robot, miss_node = np.nonzero(~have)
        self.odometry_present = have
        """(N, K) bool: the robot (by index) has odometry into the node."""
        dt_miss = nodes[miss_node] - nodes[miss_node - 1]
        miss_std = (
            np.column_stack([s.robot_max_speed * dt_miss, s.robot_max_speed * dt_miss, s.robot_max_turn_rate * dt_miss])
            + s.min_odometry_std
        )
        miss_W = np.zeros((len(miss_robot), 3, 3))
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
        oo = ds.object_obs
        object_k, object_ok = at_nodes(oo["t"])

        dt_it = float(np.median(np.diff(self.times))) if len(self.times) > 1 else 1.0
        if s.accel_std is None:
            rw_var = (s.object_speed * np.maximum(np.diff(nodes), dt_it)) ** 2
        else:
            rw_var = np.maximum(np.diff(nodes) / dt_it, 1.0) * (0.5 * float(s.accel_std) * dt_it**2) ** 2

        self.factors = Factors(
            odo_robot=np.concatenate([g_robot, miss_robot]).astype(np.int64),
            odo_node=np.concatenate([g_node, miss_node]).astype(np.int64),
            odo_D=np.vstack([D, np.zeros((len(miss_robot), 3))]),
            odo_W=np.concatenate([whiten(C), miss_W]),
            lm_observer=_index_of(robot_ids, lo["robot"][lm_ok]),
            lm_node=lk[lm_ok].astype(np.int64),
            lm_xy=np.column_stack(
                [np.asarray(ds.landmarks["x"], dtype=float)[lpos], np.asarray(ds.landmarks["y"], dtype=float)[lpos]]
            ).reshape(-1, 2),
            lm_z=np.column_stack([lo["x"], lo["y"]])[lm_ok],
            lm_W=whiten(l_cov),
            object_observer=_index_of(robot_ids, oo["robot"][object_ok]),
            object_node=object_k[object_ok].astype(np.int64),
            object_z=np.column_stack([oo["x"], oo["y"], oo["z"]])[object_ok],
            object_w=1.0 / np.sqrt(np.column_stack([oo["var_x"], oo["var_y"], oo["var_z"]])[object_ok]),
            rw_w=1.0 / np.sqrt(rw_var),
            pose0=np.asarray([meta.initial_poses[int(r)] for r in robot_ids], dtype=float),
            pose_std=np.asarray(meta.initial_pose_std, dtype=float),
            object0=np.asarray(meta.initial_object, dtype=float),
            object_std=np.asarray(meta.initial_object_std, dtype=float),
        )
        f = self.factors
        self.m = (
            3 * len(f.odo_robot) + 2 * len(f.lm_observer) + 3 * len(f.object_observer) + 3 * len(f.rw_w) + 3 * N + 3
        )

    # ------------------------------------------------------------------ residuals

    def pieces(self, x: np.ndarray, jacobian: bool = True) -> list[Piece]:
        """Whitened residuals of every factor at ``x``, with their Jacobian blocks if asked."""
        poses, object_positions = self.unpack(x)
        f, N = self.factors, self.N
        return [
            odometry_piece(f, poses, jacobian),
            landmark_piece(f, poses, jacobian),
            object_piece(f, poses, object_positions, N, jacobian),
            random_walk_piece(f, object_positions, N, jacobian),
            *prior_pieces(f, poses, object_positions, N, jacobian),
        ]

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
        return np.hstack([x[: self.n_pose].reshape(self.K, 3 * self.N), x[self.n_pose :].reshape(self.K, 3)])

    def from_nodes(self, z: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_nodes`."""
        z = np.asarray(z)
        return np.concatenate([z[:, : 3 * self.N].ravel(), z[:, 3 * self.N :].ravel()])

    def node_order(self) -> np.ndarray:
        """Permutation ``p`` with ``x[p]`` the node-ordered vector (``to_nodes(x).ravel()``)."""
        return self.to_nodes(np.arange(self.n)).ravel()

    # ------------------------------------------------------------------ start point and solve

    def dead_reckoning(self) -> np.ndarray:
        """The start point ``x`` (:mod:`~occtrack.pfuclt.baselines.mmgo_start`)."""
        return self.pack(
            *dead_reckoning(self.factors, self.dead_reckoning_increments, self.odometry_present, self.nodes)
        )

    def pack(self, poses: np.ndarray, object_positions: np.ndarray) -> np.ndarray:
        """x from poses (K, N, 3) and object positions (K, 3): their C-order flattenings, concatenated."""
        return np.concatenate(
            [np.asarray(poses, dtype=float).reshape(-1), np.asarray(object_positions, dtype=float).reshape(-1)]
        )

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses (K, N, 3) and object positions (K, 3) from x."""
        poses = np.asarray(x[: self.n_pose]).reshape(self.K, self.N, 3)
        object_positions = np.asarray(x[self.n_pose :]).reshape(self.K, 3)
        return poses, object_positions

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
        """Levenberg-Marquardt (:mod:`~occtrack.pfuclt.baselines.mmgo_solve`) from ``x0``
        (dead reckoning by default); the headings of the solution wrapped to [-pi, pi)."""
        x = self.dead_reckoning() if x0 is None else np.asarray(x0, dtype=float).copy()
        sol = levenberg_marquardt(self, x, self.settings.max_iterations, self.settings.tolerance, progress)
        x = sol["x"]
        x[2 : self.n_pose : 3] = wrap_angle(x[2 : self.n_pose : 3])
        return sol


def _interpolate(nodes: np.ndarray, values: np.ndarray, t: np.ndarray, angle: bool = False) -> np.ndarray:
    if angle:
        return wrap_angle(np.interp(t, nodes, np.unwrap(values)))
    return np.interp(t, nodes, values)


def run_mmgo(ds: Dataset, settings: MMGOSettings, *, progress: bool = False) -> RunResult:
    """Solve MMG-O on ``ds`` and return estimates at every time stamp, interpolated between nodes."""
    start = time.perf_counter()
    problem = MMGOProblem(ds, settings)
    build = time.perf_counter() - start
    sol = problem.solve(progress=progress)
    total = time.perf_counter() - start
    poses, object_positions = problem.unpack(sol["x"])
    t = problem.times
    T, N = len(t), problem.N
    robots = np.empty((T, N, 3))
    for n in range(N):
        for j in range(3):
            robots[:, n, j] = _interpolate(problem.nodes, poses[:, n, j], t, angle=(j == 2))
    object_position = np.column_stack([_interpolate(problem.nodes, object_positions[:, j], t) for j in range(3)])
    updated = np.isin(t, problem.nodes)
    info = {
        "solve_seconds": total,
        "build_seconds": build,
        "lm_iterations": sol["iterations"],
        "lm_stop": sol["stop"],
        "cost": sol["cost"],
        "gradient_norm": sol["gradient_norm"],
        "variables": problem.n,
        "residuals": problem.m,
        "nodes": problem.K,
        "stride": settings.stride,
        **{f"{k}_seconds": v for k, v in sol["seconds"].items()},
    }
    return RunResult(tuple(ds.meta.robots), t, robots, object_position, updated, np.full(T, total / max(T, 1)), info)
