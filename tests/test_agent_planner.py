"""``solvers.agent.AgentPlanner``: one quadrotor's share of the decentralised method, checked
against the joint in-process method where the two must agree exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from occtrack.models import TeamModel
from occtrack.scenario import load_scenario
from occtrack.sim.run import simulate
from solvers import make_planner
from solvers.agent import AgentPlanner, make_agent_planner
from solvers.plan_exchange import Announcement, shifted
from solvers.recovery import RecoveringPlanner


class Links:
    """In-memory links: a fixed set of teammates' announcements; records what is announced."""

    def __init__(self, heard=None):
        self._heard = dict(heard or {})
        self.announced, self.waits = [], []

    def announce(self, step, round_, controls, positions):
        self.announced.append((step, round_, np.array(controls), np.array(positions)))

    def wait_round(self, step, round_):
        self.waits.append((step, round_))

    def heard(self):
        return dict(self._heard)


def _scenario(loss=0.0, rounds=2):
    scenario = load_scenario("figure8").replace(steps=12)
    return scenario.replace(planner=dataclasses.replace(scenario.planner, plan_loss=loss, rounds=rounds))


def test_an_agent_that_hears_nobody_plans_as_the_joint_method_with_every_plan_lost():
    """With every plan lost, each quadrotor of the joint method best-responds to hovering
    teammates from its own shifted warm start: exactly what a lone agent process does."""
    scenario = _scenario(loss=1.0)
    joint = make_planner("decentralised", scenario, TeamModel.from_scenario(scenario), np.random.default_rng(0))
    reference = simulate(scenario, joint, 3)
    # The same seeded run with the three agents side by side: the same controls give the same
    # beliefs, so the runs agree step by step exactly as long as every agent does.
    agents = [make_agent_planner(scenario, i, Links()) for i in range(3)]
    replay = simulate(scenario, _Combined(agents), 3)
    np.testing.assert_array_equal(replay.controls, reference.controls)


class _Combined:
    """The three agent planners as one planner (each contributes its own row)."""

    name = "decentralised"

    def __init__(self, agents):
        self.agents = agents

    def reset(self):
        for agent in self.agents:
            agent.reset()

    def plan(self, mean, cov, t):
        plans = [agent.plan(mean, cov, t) for agent in self.agents]
        controls = np.stack([p.controls[:, i] for i, p in enumerate(plans)], axis=1)
        return dataclasses.replace(plans[0], controls=controls)


def test_teammates_plans_are_held_shifted_by_their_age_and_announced_every_round():
    scenario = _scenario(rounds=3)
    old = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    links = Links({1: Announcement(1, 4, 2, old), 0: Announcement(0, 4, 0, old * 2)})  # 0 is the agent itself
    planner = make_agent_planner(scenario, 0, links)
    assert isinstance(planner, RecoveringPlanner) and isinstance(planner.inner, AgentPlanner)
    agent = planner.inner
    from server.testing import sample_belief  # a belief with the scenario's start positions

    mean, cov = sample_belief(3, seed=1)
    plan = agent.plan(mean, cov, 6 * scenario.dt)  # step 6: teammate 1's plan of step 4 is 2 steps old
    np.testing.assert_array_equal(plan.controls[:, 1], shifted(old, 2))
    np.testing.assert_array_equal(plan.controls[:, 2], 0.0)  # never heard from: hovers
    assert agent.used == [None, (4, 2), None]  # its own announcement is never used as a teammate's
    assert [a[:2] for a in links.announced] == [(6, 0), (6, 1), (6, 2)] and links.waits == [(6, 0), (6, 1)]
    step, _, controls, positions = links.announced[-1]
    np.testing.assert_array_equal(plan.controls[:, 0], controls)
    np.testing.assert_allclose(positions, mean[0:3] + np.cumsum(controls * scenario.dt, axis=0), atol=1e-15)
    assert np.all(np.abs(controls) <= scenario.quadrotors.max_speed)
    assert plan.stats.solve_ms > 0 and agent.planned_step == 6


def test_bad_agent_index_and_rounds_are_refused():
    scenario = _scenario()
    with pytest.raises(ValueError, match="agent"):
        make_agent_planner(scenario, 3, Links())
    with pytest.raises(ValueError, match="rounds"):
        make_agent_planner(scenario, 0, Links(), rounds=0)
