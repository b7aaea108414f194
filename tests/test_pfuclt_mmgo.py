"""MMG-O baseline: odometry composition, accuracy against dead reckoning, first-order optimality."""

import numpy as np
import pytest

from occtrack.pfuclt.baselines.mmgo import MMGOProblem, MMGOSettings, compose_intervals, run_mmgo
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import robot_errors, target_errors


@pytest.fixture(scope="module")
def solved():
    # 3 robots, 15 s, landmarks within 3 m: dead reckoning drifts, landmarks and the object correct it.
    ds = generate(GeneratorSettings(robots=3, duration=15.0, landmark_range=3.0, target_range=4.0),
                  np.random.default_rng(31))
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
    assert np.median(mm) < 0.03                 # smoothing over the whole trajectory: cm level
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
    assert res.robots.shape == (len(problem.times), 3, 3) and res.target.shape == (len(problem.times), 3)
    assert res.info["nodes"] < problem.K
    errs = np.concatenate(list(robot_errors(ds, res.t, res.robots).values()))
    assert np.median(errs) < 0.05
    assert np.median(target_errors(ds, res.t, res.target)) < 0.15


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
    assert C[0][0, 0] > C[1][0, 0] > 0            # three compounded steps are less certain than two
