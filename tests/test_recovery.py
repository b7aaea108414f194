"""The search for a lost target (solvers/recovery.py) and its hand-over to the planner."""

import math

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.metrics import run_metrics
from occtrack.models import TeamModel
from occtrack.scenario import scenario_from_mapping
from occtrack.sim.planner_registry import make_planner
from occtrack.sim.run import planner_rng, simulate
from occtrack.tracking import Workspace
from solvers.base import Plan, PlanStats, PlanStatus
from solvers.recovery import RecoveringPlanner, SearchSettings, TargetSearch, plan_pass


def test_a_pass_sweeps_the_whole_rectangle_in_lanes_one_line_apart():
    workspace = Workspace(-10.0, 10.0, -10.0, 10.0)
    axes = np.array([[1.0, 0.0], [0.0, 1.0]])  # long side along x
    sweep = plan_pass(np.array([-9.0, -9.0]), np.zeros(2), axes, np.array([4.0, 5.0]), 4.0, workspace)
    lanes = sorted({round(float(y), 9) for _, y in sweep.waypoints[1:]})
    assert lanes == [-3.0, 0.0, 3.0]
    # the line (4 m long, across y) at lanes -3, 0, 3 covers y in [-5, 5]; each lane spans x in [-4, 4]
    assert min(lanes) - 2.0 <= -5.0 and max(lanes) + 2.0 >= 5.0
    assert np.all(np.diff(lanes) <= 4.0 + 1e-9)
    xs = sweep.waypoints[1:, 0]
    assert set(np.round(xs, 9)) == {-4.0, 4.0}
    np.testing.assert_allclose(sweep.waypoints[1], [-4.0, -3.0])  # starts at the corner nearest the team
    assert sweep.point(0.0) == pytest.approx(sweep.waypoints[0])
    np.testing.assert_allclose(sweep.point(1e9), sweep.waypoints[-1])
    small = plan_pass(np.zeros(2), np.zeros(2), axes, np.array([1.0, 1.0]), 4.0, workspace)
    assert len(small.waypoints) == 3  # one lane suffices


class Recorder:
    name = "recorder"

    def __init__(self, n):
        self.calls, self.resets, self.n = 0, 0, n

    def reset(self):
        self.resets += 1

    def plan(self, mean, cov, t):
        self.calls += 1
        return Plan(np.full((1, self.n, 3), 0.25), PlanStats(PlanStatus.OK))


def _setup(n=3):
    scenario = scenario_from_mapping({"quadrotors": {"count": n}})
    model = TeamModel.from_scenario(scenario)
    mean = np.zeros(model.layout.dim)
    mean[: 3 * n] = np.asarray(scenario.quadrotors.start_positions()).ravel()
    return scenario, model, mean, initial_covariance(model, scenario)


def test_a_tracked_target_leaves_the_planner_alone_and_a_lost_one_starts_a_search():
    scenario, model, mean, cov = _setup()
    inner = Recorder(3)
    planner = RecoveringPlanner(inner, model, SearchSettings.from_scenario(scenario))
    plan = planner.plan(mean, cov, 0.0)
    assert plan.stats.status is PlanStatus.OK and inner.calls == 1
    lost = cov.copy()
    lost[9:11, 9:11] *= (0.3 / 0.05) ** 2  # position std 0.3 m > lost_std
    statuses = [planner.plan(mean, lost * (1 + 0.1 * k), 0.1 * (k + 1)).stats.status for k in range(5)]
    assert statuses == [PlanStatus.LOST] + [PlanStatus.RECOVERING] * 4
    assert inner.calls == 1  # the search flew, not the planner
    plan = planner.plan(mean, cov, 1.0)  # found again: the planner takes over afresh
    assert plan.stats.status is PlanStatus.OK and inner.calls == 2 and inner.resets == 2


def test_the_search_lines_the_footprints_up_at_the_search_altitudes():
    scenario, model, mean, cov = _setup()
    search = TargetSearch(model, SearchSettings.from_scenario(scenario))
    cov = cov.copy()
    cov[9:11, 9:11] = np.diag([4.0, 0.25])  # wide along x: too wide to watch at once
    search.start(mean, cov, 0.0)
    goals = search.goals(mean, cov, 0.0)
    np.testing.assert_allclose(goals[:, 2], scenario.search_altitude - 0.2 * np.arange(3))
    pairs = np.sort([np.linalg.norm(goals[i, :2] - goals[j, :2]) for i in range(3) for j in range(i + 1, 3)])
    np.testing.assert_allclose(pairs, [2 * search.half_width, 2 * search.half_width, 4 * search.half_width])
    assert search.half_width == pytest.approx((scenario.search_altitude - 0.4) * math.tan(scenario.camera.half_angle_x))
    controls = search.controls(mean, cov, 0.0)
    assert controls.shape == (1, 3, 3) and np.abs(controls).max() <= scenario.quadrotors.max_speed


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_target_lost_from_the_start_is_found(seed):
    """The target waits 2 m away from where the team believes it is (initial std 1 m):
    lost from the first step, the search finds it and tracking resumes."""
    scenario = scenario_from_mapping(
        {
            "steps": 250,
            "target": {"initial_std": 1.0},
            "trajectory": {"kind": "waypoints", "points": [[0.0, 1.6, -1.2]]},
        }
    )
    log = simulate(scenario, make_planner("ours", scenario, TeamModel.from_scenario(scenario), planner_rng(seed)), seed)
    metrics = run_metrics(log)
    assert PlanStatus.LOST in log.statuses and PlanStatus.RECOVERING in log.statuses
    assert metrics["losses"] >= 1 and not metrics["lost_at_end"]
    errors = np.linalg.norm(log.target_est[-50:, :2] - log.target_true[-50:, :2], axis=1)
    assert errors.mean() < 0.2  # found: the last 5 s track it (the team is far from the global camera)
