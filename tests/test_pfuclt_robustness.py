"""The object model with velocity, the outlier mixture, object loss and recovery, diagnostics."""

import dataclasses

import numpy as np
import pytest

from occtrack.pfuclt import filter as flt
from occtrack.pfuclt.dataset import DatasetMeta, Table
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.object_motion import ObjectDynamics, predict_constant_velocity
from occtrack.pfuclt.robust import LOG_2PI, OutlierModel, robust_loglik
from occtrack.pfuclt.runner import run_method


def test_constant_velocity_prediction_matches_the_discrete_white_noise_model():
    """Mean p0 + v0 dt; var (sigma dt^2 / 2)^2 and (sigma dt)^2; covariance sigma^2 dt^3 / 2."""
    rng = np.random.default_rng(1)
    M, dt, sh, sv = 200_000, 0.05, 2.0, 20.0
    p0, v0 = np.array([0.5, -0.3, 1.0]), np.array([1.0, 0.5, 0.0])
    dyn = ObjectDynamics(horizontal_accel_std=sh, vertical_accel_std=sv, field=None, max_height=None)
    p, v = predict_constant_velocity(np.tile(p0, (M, 1)), np.tile(v0, (M, 1)), dt, dyn, rng)
    sigma = np.array([sh, sh, sv])
    assert np.all(np.abs(p.mean(axis=0) - (p0 + v0 * dt)) < 4 * 0.5 * sigma * dt * dt / np.sqrt(M))
    np.testing.assert_allclose(p.std(axis=0), 0.5 * sigma * dt * dt, rtol=0.01)
    np.testing.assert_allclose(v.std(axis=0), sigma * dt, rtol=0.01)
    cross = ((p - p.mean(0)) * (v - v.mean(0))).mean(axis=0)
    np.testing.assert_allclose(cross, 0.5 * sigma**2 * dt**3, rtol=0.02)


def test_object_stays_in_the_field_and_above_the_ground():
    rng = np.random.default_rng(2)
    dyn = ObjectDynamics(horizontal_accel_std=2.0, vertical_accel_std=20.0, field=(-1.0, 1.0, -2.0, 2.0))
    p, v = np.zeros((500, 3)), 3.0 * rng.standard_normal((500, 3))
    for _ in range(300):
        p, v = predict_constant_velocity(p, v, 0.03, dyn, rng)
    assert p[:, 0].min() >= -1 and p[:, 0].max() <= 1 and p[:, 1].min() >= -2 and p[:, 1].max() <= 2
    assert p[:, 2].min() >= 0 and p[:, 2].max() <= 3.0
    assert np.abs(v[:, 0]).max() > 1.0  # mirrored, not stopped


def test_mixture_log_likelihood_in_closed_form():
    """log((1 - eps) N(z; h, Q) + eps u) - log((1 - eps) peak) is robust_loglik(d2, cut)."""
    model = OutlierModel(probability=0.1, range=3.0)
    cov = np.array([[0.04, 0.09, 0.01]])
    det = cov[0, 0] * cov[0, 1] - cov[0, 2] ** 2
    peak = 1.0 / (2 * np.pi * np.sqrt(det))
    d2 = np.array([[0.0, 3.0, 30.0, 300.0]])
    direct = np.log(0.9 * peak * np.exp(-0.5 * d2) + 0.1 / (np.pi * 9.0)) - np.log(0.9 * peak)
    np.testing.assert_allclose(robust_loglik(d2, model.landmark_cut(cov)), direct, rtol=1e-12)
    var = np.array([[0.01, 0.02, 0.005]])
    cut = model.object_cut(var)[0]
    expected = np.log(0.9 / 0.1 * np.pi * 9.0 * 2.0) - 1.5 * LOG_2PI - 0.5 * np.log(var.prod())
    assert cut == pytest.approx(expected)


