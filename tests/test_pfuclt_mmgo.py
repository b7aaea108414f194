"""MMG-O baseline: odometry composition, accuracy against dead reckoning, first-order optimality,
and the analytic residuals / block-tridiagonal solve against an independent CasADi reference."""

import numpy as np
import pytest

from occtrack.pfuclt.baselines.mmgo import MMGOProblem, MMGOSettings, compose_intervals, pose_from_landmarks, run_mmgo
from occtrack.pfuclt.baselines.mmgo_linalg import block_tridiagonal_dense, solve_block_tridiagonal
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import object_errors, robot_errors
from occtrack.pfuclt.motion import wrap_angle
from occtrack.pfuclt.runner import Drop, apply_drops


@pytest.fixture(scope="module")
def solved():
    # 3 robots, 15 s, landmarks within 3 m: dead reckoning drifts, landmarks and the object correct it.
    ds = generate(
        GeneratorSettings(robots=3, duration=15.0, landmark_range=3.0, target_range=4.0), np.random.default_rng(31)
    )
    problem = MMGOProblem(ds, MMGOSettings())
    x0 = problem.dead_reckoning()
    sol = problem.solve(x0)
    return ds, problem, x0, sol


def _pose_errors(ds, problem, x):
    poses, _ = problem.unpack(x)
    truth = ds.truth_robots
    errs = []
    for n, rid in enumerate(ds.meta.robots):
        rows = truth["robot"] == rid
        tx = np.interp(problem.nodes, truth["t"][rows], truth["x"][rows])
        ty = np.interp(problem.nodes, truth["t"][rows], truth["y"][rows])
        errs.append(np.hypot(poses[:, n, 0] - tx, poses[:, n, 1] - ty))
    return np.concatenate(errs)


def test_mmgo_beats_dead_reckoning(solved):
    ds, problem, x0, sol = solved
    dr, mm = _pose_errors(ds, problem, x0), _pose_errors(ds, problem, sol["x"])
    assert np.median(mm) < 0.5 * np.median(dr)
    assert np.median(mm) < 0.03  # smoothing over the whole trajectory: cm level
    assert sol["cost"] < 0.5 * problem.cost(x0)


def test_mmgo_solution_is_first_order_optimal(solved):
    """At the solution the gradient vanishes (relative to the start) and it is a local minimum."""
    _, problem, x0, sol = solved
    x = sol["x"]
    g0 = np.linalg.norm(problem.gradient(x0))
    g = problem.gradient(x)
    assert np.linalg.norm(g) < 1e-6 * g0
    # Independent of the analytic gradient: central differences of the cost along random
    # directions are ~0, and the cost rises on both sides (curvature > 0).
    rng = np.random.default_rng(0)
    f = problem.cost(x)
    for _ in range(3):
        d = rng.normal(size=problem.n)
        d /= np.linalg.norm(d)
        h = 1e-4
        fp, fm = problem.cost(x + h * d), problem.cost(x - h * d)
        slope = (fp - fm) / (2 * h)
        assert abs(slope) < 1e-3 * np.sqrt(f)
        assert fp > f and fm > f


def test_run_mmgo_outputs_every_time_stamp(solved):
    ds, problem, _, _ = solved
    res = run_mmgo(ds, MMGOSettings(stride=3, max_iterations=20))
    assert res.robots.shape == (len(problem.times), 3, 3) and res.object_position.shape == (len(problem.times), 3)
    assert res.info["nodes"] < problem.K
    errs = np.concatenate(list(robot_errors(ds, res.t, res.robots).values()))
    assert np.median(errs) < 0.05
    assert np.median(object_errors(ds, res.t, res.object_position)) < 0.15
    for key in (
        "solve_seconds",
        "build_seconds",
        "lm_iterations",
        "cost",
        "gradient_norm",
        "variables",
        "residuals",
        "nodes",
        "stride",
    ):
        assert key in res.info


def test_compose_intervals_matches_sequential_composition():
    rng = np.random.default_rng(4)
    d = rng.normal(size=(7, 3)) * [0.1, 0.05, 0.3]
    group = np.array([0, 0, 0, 1, 1, 2, 2])
    cov = np.tile(np.eye(3) * 1e-4, (7, 1, 1))
    D, C = compose_intervals(group, d, cov, 3)
    for g in range(3):
        pose = np.zeros(3)
        for inc in d[group == g]:
            c, s = np.cos(pose[2]), np.sin(pose[2])
            pose = pose + [c * inc[0] - s * inc[1], s * inc[0] + c * inc[1], inc[2]]
        np.testing.assert_allclose(D[g], pose, atol=1e-12)
    # One increment: its own covariance; covariances are symmetric positive definite.
    np.testing.assert_allclose(C[0], C[0].T)
    assert np.all(np.linalg.eigvalsh(C) > 0)
    assert C[0][0, 0] > C[1][0, 0] > 0  # three compounded steps are less certain than two


