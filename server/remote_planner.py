"""A :class:`occtrack.sim.planner.Planner` that plans through a running planning service.

``occtrack simulate SCENARIO --via-zenoh ENDPOINT`` runs the simulator with this object in
place of the in-process planner, so the closed loop goes over the network:

    with RemotePlanner("tcp/127.0.0.1:7447", "ours", scenario, seed=0) as planner:
        log = simulate(scenario, planner, seed=0)

Every ``plan`` call is one ``<prefix>/<team>/plan`` query carrying the belief, the method and
the whole scenario (so the service plans with exactly the simulator's camera, cost and model
parameters). The query's JSON carries the doubles exactly (shortest round-trip repr), so the
service plans on bit-identical inputs.

Reset, for in-process/remote equality: :meth:`reset` (called by the simulator at the start of
a run) makes the next request carry ``"reset": true`` and ``"seed": <run seed>``; the service
then drops the team's planner (its warm start) and builds a fresh one whose random stream is
the simulator's ``planner_rng(seed)``, exactly as the in-process ``make_planner(method,
scenario, model, planner_rng(seed))``. Each :class:`RemotePlanner` also uses its own team
name (``sim-<random hex>`` unless given), so two simulators never share a planner.

With ``agents=TEAM`` (``simulate --method decentralised --via-zenoh ENDPOINT --agents TEAM``)
the object made is a :class:`server.agent_client.AgentTeamPlanner` instead: the team's
``occtrack serve agent`` processes plan, one per quadrotor (this class is the entry point of the
``zenoh`` planner transport, so the choice is made here).
"""

from __future__ import annotations

import secrets
from typing import Any

import numpy as np

from server.client import PlannerClient, ServiceError
from server.config import ZenohSettings
from solvers.base import Plan, PlanStats, PlanStatus

#: Seconds to wait for the service when a RemotePlanner opens (``connect_timeout=None``).
DEFAULT_CONNECT_TIMEOUT_S = 10.0


class RemotePlanner:
    """Plan over Zenoh; use as a context manager (closes the session)."""

    def __new__(
        cls, config, method: str, scenario, seed: int | None = None, *args: Any, agents: str | None = None, **kw
    ):
        if agents is None:
            return super().__new__(cls)
        from occtrack.errors import InputError
        from server.agent_client import AgentTeamPlanner

        if method != "decentralised":
            raise InputError(f"--agents: only with --method decentralised (method is {method!r})")
        return AgentTeamPlanner(config, scenario, agents, seed=seed, **kw)

    def __init__(
        self,
        config: ZenohSettings | str | list[str],
        method: str,
        scenario,
        seed: int | None = None,
        team: str | None = None,
        prefix: str = "occtrack",
        timeout: float = 30.0,
        connect_timeout: float | None = None,
        agents: None = None,
    ) -> None:
        from occtrack.scenario import scenario_to_mapping

        if connect_timeout is None:
            connect_timeout = DEFAULT_CONNECT_TIMEOUT_S
        self.name = method
        self.method = method
        self.seed = seed
        self.timeout = timeout
        self._scenario = scenario_to_mapping(scenario)
        self._reset_pending = True
        self.team = team or f"sim-{secrets.token_hex(4)}"
        self.client = PlannerClient(self.team, config, prefix=prefix, connect_timeout=connect_timeout)
        self.calls = 0
        if not self.client.wait_for_service(connect_timeout):
            self.client.close()
            raise ConnectionError(f"no planner service serves {self.client.plan_key} within {connect_timeout:g} s")

    def reset(self) -> None:
        """The next request asks the service for a fresh planner (see the module docstring)."""
        self._reset_pending = True

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        from server.schema import PlanRequest

        options: dict[str, Any] = {"method": self.method, "scenario": self._scenario}
        if self._reset_pending:
            options["reset"] = True
            options["seed"] = self.seed
        request = PlanRequest.from_belief(mean, cov, float(t), **options)
        reply = self.client.plan(request, timeout=self.timeout)
        self._reset_pending = False
        self.calls += 1
        try:
            status = PlanStatus.parse(reply.status)
        except ValueError as exc:
            raise ServiceError("internal", f"the service's reply breaks the protocol: {exc}") from None
        return Plan(
            np.array(reply.plan, dtype=float), PlanStats(status, iterations=reply.iterations, solve_ms=reply.solve_ms)
        )

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> RemotePlanner:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


__all__ = ["RemotePlanner", "ServiceError"]