def _meta(n=3, object_at=(0.0, 2.0, 0.2), object_std=0.05):
    ids = tuple(range(1, n + 1))
    return DatasetMeta(
        robots=ids,
        field=(-6, 6, -4.5, 4.5),
        odometry_noise={r: (0.01, 0.01, 0.01, 0.01) for r in ids},
        initial_poses={r: (float(r), 0.0, 0.0) for r in ids},
        initial_pose_std=(0.05, 0.05, 0.02),
        initial_object=object_at,
        initial_object_std=(object_std,) * 3,
        object_accel_std=2.0,
    )


LANDMARKS = {0: (0.0, -2.0), 1: (4.0, -2.0), 2: (2.0, 3.0)}


def _observe(t, meta, obj, wrong=None):
    """Every robot sees every landmark and the object ``obj`` (robot ``wrong`` sees it 2 m off),
    without noise, from its prior mean pose (heading 0, so the robot frame is the world's)."""
    lo, lid, lz, oo, oz = [], [], [], [], []
    for n, r in enumerate(meta.robots):
        x, y, _ = meta.initial_poses[r]
        for i, (lx, ly) in LANDMARKS.items():
            lo.append(n), lid.append(i), lz.append((lx - x, ly - y))
        oo.append(n)
        oz.append((obj[0] - x + (2.0 if n == wrong else 0.0), obj[1] - y, obj[2]))
    return flt.StepInput(
        t=t,
        landmark_observer=np.array(lo),
        landmark_id=np.array(lid),
        landmark_z=np.array(lz),
        landmark_cov=np.tile([0.01, 0.01, 0.0], (len(lo), 1)),
        object_observer=np.array(oo),
        object_z=np.array(oz),
        object_var=np.tile([0.01, 0.01, 0.005], (len(oo), 1)),
    )


def _run(meta, settings, seed, steps, **observe):
    pf = flt.PFUCLT(meta, LANDMARKS, settings, np.random.default_rng(seed))
    for k in range(1, steps + 1):
        res = pf.step(_observe(0.06 * k, meta, **observe))
    return pf, res


@pytest.mark.parametrize("probability", [0.05, 0.0])
def test_a_wrong_object_observation_does_not_pull_the_robots(probability):
    """Robot 2 reports the object 2 m from where robots 1 and 3 see it, every time.

    With the mixture, robot 2's landmarks vouch for its pose and its object observation is an
    outlier: every robot stays where its landmarks say. With Gaussian likelihoods (eps = 0, as
    in Algorithm 1) the product over robots makes every row compromise, and the filter is
    dragged off. Poses are exact here, so the errors are those of the filter alone.
    """
    meta = _meta()
    settings = flt.FilterSettings(particles=300, outlier_probability=probability, robot_recovery="none")
    truth = np.array([meta.initial_poses[r][:2] for r in meta.robots])
    pf, res = _run(meta, settings, 3, 15, obj=meta.initial_object, wrong=1)
    robot_error = np.linalg.norm(res.robots[:, :2] - truth, axis=1).max()
    object_error = np.linalg.norm(res.object_position - meta.initial_object)
    if probability > 0:
        assert robot_error < 0.03 and object_error < 0.05
        assert pf.summary_diagnostics()["outlier_fraction"]["object"] == pytest.approx(1 / 3, abs=0.02)
    else:
        assert object_error > 0.3 or robot_error > 0.1


def test_a_lost_object_is_reset_without_dragging_the_robots():
    """The prior puts the object 2 m from where every robot sees it, and is sure of it (5 cm).

    Every observation disagrees; the robots' landmarks vouch for them, so nothing pulls them.
    After ``object_lost_iterations`` such iterations half the object sub-particles are redrawn
    around the observations and the object is tracked again.
    """
    meta = _meta(object_at=(0.0, 2.0, 0.2))
    seen = (2.0, 2.0, 0.2)
    truth = np.array([meta.initial_poses[r][:2] for r in meta.robots])
    pf, res = _run(meta, flt.FilterSettings(particles=300), 4, 6, obj=seen)
    assert pf.object.resets == 1
    assert np.linalg.norm(res.object_position - seen) < 0.05
    assert np.linalg.norm(res.robots[:, :2] - truth, axis=1).max() < 0.03


