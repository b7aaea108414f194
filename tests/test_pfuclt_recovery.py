"""Paper VI-B: a teammate re-localises after a temporary communication or vision failure.

Each test also runs the same case with ``robot_recovery="none"`` (Algorithm 1 alone), which
stays lost: so the bound is not met by accident, and the tests fail if re-localisation breaks.
"""

import numpy as np
import pytest

from occtrack.pfuclt import relocalise
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.runner import Drop, apply_drops, run_method

BOUND_M = 0.10
"""Median 2-D error of the failed robot from ``SETTLE_S`` after its failure ends to the end."""
SETTLE_S = 6.0


def _errors(ds, drop, **options):
    res = run_method(apply_drops(ds, [drop]), "pfuclt", 0, particles=250, filter_options=options)
    tr = ds.truth_robots
    rows = tr["robot"] == drop.robot_id
    x = np.interp(res.t, tr["t"][rows], tr["x"][rows])
    y = np.interp(res.t, tr["t"][rows], tr["y"][rows])
    n = list(ds.meta.robots).index(drop.robot_id)
    return res.t, np.hypot(res.robots[:, n, 0] - x, res.robots[:, n, 1] - y)


@pytest.mark.parametrize("seed", [0, 3])
def test_temporary_comm_failure_relocalises(seed):
    ds = generate(GeneratorSettings(robots=4, duration=24.0), np.random.default_rng(seed))
    drop = Drop.parse("comm", "2:8-12")  # `estimate --drop-comm 2:8-12`, 4 s unheard
    t, err = _errors(ds, drop)
    late = t >= drop.t1 + SETTLE_S
    assert err[(t > drop.t1 - 0.5) & (t <= drop.t1)].mean() > 0.2  # it was lost when it came back
    assert np.median(err[late]) < BOUND_M
    assert err[late].max() < 0.2
    if seed == 0:
        t, err = _errors(ds, drop, robot_recovery="none")
        assert np.median(err[t >= drop.t1 + SETTLE_S]) > 0.3  # the defect this guards against


def test_temporary_vision_failure_relocalises():
    # Noisier odometry (rotation alphas x4 in std) so that 6 s of dead reckoning loses the robot.
    gs = GeneratorSettings(robots=4, duration=24.0, odometry_alphas=(0.06**2, 0.4**2, 0.5**2, 0.001**2))
    ds = generate(gs, np.random.default_rng(0))
    drop = Drop.parse("vision", "2:8-14")  # `estimate --drop-vision 2:8-14`
    t, err = _errors(ds, drop)
    late = t >= drop.t1 + SETTLE_S
    assert err[(t > drop.t1 - 0.5) & (t <= drop.t1)].mean() > 0.2
    assert np.median(err[late]) < BOUND_M
    t, err = _errors(ds, drop, robot_recovery="none")
    assert np.median(err[t >= drop.t1 + SETTLE_S]) > 0.3


def test_reset_poses_explain_the_observations():
    rng = np.random.default_rng(0)
    truth = np.array([1.0, -0.5, 0.7])
    lm = np.array([[3.0, 1.0], [-1.0, 2.0]])
    c, s = np.cos(truth[2]), np.sin(truth[2])
    z = (lm - truth[:2]) @ np.array([[c, -s], [s, c]])  # R^T (l - p), row-wise
    cov = np.tile([1e-4, 1e-4, 0.0], (2, 1))
    far = np.tile([-4.0, 3.0, -2.0], (100, 1))
    two = relocalise.reset_poses(far, lm, z, cov, 0.05, rng)
    assert np.abs(two - truth).max() < 0.05  # two landmarks fix the pose
    one = relocalise.reset_poses(far + [0, 0, 2.7], lm[:1], z[:1], cov[:1], 0.0, rng)
    np.testing.assert_allclose(one[:, 2], truth[2], atol=1e-12)  # own heading kept ...
    np.testing.assert_allclose(one[:, :2], np.tile(truth[:2], (100, 1)), atol=0.05)  # ... landmark placed


def test_suspects_and_the_reset_test():
    """A robot is suspect when half or more of its observations are far from its best
    sub-particle; it is reset only when poses drawn from its observations beat that sub-particle
    by the margin."""
    # Two sub-particles, three robots; observations 0 (robot 0), 1-2 (robot 1), 3-5 (robot 2).
    d2 = np.array([[2.0, 20.0, 4.0, 1.0, 2.0, 900.0], [3.0, 50.0, 60.0, 30.0, 40.0, 50.0]])
    observer = np.array([0, 1, 1, 2, 2, 2])
    logw = np.column_stack([-0.5 * d2[:, :1].sum(1), -0.5 * d2[:, 1:3].sum(1), [-3.0, -60.0]])  # row 0 best
    assert relocalise.suspect_robots(d2, logw, observer, 13.8).tolist() == [1]  # robot 2: one of three far
    assert relocalise.suspect_robots(d2, logw, observer, 21.0).tolist() == []
    assert relocalise.suspect_robots(d2, logw, observer, 1.5).tolist() == [0, 1, 2]
    assert relocalise.better_poses(np.array([-5.0, -0.5]), -3.0, 2.0)
    assert not relocalise.better_poses(np.array([-5.0, -1.5]), -3.0, 2.0)
    assert not relocalise.better_poses(np.zeros(0), -3.0, 2.0)
