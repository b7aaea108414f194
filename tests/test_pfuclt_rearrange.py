"""Sorting and swapping of sub-particles (Algorithm 1 lines 16-24) and the appendix proposition."""

import itertools
import math

import numpy as np
import pytest

from occtrack.pfuclt.likelihood import landmark_loglik, object_loglik_matrix, object_loglik_pairs
from occtrack.pfuclt.rearrange import greedy_swap, sort_descending
from occtrack.pfuclt.robust import OutlierModel


def _cloud(rng, M, N, spread=0.3):
    robots = np.column_stack([rng.normal(0, spread, (M * N, 2)), rng.uniform(-np.pi, np.pi, M * N)]).reshape(M, N, 3)
    robots[..., :2] += rng.uniform(-3, 3, (1, N, 2))
    obj = rng.normal([0.5, -0.2, 0.3], spread, (M, 3))
    return robots, obj


def _object_obs(rng, N, observers):
    z = np.column_stack([rng.uniform(-2, 2, (len(observers), 2)), rng.uniform(0.1, 0.8, len(observers))])
    var = rng.uniform(0.05, 0.3, (len(observers), 3))
    return np.asarray(observers), z, var


def _rows_as_set(a):
    a = np.asarray(a).reshape(len(a), -1)
    return a[np.lexsort(a.T[::-1])]


def test_sort_descending_orders_each_robot_and_keeps_pairs():
    rng = np.random.default_rng(1)
    robots, _ = _cloud(rng, 40, 3)
    logw = rng.normal(size=(40, 3))
    srt, slw, order = sort_descending(robots, logw)
    for n in range(3):
        assert np.all(np.diff(slw[:, n]) <= 0)
        # Each sub-particle keeps its own weight.
        np.testing.assert_array_equal(srt[:, n], robots[order[:, n], n])
        np.testing.assert_array_equal(slw[:, n], logw[order[:, n], n])
        np.testing.assert_array_equal(_rows_as_set(srt[:, n]), _rows_as_set(robots[:, n]))


def test_sort_is_stable_for_neutral_weights():
    rng = np.random.default_rng(2)
    robots, _ = _cloud(rng, 30, 2)
    srt, _, _ = sort_descending(robots, np.zeros((30, 2)))
    np.testing.assert_array_equal(srt, robots)


def test_swap_is_a_permutation_and_preserves_the_multiset():
    rng = np.random.default_rng(3)
    M, N = 60, 4
    robots, obj = _cloud(rng, M, N)
    idx, z, var = _object_obs(rng, N, [0, 2, 3])
    ll = object_loglik_matrix(robots, obj, idx, z, var)
    perm = greedy_swap(ll)
    assert sorted(perm.tolist()) == list(range(M))
    np.testing.assert_array_equal(_rows_as_set(obj[perm]), _rows_as_set(obj))


def test_filter_step_creates_and_destroys_no_sub_particle(monkeypatch):
    """A full PF-UCLT update with resampling disabled only permutes sub-particles."""
    from occtrack.pfuclt import filter as flt
    from occtrack.pfuclt.dataset import DatasetMeta

    monkeypatch.setattr(flt, "resample", lambda w, rng, method: np.arange(len(w)))
    meta = DatasetMeta(
        robots=(1, 2, 3),
        field=(-6, 6, -4.5, 4.5),
        odometry_noise={r: (0.01, 0.01, 0.01, 0.01) for r in (1, 2, 3)},
        initial_poses={1: (0, 0, 0), 2: (1, 1, 1), 3: (-1, 2, -2)},
        initial_pose_std=(0.5, 0.5, 0.3),
        initial_object=(0.5, 0.5, 0.2),
        initial_object_std=(0.5, 0.5, 0.2),
        object_accel_std=0.0,
    )
    settings = flt.FilterSettings(particles=80, object_model="random-acceleration")
    pf = flt.PFUCLT(meta, {7: (2.0, 0.0), 8: (0.0, 3.0)}, settings, np.random.default_rng(4))
    before_r, before_o = pf.robots.copy(), pf.object_particles.copy()
    inp = flt.StepInput(
        t=0.1,
        landmark_observer=np.array([0, 0, 1]),
        landmark_id=np.array([7, 8, 7]),
        landmark_z=np.array([[2.0, 0.0], [0.0, 3.0], [1.0, -1.0]]),
        landmark_cov=np.tile([0.04, 0.04, 0.0], (3, 1)),
        object_observer=np.array([0, 2]),
        object_z=np.array([[0.5, 0.5, 0.2], [1.5, -1.5, 0.2]]),
        object_var=np.full((2, 3), 0.05),
    )
    res = pf.step(inp)
    assert res.updated
    for n in range(3):
        np.testing.assert_array_equal(_rows_as_set(pf.robots[:, n]), _rows_as_set(before_r[:, n]))
    np.testing.assert_array_equal(_rows_as_set(pf.object_particles), _rows_as_set(before_o))
    # Robots 1 and 2 saw landmarks: their columns are now sorted by their own landmark weights.
    lw = landmark_loglik(
        pf.robots,
        inp.landmark_observer,
        np.array([[2.0, 0.0], [0.0, 3.0], [2.0, 0.0]]),
        inp.landmark_z,
        inp.landmark_cov,
        cut=OutlierModel().landmark_cut(inp.landmark_cov),  # the filter's default outlier mixture
    )
    assert np.all(np.diff(lw[:, 0]) <= 1e-12) and np.all(np.diff(lw[:, 1]) <= 1e-12)