# ------------------------------------------------------------------ CasADi reference
# The former implementation: the residual vector built symbolically in CasADi MX from the same
# factors, its sparse Jacobian, and Levenberg-Marquardt with CasADi's sparse LU on the
# poses-then-objects order. Independent of the analytic Jacobians and the block solve.


class CasadiReference:
    def __init__(self, problem: MMGOProblem):
        import casadi as ca

        f, N, K = problem.factors, problem.N, problem.K
        x = ca.MX.sym("x", problem.n)
        P = ca.reshape(x[: problem.n_pose], 3, N * K)  # column k*N + n
        objects = ca.reshape(x[problem.n_pose :], 3, K)  # column k
        a, b, dd = ca.SX.sym("a", 3), ca.SX.sym("b", 3), ca.SX.sym("d", 3)
        W3 = ca.SX.sym("W", 3, 3)
        c, sn = ca.cos(a[2]), ca.sin(a[2])
        rel = ca.vertcat(
            c * (b[0] - a[0]) + sn * (b[1] - a[1]) - dd[0],
            -sn * (b[0] - a[0]) + c * (b[1] - a[1]) - dd[1],
            ca.atan2(ca.sin(b[2] - a[2] - dd[2]), ca.cos(b[2] - a[2] - dd[2])),
        )
        f_odo = ca.Function("odo", [a, b, dd, ca.vec(W3)], [ca.mtimes(W3, rel)])
        l2, z2, W2 = ca.SX.sym("l", 2), ca.SX.sym("z", 2), ca.SX.sym("W", 2, 2)
        e_lm = z2 - ca.vertcat(c * (l2[0] - a[0]) + sn * (l2[1] - a[1]), -sn * (l2[0] - a[0]) + c * (l2[1] - a[1]))
        f_lm = ca.Function("lm", [a, l2, z2, ca.vec(W2)], [ca.mtimes(W2, e_lm)])
        o3, z3, w3 = ca.SX.sym("o", 3), ca.SX.sym("z", 3), ca.SX.sym("w", 3)
        e_tg = z3 - ca.vertcat(
            c * (o3[0] - a[0]) + sn * (o3[1] - a[1]), -sn * (o3[0] - a[0]) + c * (o3[1] - a[1]), o3[2]
        )
        f_tg = ca.Function("tg", [a, o3, z3, w3], [w3 * e_tg])

        def cols(n, k):
            return (np.asarray(k) * N + np.asarray(n)).tolist()

        def flat(W):
            return ca.DM(W.transpose(0, 2, 1).reshape(len(W), -1).T)  # ca.vec is column-major

        parts = []
        if len(f.odo_robot):
            parts.append(
                ca.vec(
                    f_odo.map(len(f.odo_robot))(
                        P[:, cols(f.odo_robot, f.odo_node - 1)],
                        P[:, cols(f.odo_robot, f.odo_node)],
                        ca.DM(f.odo_D.T),
                        flat(f.odo_W),
                    )
                )
            )
        if len(f.lm_observer):
            parts.append(
                ca.vec(
                    f_lm.map(len(f.lm_observer))(
                        P[:, cols(f.lm_observer, f.lm_node)], ca.DM(f.lm_xy.T), ca.DM(f.lm_z.T), flat(f.lm_W)
                    )
                )
            )
        if len(f.object_observer):
            parts.append(
                ca.vec(
                    f_tg.map(len(f.object_observer))(
                        P[:, cols(f.object_observer, f.object_node)],
                        objects[:, f.object_node.tolist()],
                        ca.DM(f.object_z.T),
                        ca.DM(f.object_w.T),
                    )
                )
            )
        if K > 1:
            parts.append(ca.vec((objects[:, 1:] - objects[:, :-1]) * ca.repmat(ca.DM(f.rw_w).T, 3, 1)))
        pstd = f.pose_std
        prior_p = (P[:, :N] - ca.DM(f.pose0.T)) / ca.repmat(ca.DM(pstd), 1, N)
        prior_p[2, :] = ca.atan2(ca.sin(prior_p[2, :] * pstd[2]), ca.cos(prior_p[2, :] * pstd[2])) / pstd[2]
        parts.append(ca.vec(prior_p))
        parts.append((objects[:, 0] - ca.DM(f.object0)) / ca.DM(f.object_std))
        r = ca.vertcat(*parts)
        J = ca.jacobian(r, x)
        self.m = r.shape[0]
        self.cost = ca.Function("cost", [x], [ca.sumsqr(r)])
        self.linear = ca.Function("linear", [x], [ca.sumsqr(r), ca.mtimes(J.T, J), ca.mtimes(J.T, r)])

    def solve(self, problem: MMGOProblem, x0: np.ndarray) -> dict:
        """The former Levenberg-Marquardt loop, verbatim but for the CasADi objects."""
        import casadi as ca

        x, lam, n = x0.copy(), 1e-4, problem.n
        cost, A, g = self.linear(x)
        cost = float(cost)
        it = 0
        while it < problem.settings.max_iterations:
            it += 1
            diag = ca.DM(ca.Sparsity.diag(n), np.asarray(ca.diag(A)).ravel() + 1e-9)
            step = -np.asarray(ca.solve(A + lam * diag, g, "csparse")).ravel()
            new = float(self.cost(x + step))
            if new < cost:
                x = x + step
                rel = (cost - new) / max(cost, 1e-300)
                cost = new
                lam = max(lam / 3.0, 1e-12)
                _, A, g = self.linear(x)
                if rel < problem.settings.tolerance:
                    break
            else:
                lam *= 5.0
                if lam > 1e12:
                    break
        x[2 : problem.n_pose : 3] = wrap_angle(x[2 : problem.n_pose : 3])
        return {"x": x, "cost": cost, "iterations": it}


