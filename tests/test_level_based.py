"""The level-based baseline (paper IV-A.5; authors' topology.cpp and getControlTopo)."""

import numpy as np
import pytest

from occtrack.belief import initial_covariance, predict, target_cov_trace, update
from occtrack.models import GLOBAL_CAMERA, TARGET, TeamModel
from occtrack.scenario import scenario_from_mapping
from occtrack.sim.run import simulate
from occtrack.visibility import signed_distance_function
from solvers.level_based import (
    LevelBasedPlanner,
    LevelSettings,
    horizon_cost,
    initial_topology,
    level_altitudes,
    neighbours,
    sensed_pairs,
)


def test_neighbours_move_one_quadrotor_one_level_as_the_authors_code_does():
    # string: a lone quadrotor on the top or bottom level opens no new level; (2, 1) and (1, 2) once each
    assert neighbours(initial_topology(3, "string")) == [((0, 1), (2,)), ((0,), (1, 2))]
    # flat: moving up or down opens a level; the other quadrotors' moves give the same sizes
    assert neighbours(initial_topology(3, "flat")) == [((0,), (1, 2)), ((1, 2), (0,))]
    assert neighbours(((0, 1), (2,))) == [((0,), (1,), (2,)), ((1,), (0, 2)), ((0, 1, 2),)]


def test_levels_sense_the_level_below_and_the_bottom_sees_the_target():
    pairs = sensed_pairs(((0,), (1, 2), (3,)))
    assert pairs == {(GLOBAL_CAMERA, 0), (0, 1), (0, 2), (1, 3), (2, 3), (3, TARGET)}
    settings = LevelSettings()
    np.testing.assert_allclose(level_altitudes(((0,), (1, 2), (3,)), 4, settings), [2.6, 2.0, 2.0, 1.4])
    np.testing.assert_allclose(level_altitudes(((2, 0, 1),), 3, settings), [1.4, 1.4, 1.4])


def _setup(n=3):
    scenario = scenario_from_mapping({"quadrotors": {"count": n}})
    model = TeamModel.from_scenario(scenario)
    mean = np.zeros(model.layout.dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).ravel()
    mean[3 * n : 3 * n + 2] = [0.3, -0.2]
    return scenario, model, mean, initial_covariance(model, scenario)


def test_the_horizon_cost_is_the_discounted_trace_of_sequential_binary_updates():
    scenario, model, mean0, cov0 = _setup()
    settings = LevelSettings(horizon=6)
    planner = LevelBasedPlanner(model, settings)
    sd = signed_distance_function(model)
    rng = np.random.default_rng(0)
    for topology in (initial_topology(3, "string"), ((0,), (1, 2)), initial_topology(3, "flat")):
        u = rng.uniform(-0.5, 0.5, 6)
        altitudes = level_altitudes(topology, 3, settings)
        sensed = sensed_pairs(topology)
        mean, cov, expected, weight = mean0.copy(), cov0.copy(), 0.0, 1.0
        for _ in range(settings.horizon):
            vz = np.clip(settings.altitude_gain * (altitudes - mean[2:9:3]), -1.0, 1.0)
            control = np.column_stack([u.reshape(3, 2), vz]).ravel()
            mean, cov = predict(model, mean, cov, control)
            visible = np.asarray(sd(mean)).ravel() < 0.0
            for k, meas in enumerate(model.measurements):
                if visible[k] and (meas.camera, meas.body) in sensed:
                    mean, cov = update(model, mean, cov, meas, 1.0, None)
            expected += weight * target_cov_trace(model, cov)
            weight *= settings.discount
        cost = horizon_cost(model, settings.horizon, settings.discount, settings.altitude_gain)
        assert float(cost(u, planner._parameters(mean0, cov0, topology))) == pytest.approx(expected, rel=1e-9)


def test_a_switch_is_held_for_the_delay_and_controls_stay_in_bounds():
    scenario = scenario_from_mapping({"steps": 40})
    model = TeamModel.from_scenario(scenario)
    planner = LevelBasedPlanner(model, LevelSettings(max_evaluations=25))
    log = simulate(scenario, planner, 3, 40)
    history = planner.topology_history
    assert len(history) == 40 and np.abs(log.controls).max() <= scenario.quadrotors.max_speed
    changes = [k for k in range(1, len(history)) if history[k] != history[k - 1]]
    for first, second in zip(changes, changes[1:], strict=False):
        assert second - first > LevelSettings().switch_delay
    assert changes, "the topology never changed from its initial string"


def test_cobyla_returns_the_best_control_it_evaluated_within_bounds_and_budget():
    """NLopt's COBYLA from a start: the returned control is inside the speed bounds, costs less
    than the random start (the horizon cost evaluated anew), and the evaluations stay
    within ``max_evaluations``."""
    scenario, model, mean, cov = _setup()
    settings = LevelSettings(max_evaluations=30)
    planner = LevelBasedPlanner(model, settings)
    rng = np.random.default_rng(7)
    for topology in (initial_topology(3, "string"), ((0,), (1, 2))):
        start = rng.uniform(-0.8, 0.8, 6)
        planner._controls = {topology: start}
        u, cost, evaluations = planner._optimise(mean, cov, topology)
        p = planner._parameters(mean, cov, topology)
        assert np.abs(u).max() <= scenario.quadrotors.max_speed
        assert cost == pytest.approx(float(planner.cost(u, p)), rel=1e-12)
        assert cost < float(planner.cost(start, p))  # a random start is improved on
        assert 1 < evaluations <= settings.max_evaluations
