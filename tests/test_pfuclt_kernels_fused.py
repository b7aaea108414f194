"""The fused numba kernels of a filter iteration give what their numpy versions give, and a whole
run with numba gives the run without it (occtrack/pfuclt/kernels_numba*.py)."""

import numpy as np
import pytest

from occtrack.pfuclt import kernels
from occtrack.pfuclt.filter import particle_estimate, particle_estimate_numpy
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.likelihood import landmark_terms, object_loglik_pairs, object_loglik_pairs_numpy
from occtrack.pfuclt.motion import predict_robots, sample_odometry_numpy
from occtrack.pfuclt.noise_scale import NoiseScale
from occtrack.pfuclt.object_motion import ObjectDynamics, predict_constant_velocity, predict_constant_velocity_numpy
from occtrack.pfuclt.observation_inputs import (
    landmark_inputs,
    landmark_inputs_numpy,
    object_inputs,
    object_inputs_numpy,
)
from occtrack.pfuclt.rearrange import object_swap, object_swap_numpy, sort_descending, sort_descending_numpy
from occtrack.pfuclt.resample import combine_weights, combine_weights_numpy, low_variance, low_variance_numpy
from occtrack.pfuclt.robust import OutlierModel, landmark_checks, landmark_checks_numpy, object_gate, object_gate_numpy
from occtrack.pfuclt.runner import run_method

pytestmark = pytest.mark.skipif(kernels.compiled() is None, reason="numba is not installed")
TOL = {"rtol": 1e-11, "atol": 1e-11}


def _cloud(rng, M=200, N=4):
    robots = np.column_stack([rng.normal(0, 1, (M * N, 2)), rng.uniform(-np.pi, np.pi, M * N)]).reshape(M, N, 3)
    return robots, rng.normal([1.0, 2.0, 0.3], [0.3, 0.3, 0.1], (M, 3))


def _object_obs(rng, observers):
    J = len(observers)
    return np.asarray(observers), rng.normal([1.0, 1.5, 0.3], 1.0, (J, 3)), rng.uniform(0.005, 0.05, (J, 3))


def test_robot_prediction_in_place_moves_only_the_listed_columns():
    robots = _cloud(np.random.default_rng(0))[0]
    idx = np.array([2, 0])
    d = np.array([[0.012, 0.002, 0.01], [-0.01, 0.0, -0.02]])  # forward, backward
    alphas = np.tile([0.02, 0.05, 0.3, 0.001], (2, 1))
    for model in ("variance", "linear-std"):
        got = robots.copy()
        predict_robots(got, idx, d, alphas, model, np.random.default_rng(1))
        want = robots.copy()
        want[:, idx, :] = sample_odometry_numpy(robots[:, idx, :], d, alphas, model, np.random.default_rng(1))
        np.testing.assert_allclose(got, want, **TOL)
        np.testing.assert_array_equal(got[:, [1, 3]], robots[:, [1, 3]])


def test_object_prediction_equals_numpy_with_bounces_on_every_side():
    rng = np.random.default_rng(2)
    position = rng.uniform([-3.2, -2.2, -0.1], [3.2, 2.2, 3.1], (300, 3))  # near or past every wall
    velocity = rng.normal(0, 2.0, (300, 3))
    runs = []
    for field in ((-3.0, 3.0, -2.0, 2.0), None):
        dyn = ObjectDynamics(2.0, 20.0, field, 3.0 if field else None)
        got = predict_constant_velocity(position, velocity, 0.06, dyn, np.random.default_rng(3))
        want = predict_constant_velocity_numpy(position, velocity, 0.06, dyn, np.random.default_rng(3))
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, **TOL)
        runs.append(got)
    (p, v), (p_free, v_free) = runs
    assert (np.abs(p[:, :2]) <= [3.0, 2.0]).all() and (p[:, 2] >= 0).all() and (p[:, 2] <= 3.0).all()
    bounced = np.sign(v) != np.sign(v_free)  # the same draws: only a bounce reverses a velocity
    assert bounced[:, 0].any() and bounced[:, 1].any() and bounced[:, 2].any()