def _small(stride=1, drop=False, seed=5):
    """3 robots, 8 s; with ``drop`` robot 2's data (odometry included) is missing over 3-5 s."""
    ds = generate(
        GeneratorSettings(robots=3, duration=8.0, landmark_range=3.0, target_range=4.0), np.random.default_rng(seed)
    )
    if drop:
        ds = apply_drops(ds, [Drop("comm", 2, 3.0, 5.0)])
    return MMGOProblem(ds, MMGOSettings(stride=stride))


CASES = {"stride1": {}, "stride2-missing-odometry": {"stride": 2, "drop": True}, "stride3": {"stride": 3, "seed": 6}}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    problem = _small(**CASES[request.param])
    return request.param, problem, CasadiReference(problem)


def test_missing_odometry_case_has_zero_motion_factors():
    problem = _small(**CASES["stride2-missing-odometry"])
    f = problem.factors
    composed = len(problem.dead_reckoning_increments[0])
    assert len(f.odo_robot) > composed  # the zero-motion factors come after
    assert np.all(f.odo_D[composed:] == 0) and np.all(f.odo_robot[composed:] == 1)


def test_pose_from_landmarks_recovers_an_exact_pose():
    rng = np.random.default_rng(12)
    for _ in range(20):
        pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)])
        world = rng.uniform(-6, 6, (int(rng.integers(2, 6)), 2))
        c, s = np.cos(pose[2]), np.sin(pose[2])
        observed = (world - pose[:2]) @ np.array([[c, -s], [s, c]])  # R^T (l - p), row-wise
        fit = pose_from_landmarks(world, observed)
        np.testing.assert_allclose(fit[:2], pose[:2], atol=1e-9)
        assert abs(wrap_angle(fit[2] - pose[2])) < 1e-9


def test_start_point_is_reanchored_after_an_odometry_gap():
    """Robot 2 loses 6 s of data: plain dead reckoning restarts it where it stopped; the start
    point re-anchors it on its landmarks after the gap, and LM then needs fewer iterations."""
    ds = generate(
        GeneratorSettings(robots=3, duration=12.0, landmark_range=3.0, target_range=4.0), np.random.default_rng(5)
    )
    problem = MMGOProblem(apply_drops(ds, [Drop("comm", 2, 3.0, 9.0)]), MMGOSettings())
    x0 = problem.dead_reckoning()
    errors = _pose_errors(ds, problem, x0).reshape(3, problem.K)[1]
    after = np.flatnonzero(problem.nodes > 9.0)[:5]
    poses, obj = (a.copy() for a in problem.unpack(x0))
    # Plain dead reckoning of robot 2: odometry composed across the gap with no motion in it.
    g_n, g_k, D = problem.dead_reckoning_increments
    inc = np.zeros((problem.K, 3))
    inc[g_k[g_n == 1]] = D[g_n == 1]
    track = np.zeros((problem.K, 3))
    track[0] = problem.factors.pose0[1]
    for k in range(1, problem.K):
        c, s = np.cos(track[k - 1, 2]), np.sin(track[k - 1, 2])
        track[k] = track[k - 1] + [c * inc[k, 0] - s * inc[k, 1], s * inc[k, 0] + c * inc[k, 1], inc[k, 2]]
    poses[:, 1] = track
    plain_errors = _pose_errors(ds, problem, problem.pack(poses, obj)).reshape(3, problem.K)[1]
    assert np.median(errors[after]) < 0.5 * np.median(plain_errors[after]), (errors[after], plain_errors[after])
    reanchored, unanchored = problem.solve(x0), problem.solve(problem.pack(poses, obj))
    assert reanchored["cost"] <= unanchored["cost"] * (1 + 1e-6)
    assert reanchored["iterations"] <= unanchored["iterations"]