def _understate(ds, factor):
    """The same dataset with every stated observation variance divided by ``factor``."""

    def scaled(table, columns):
        data = dict(table.data)
        for c in columns:
            data[c] = data[c] / factor
        return Table(table.name, data)

    return dataclasses.replace(
        ds,
        landmark_obs=scaled(ds.landmark_obs, ("var_x", "var_y", "cov_xy")),
        object_obs=scaled(ds.object_obs, ("var_x", "var_y", "var_z")),
    )


def test_diagnostics_show_a_mismatch_between_stated_and_true_noise():
    """Noise stated 3 times too small (variances / 9). By default the filter learns a factor on
    the stated variances per robot (``noise_scale``): about 9 (measured 8.2-14), against 1-1.4
    with the true noise. With that off (Algorithm 1's stated noise as it is), the NIS, the
    outlier fraction and the robot resets jump and the effective sample size falls (measured:
    landmark NIS median 1.41 -> 11.4, outliers 0 -> 26 %, resets 0 -> 25-38 per robot, ESS
    median 69 -> 4 of 250)."""
    ds = generate(GeneratorSettings(robots=3, duration=20.0), np.random.default_rng(8))
    learnt = run_method(ds, "pfuclt", 0).info["diagnostics"]["noise_scale"]
    learnt_wrong = run_method(_understate(ds, 9.0), "pfuclt", 0).info["diagnostics"]["noise_scale"]
    assert max(learnt.values()) < 2.0 and 5.0 < min(learnt_wrong.values()) and max(learnt_wrong.values()) < 20.0
    fixed = {"noise_scale_rate": 0.0}
    right = run_method(ds, "pfuclt", 0, filter_options=fixed).info["diagnostics"]
    wrong = run_method(_understate(ds, 9.0), "pfuclt", 0, filter_options=fixed).info["diagnostics"]
    assert 1.5 < right["landmark_nis_mean"] < 3.0 and right["outlier_fraction"]["landmark"] < 0.01
    assert 1.0 < right["landmark_nis_median"] < 1.8  # chi-square(2) median 1.39
    assert sum(right["robot_resets"].values()) <= 3
    assert wrong["landmark_nis_median"] > 2 * right["landmark_nis_median"]
    assert wrong["outlier_fraction"]["landmark"] > 0.03
    assert min(wrong["robot_resets"].values()) > 10
    assert wrong["effective_sample_size_median"] < 0.3 * right["effective_sample_size_median"]


@pytest.mark.parametrize(
    "k2, outliers, expected", [(1.0, 0.0, 1.0), (9.0, 0.0, 9.0), (1.0, 0.2, 1.4), (16.0, 0.0, 16.0)]
)
def test_noise_scale_tracks_the_nis_median(k2, outliers, expected):
    """NIS of a sensor with variances k2 times the stated ones is k2 chi-square(2) / lambda; the
    tracker settles where its median is chi-square(2)'s: lambda = k2 (>= 1). Gross outliers
    (NIS huge) shift it only to the quantile that leaves them out: 1.4 for 20 %."""
    from occtrack.pfuclt.noise_scale import NoiseScale

    rng = np.random.default_rng(9)
    tracker = NoiseScale(1, rate=0.02, max_scale=100.0)
    history = []
    for _ in range(6000):
        nis = k2 * rng.chisquare(2, 3) / tracker.scale[0]
        nis[rng.random(3) < outliers] = 1e4
        tracker.update(np.zeros(3, dtype=np.int64), nis)
        history.append(tracker.scale[0])
    assert np.median(history[3000:]) == pytest.approx(expected, rel=0.15)


def test_noise_scale_finds_the_teammate_worse_than_stated():
    """--biased-robot 2: its factor grows to about its true / stated variance ratio (the extra
    0.3 m std over the stated 0.08 m: 15), the others stay near 1."""
    ds = generate(GeneratorSettings(robots=3, duration=20.0, biased_robot=2), np.random.default_rng(12))
    scale = run_method(ds, "pfuclt", 0).info["diagnostics"]["noise_scale"]
    assert scale["2"] > 6.0 and scale["1"] < 2.0 and scale["3"] < 2.0, scale
