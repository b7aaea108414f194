"""Losing and finding the target (occtrack/tracking.py), the workspace bound, reflected and
persistent random walks, and the visibility margin of the planning problem."""

import math

import numpy as np
import pytest

from occtrack.errors import InputError
from occtrack.models import TARGET, TeamModel
from occtrack.scenario import RandomWalkTrajectory, scenario_from_mapping
from occtrack.sim.trajectories import random_walk_headings, reflect_into, target_positions
from occtrack.tracking import LossEpisode, Workspace, bound_to_workspace, loss_episodes, position_std
from occtrack.visibility import availabilities, signed_distances
from solvers.problem import target_margin


def _traces(stds):
    return [2.0 * s * s for s in stds]


def test_loss_episodes_follow_the_hysteresis():
    stds = [0.03, 0.1, 0.16, 0.3, 0.12, 0.11, 0.09, 0.04, 0.2, 0.5]
    episodes = loss_episodes(_traces(stds), lost_std=0.15, found_std=0.1)
    # lost at 2 (0.16 > 0.15), still lost at 4-5 (0.12, 0.11 not below 0.1), found at 6; lost again at 8
    assert episodes == [LossEpisode(2, 6), LossEpisode(8, None)]
    assert [e.duration_steps(len(stds)) for e in episodes] == [4, 2]
    assert loss_episodes(_traces([0.05] * 5), 0.15, 0.1) == []
    assert position_std(2 * 0.2**2) == pytest.approx(0.2)


WORKSPACE = Workspace(-2.0, 3.0, -1.0, 1.0)


def _belief(rng, n=2):
    dim = 3 * n + 4
    a = rng.normal(size=(dim, dim))
    return rng.normal(size=dim), a @ a.T + 0.1 * np.eye(dim)


def test_a_belief_inside_the_workspace_is_unchanged():
    rng = np.random.default_rng(0)
    mean, cov = _belief(rng)
    mean[6:8] = [0.5, 0.2]
    cov *= 1e-4 / np.max(np.diag(cov))  # a tracked target: position std at most 1 cm
    new_mean, new_cov = bound_to_workspace(mean, cov, slice(6, 10), WORKSPACE)
    np.testing.assert_array_equal(new_mean, mean)
    np.testing.assert_array_equal(new_cov, cov)


def test_an_estimate_outside_is_clamped_and_stops_at_the_wall():
    rng = np.random.default_rng(1)
    mean, cov = _belief(rng)
    mean[6:10] = [4.0, -3.0, 0.7, 0.4]  # beyond x_max moving out, below y_min moving in
    new_mean, _ = bound_to_workspace(mean, cov * 1e-3, slice(6, 10), WORKSPACE)
    np.testing.assert_array_equal(new_mean[6:10], [3.0, -1.0, 0.0, 0.4])
    mean[6:10] = [-5.0, 2.0, -0.3, 0.2]
    new_mean, _ = bound_to_workspace(mean, cov * 1e-3, slice(6, 10), WORKSPACE)
    np.testing.assert_array_equal(new_mean[6:10], [-2.0, 1.0, 0.0, 0.0])


def test_the_position_variance_is_capped_at_a_uniform_distributions():
    rng = np.random.default_rng(2)
    for _ in range(20):
        mean, cov = _belief(rng)
        cov *= 50.0
        _, new = bound_to_workspace(mean, cov, slice(6, 10), WORKSPACE)
        assert new[6, 6] == pytest.approx(min(cov[6, 6], 5.0**2 / 12))
        assert new[7, 7] == pytest.approx(min(cov[7, 7], 2.0**2 / 12))
        assert np.linalg.eigvalsh(new).min() > 0  # a congruence keeps it positive definite
        np.testing.assert_array_equal(new[:6, :6], cov[:6, :6])  # the quadrotors' block untouched
        # correlations are kept: the congruence scales rows and columns only
        corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
        new_corr = new / np.sqrt(np.outer(np.diag(new), np.diag(new)))
        np.testing.assert_allclose(new_corr, corr, atol=1e-12)


def test_reflection_folds_values_into_the_interval():
    np.testing.assert_allclose(
        reflect_into(np.array([0.5, 1.5, 2.5, -0.5, 4.5, -1.5]), 0.0, 2.0), [0.5, 1.5, 1.5, 0.5, 0.5, 1.5]
    )


def test_a_reflected_walk_stays_in_the_workspace_and_turns_as_persistent():
    walk = RandomWalkTrajectory(step_length=0.3, persistence=0.9)
    positions = target_positions(walk, 2000, 0.1, np.random.default_rng(3), WORKSPACE)
    assert WORKSPACE.contains(positions).all()
    assert positions[:, 0].min() < -1.5 and positions[:, 0].max() > 2.5  # it crosses the workspace
    headings = random_walk_headings(walk, 500, np.random.default_rng(4))
    assert np.abs(np.diff(headings)).max() <= 0.1 * math.pi + 1e-12
    paper = RandomWalkTrajectory()  # persistence 0: the paper's draws, unchanged
    np.testing.assert_array_equal(
        random_walk_headings(paper, 50, np.random.default_rng(5)),
        np.random.default_rng(5).uniform(0.0, 2.0 * np.pi, 50),
    )


@pytest.mark.parametrize(
    "tracking, message",
    [
        ({"workspace": [1.0, -1.0, 0.0, 1.0]}, "tracking.workspace"),
        ({"found_std": 0.2}, "tracking.found_std"),
        ({"lost_std": -1.0}, "tracking.lost_std"),
        ({"workspace": [-1.0, 1.0, -1.0, 1.0]}, "trajectory: the figure eight"),
        ({"search_altitude": 3.5}, "tracking.search_altitude"),
    ],
)
def test_inconsistent_tracking_settings_are_refused(tracking, message):
    with pytest.raises(InputError, match=message):
        scenario_from_mapping({"tracking": tracking})


def test_the_margin_is_the_distance_covered_at_the_estimated_speed():
    scenario = scenario_from_mapping({"quadrotors": {"count": 2}})
    model = TeamModel.from_scenario(scenario)
    mean = np.zeros(model.layout.dim)
    mean[:6] = [0.0, 0.0, 1.5, 0.3, 0.0, 2.0]
    mean[6:10] = [0.1, 0.05, 0.6, -0.8]
    assert target_margin(model, mean, 0.3) == pytest.approx(0.3 * 1.0)
    assert target_margin(model, mean, 0.0) == 0.0
    plain = availabilities(model, mean, 5.0)
    shifted = availabilities(model, mean, 5.0, target_margin=0.3)
    sd = signed_distances(model, mean)
    for meas, a, b, d in zip(model.measurements, plain, shifted, sd, strict=True):
        if meas.body == TARGET:
            assert b == pytest.approx(1.0 / (1.0 + math.exp(5.0 * (d + 0.3))))
            assert b < a
        else:
            assert b == a