def _dense(M):
    import casadi as ca

    return ca.densify(M).full()


def _random_points(problem, seed):
    """Dead reckoning plus noise at three scales, the largest wrapping headings across +-pi."""
    rng = np.random.default_rng(seed)
    x0 = problem.dead_reckoning()
    return [x0 + scale * rng.normal(size=problem.n) for scale in (0.0, 0.05, 2.0)]


def test_cost_matches_casadi(case):
    _, problem, ref = case
    assert problem.m == ref.m
    for x in _random_points(problem, 1):
        assert problem.cost(x) == pytest.approx(float(ref.cost(x)), rel=1e-9)


def test_gradient_and_normal_matrix_match_casadi(case):
    """J^T r and J^T J: analytic blocks in node order against CasADi's sparse Jacobian."""
    _, problem, ref = case
    perm = problem.node_order()
    for x in _random_points(problem, 2):
        cost, D, U, g = problem.normal_equations(x)
        c_ref, A_ref, g_ref = ref.linear(x)
        A_ref = _dense(A_ref)[np.ix_(perm, perm)]
        g_ref = np.asarray(g_ref).ravel()
        assert cost == pytest.approx(float(c_ref), rel=1e-9)
        np.testing.assert_allclose(g.ravel(), g_ref[perm], rtol=1e-9, atol=1e-9 * np.max(np.abs(g_ref)))
        A = block_tridiagonal_dense(D, U)  # zero outside the block tridiagonal
        np.testing.assert_allclose(A, A_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(A_ref)))
        np.testing.assert_allclose(
            problem.gradient(x), 2 * np.asarray(ref.linear(x)[2]).ravel(), rtol=1e-9, atol=1e-9 * np.max(np.abs(g_ref))
        )


@pytest.mark.parametrize("K,b", [(1, 4), (2, 3), (7, 5), (16, 6), (33, 15)])
def test_block_tridiagonal_solve_matches_dense(K, b):
    """A = B^T B with B block bidiagonal (as J in node order) is SPD block tridiagonal."""
    rng = np.random.default_rng(K * 100 + b)
    Bd, Bo = rng.normal(size=(K, b, b)), rng.normal(size=(max(K - 1, 0), b, b))
    D = Bd.transpose(0, 2, 1) @ Bd + 1e-2 * np.eye(b)
    D[1:] += Bo.transpose(0, 2, 1) @ Bo
    U = Bd[:-1].transpose(0, 2, 1) @ Bo
    g = rng.normal(size=(K, b))
    x = solve_block_tridiagonal(D, U, g)
    A = block_tridiagonal_dense(D, U)
    np.testing.assert_allclose(x.ravel(), np.linalg.solve(A, g.ravel()), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(A @ x.ravel(), g.ravel(), atol=1e-9)


def test_lm_solution_matches_casadi(case):
    """Same start, same LM logic: the same minimum (cost to 1e-6 relative, estimates to ~1e-6 m)."""
    _, problem, ref = case
    x0 = problem.dead_reckoning()
    new, old = problem.solve(x0), ref.solve(problem, x0)
    assert new["cost"] == pytest.approx(old["cost"], rel=1e-6)
    assert new["cost"] < 0.5 * problem.cost(x0)
    (pn, on), (po, oo) = problem.unpack(new["x"]), problem.unpack(old["x"])
    np.testing.assert_allclose(pn[..., :2], po[..., :2], atol=1e-6)
    np.testing.assert_allclose(on, oo, atol=1e-6)
    assert np.max(np.abs(wrap_angle(pn[..., 2] - po[..., 2]))) < 1e-6