@pytest.mark.parametrize("M", [1, 2, 3, 4, 5, 6])
def test_appendix_proposition_against_brute_force(M):
    """Pairing two descending sequences maximises the sum of products (paper appendix)."""
    rng = np.random.default_rng(10 + M)
    for _ in range(20):
        a = np.sort(rng.exponential(size=M))[::-1]
        b = np.sort(rng.exponential(size=M))[::-1]
        brute = max(sum(a[i] * b[p[i]] for i in range(M)) for p in itertools.permutations(range(M)))
        assert float(a @ b) == pytest.approx(brute, rel=1e-12)


@pytest.mark.parametrize("M", [3, 5, 6])
def test_greedy_swap_reaches_the_appendix_optimum(M):
    """When the object likelihood does not depend on the robot rows, lines 19-21 sort the object
    sub-particles descending, and with descending robot weights the SOP of Eq. 15 is maximal."""
    rng = np.random.default_rng(20 + M)
    a = np.sort(rng.exponential(size=M))[::-1]  # sorted robot weights (lines 16-18)
    b = rng.exponential(size=M)  # object likelihoods, unsorted
    perm = greedy_swap(np.tile(np.log(b), (M, 1)))
    assert np.all(np.diff(b[perm]) <= 0)
    brute = max(float(a @ b[list(p)]) for p in itertools.permutations(range(M)))
    assert float(a @ b[perm]) == pytest.approx(brute, rel=1e-12)


def _plain_object_likelihood(pose, o, z, var):
    """p(z | robot pose, object o), unnormalised, written out without numpy."""
    x, y, th = pose
    dx, dy = o[0] - x, o[1] - y
    hx = math.cos(th) * dx + math.sin(th) * dy
    hy = -math.sin(th) * dx + math.cos(th) * dy
    e = (z[0] - hx, z[1] - hy, z[2] - o[2])
    return math.exp(-0.5 * sum(e[c] ** 2 / var[c] for c in range(3)))


def _plain_lines_19_to_24(robots, obj, w_robot, observers, z, var):
    """A plain-loop transcription of Algorithm 1 lines 19-24 (likelihoods, not logs)."""
    M, N = len(robots), robots.shape[1]
    obj = [list(o) for o in obj]
    w_obj, w_bar = [0.0] * M, [0.0] * M
    for m in range(M):
        best, m_star = -1.0, m
        for mp in range(m, M):
            prod = 1.0
            for j, n in enumerate(observers):
                prod *= _plain_object_likelihood(robots[m, n], obj[mp], z[j], var[j])
            if prod > best:
                best, m_star = prod, mp
        obj[m], obj[m_star] = obj[m_star], obj[m]
        prod = 1.0
        for j, n in enumerate(observers):
            prod *= _plain_object_likelihood(robots[m, n], obj[m], z[j], var[j])
        w_obj[m] = prod
        w = w_obj[m]
        for n in range(N):
            w *= w_robot[m][n]
        w_bar[m] = w
    return np.asarray(obj), np.asarray(w_obj), np.asarray(w_bar)


