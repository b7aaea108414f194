"""The authors' code variants, offered as options: each changes what it should and nothing else."""

import numpy as np
import pytest

from occtrack.pfuclt import filter as flt
from occtrack.pfuclt.dataset import DatasetMeta
from occtrack.pfuclt.likelihood import object_loglik_matrix, object_loglik_pairs
from occtrack.pfuclt.resample import keep_best_half, low_variance


def _two_robots_disagree():
    """Two robots at the origin; A sees the object at x = 0, B at x = 1. Objects at x = 0, 0.5, 1."""
    robots = np.zeros((3, 2, 3))
    obj = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])
    z = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    var = np.full((2, 3), 0.01)
    return robots, obj, np.array([0, 1]), z, var


def test_object_likelihood_product_vs_sum():
    robots, obj, idx, z, var = _two_robots_disagree()
    la = -0.5 * (obj[:, 0] - 0.0) ** 2 / 0.01  # robot A's log likelihood of each object sub-particle
    lb = -0.5 * (obj[:, 0] - 1.0) ** 2 / 0.01
    prod = object_loglik_matrix(robots, obj, idx, z, var, "product")
    summ = object_loglik_matrix(robots, obj, idx, z, var, "sum")
    np.testing.assert_allclose(prod, np.tile(la + lb, (3, 1)), atol=1e-9)
    np.testing.assert_allclose(summ, np.tile(np.log(np.exp(la) + np.exp(lb)), (3, 1)), atol=1e-9)
    assert prod[0].argmax() == 1  # Eq. 10: the compromise both robots accept
    assert summ[0].argmax() in (0, 2)  # sum: either robot alone suffices
    np.testing.assert_allclose(object_loglik_pairs(robots, obj, idx, z, var, "product"), la + lb, atol=1e-9)
    np.testing.assert_allclose(
        object_loglik_pairs(robots, obj, idx, z, var, "sum"), np.log(np.exp(la) + np.exp(lb)), atol=1e-9
    )
    one = object_loglik_matrix(robots, obj, idx[:1], z[:1], var[:1], "sum")  # one robot: no difference
    np.testing.assert_allclose(one, object_loglik_matrix(robots, obj, idx[:1], z[:1], var[:1]), atol=1e-9)


def test_keep_best_half_keeps_the_best_rows():
    w = np.array([0.02, 0.5, 0.03, 0.3, 0.05, 0.1])
    rng = np.random.default_rng(0)
    idx = keep_best_half(w, rng)
    assert len(idx) == 6
    assert idx[:3].tolist() == [1, 3, 5]  # the heaviest half, once each, as they are
    # Low-variance resampling can drop particle 5 (expected count 0.6); keep-best-half never does.
    drops = sum(5 not in low_variance(w, rng) for _ in range(200))
    assert drops > 50
    # The other half is drawn multinomially over the whole set: frequencies follow w.
    counts = np.bincount(np.concatenate([keep_best_half(w, rng)[3:] for _ in range(4000)]), minlength=6)
    np.testing.assert_allclose(counts / counts.sum(), w, atol=0.02)


def _meta():
    ids = (1, 2)
    return DatasetMeta(
        robots=ids,
        field=(-6, 6, -4.5, 4.5),
        odometry_noise={r: (0.01,) * 4 for r in ids},
        initial_poses={1: (0.0, 0.0, 0.0), 2: (1.0, 0.0, 0.0)},
        initial_pose_std=(0.3, 0.3, 0.02),
        initial_object=(0.0, 2.0, 0.2),
        initial_object_std=(0.05, 0.05, 0.05),
        object_accel_std=0.0,
    )


def _lm(robot, z, t, var=0.01):
    return flt.StepInput(
        t=t,
        landmark_observer=np.array([robot]),
        landmark_id=np.array([0]),
        landmark_z=np.array([z]),
        landmark_cov=np.array([[var, var, 0.0]]),
    )


@pytest.mark.parametrize("reuse", [False, True])
def test_reuse_messages(reuse):
    settings = flt.FilterSettings(particles=300, reuse_messages=reuse, robot_recovery="none")
    pf = flt.PFUCLT(_meta(), {0: (3.0, 0.0)}, settings, np.random.default_rng(1))
    pf.step(_lm(1, (2.0, 0.0), 0.06))  # robot 2 (index 1) sees the landmark once
    spread = pf.robots[:, 1, 0].std()
    for k in range(2, 8):  # then only robot 1 is heard from (vaguely)
        pf.step(_lm(0, (3.0, 0.0), 0.06 * k, var=100.0))
    later = pf.robots[:, 1, 0].std()
    if reuse:  # robot 2's one message is used at every iteration: its cloud keeps shrinking
        assert later < 0.5 * spread
    else:  # robot 2 is only resampled, with neutral weights
        assert later > 0.7 * spread
    if reuse:  # a message that arrives with nothing seen (odometry only) replaces the buffered one
        assert pf._messages.fill(_lm(0, (3.0, 0.0), 0.63)).landmark_observer.tolist() == [0, 1]
        pf.step(flt.StepInput(t=0.6, odometry=[(1, np.zeros(3))]))
        assert pf._messages.fill(_lm(0, (3.0, 0.0), 0.66)).landmark_observer.tolist() == [0]


def test_variant_settings_are_checked():
    with pytest.raises(ValueError, match="object likelihood"):
        flt.FilterSettings(object_likelihood="mean")
    with pytest.raises(ValueError, match="resampling"):
        flt.FilterSettings(resampling="best")
    with pytest.raises(ValueError, match="robot_recovery_fraction"):
        flt.FilterSettings(robot_recovery_fraction=2.0)
