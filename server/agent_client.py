"""The simulator's side of a decentralised team over Zenoh: beliefs out, each agent's command in.

``occtrack simulate SCENARIO --method decentralised --via-zenoh ENDPOINT --agents TEAM`` runs the
simulator with an :class:`AgentTeamPlanner` in place of the planner; the quadrotors are planned
by ``occtrack serve agent --team TEAM --quad I`` processes, one per quadrotor. At every step:

1. the joint belief (the simulator's joint EKF, fed by the whole team's measurements) goes out on
   ``<prefix>/<team>/belief`` in the planning service's belief schema, with the whole scenario
   (and ``"reset": true`` at the start of a run);
2. the planner waits for the command of time ``t`` on ``<prefix>/<team>/agent/<i>/cmd`` from every
   agent whose token ``<prefix>/<team>/alive/agent/<i>`` was there when the belief went out and is
   still there, at most ``timeout`` s, putting the same belief again every ``resend_s`` s while one
   is missing (a belief that reached a just-joined agent too early, a dropped command: an agent
   answers a repeated belief with its command again);
3. a quadrotor without a command hovers (zero velocity; the simulator's altitude hold still acts).

The plan it returns holds each agent's own planned controls (zero rows for the missing ones),
the agents' compute times (``solve_ms_q<i>``, NaN where missing) and the most severe status.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from server.agent_links import AgentRoster
from server.agent_schema import AgentCommand, decode_agent_command
from server.config import ZenohSettings, client_settings, open_session, undeclare_all
from server.errors import SchemaError
from server.keys import AgentLeaf, TeamLeaf, agent_key, agent_of, team_key
from server.schema import ENCODING, PlanRequest
from solvers.base import Plan, PlanStats, PlanStatus
from solvers.decentralised import _SEVERITY

log = logging.getLogger("occtrack.agent")


class AgentTeamPlanner:
    """Plan through agent processes (see the module doc); use as a context manager."""

    name = "decentralised"
    reports_agent_times = True

    def __init__(
        self,
        config: ZenohSettings | str | list[str],
        scenario,
        team: str,
        seed: int | None = None,
        prefix: str = "occtrack",
        timeout: float = 30.0,
        connect_timeout: float | None = 10.0,
        resend_s: float = 1.0,
    ) -> None:
        import zenoh

        from occtrack.errors import InputError
        from occtrack.scenario import scenario_to_mapping
        from server.keys import is_prefix, is_team_name

        if not is_team_name(team):
            raise InputError(f"--agents: {team!r} must be a team name of 1 to 64 letters, digits, '_', '.', '-'")
        if not is_prefix(prefix):
            raise InputError(f"prefix: {prefix!r} must be key chunks of letters, digits, '_', '.', '-'")
        connect_timeout = 10.0 if connect_timeout is None else connect_timeout
        self.team, self.prefix, self.seed, self.timeout, self.resend_s = team, prefix, seed, timeout, resend_s
        self.n, self.horizon = scenario.quadrotors.count, scenario.planner.horizon
        self._scenario = scenario_to_mapping(scenario)
        self._reset_pending = True
        self._cond = threading.Condition()
        self._cmds: dict[int, AgentCommand] = {}
        #: Commands received per agent, and steps each agent's quadrotor hovered for want of one.
        self.received = np.zeros(self.n, int)
        self.missing = np.zeros(self.n, int)
        self.bad_messages = 0
        #: Beliefs put again because an expected agent had not answered within ``resend_s``.
        self.resends = 0
        settings = client_settings(config) if isinstance(config, (str, list)) else config
        self._entities: list[Any] = []
        self._session = open_session(settings)
        try:
            keep = self._entities.append
            self.roster = AgentRoster(self._session, prefix, team, self._cond, keep)
            keep(self._session.declare_subscriber(agent_key(prefix, team, "*", AgentLeaf.CMD), self._on_cmd))
            self._belief = self._session.declare_publisher(
                team_key(prefix, team, TeamLeaf.BELIEF),
                encoding=ENCODING,
                congestion_control=zenoh.CongestionControl.BLOCK,  # every step's belief must go out
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True,
            )
            keep(self._belief)
            if not self.wait_for_agents(range(self.n), connect_timeout):
                absent = sorted(set(range(self.n)) - self.roster.alive())
                raise ConnectionError(
                    f"agent(s) {', '.join(map(str, absent))} of team {team} not alive within {connect_timeout:g} s "
                    f"(start `occtrack serve agent --team {team} --quad I` for each)"
                )
        except BaseException:
            self.close()
            raise

    def wait_for_agents(self, agents, timeout: float) -> bool:
        """Whether every agent of ``agents`` is alive, waiting up to ``timeout`` s; also waits for
        the belief publisher to match a subscriber (slow joiner)."""
        deadline = time.monotonic() + timeout
        wanted = set(agents)
        with self._cond:
            while not wanted <= self.roster.alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
        while not self._belief.matching_status.matching:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _on_cmd(self, sample) -> None:
        try:
            agent = agent_of(str(sample.key_expr))
            command = decode_agent_command(sample.payload.to_bytes())
            if command.agent != agent or agent >= self.n:
                raise SchemaError("wrong_dimension", f"agent: {command.agent} on the key of agent {agent}")
            with self._cond:
                self._cmds[agent] = command
                self._cond.notify_all()
        except SchemaError as exc:
            self.bad_messages += 1
            log.warning("bad command on %s dropped: %s: %s", str(sample.key_expr)[:120], exc.code, exc)
        except Exception:
            log.exception("command callback failed")

    def reset(self) -> None:
        """The next belief carries ``"reset": true`` (and the run's seed): the agents start afresh."""
        self._reset_pending = True

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started = time.perf_counter()
        options: dict[str, Any] = {"method": "decentralised", "scenario": self._scenario}
        if self._reset_pending:
            options.update(reset=True, seed=self.seed)
        request = PlanRequest.from_belief(mean, cov, float(t), **options)
        payload = request.encode()
        with self._cond:
            expected = self.roster.alive() & set(range(self.n))
        self._belief.put(payload)
        self._reset_pending = False
        sent = time.monotonic()
        deadline = sent + self.timeout
        with self._cond:
            while True:
                waiting = [j for j in expected if self.roster.is_alive(j) and not self._has(j, request.t)]
                now = time.monotonic()
                if not waiting or now >= deadline:
                    break
                if now - sent >= self.resend_s:
                    # A belief missed by an agent that had just joined, or a command dropped on the way:
                    # the same payload again (an agent that has planned it repeats its command).
                    self._belief.put(payload)
                    self.resends += 1
                    sent = now
                self._cond.wait(min(deadline - now, self.resend_s - (now - sent), 0.05))
            got = {j: c for j, c in self._cmds.items() if self._has(j, request.t)}
        return self._joint_plan(got, started)

    def _has(self, agent: int, t: float) -> bool:
        command = self._cmds.get(agent)
        return command is not None and command.t == t

    def _joint_plan(self, got: dict[int, AgentCommand], started: float) -> Plan:
        controls = np.zeros((self.horizon, self.n, 3))
        agent_ms = np.full(self.n, np.nan)
        statuses = []
        for j in range(self.n):
            command = got.get(j)
            if command is None:
                self.missing[j] += 1
                continue
            self.received[j] += 1
            rows = np.minimum(np.arange(self.horizon), len(command.controls) - 1)  # a shorter plan: last held
            controls[:, j] = command.controls[rows]
            agent_ms[j] = command.solve_ms
            try:
                statuses.append(PlanStatus.parse(command.status))
            except ValueError:
                statuses.append(PlanStatus.FAILED)
        status = min(statuses, key=_severity) if statuses else PlanStatus.FALLBACK_HOVER
        iterations = max((c.iterations for c in got.values()), default=0)
        stats = PlanStats(
            status, iterations, 0, (time.perf_counter() - started) * 1e3, agent_solve_ms=tuple(map(float, agent_ms))
        )
        return Plan(controls, stats)

    def last_commands(self) -> dict[int, AgentCommand]:
        with self._cond:
            return dict(self._cmds)

    def close(self) -> None:
        undeclare_all(self._entities)
        if self._session is not None:
            try:
                self._session.close()
            finally:
                self._session = None

    def __enter__(self) -> AgentTeamPlanner:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _severity(status: PlanStatus) -> int:
    """Rank for "the most severe status" (the search's ``lost``/``recovering`` first: the team searches)."""
    return _SEVERITY.index(status) if status in _SEVERITY else -1