@pytest.mark.parametrize("seed,observers", [(0, [0]), (1, [0, 1]), (2, [1, 2, 3]), (3, [0, 1, 2, 3])])
def test_vectorised_swap_equals_plain_loop(seed, observers):
    rng = np.random.default_rng(seed)
    M, N = 30, 4
    robots, obj = _cloud(rng, M, N, spread=0.2)
    idx, z, var = _object_obs(rng, N, observers)
    # Make the observation roughly consistent with the clouds so likelihoods do not underflow.
    for j, n in enumerate(idx):
        p = robots[:, n].mean(axis=0)
        d = obj.mean(axis=0)[:2] - p[:2]
        z[j, :2] = [math.cos(p[2]) * d[0] + math.sin(p[2]) * d[1], -math.sin(p[2]) * d[0] + math.cos(p[2]) * d[1]]
        z[j, 2] = obj[:, 2].mean()
    logw_robot = np.sort(rng.normal(size=(M, N)), axis=0)[::-1]
    ll = object_loglik_matrix(robots, obj, idx, z, var)
    perm = greedy_swap(ll)
    logw_obj = ll[np.arange(M), perm]
    logw_bar = logw_obj + logw_robot.sum(axis=1)
    ref_obj, ref_wobj, ref_wbar = _plain_lines_19_to_24(robots, obj, np.exp(logw_robot), idx, z, var)
    np.testing.assert_array_equal(obj[perm], ref_obj)
    np.testing.assert_allclose(np.exp(logw_obj), ref_wobj, rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(np.exp(logw_bar), ref_wbar, rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(object_loglik_pairs(robots, obj[perm], idx, z, var), logw_obj, rtol=1e-9, atol=1e-9)


def test_object_matrix_equals_direct_broadcast():
    """The quadratic-form matrix equals the (M, M, 3) computation it replaces."""
    rng = np.random.default_rng(7)
    M, N = 25, 3
    robots, obj = _cloud(rng, M, N, spread=1.0)
    obj += 100.0  # far from the origin: the centring must keep the digits
    robots[..., :2] += 100.0
    idx, z, var = _object_obs(rng, N, [0, 2])
    direct = np.zeros((M, M))
    for j, n in enumerate(idx):
        p = robots[:, n]
        d = obj[None, :, :2] - p[:, None, :2]
        c, s = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]
        e = np.stack(
            [
                z[j, 0] - (c * d[..., 0] + s * d[..., 1]),
                z[j, 1] - (-s * d[..., 0] + c * d[..., 1]),
                z[j, 2] - np.broadcast_to(obj[None, :, 2], (M, M)),
            ],
            axis=-1,
        )
        direct += -0.5 * (e**2 / var[j]).sum(-1)
    np.testing.assert_allclose(object_loglik_matrix(robots, obj, idx, z, var), direct, rtol=1e-9, atol=1e-7)


def test_landmark_loglik_equals_plain_loop_and_is_neutral_without_observations():
    rng = np.random.default_rng(8)
    M, N = 20, 3
    robots, _ = _cloud(rng, M, N)
    idx = np.array([0, 0, 2])
    lm = rng.uniform(-3, 3, (3, 2))
    z = rng.uniform(-2, 2, (3, 2))
    cov = np.array([[0.1, 0.2, 0.05], [0.3, 0.1, -0.1], [0.2, 0.2, 0.0]])
    got = landmark_loglik(robots, idx, lm, z, cov)
    for m in range(M):
        for n in range(N):
            ref = 0.0
            for k in range(3):
                if idx[k] != n:
                    continue
                x, y, th = robots[m, n]
                R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
                e = z[k] - R.T @ (lm[k] - [x, y])
                S = np.array([[cov[k, 0], cov[k, 2]], [cov[k, 2], cov[k, 1]]])
                ref += -0.5 * e @ np.linalg.solve(S, e)
            assert got[m, n] == pytest.approx(ref, rel=1e-10, abs=1e-12)
    assert np.all(got[:, 1] == 0.0)  # robot 1 saw nothing: neutral weights
