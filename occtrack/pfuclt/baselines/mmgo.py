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

CasADi builds the residual vector from mapped per-factor functions and differentiates it; each
iteration solves ``(J^T J + lambda diag(J^T J)) dx = -J^T r`` with CasADi's sparse LU. The start
point is dead reckoning from the prior, with the object placed by the first observation each
node has. Estimates at the other time stamps are interpolated linearly between nodes. The
summary reports the whole solve time (offline: there is no per-iteration time; ``seconds`` per
time stamp is the solve time spread evenly) and the final gradient norm.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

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


class MMGOProblem:
    """The least-squares problem of one dataset: residuals, Jacobian, start point, unpacking."""

    def __init__(self, ds: Dataset, settings: MMGOSettings):
        import casadi as ca

        from occtrack.pfuclt.runner import start_time, step_times

        self.settings = s = settings
        meta = ds.meta
        ids = np.asarray(meta.robots)
        N = self.N = len(ids)
        index = {int(r): n for n, r in enumerate(ids)}
        self.times = step_times(ds)
        obs_t = np.unique(np.concatenate([ds.landmark_obs["t"], ds.target_obs["t"]]))[::s.stride]
        t0 = start_time(ds)
        last = [self.times[-1]] if len(self.times) else []
        nodes = self.nodes = np.unique(np.concatenate([[t0], obs_t, last]))
        K = self.K = len(nodes)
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
        on = np.asarray([index[int(r)] for r in od["robot"]], dtype=np.int64)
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
        dt_miss = nodes[miss_k] - nodes[miss_k - 1]
        miss_std = np.column_stack([s.robot_max_speed * dt_miss, s.robot_max_speed * dt_miss,
                                    s.robot_max_turn_rate * dt_miss]) + s.min_odometry_std
        odo_n = np.concatenate([g_n, miss_n])
        odo_k = np.concatenate([g_k, miss_k])
        odo_D = np.vstack([D, np.zeros((len(miss_n), 3))])
        odo_W = np.concatenate([_whiten(C), np.stack([np.diag(1.0 / v) for v in miss_std]) if len(miss_n)
                                else np.zeros((0, 3, 3))])

        def at_nodes(t):
            k = np.searchsorted(nodes, t)
            k = np.minimum(k, K - 1)
            return k, np.abs(nodes[k] - t) <= 1e-9

        lo = ds.landmark_obs
        lk, lm_ok = at_nodes(lo["t"])
        ln = np.asarray([index[int(r)] for r in lo["robot"]], dtype=np.int64)[lm_ok]
        lk = lk[lm_ok]
        lm = ds.landmark_xy()
        l_xy = np.asarray([lm[int(i)] for i in lo["landmark"][lm_ok]], dtype=float).reshape(-1, 2)
        l_z = np.column_stack([lo["x"], lo["y"]])[lm_ok]
        l_cov = np.zeros((len(ln), 2, 2))
        l_cov[:, 0, 0], l_cov[:, 1, 1] = lo["var_x"][lm_ok], lo["var_y"][lm_ok]
        l_cov[:, 0, 1] = l_cov[:, 1, 0] = lo["cov_xy"][lm_ok]
        to = ds.target_obs
        tk, tg_ok = at_nodes(to["t"])
        tn = np.asarray([index[int(r)] for r in to["robot"]], dtype=np.int64)[tg_ok]
        tk = tk[tg_ok]
        t_z = np.column_stack([to["x"], to["y"], to["z"]])[tg_ok]
        t_w = 1.0 / np.sqrt(np.column_stack([to["var_x"], to["var_y"], to["var_z"]])[tg_ok])
        self.observations = (ln, lk, l_xy, l_z, tn, tk, t_z)

        accel = meta.target_accel_std if s.accel_std is None else float(s.accel_std)
        dt_it = float(np.median(np.diff(self.times))) if len(self.times) > 1 else 1.0
        rw_var = np.maximum(np.diff(nodes) / dt_it, 1.0) * (0.5 * accel * dt_it**2) ** 2
        rw_w = 1.0 / np.sqrt(rw_var)

        # ---------------------------------------------------------------- CasADi residuals
        x = ca.MX.sym("x", self.n)
        P = ca.reshape(x[:self.n_pose], 3, N * K)          # column k*N + n
        O = ca.reshape(x[self.n_pose:], 3, K)              # column k
        a, b, dd = ca.SX.sym("a", 3), ca.SX.sym("b", 3), ca.SX.sym("d", 3)
        W3 = ca.SX.sym("W", 3, 3)
        c, sn = ca.cos(a[2]), ca.sin(a[2])
        rel = ca.vertcat(c * (b[0] - a[0]) + sn * (b[1] - a[1]) - dd[0],
                         -sn * (b[0] - a[0]) + c * (b[1] - a[1]) - dd[1],
                         ca.atan2(ca.sin(b[2] - a[2] - dd[2]), ca.cos(b[2] - a[2] - dd[2])))
        f_odo = ca.Function("odo", [a, b, dd, ca.vec(W3)], [ca.mtimes(W3, rel)])
        l2, z2, W2 = ca.SX.sym("l", 2), ca.SX.sym("z", 2), ca.SX.sym("W", 2, 2)
        e_lm = z2 - ca.vertcat(c * (l2[0] - a[0]) + sn * (l2[1] - a[1]), -sn * (l2[0] - a[0]) + c * (l2[1] - a[1]))
        f_lm = ca.Function("lm", [a, l2, z2, ca.vec(W2)], [ca.mtimes(W2, e_lm)])
        o3, z3, w3 = ca.SX.sym("o", 3), ca.SX.sym("z", 3), ca.SX.sym("w", 3)
        e_tg = z3 - ca.vertcat(c * (o3[0] - a[0]) + sn * (o3[1] - a[1]),
                               -sn * (o3[0] - a[0]) + c * (o3[1] - a[1]), o3[2])
        f_tg = ca.Function("tg", [a, o3, z3, w3], [w3 * e_tg])

        def cols(n, k):
            return (np.asarray(k) * N + np.asarray(n)).tolist()

        def flat(W):
            # ca.vec is column-major: pass W^T row-major = W column-major.
            return ca.DM(W.transpose(0, 2, 1).reshape(len(W), -1).T) if len(W) else None

        parts = []
        if len(odo_n):
            parts.append(ca.vec(f_odo.map(len(odo_n))(P[:, cols(odo_n, odo_k - 1)], P[:, cols(odo_n, odo_k)],
                                                      ca.DM(odo_D.T), flat(odo_W))))
        if len(ln):
            parts.append(ca.vec(f_lm.map(len(ln))(P[:, cols(ln, lk)], ca.DM(l_xy.T), ca.DM(l_z.T),
                                                  flat(_whiten(l_cov)))))
        if len(tn):
            parts.append(ca.vec(f_tg.map(len(tn))(P[:, cols(tn, tk)], O[:, tk.tolist()], ca.DM(t_z.T),
                                                  ca.DM(t_w.T))))
        if K > 1:
            parts.append(ca.vec((O[:, 1:] - O[:, :-1]) * ca.repmat(ca.DM(rw_w).T, 3, 1)))
        pose0 = np.asarray([meta.initial_poses[int(r)] for r in ids], dtype=float)
        pstd = np.asarray(meta.initial_pose_std, dtype=float)
        prior_p = (P[:, :N] - ca.DM(pose0.T)) / ca.repmat(ca.DM(pstd), 1, N)
        prior_p[2, :] = ca.atan2(ca.sin(prior_p[2, :] * pstd[2]), ca.cos(prior_p[2, :] * pstd[2])) / pstd[2]
        parts.append(ca.vec(prior_p))
        parts.append((O[:, 0] - ca.DM(meta.initial_target)) / ca.DM(meta.initial_target_std))
        r = ca.vertcat(*parts)
        J = ca.jacobian(r, x)
        self.m = r.shape[0]
        self._cost = ca.Function("cost", [x], [ca.sumsqr(r)])
        self._linear = ca.Function("linear", [x], [ca.sumsqr(r), ca.mtimes(J.T, J), ca.mtimes(J.T, r)])
        self._pose0 = pose0
        self._obs_init = (tn, tk, t_z)
        self._initial_target = np.asarray(meta.initial_target, dtype=float)

    # ------------------------------------------------------------------ helpers

    def cost(self, x: np.ndarray) -> float:
        """Sum of squared whitened residuals (twice the negative log posterior, up to a constant)."""
        return float(self._cost(x))

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`cost`: ``2 J^T r``."""
        return 2.0 * np.asarray(self._linear(x)[2]).ravel()

    def dead_reckoning(self) -> np.ndarray:
        """Start point: poses by composing odometry from the prior; object from observations."""
        N, K = self.N, self.K
        poses = np.zeros((K, N, 3))
        poses[0] = self._pose0
        inc = np.zeros((K, N, 3))
        g_n, g_k, D = self.dead_reckoning_increments
        inc[g_k, g_n] = D
        for k in range(1, K):
            p = poses[k - 1]
            c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
            poses[k, :, 0] = p[:, 0] + c * inc[k, :, 0] - s * inc[k, :, 1]
            poses[k, :, 1] = p[:, 1] + s * inc[k, :, 0] + c * inc[k, :, 1]
            poses[k, :, 2] = wrap_angle(p[:, 2] + inc[k, :, 2])
        obj = np.full((K, 3), np.nan)
        obj[0] = self._initial_target
        tn, tk, tz = self._obs_init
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

    def pack(self, poses: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """x from poses (K, N, 3) and object positions (K, 3).

        CasADi's reshape is column-major, so column ``k*N + n`` of the (3, N K) pose matrix is
        ``x[3 (k N + n) : 3 (k N + n) + 3]``: the C-order flattening of (K, N, 3).
        """
        return np.concatenate([np.asarray(poses, dtype=float).reshape(-1), np.asarray(obj, dtype=float).reshape(-1)])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses (K, N, 3) and object positions (K, 3) from x (CasADi reshape is column-major)."""
        poses = np.asarray(x[:self.n_pose]).reshape(self.K * self.N, 3).reshape(self.K, self.N, 3)
        obj = np.asarray(x[self.n_pose:]).reshape(self.K, 3)
        return poses, obj

    # ------------------------------------------------------------------ solve

    def solve(self, x0: np.ndarray | None = None, progress: bool = False) -> dict:
        """Levenberg-Marquardt from ``x0`` (dead reckoning by default)."""
        import casadi as ca

        x = self.dead_reckoning() if x0 is None else np.asarray(x0, dtype=float).copy()
        lam = 1e-4
        cost, A, g = self._linear(x)
        cost = float(cost)
        history = [cost]
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=self.settings.max_iterations, file=sys.stderr, desc="mmgo", unit="it", mininterval=0.5)
        it = 0
        try:
            while it < self.settings.max_iterations:
                it += 1
                diag = ca.DM(ca.Sparsity.diag(self.n), np.asarray(ca.diag(A)).ravel() + 1e-9)
                step = -np.asarray(ca.solve(A + lam * diag, g, "csparse")).ravel()
                new = float(self._cost(x + step))
                if bar is not None:
                    bar.update(1)
                if new < cost:
                    x = x + step
                    rel = (cost - new) / max(cost, 1e-300)
                    cost = new
                    history.append(cost)
                    lam = max(lam / 3.0, 1e-12)
                    cost_, A, g = self._linear(x)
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
        grad = 2.0 * np.asarray(g).ravel()
        return {"x": x, "cost": cost, "iterations": it, "gradient_norm": float(np.linalg.norm(grad)),
                "gradient_max": float(np.max(np.abs(grad))) if len(grad) else 0.0, "cost_history": history}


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
            "residuals": problem.m, "nodes": problem.K, "stride": settings.stride}
    return RunResult(tuple(ds.meta.robots), t, robots, target, updated, np.full(T, total / max(T, 1)), info)
