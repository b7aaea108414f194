"""The planning service: ``occtrack serve planner`` (protocol in ``docs/protocol.md``).

Under ``<prefix>`` (default ``occtrack``) and a team name:

* queryable ``<prefix>/*/plan``: a :class:`~server.schema.PlanRequest` in, a
  :class:`~server.schema.PlanReply` or an error reply out;
* subscriber ``<prefix>/*/belief`` -> publication on ``<prefix>/<team>/cmd`` (errors on
  ``<prefix>/<team>/error``); only the latest unplanned belief of a team is kept;
* subscriber ``<prefix>/*/measurements`` (measurement mode, :mod:`server.measurements`):
  every message is fused in arrival order by the team's joint EKF; the belief goes out on
  ``<prefix>/<team>/estimate`` after each message, a plan on ``cmd`` after each batch;
* liveliness token ``<prefix>/<team>/alive/planner`` while the team is served.

Threads. Zenoh callbacks only parse the key, check the size and queue the work (they never
plan and never raise); one worker thread decodes, plans and answers, alternating between
queued queries, teams with a pending belief and teams with queued measurements. Each team has its own planner instance (warm
start), rebuilt when the method, the team size or the scenario changes, and is released
with its token after ``idle_release_s`` without traffic. :meth:`PlannerService.close`
undeclares everything, answers queued queries with ``shutting_down`` and closes the session.
"""

from __future__ import annotations

import collections
import json
import logging
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.config import ZenohSettings, open_session, undeclare_all
from server.schema import (
    DEFAULT_MAX_PAYLOAD_BYTES,
    ENCODING,
    PlanReply,
    PlanRequest,
    SchemaError,
    check_encoding,
    decode_plan_request,
)

log = logging.getLogger("occtrack.server.planner")

TEAM_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
PREFIX_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$")


def default_method() -> str:
    """``ours`` once it is registered, else ``chain`` (looked up at request time)."""
    from solvers import PLANNERS

    return "ours" if "ours" in PLANNERS else "chain"


@dataclass(frozen=True)
class ServiceSettings:
    """Behaviour of the planning service (times in s, sizes in bytes)."""

    prefix: str = "occtrack"
    idle_release_s: float = 300.0  # s without traffic before a team's planner and token go
    max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES  # bytes; larger requests get too_large
    max_teams: int = 64  # teams served at once; a new team beyond gets busy
    max_queued_queries: int = 256  # queries waiting for the worker; beyond, busy
    max_queued_measurements: int = 1024  # measurement messages waiting per team; beyond, busy
    seed: int = 0  # seed of the random generator handed to each team's planner

    def __post_init__(self) -> None:
        from occtrack.errors import InputError

        if not PREFIX_PATTERN.match(self.prefix):
            raise InputError(f"--prefix: {self.prefix!r} must be key chunks of letters, digits, '_', '.', '-' separated by '/'")
        if not self.idle_release_s > 0:
            raise InputError(f"--idle-release: must be > 0 s, got {self.idle_release_s}")
        for name in ("max_payload_bytes", "max_teams", "max_queued_queries", "max_queued_measurements"):
            if getattr(self, name) < 1:
                raise InputError(f"{name}: must be >= 1, got {getattr(self, name)}")


@dataclass
class _Team:
    name: str
    token: Any
    cmd: Any
    rng: np.random.Generator
    last_used: float
    planner: Any = None
    planner_key: tuple | None = None
    raw_key: tuple | None = None
    model: Any = None
    base_deadline_ms: float = 0.0
    plans: int = 0
    estimator: Any = None  # server.measurements.TeamEstimator, made on the first measurements
    estimate: Any = None  # publisher of <prefix>/<team>/estimate


@dataclass
class _Job:
    kind: str  # "query", "belief" or "measurements"
    team: str
    payload: bytes
    received: float  # time.monotonic() at arrival
    query: Any = None
    encoding: Any = None


