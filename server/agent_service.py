"""``occtrack serve agent``: one quadrotor of a decentralised team, planning in its own process.

Agent ``i`` of team ``T`` (``docs/protocol.md``, "Decentralised agents"):

* subscribes to the team's beliefs on ``<prefix>/<team>/belief`` (the planning service's belief
  schema, latest wins) and plans on each with :class:`solvers.agent.AgentPlanner`: ``rounds``
  best responses, each announced on ``<prefix>/<team>/agent/<i>/plan``, waiting before each
  later round at most ``round_timeout_s`` for the live teammates' plans of the round before
  (:class:`server.agent_links.ZenohPlanLinks`);
* publishes its quadrotor's command on ``<prefix>/<team>/agent/<i>/cmd``
  (:class:`server.agent_schema.AgentCommand`);
* holds the liveliness token ``<prefix>/<team>/alive/agent/<i>`` while it runs, declared after
  its subscribers, so whoever sees the token can reach it.

A belief equal to the last one planned (the simulator repeats a belief while a command is
missing) is answered with the same command again, without planning. A bad belief or plan is one
log line and is dropped; the agent keeps serving. ``close`` (also on
SIGINT/SIGTERM through :func:`serve`) undeclares everything and closes the session.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.agent_links import ZenohPlanLinks
from server.agent_schema import AgentCommand
from server.config import ZenohSettings
from server.errors import SchemaError
from server.keys import AgentLeaf, TeamLeaf, agent_alive_key, agent_key, team_key
from server.schema import DEFAULT_MAX_PAYLOAD_BYTES, ENCODING, check_encoding, decode_plan_request
from server.service_base import ErrorCounts, ZenohService

log = logging.getLogger("occtrack.agent")


@dataclass(frozen=True)
class AgentSettings:
    """One agent process of a decentralised team."""

    team: str
    agent: int = field(metadata={"doc": "index i of this agent's quadrotor in the team's beliefs"})
    prefix: str = "occtrack"
    rounds: int | None = field(default=None, metadata={"doc": "rounds K per step (None: planner.rounds)"})
    round_timeout_s: float = field(
        default=0.5, metadata={"unit": "s", "doc": "longest wait for the teammates' plans of one round"}
    )
    max_payload_bytes: int = field(default=DEFAULT_MAX_PAYLOAD_BYTES, metadata={"unit": "bytes"})

    def __post_init__(self) -> None:
        from occtrack.errors import InputError
        from server.keys import is_prefix, is_team_name

        if not is_team_name(self.team):
            raise InputError(f"--team: {self.team!r} must be 1 to 64 letters, digits, '_', '.', '-'")
        if not is_prefix(self.prefix):
            raise InputError(f"--prefix: {self.prefix!r} must be key chunks of letters, digits, '_', '.', '-'")
        if not 0 <= self.agent < 64:
            raise InputError(f"--quad: must be in [0, 63], got {self.agent}")
        if self.rounds is not None and not 1 <= self.rounds <= 99:
            raise InputError(f"--rounds: must be in [1, 99], got {self.rounds}")
        if not 0 < self.round_timeout_s <= 60:
            raise InputError(f"--round-timeout: must be in (0, 60000] ms, got {self.round_timeout_s * 1e3:g}")


@dataclass
class AgentStats(ErrorCounts):
    beliefs: int = 0
    beliefs_dropped: int = 0  # replaced by a newer one before planning
    cmds: int = 0
    plans_heard: int = 0  # teammates' plans received
    bad_plans: int = 0  # ... of which refused
    round_timeouts: int = 0  # rounds that went ahead without every live teammate's plan


class AgentService(ZenohService):
    """Agent ``settings.agent`` of ``settings.team`` (see the module doc). Use as a context manager."""

    worker_name = "occtrack-agent-worker"
    worker_log = log

    def __init__(self, zenoh_settings: ZenohSettings, settings: AgentSettings) -> None:
        super().__init__(zenoh_settings, AgentStats())
        self.settings = settings
        self._cond = threading.Condition()
        self._waiting: tuple[bytes, Any] | None = None
        self._planner = None
        self._planner_key: str | None = None
        self._last_t: float | None = None
        self._last: tuple[bytes, bytes] | None = None  # the last belief planned and its command
        self.links: ZenohPlanLinks | None = None

    def _declare(self) -> None:
        import zenoh

        s, session = self.settings, self._session
        self.links = ZenohPlanLinks(
            session, s.prefix, s.team, s.agent, s.round_timeout_s, self._stopping, self._keep, s.max_payload_bytes
        )
        self._cmd = self._keep(
            session.declare_publisher(
                agent_key(s.prefix, s.team, s.agent, AgentLeaf.CMD),
                encoding=ENCODING,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True,
            )
        )
        self._keep(session.declare_subscriber(team_key(s.prefix, s.team, TeamLeaf.BELIEF), self._on_belief))
        self._keep(session.liveliness().declare_token(agent_alive_key(s.prefix, s.team, s.agent)))

    def _wake(self) -> None:
        with self._cond:
            self._cond.notify_all()
        if self.links is not None:
            self.links.wake()

    def _drain(self) -> None:
        if self.links is not None:
            links = self.links
            self.stats.plans_heard, self.stats.bad_plans = links.plans_heard, links.bad_plans
            self.stats.round_timeouts = links.round_timeouts

    def _on_belief(self, sample) -> None:
        try:
            with self._cond:
                self.stats.beliefs += 1
                if self._waiting is not None:
                    self.stats.beliefs_dropped += 1  # latest wins
                self._waiting = (sample.payload.to_bytes(), sample.encoding)
                self._cond.notify_all()
        except Exception:
            log.exception("belief callback failed")

    def _work(self, timeout_s: float) -> None:
        with self._cond:
            if self._waiting is None:
                self._cond.wait(timeout_s)
            taken, self._waiting = self._waiting, None
        if taken is None or self._stopping.is_set():
            return
        try:
            self._plan(*taken)
        except SchemaError as exc:
            self.stats.count_error(exc.code)
            log.warning("bad belief dropped: %s: %s", exc.code, exc)

    def _planner_for(self, request):
        from occtrack.scenario import scenario_to_mapping
        from solvers.agent import make_agent_planner

        scenario = request.build_scenario()
        key = json.dumps(scenario_to_mapping(scenario), sort_keys=True)
        if key != self._planner_key:
            self._planner = make_agent_planner(scenario, self.settings.agent, self.links, self.settings.rounds)
            self._planner_key, self._last_t = key, None
            self.links.dt = scenario.dt
            log.info("planner for %d quadrotors, horizon %d", request.n_quads, scenario.planner.horizon)
        return self._planner

    def _plan(self, payload: bytes, encoding: Any) -> None:
        if self._last is not None and payload == self._last[0]:
            self._cmd.put(self._last[1])  # the simulator repeats a belief until every command is in
            self.stats.cmds += 1
            return
        check_encoding(encoding)
        request = decode_plan_request(payload, self.settings.max_payload_bytes)
        agent = self.settings.agent
        if agent >= request.n_quads:
            raise SchemaError("wrong_dimension", f"quads: {request.n_quads} quadrotors, no quadrotor {agent}")
        planner = self._planner_for(request)
        if request.reset:
            planner.reset()
            self._last_t = None
        elif self._last_t is not None and request.t <= self._last_t:
            raise SchemaError(
                "out_of_order", f"t: {request.t!r} is not after the last belief planned, {self._last_t!r}"
            )
        self._last_t = request.t
        started = time.perf_counter()
        plan = planner.plan(request.mean, request.cov, request.t)
        controls = np.asarray(plan.controls, float)[:, agent]
        inner = getattr(planner, "inner", planner)
        positions = inner.predicted_positions(request.mean, controls)
        fresh = inner.planned_step == int(round(request.t / self.links.dt))  # False while the team searches
        used = [None if u is None or not fresh else (u[0] * self.links.dt, u[1]) for u in inner.used]
        used[agent] = None
        command = AgentCommand(
            t=request.t,
            agent=agent,
            u=controls[0],
            controls=controls,
            positions=positions,
            rounds=inner.rounds if fresh else 0,
            status=str(plan.stats.status),
            iterations=int(plan.stats.iterations),
            solve_ms=float(plan.stats.solve_ms) if np.isfinite(plan.stats.solve_ms) else 0.0,
            teammates=tuple(used),
        )
        encoded = command.encode()
        self._last = (payload, encoded)
        if self._stopping.is_set():
            return  # closing: the publisher may be gone already
        self._cmd.put(encoded)
        self.stats.cmds += 1
        log.debug("t %.2f: cmd after %.1f ms", request.t, (time.perf_counter() - started) * 1e3)


def serve(zenoh_settings: ZenohSettings, settings: AgentSettings, stop, on_ready=None) -> AgentStats:
    """Run an agent until ``stop`` is set (by a signal handler), then close it."""
    with AgentService(zenoh_settings, settings) as service:
        if on_ready is not None:
            on_ready(service)
        while not stop.wait(0.2):
            pass
    return service.stats


__all__ = ["AgentService", "AgentSettings", "AgentStats", "serve"]