def test_estimate_and_sort_equal_numpy_ties_included():
    rng = np.random.default_rng(4)
    robots, obj = _cloud(rng)
    for g, w in zip(particle_estimate(robots, obj), particle_estimate_numpy(robots, obj), strict=True):
        np.testing.assert_allclose(g, w, **TOL)
    logw = np.round(rng.normal(size=(200, 4)), 1)  # many ties: the stable order keeps them by row
    logw[:, 3] = 0.0  # a robot without landmarks: its column keeps its order
    got, want = sort_descending(robots, logw), sort_descending_numpy(robots, logw)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    np.testing.assert_array_equal(got[2][:, 3], np.arange(200))


def test_weights_and_low_variance_resampling_equal_numpy():
    rng = np.random.default_rng(5)
    logw, logw_object = rng.normal(0, 3, (250, 4)), rng.normal(0, 5, 250)
    for lo in (logw_object, 0.0):
        got, want = combine_weights(logw, lo), combine_weights_numpy(logw, lo)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, **TOL)
    w = got[0]
    np.testing.assert_array_equal(
        low_variance(w, np.random.default_rng(6)), low_variance_numpy(w, np.random.default_rng(6))
    )
    spiky = np.zeros(250)
    spiky[[3, 100]] = [0.25, 0.75]
    np.testing.assert_array_equal(
        low_variance(spiky, np.random.default_rng(7)), low_variance_numpy(spiky, np.random.default_rng(7))
    )


def test_landmark_checks_equal_numpy():
    rng = np.random.default_rng(8)
    robots = _cloud(rng)[0]
    K = 9
    observer = rng.integers(0, 3, K)  # robot 3 sees nothing
    lm, z = rng.normal(size=(K, 2)) * 3, rng.normal(size=(K, 2)) * 2
    cov = np.column_stack([rng.uniform(0.01, 0.1, K), rng.uniform(0.01, 0.1, K), rng.uniform(-0.005, 0.005, K)])
    terms = landmark_terms(robots, observer, lm, z, cov, OutlierModel().landmark_cut(cov))
    for log_odds in (OutlierModel().landmark_log_odds(), np.inf):
        got = landmark_checks(*terms, observer, z, cov, log_odds, 13.8)
        want = landmark_checks_numpy(*terms, observer, z, cov, log_odds, 13.8)
        np.testing.assert_allclose(got[0], want[0], **TOL)
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_array_equal(got[2], want[2])
    assert want[2].any() and not want[2][3]  # the scattered cloud makes some robot suspect


def test_object_gate_pairs_and_swap_equal_numpy():
    rng = np.random.default_rng(9)
    robots, obj = _cloud(rng, M=250)
    observer, z, var = _object_obs(rng, [0, 2, 3])
    cut = OutlierModel().object_cut(var)
    for log_odds in (OutlierModel().object_log_odds(), np.inf):
        got, want = (
            object_gate(robots, obj, observer, z, var, log_odds),
            object_gate_numpy(robots, obj, observer, z, var, log_odds),
        )
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_allclose(got[1], want[1], **TOL)
    for c in (cut, None):
        np.testing.assert_allclose(
            object_loglik_pairs(robots, obj, observer, z, var, cut=c),
            object_loglik_pairs_numpy(robots, obj, observer, z, var, cut=c),
            **TOL,
        )
    np.testing.assert_array_equal(
        object_swap(robots, obj, observer, z, var), object_swap_numpy(robots, obj, observer, z, var)
    )
    copies = obj[rng.integers(0, 40, 250)]  # after resampling: many equal object sub-particles, exact ties
    np.testing.assert_array_equal(
        object_swap(robots, copies, observer, z, var), object_swap_numpy(robots, copies, observer, z, var)
    )


def test_a_run_with_numba_gives_the_run_without(monkeypatch):
    """Every kernel on the same draws in the same order: the estimates of a seeded 3 s run agree."""
    ds = generate(GeneratorSettings(robots=4, duration=3.0), np.random.default_rng(10))
    fast = run_method(ds, "pfuclt", 11, particles=150)
    monkeypatch.setattr(kernels, "_compiled", False)
    assert kernels.compiled() is None
    slow = run_method(ds, "pfuclt", 11, particles=150)
    assert fast.updated.sum() > 40
    np.testing.assert_allclose(fast.robots, slow.robots, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fast.object_position, slow.object_position, rtol=1e-9, atol=1e-9)


