"""One quadrotor of a decentralised team planning in a process of its own (Hausman et al. 2016, Sec. V).

:class:`AgentPlanner` is the per-quadrotor half of :mod:`solvers.decentralised`: at every MPC
step quadrotor ``agent`` runs ``rounds`` best responses (Eq. 6 over the joint belief, its own
``3 h`` controls free, its teammates' held at the plans it heard), announcing each one through
its :class:`PlanLinks` and, before rounds after the first, waiting (bounded by the links) for its
live teammates' plans of the previous round of the same step. The agents of a team run at
once, so the order is Jacobi: round ``r`` of every agent sees the round ``r - 1`` plans of the
others (round 0 their last round of the previous step), unless a teammate was faster and its
round ``r`` plan is already in (the newest plan heard is used).

What an agent assumes about a teammate ``j`` (as :mod:`solvers.plan_exchange`): its newest
plan, shifted by its age in steps with the last control held; a teammate the links report as
not alive, or never heard from, hovers (zero velocity). Every agent plans on the belief it is
given; it assumes its teammates got the same one.

Warm start: the agent's own previous plan shifted by one step, as in the joint method.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Protocol

import numpy as np

from solvers.base import Plan, PlanStats, PlanStatus
from solvers.blas import single_blas_thread
from solvers.decentralised import DecentralisedOptions, DecentralisedPlanner, RoundOrder
from solvers.plan_exchange import Announcement, shifted


class PlanLinks(Protocol):
    """How an agent's plans reach its teammates and theirs reach it (e.g. over Zenoh)."""

    def announce(self, step: int, round_: int, controls: np.ndarray, positions: np.ndarray) -> None:
        """Send this agent's plan ``controls`` ``(horizon, 3)`` m/s, made at ``step`` in round ``round_``,
        and the mean ``positions`` ``(horizon, 3)`` m they lead to."""

    def wait_round(self, step: int, round_: int) -> None:
        """Return once every live teammate's plan of ``(step, round_)`` or later is in, or at the
        links' deadline for one round."""

    def heard(self) -> dict[int, Announcement]:
        """The newest plan of every live teammate heard from (teammates not alive are left out)."""


class AgentPlanner:
    """Quadrotor ``agent``'s share of the decentralised method (see the module doc)."""

    def __init__(self, agent: int, planner: DecentralisedPlanner, links: PlanLinks, rounds: int | None = None) -> None:
        if not 0 <= agent < planner.n:
            raise ValueError(f"agent: must be in [0, {planner.n - 1}], got {agent}")
        self.agent, self.planner, self.links = agent, planner, links
        self.rounds = planner.settings.rounds if rounds is None else int(rounds)
        if self.rounds < 1:
            raise ValueError(f"rounds: must be >= 1, got {self.rounds}")
        self.name = planner.name
        self.n, self.horizon = planner.n, planner.horizon
        self.reset()

    def reset(self) -> None:
        self._own = np.zeros((self.horizon, 3))
        self._own_step: int | None = None
        #: The ``(step, round)`` of each teammate's plan in the last round's view (None: hover).
        self.used: list[tuple[int, int] | None] = [None] * self.n
        #: Compute time (ms) of the last plan, without the waits for teammates.
        self.compute_ms = 0.0
        #: MPC step of the last plan (None before the first).
        self.planned_step: int | None = None

    def _view(self, step: int) -> tuple[np.ndarray, list[tuple[int, int] | None]]:
        view = np.zeros((self.horizon, self.n, 3))
        used: list[tuple[int, int] | None] = [None] * self.n
        for j, message in self.links.heard().items():
            if j == self.agent or not 0 <= j < self.n or message.controls.shape != (self.horizon, 3):
                continue
            view[:, j] = shifted(message.controls, step - message.step)
            used[j] = (message.step, message.round)
        return view, used

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        """``rounds`` best responses at the belief ``(mean, cov)`` of time ``t`` (s). The plan's
        controls ``(horizon, n, 3)`` hold this agent's plan and its last view of the others'."""
        with single_blas_thread():
            return self._plan(np.asarray(mean, float), np.asarray(cov, float), float(t))

    def _plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started = time.perf_counter()
        step = int(round(t / self.planner.spec.model.dt))
        costs = self.planner.step_costs(mean, cov)
        compute_s = time.perf_counter() - started
        age = 0 if self._own_step is None else step - self._own_step
        own = np.clip(shifted(self._own, age), -self.planner.max_speed, self.planner.max_speed)
        budget_ms = self.planner.deadline_ms
        status, iterations, qp_iterations = PlanStatus.OK, 0, 0
        view = np.zeros((self.horizon, self.n, 3))
        for round_ in range(self.rounds):
            if round_ > 0:
                self.links.wait_round(step, round_ - 1)
            clock = time.perf_counter()
            view, self.used = self._view(step)
            view[:, self.agent] = own
            deadline = clock + max(budget_ms / 1e3 - compute_s, 0.0) if budget_ms > 0 else None
            response = self.planner.best_response(self.agent, view, costs, deadline)
            own = response.controls
            view[:, self.agent] = own
            status = response.status  # the last round's, as the joint method reports
            iterations += response.iterations
            qp_iterations += response.qp_iterations
            compute_s += time.perf_counter() - clock
            self.links.announce(step, round_, own, self.predicted_positions(mean, own))
        self._own, self._own_step = own, step
        self.planned_step = step
        self.compute_ms = compute_s * 1e3
        stats = PlanStats(status, iterations, qp_iterations, self.compute_ms)
        return Plan(view, stats)

    def predicted_positions(self, mean: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """This agent's mean position after each of ``controls`` ``(horizon, 3)``: ``x + dt u``
        summed (the quadrotor model of Sec. III-B.3 without noise), ``(horizon, 3)`` m."""
        layout = self.planner.spec.model.layout
        start = np.asarray(mean, float)[layout.quad(self.agent)]
        return start + np.cumsum(np.asarray(controls, float) * self.planner.spec.model.dt, axis=0)


def make_agent_planner(scenario, agent: int, links: PlanLinks, rounds: int | None = None):
    """Quadrotor ``agent``'s planner for ``scenario`` (its ``[planner]`` table; ``rounds`` overrides
    ``planner.rounds``), wrapped in the lost-target search of :mod:`solvers.recovery` as the joint
    method is: the search points are a function of the shared belief, so every agent computes the
    same ones and flies its own."""
    from occtrack.models import TeamModel
    from solvers import _planner_options, with_recovery
    from solvers.problem import spec_from_scenario

    settings = scenario.planner
    options = DecentralisedOptions.from_settings(settings)
    options = dataclasses.replace(options, rounds=options.rounds if rounds is None else rounds, order=RoundOrder.JACOBI)
    core = DecentralisedPlanner(
        "decentralised",
        spec_from_scenario(scenario),
        scenario.quadrotors.max_speed,
        settings.availability_slope,
        settings.deadline_ms,
        _planner_options(settings),
        options,
        np.random.default_rng(0),  # draws only the simulated losses, unused here
    )
    return with_recovery(AgentPlanner(agent, core, links), scenario, TeamModel.from_scenario(scenario))
