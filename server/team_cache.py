"""The planning service's teams: one planner instance per team, kept between requests.

A team is opened on its first message (its liveliness token and ``cmd`` publisher are
declared then), at most ``max_teams`` at once: a new team beyond takes the place of the least
recently used team idle for ``evict_idle_s`` (evicted, counted), else it gets ``busy``. Its planner is kept for the
warm start and rebuilt when the method, the team size or the scenario changes, or on a
request's ``reset``. A team is released, with its token and publishers, after
``idle_release_s`` without traffic, on a client's ``release``, when evicted, or when the
service closes; releases (and evictions) are counted on the service's stats.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from server.config import undeclare_all
from server.errors import SchemaError
from server.schema import PlanRequest

log = logging.getLogger("occtrack.server.planner")


def default_method() -> str:
    """``ours`` once it is registered, else ``chain`` (looked up at request time)."""
    from solvers import PLANNERS

    return "ours" if "ours" in PLANNERS else "chain"


@dataclass
class Team:
    """One served team; only the worker thread changes it."""

    name: str
    token: Any  # liveliness token <prefix>/<team>/alive/planner
    cmd: Any  # publisher of <prefix>/<team>/cmd
    rng: np.random.Generator
    last_used: float  # time.monotonic() of the last message
    planner: Any = None
    planner_key: tuple | None = None  # what the planner was built from (method, scenario)
    raw_key: tuple | None = None  # the request settings last seen, to skip rebuilding the scenario
    model: Any = None
    base_deadline_ms: float = 0.0  # the scenario's planner deadline, for requests without one
    plans: int = 0
    estimator: Any = None  # server.measurements.TeamEstimator, made on the first measurements
    estimate: Any = None  # publisher of <prefix>/<team>/estimate


class ReleaseCounter(Protocol):
    teams_released: int
    teams_evicted: int


#: Declares a new team's Zenoh entities: ``name -> (liveliness token, cmd publisher)``.
OpenTeam = Callable[[str], tuple[Any, Any]]


class TeamCache(Mapping[str, Team]):
    """The served teams by name (a read-only mapping); opening and releasing are thread-safe."""

    def __init__(
        self,
        open_team: OpenTeam,
        stats: ReleaseCounter,
        max_teams: int,
        idle_release_s: float,
        seed: int,
        evict_idle_s: float = 10.0,
    ) -> None:
        self._open_team = open_team
        self._stats = stats
        self.max_teams = max_teams
        self.idle_release_s = idle_release_s
        self.evict_idle_s = evict_idle_s
        self.seed = seed
        self._teams: dict[str, Team] = {}
        self._lock = threading.Lock()

    def __getitem__(self, name: str) -> Team:
        return self._teams[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._teams)

    def names(self) -> list[str]:
        with self._lock:
            return sorted(self._teams)

    def _rng(self, name: str) -> np.random.Generator:
        return np.random.default_rng([self.seed, *name.encode()])

    def team(self, name: str) -> Team:
        """The team ``name``, opened if new (``busy`` beyond ``max_teams``); marks it used now."""
        team = self._teams.get(name)
        if team is not None:
            team.last_used = time.monotonic()
            return team
        if len(self._teams) >= self.max_teams:
            self._evict_one(name)
        token, cmd = self._open_team(name)
        team = Team(name, token, cmd, self._rng(name), time.monotonic())
        with self._lock:
            self._teams[name] = team
        log.info("serving team %s", name)
        return team

    def _evict_one(self, name: str) -> None:
        """Release the least recently used team idle for ``evict_idle_s`` to make room for
        ``name``; ``busy`` if every team was used more recently."""
        oldest = min(self._teams.values(), key=lambda team: team.last_used)
        idle_s = time.monotonic() - oldest.last_used
        if idle_s < self.evict_idle_s:
            raise SchemaError(
                "busy",
                f"team: the service already serves {len(self._teams)} teams (max_teams), the least recently used "
                f"one {idle_s:.1f} s ago (evicted after {self.evict_idle_s:g} s idle)",
            )
        log.info("evicting team %s (idle %.1f s) for team %s", oldest.name, idle_s, name)
        self.release(oldest)
        self._stats.teams_evicted += 1

    def planner_for(self, team: Team, request: PlanRequest):
        """The team's planner for ``request``: the kept one if built from the same method and
        scenario, else a new one (``unknown_method``, ``planner_failed`` when building fails)."""
        from occtrack.models import TeamModel
        from occtrack.scenario import scenario_to_mapping
        from solvers import PLANNERS, make_planner

        method = request.method or default_method()
        if method not in PLANNERS:
            known = ", ".join(sorted(PLANNERS))
            raise SchemaError("unknown_method", f"method: unknown planner {method!r} (known: {known})")
        scenario_json = json.dumps(request.scenario, sort_keys=True)
        raw_key = (method, PLANNERS[method], request.n_quads, request.horizon, scenario_json)
        if team.raw_key == raw_key:  # same request settings as last time: skip scenario building
            return team.planner
        scenario = request.build_scenario()
        key = (method, PLANNERS[method], json.dumps(scenario_to_mapping(scenario), sort_keys=True))
        team.raw_key = None
        if team.planner_key != key:
            try:
                model = TeamModel.from_scenario(scenario)
                planner = make_planner(method, scenario, model, team.rng)
            except SchemaError:
                raise
            except Exception as exc:
                log.exception("building planner %s failed", method)
                message = f"method: building {method} raised {type(exc).__name__}: {exc}"
                raise SchemaError("planner_failed", message) from None
            team.planner, team.planner_key, team.model = planner, key, model
            team.base_deadline_ms = scenario.planner.deadline_ms
        team.raw_key = raw_key
        return team.planner

    def reset_planner(self, team: Team, seed: int | None) -> None:
        """Forget the team's planner (rebuilt on this request, as a fresh ``make_planner``);
        with ``seed``, its random stream is the simulator's ``planner_rng(seed)``."""
        from occtrack.sim.run import planner_rng

        team.planner = team.planner_key = team.raw_key = None
        team.rng = planner_rng(seed) if seed is not None else self._rng(team.name)

    def release_idle(self) -> None:
        """Release every team without traffic for ``idle_release_s``."""
        now = time.monotonic()
        for team in list(self._teams.values()):
            if now - team.last_used > self.idle_release_s:
                self.release(team)

    def release_all(self) -> None:
        for team in list(self._teams.values()):
            self.release(team)

    def release(self, team: Team) -> None:
        with self._lock:
            self._teams.pop(team.name, None)
            self._stats.teams_released += 1  # with the removal: whoever sees the team gone sees the count
        undeclare_all([team.token, *([team.estimate] if team.estimate is not None else []), team.cmd])
        log.info("released team %s after %d plans", team.name, team.plans)
