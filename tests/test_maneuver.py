"""The target's acceleration noise adapts to innovations (occtrack.maneuver, Bar-Shalom et al. Sec. 11.2)."""

import numpy as np
import pytest

from occtrack.belief import initial_covariance, predict, update
from occtrack.maneuver import (
    ManeuverAdaptation,
    ManeuverSettings,
    innovation_nis,
    predict_adapted,
    update_adapted,
)
from occtrack.models import TARGET, TeamModel
from occtrack.scenario import scenario_from_mapping

#: One quadrotor hovering 1 m above the origin watches the target (always, wherever it goes);
#: the stated acceleration std.
STATED_ACCEL = 0.5


def _model():
    scenario = scenario_from_mapping(
        {
            "name": "adapt",
            "quadrotors": {"count": 1, "initial_positions": [[0.0, 0.0, 1.0]]},
            "target": {"accel_std": STATED_ACCEL},
            # A noise independent of distance, so that a target wandering off stays as well observed.
            "camera": {"noise_growth": 0.0},
        }
    )
    return scenario, TeamModel.from_scenario(scenario)


def _run(true_accel_std: float, seed: int, steps: int = 600, adaptation=None):
    """A target that truly follows the constant-velocity model with ``true_accel_std``, always in
    view of a fixed quadrotor; returns the adaptation's scale per step."""
    scenario, model = _model()
    rng = np.random.default_rng(seed)
    layout = model.layout
    target_measurement = next(m for m in model.measurements if m.body == TARGET)
    truth = np.zeros(layout.dim)
    truth[layout.quads] = [0.0, 0.0, 1.0]
    cov = initial_covariance(model, scenario)
    mean = truth.copy()
    adaptation = adaptation or ManeuverAdaptation(ManeuverSettings())
    dt = model.dt
    scales = []
    for _ in range(steps):
        a = rng.normal(0.0, true_accel_std, 2)
        t = layout.target.start
        truth[t : t + 2] += truth[t + 2 : t + 4] * dt + 0.5 * a * dt**2
        truth[t + 2 : t + 4] += a * dt
        mean, cov = predict_adapted(model, mean, cov, np.zeros(3), adaptation)
        variance = model.noise_variance(model.distance_sq(truth, target_measurement))
        z = target_measurement.H @ truth + rng.normal(0.0, np.sqrt(variance), 3)
        mean, cov = update_adapted(model, mean, cov, target_measurement, z, adaptation)
        scales.append(adaptation.scale)
    return np.array(scales)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stated_noise_that_is_true_keeps_the_factor_near_one(seed):
    scales = _run(STATED_ACCEL, seed)
    assert scales.min() >= 1.0
    assert np.median(scales[100:]) < 1.5


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("ratio", [4.0, 8.0])
def test_a_target_noisier_than_stated_is_learnt_near_its_true_noise(seed, ratio):
    """The factor on the variance settles near the true ratio squared (measured: 0.75 of the ratio on the std
    at 4x and 8x, from the leak; the test allows a factor 1.5)."""
    scales = _run(STATED_ACCEL * ratio, seed)
    learnt_ratio = np.sqrt(np.median(scales[200:]))
    assert ratio / 1.5 < learnt_ratio < ratio * 1.5


def test_one_gross_outlier_moves_the_factor_by_at_most_its_cap():
    settings = ManeuverSettings()
    adaptation = ManeuverAdaptation(settings)
    adaptation.observe(1e12)
    assert adaptation.log_scale == pytest.approx(settings.gain * (settings.nis_cap - 1.0))
    adaptation.observe(float("nan"))
    assert adaptation.log_scale == pytest.approx(settings.gain * (settings.nis_cap - 1.0))


def test_the_factor_leaks_back_to_the_stated_noise_and_never_below():
    adaptation = ManeuverAdaptation(ManeuverSettings(memory_s=2.0), log_scale=1.0)
    adaptation.elapse(2.0)
    assert adaptation.log_scale == pytest.approx(np.exp(-1.0))
    for _ in range(100):
        adaptation.observe(0.0)
    assert adaptation.scale == 1.0


def test_disabled_is_the_plain_filter_and_the_scaled_prediction_adds_to_the_target_block():
    scenario, model = _model()
    rng = np.random.default_rng(5)
    cov = initial_covariance(model, scenario)
    mean = rng.normal(size=model.layout.dim)
    off = ManeuverAdaptation(ManeuverSettings(enabled=False))
    off.observe(100.0)
    np.testing.assert_array_equal(
        predict_adapted(model, mean, cov, np.zeros(3), off)[1], predict(model, mean, cov, np.zeros(3))[1]
    )
    measurement = next(m for m in model.measurements if m.body == TARGET)
    z = rng.normal(size=3)
    np.testing.assert_array_equal(
        update_adapted(model, mean, cov, measurement, z, off)[0], update(model, mean, cov, measurement, 1.0, z)[0]
    )
    on = ManeuverAdaptation(ManeuverSettings(), log_scale=np.log(9.0))
    _, scaled = predict_adapted(model, mean, cov, np.zeros(3), on)
    _, plain = predict(model, mean, cov, np.zeros(3))
    target = model.layout.target
    # Q's target block is proportional to the variance: factor 9 adds 8 times the stated block.
    np.testing.assert_allclose(scaled - plain, _embed(8.0 * model.process_noise[target, target], model), atol=1e-15)


def _embed(block, model):
    full = np.zeros((model.layout.dim, model.layout.dim))
    target = model.layout.target
    full[target, target] = block
    return full


def test_nis_is_the_closed_form_quadratic():
    scenario, model = _model()
    cov = initial_covariance(model, scenario)
    mean = np.zeros(model.layout.dim)
    mean[model.layout.quads] = [0.0, 0.0, 1.0]
    measurement = next(m for m in model.measurements if m.body == TARGET)
    z = measurement.H @ mean + np.array([0.1, -0.2, 0.05])
    S = measurement.H @ cov @ measurement.H.T + model.noise_variance(1.0) * np.eye(3)
    # The planar part: the vertical component (0.05) does not count.
    expected = np.array([0.1, -0.2]) @ np.linalg.inv(S[:2, :2]) @ np.array([0.1, -0.2])
    assert innovation_nis(model, mean, cov, measurement, z) == pytest.approx(expected, rel=1e-12)


def test_the_fast_figure_eight_stays_tracked_where_the_stated_noise_loses_it():
    """Seed 24 of the fast figure eight loses the target twice with the plain filter (its stated
    0.5 m/s^2 is a third of the path's peak acceleration); with the adaptation it does not, and
    the error is lower. (Over 30 seeds: docs/planner.md.)"""
    from occtrack.experiments.robustness import with_overrides
    from occtrack.metrics import run_metrics
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    for seed in (24,):
        results = {}
        for adapt in (False, True):
            # The guard term off: it holds a camera high enough that the plain filter keeps the
            # target too; this test is about the filter.
            overrides = [("target.adapt_accel", adapt), ("planner.guard_time", 0.0)]
            scenario = with_overrides(load_scenario("figure8_fast"), overrides)
            planner = make_planner("ours", scenario, TeamModel.from_scenario(scenario), planner_rng(seed))
            log = simulate(scenario, planner, seed)
            results[adapt] = run_metrics(log)
            if adapt:
                assert log.accel_scale.min() >= 1.0 and np.median(log.accel_scale) > 2.0
            else:
                assert np.all(log.accel_scale == 1.0)
        assert results[False]["losses"] >= 1
        assert results[True]["losses"] == 0
        assert results[True]["mean_error_m"] < results[False]["mean_error_m"]