@dataclass
class ServiceStats:
    """Counters, read by tests and printed at shutdown."""

    queries: int = 0
    replies: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    beliefs: int = 0
    beliefs_dropped: int = 0
    cmds: int = 0
    teams_released: int = 0
    measurements: int = 0  # measurement messages received
    measurements_fused: int = 0
    estimates: int = 0

    def count_error(self, code: str) -> None:
        self.errors[code] = self.errors.get(code, 0) + 1


class PlannerService:
    """One Zenoh session serving any number of teams. Use as a context manager."""

    def __init__(self, zenoh_settings: ZenohSettings = ZenohSettings(), settings: ServiceSettings = ServiceSettings()) -> None:
        self.zenoh_settings = zenoh_settings
        self.settings = settings
        self.stats = ServiceStats()
        self._teams: dict[str, _Team] = {}
        self._queries: collections.deque[_Job] = collections.deque()
        self._beliefs: dict[str, _Job] = {}  # latest unplanned belief per team, oldest team first
        self._measurements: dict[str, collections.deque[_Job]] = {}  # FIFO per team, oldest team first
        self._cond = threading.Condition()
        self._stopping = threading.Event()
        self._turn = 0
        self._session = None
        self._entities: list[Any] = []
        self._worker: threading.Thread | None = None
        self._closed = False

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> "PlannerService":
        prefix = self.settings.prefix
        self._session = open_session(self.zenoh_settings)
        try:
            self._entities.append(self._session.declare_queryable(f"{prefix}/*/plan", self._on_query))
            self._entities.append(self._session.declare_subscriber(f"{prefix}/*/belief", self._on_belief))
            self._entities.append(self._session.declare_subscriber(f"{prefix}/*/measurements", self._on_measurements))
            self._worker = threading.Thread(target=self._run, name="occtrack-planner-worker", daemon=True)
            self._worker.start()
        except BaseException:
            self.close()
            raise
        log.info("planner service on %s (zid %s)", prefix, self._session.zid())
        return self

    @property
    def session(self):
        return self._session

    def close(self, join_timeout_s: float = 10.0) -> None:
        """Stop serving; idempotent, safe from any thread but the worker."""
        if self._closed:
            return
        self._closed = True
        undeclare_all(self._entities)
        self._stopping.set()
        with self._cond:
            self._cond.notify_all()
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(join_timeout_s)
        with self._cond:
            leftover, self._queries = list(self._queries), collections.deque()
            self._beliefs.clear()
            self._measurements.clear()
        for job in leftover:
            self._reply_error(job.query, SchemaError("shutting_down", "the planner service stopped before planning this request"))
        for team in list(self._teams.values()):
            self._release(team)
        if self._session is not None:
            _quietly(self._session.close)

    def __enter__(self) -> "PlannerService":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def teams(self) -> list[str]:
        with self._cond:
            return sorted(self._teams)

    # ------------------------------------------------------------------ callbacks (Zenoh threads)

    def _team_of(self, key: str, leaf: str) -> str:
        prefix = self.settings.prefix + "/"
        team = key[len(prefix) : -len(leaf) - 1] if key.startswith(prefix) and key.endswith("/" + leaf) else ""
        if not TEAM_PATTERN.match(team):
            raise SchemaError("bad_key", f"key expression: {key[:120]!r} must be {prefix}<team>/{leaf} with a team of letters, digits, '_', '.', '-' (no wildcards)")
        return team

    def _on_query(self, query) -> None:
        try:
            self.stats.queries += 1
            team = self._team_of(str(query.key_expr), "plan")
            payload = b"" if query.payload is None else query.payload.to_bytes()
            if query.payload is not None:
                check_encoding(query.encoding)
            if len(payload) > self.settings.max_payload_bytes:
                raise SchemaError("too_large", f"payload: {len(payload)} bytes is over the limit of {self.settings.max_payload_bytes} bytes")
            with self._cond:
                if self._stopping.is_set():
                    raise SchemaError("shutting_down", "the planner service is stopping")
                if len(self._queries) >= self.settings.max_queued_queries:
                    raise SchemaError("busy", f"queue: {len(self._queries)} requests are waiting, try again later")
                self._queries.append(_Job("query", team, payload, time.monotonic(), query=query))
                self._cond.notify()
        except SchemaError as exc:
            self._reply_error(query, exc)
        except Exception as exc:  # never let a callback die silently
            log.exception("plan query callback failed")
            self._reply_error(query, SchemaError("internal", f"callback: {type(exc).__name__}: {exc}"))

    def _on_belief(self, sample) -> None:
        try:
            team = self._team_of(str(sample.key_expr), "belief")
            job = _Job("belief", team, sample.payload.to_bytes(), time.monotonic(), encoding=sample.encoding)
            with self._cond:
                self.stats.beliefs += 1
                if team in self._beliefs:
                    self.stats.beliefs_dropped += 1
                self._beliefs[team] = job
                self._cond.notify()
        except SchemaError as exc:
            self.stats.count_error(exc.code)  # no team to answer on
        except Exception:
            log.exception("belief callback failed")

    def _on_measurements(self, sample) -> None:
        try:
            team = self._team_of(str(sample.key_expr), "measurements")
            payload = sample.payload.to_bytes()
            with self._cond:
                self.stats.measurements += 1
                queue = self._measurements.setdefault(team, collections.deque())
                if len(queue) >= self.settings.max_queued_measurements:
                    raise SchemaError("busy", f"measurements: {len(queue)} messages of team {team} wait to be fused; this one is refused")
                queue.append(_Job("measurements", team, payload, time.monotonic(), encoding=sample.encoding))
                self._cond.notify()
        except SchemaError as exc:
            self.stats.count_error(exc.code)
            if exc.code != "bad_key":
                _quietly(self._session.put, f"{self.settings.prefix}/{team}/error", exc.payload(), encoding=ENCODING)
        except Exception:
            log.exception("measurements callback failed")

    # ------------------------------------------------------------------ worker thread

    def _next_job(self, timeout_s: float) -> _Job | list[_Job] | None:
        """A query, a belief, or every queued measurement message of one team (a list)."""
        with self._cond:
            if not self._queries and not self._beliefs and not self._measurements and not self._stopping.is_set():
                self._cond.wait(timeout_s)
            if self._stopping.is_set():
                return None
            self._turn = (self._turn + 1) % 3
            for kind in (self._turn, (self._turn + 1) % 3, (self._turn + 2) % 3):
                if kind == 0 and self._queries:
                    return self._queries.popleft()
                if kind == 1 and self._beliefs:
                    return self._beliefs.pop(next(iter(self._beliefs)))
                if kind == 2 and self._measurements:
                    return list(self._measurements.pop(next(iter(self._measurements))))
            return None

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                job = self._next_job(0.1)
                if job is not None:
                    self._handle(job)
                self._release_idle()
            except Exception:  # keep serving whatever happens
                log.exception("planner worker iteration failed")

    def _handle(self, job: _Job | list[_Job]) -> None:
        if isinstance(job, list):
            self._handle_measurements(job)
            return
        try:
            if job.kind == "belief":
                check_encoding(job.encoding)
            reply = self.plan_payload(job.team, job.payload, job.received)
        except SchemaError as exc:
            error = exc
        except Exception as exc:
            log.exception("planning failed")
            error = SchemaError("internal", f"{type(exc).__name__}: {exc}")
        else:
            error = None
        if job.kind == "query":
            if error is None:
                try:
                    job.query.reply(f"{self.settings.prefix}/{job.team}/plan", reply.encode(), encoding=ENCODING)
                    self.stats.replies += 1
                finally:
                    _quietly(job.query.drop)
            else:
                self._reply_error(job.query, error)
        elif error is None:
            team = self._teams.get(job.team)
            if team is not None:
                team.cmd.put(reply.encode())
                self.stats.cmds += 1
        else:
            self.stats.count_error(error.code)
            _quietly(self._session.put, f"{self.settings.prefix}/{job.team}/error", error.payload(), encoding=ENCODING)

    def _handle_measurements(self, jobs: list[_Job]) -> None:
        """Fuse every message of one team in order, publish the belief after each, then plan
        once on the final belief with the last good message's options and publish ``cmd``."""
        from server.measurements import TeamEstimator, decode_measurements
        from solvers import PLANNERS

        name = jobs[0].team
        last = None
        for job in jobs:
            try:
                check_encoding(job.encoding)
                message = decode_measurements(job.payload, self.settings.max_payload_bytes, methods=PLANNERS)
                team = self._team(name)
                if team.estimator is None:
                    team.estimator = TeamEstimator()
                belief = team.estimator.fuse(message)
                self.stats.measurements_fused += 1
                if team.estimate is None:
                    team.estimate = self._session.declare_publisher(f"{self.settings.prefix}/{name}/estimate", encoding=ENCODING)
                team.estimate.put(belief.encode())
                self.stats.estimates += 1
                last = (message, belief, job.received)
            except Exception as exc:
                self._publish_error(name, exc)
        if last is None:
            return
        message, belief, received = last
        try:
            request = PlanRequest(belief.t, belief.quads, belief.target, belief.cov, message.horizon, message.deadline_ms, message.method, message.scenario)
            reply = self.plan_request(name, request, received)
            team = self._teams.get(name)
            if team is not None:
                team.cmd.put(reply.encode())
                self.stats.cmds += 1
        except Exception as exc:
            self._publish_error(name, exc)

    def _publish_error(self, team: str, exc: Exception) -> None:
        if not isinstance(exc, SchemaError):
            log.exception("measurement mode failed", exc_info=exc)
            exc = SchemaError("internal", f"{type(exc).__name__}: {exc}")
        self.stats.count_error(exc.code)
        _quietly(self._session.put, f"{self.settings.prefix}/{team}/error", exc.payload(), encoding=ENCODING)

    def _reply_error(self, query, error: SchemaError) -> None:
        self.stats.count_error(error.code)
        try:
            query.reply_err(error.payload(), encoding=ENCODING)
        except Exception:
            log.warning("could not send the error reply %s", error.code)
        finally:
            _quietly(query.drop)

    # ------------------------------------------------------------------ planning

    def plan_payload(self, team_name: str, payload: bytes, received: float) -> PlanReply:
        """Decode ``payload`` and plan it for ``team_name`` (raises :class:`SchemaError`)."""
        from solvers import PLANNERS

        request = decode_plan_request(payload, self.settings.max_payload_bytes, methods=PLANNERS)
        return self.plan_request(team_name, request, received)

    def plan_request(self, team_name: str, request: PlanRequest, received: float) -> PlanReply:
        from occtrack.belief import target_cov_trace

        team = self._team(team_name)
        if request.reset:
            self._reset_planner(team, request.seed)
        queued_ms = (time.monotonic() - received) * 1e3
        planner = self._planner_for(team, request)
        if request.deadline_ms is not None:
            # The budget covers everything from arrival: the queue, and building a planner
            # (a team's first request, or a new method, horizon or scenario: tens of ms).
            elapsed_ms = (time.monotonic() - received) * 1e3
            remaining = request.deadline_ms - elapsed_ms
            if remaining <= 0:
                raise SchemaError("deadline_exceeded", f"deadline_ms: {request.deadline_ms:g} ms passed before planning started "
                                  f"({queued_ms:.1f} ms queued, {elapsed_ms - queued_ms:.1f} ms building the {getattr(planner, 'name', '?')} planner)")
            budget = remaining
        else:
            budget = team.base_deadline_ms
        if hasattr(planner, "deadline_ms"):
            planner.deadline_ms = budget
        try:
            plan = planner.plan(request.mean, np.array(request.cov), request.t)
            controls = np.asarray(plan.controls, dtype=float)
        except Exception as exc:
            log.exception("planner %s failed", getattr(planner, "name", "?"))
            raise SchemaError("planner_failed", f"method: {getattr(planner, 'name', '?')} raised {type(exc).__name__}: {exc}") from None
        if controls.ndim != 3 or controls.shape[1:] != (request.n_quads, 3) or controls.shape[0] < 1:
            raise SchemaError("planner_failed", f"plan: the planner returned controls of shape {controls.shape}, expected (h, {request.n_quads}, 3)")
        if not np.all(np.isfinite(controls)):
            raise SchemaError("planner_failed", "plan: the planner returned non-finite controls")
        team.last_used = time.monotonic()
        team.plans += 1
        stats = plan.stats
        return PlanReply(
            t=request.t,
            u=controls[0],
            plan=controls,
            status=str(stats.status),
            iterations=int(stats.iterations),
            solve_ms=max(0.0, float(stats.solve_ms)) if np.isfinite(stats.solve_ms) else 0.0,
            target_cov_trace=max(0.0, float(target_cov_trace(team.model, request.cov))),
        )

    def _team(self, name: str) -> _Team:
        team = self._teams.get(name)
        if team is not None:
            team.last_used = time.monotonic()
            return team
        if len(self._teams) >= self.settings.max_teams:
            raise SchemaError("busy", f"team: the service already serves {len(self._teams)} teams (max_teams)")
        import zenoh

        prefix = self.settings.prefix
        token = self._session.liveliness().declare_token(f"{prefix}/{name}/alive/planner")
        cmd = self._session.declare_publisher(
            f"{prefix}/{name}/cmd",
            encoding=ENCODING,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            express=True,
        )
        seed = [self.settings.seed, *name.encode()]
        team = _Team(name, token, cmd, np.random.default_rng(seed), time.monotonic())
        with self._cond:
            self._teams[name] = team
        log.info("serving team %s", name)
        return team

    def _planner_for(self, team: _Team, request: PlanRequest):
        from occtrack.models import TeamModel
        from occtrack.scenario import scenario_to_mapping
        from solvers import PLANNERS, make_planner

        method = request.method or default_method()
        if method not in PLANNERS:
            raise SchemaError("unknown_method", f"method: unknown planner {method!r} (known: {', '.join(sorted(PLANNERS))})")
        raw_key = (method, PLANNERS[method], request.n_quads, request.horizon, json.dumps(request.scenario, sort_keys=True))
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
                raise SchemaError("planner_failed", f"method: building {method} raised {type(exc).__name__}: {exc}") from None
            team.planner, team.planner_key, team.model = planner, key, model
            team.base_deadline_ms = scenario.planner.deadline_ms
        team.raw_key = raw_key
        return team.planner

    def _reset_planner(self, team: _Team, seed: int | None) -> None:
        """Forget the team's planner (rebuilt on this request, as a fresh ``make_planner``);
        with ``seed``, its random stream is the simulator's ``planner_rng(seed)``."""
        from occtrack.sim.run import planner_rng

        team.planner = team.planner_key = team.raw_key = None
        team.rng = planner_rng(seed) if seed is not None else np.random.default_rng([self.settings.seed, *team.name.encode()])

    def _release_idle(self) -> None:
        now = time.monotonic()
        for team in list(self._teams.values()):
            if now - team.last_used > self.settings.idle_release_s:
                self._release(team)

    def _release(self, team: _Team) -> None:
        with self._cond:
            self._teams.pop(team.name, None)
            self.stats.teams_released += 1  # with the removal: whoever sees the team gone sees the count
        _quietly(team.cmd.undeclare)
        if team.estimate is not None:
            _quietly(team.estimate.undeclare)
        _quietly(team.token.undeclare)
        log.info("released team %s after %d plans", team.name, team.plans)


def _quietly(function, *args: Any, **kwargs: Any) -> None:
    try:
        function(*args, **kwargs)
    except Exception:
        log.debug("ignored error in %s", getattr(function, "__name__", function), exc_info=True)


def serve(zenoh_settings: ZenohSettings, settings: ServiceSettings, stop: threading.Event, on_ready=None) -> ServiceStats:
    """Run a service until ``stop`` is set (by a signal handler), then close it."""
    with PlannerService(zenoh_settings, settings) as service:
        if on_ready is not None:
            on_ready(service)
        while not stop.wait(0.2):
            pass
    return service.stats