def test_observation_inputs_and_noise_factors_equal_numpy():
    rng = np.random.default_rng(12)
    lm_ids, lm_xy = np.array([2, 5, 7, 11]), rng.normal(size=(4, 2))
    ids, observer = np.array([7, 2, 11, 7, 5]), np.array([0, 3, 1, 1, 2])
    cov = np.column_stack([rng.uniform(0.01, 0.1, 5), rng.uniform(0.01, 0.1, 5), rng.uniform(-0.005, 0.005, 5)])
    scale, model = np.array([1.0, 2.5, 1.2, 4.0]), OutlierModel()
    for log_odds in (model.landmark_log_odds(), None):
        got = landmark_inputs(lm_ids, lm_xy, ids, observer, cov, scale, log_odds)
        want = landmark_inputs_numpy(lm_ids, lm_xy, ids, observer, cov, scale, log_odds)
        assert (got[2] is None) == (want[2] is None) == (log_odds is None)
        for g, w in zip(got, want, strict=True):
            if w is not None:
                np.testing.assert_allclose(g, w, **TOL)
    np.testing.assert_allclose(got[1][1], cov[1] * 4.0, **TOL)  # robot 3's factor
    np.testing.assert_allclose(  # the cut is the OutlierModel's on the scaled covariances
        landmark_inputs(lm_ids, lm_xy, ids, observer, cov, scale, model.landmark_log_odds())[2],
        model.landmark_cut(cov * scale[observer][:, None]),
        **TOL,
    )
    for bad_ids, bad_map in ((np.array([7, 3]), lm_ids), (np.array([12]), lm_ids), (np.array([2]), lm_ids[:0])):
        with pytest.raises(ValueError, match="not in the map"):
            landmark_inputs(
                bad_map, lm_xy[: len(bad_map)], bad_ids, observer[: len(bad_ids)], cov[: len(bad_ids)], scale, None
            )
    var = rng.uniform(0.005, 0.05, (3, 3))
    got = object_inputs(observer[:3], var, scale, model.object_log_odds())
    np.testing.assert_allclose(got[0], var * scale[observer[:3]][:, None], **TOL)
    np.testing.assert_allclose(got[1], model.object_cut(got[0]), **TOL)
    np.testing.assert_allclose(got[1], object_inputs_numpy(observer[:3], var, scale, model.object_log_odds())[1], **TOL)
    assert object_inputs(observer[:3], var, scale, None)[1] is None
    fast, slow = NoiseScale(4, 0.05, 100.0), NoiseScale(4, 0.05, 100.0)
    for _ in range(30):  # robot 1 sees worse than stated, robot 0 as stated: its factor stays at 1
        obs = np.array([0, 0, 1, 1, 2])
        nis = rng.chisquare(2, 5) * np.array([1.0, 1.0, 9.0, 9.0, 1.0])
        fast.update(obs, nis)
        monkey = kernels._compiled
        kernels._compiled = False
        try:
            slow.update(obs, nis)
        finally:
            kernels._compiled = monkey
    np.testing.assert_allclose(fast.scale, slow.scale, **TOL)
    assert fast.scale[1] > 2.0 and fast.scale[3] == 1.0


def test_compiled_angle_wrap_is_numpys_bit_for_bit():
    from occtrack.pfuclt.kernels_numba import _wrap
    from occtrack.pfuclt.motion import wrap_angle

    rng = np.random.default_rng(13)
    edges = [np.pi, -np.pi, 0.0, -0.0, np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), 3 * np.pi, -3 * np.pi, 1e300]
    a = np.concatenate([rng.uniform(-10, 10, 5000), rng.uniform(-np.pi - 1e-9, np.pi + 1e-9, 5000), edges])
    np.testing.assert_array_equal(np.array([_wrap(x) for x in a]), wrap_angle(a))
