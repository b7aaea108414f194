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
queued queries, teams with a pending belief and teams with queued measurements
(:mod:`server.jobs`). Each team has its own planner instance (warm start,
:mod:`server.team_cache`), rebuilt when the method, the team size or the scenario changes,
and is released with its token after ``idle_release_s`` without traffic. The time budget of
each plan is :func:`server.deadline.planning_budget_ms`. :meth:`PlannerService.close`
undeclares everything, answers queued queries with ``shutting_down`` and closes the session
(:class:`server.service_base.ZenohService`).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from server.config import ZenohSettings
from server.deadline import DeadlineWatch, ReplyOnce, peek_deadline_ms, planning_budget_ms
from server.jobs import Job, JobKind, JobQueues
from server.keys import (
    PREFIX_PATTERN,
    TEAM_PATTERN,
    TeamLeaf,
    every_team_key,
    team_key,
    team_of,
)
from server.measurement_mode import MeasurementMode
from server.planner_settings import ServiceSettings, ServiceStats
from server.schema import (
    ENCODING,
    PlanReply,
    PlanRequest,
    SchemaError,
    check_encoding,
    decode_plan_request,
)
from server.service_base import ZenohService, quietly
from server.shard_service import ShardMember
from server.state import StateStore, resume_warm_start
from server.team_cache import TeamCache, default_method
from server.team_release import TeamRelease

log = logging.getLogger("occtrack.server.planner")

# PREFIX_PATTERN, TEAM_PATTERN (now in server.keys) and default_method (server.team_cache)
# are re-exported for the importers of this module from before the split.
__all__ = [
    "PREFIX_PATTERN",
    "TEAM_PATTERN",
    "PlannerService",
    "ServiceSettings",
    "ServiceStats",
    "default_method",
    "serve",
]


class PlannerService(MeasurementMode, ShardMember, TeamRelease, ZenohService):
    """One Zenoh session serving any number of teams. Use as a context manager."""

    worker_name = "occtrack-planner-worker"
    worker_log = log

    def __init__(
        self, zenoh_settings: ZenohSettings = ZenohSettings(), settings: ServiceSettings = ServiceSettings()
    ) -> None:
        super().__init__(zenoh_settings, ServiceStats())
        self.settings = settings
        self._jobs = JobQueues(settings.max_queued_queries, settings.max_queued_measurements)
        self._teams = TeamCache(
            self._open_team,
            self.stats,
            settings.max_teams,
            settings.idle_release_s,
            settings.seed,
            settings.evict_idle_s,
        )
        self._watch = DeadlineWatch(self._answer_at_deadline)
        self._state = (
            None
            if settings.state_path is None
            else StateStore(settings.state_path, settings.prefix, settings.state_interval_s)
        )
        self.recording = None  # server.recording_topics.PlannerRecording with settings.record

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> PlannerService:
        if self.settings.record is not None:  # before serving: a refused file stops the start
            from server.recording import RecordSettings
            from server.recording_topics import PlannerRecording

            settings = RecordSettings(self.settings.record, self.settings.overwrite_record)
            self.recording = PlannerRecording(settings, self.settings.prefix)
        self._watch.start()
        try:
            super().start()
        except BaseException:
            self._watch.close()
            if self.recording is not None:
                self.recording.close()
            raise
        log.info("planner service on %s (zid %s)", self.settings.prefix, self._session.zid())
        return self

    def _key(self, team: str, leaf: TeamLeaf) -> str:
        return team_key(self.settings.prefix, team, leaf)

    def _declare(self) -> None:
        prefix, session = self.settings.prefix, self._session
        self._declare_membership()  # before serving: know the other instances first
        self._keep(session.declare_queryable(every_team_key(prefix, TeamLeaf.PLAN), self._on_query))
        self._keep(session.declare_subscriber(every_team_key(prefix, TeamLeaf.BELIEF), self._on_belief))
        self._keep(session.declare_subscriber(every_team_key(prefix, TeamLeaf.MEASUREMENTS), self._on_measurements))
        release = every_team_key(prefix, TeamLeaf.RELEASE)
        self._keep(session.declare_subscriber(release, lambda sample: self._on_release(sample.key_expr, None)))
        self._keep(session.declare_queryable(release, lambda query: self._on_release(query.key_expr, query)))

    def _wake(self) -> None:
        self._jobs.close()

    def _drain(self) -> None:
        self._watch.close()
        for job in self._jobs.drain():
            stopped = SchemaError("shutting_down", "the planner service stopped before planning this request")
            if job.answer is None or job.answer.claim():
                self._reply_error(job.query, stopped)
        self._teams.release_all()
        if self._state is not None:
            self._state.close()
        if self.recording is not None:  # after the worker: nothing more is submitted
            self.recording.close()

    def _open_team(self, name: str) -> tuple[Any, Any]:
        import zenoh

        token = self._session.liveliness().declare_token(self._key(name, TeamLeaf.ALIVE))
        try:
            cmd = self._session.declare_publisher(
                self._key(name, TeamLeaf.CMD),
                encoding=ENCODING,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True,
            )
        except BaseException:
            quietly(token.undeclare)  # the team is not served, so it must not look alive
            raise
        return token, cmd

    def teams(self) -> list[str]:
        return self._teams.names()

    # ------------------------------------------------------------------ callbacks (Zenoh threads)

    def _on_query(self, query) -> None:
        try:
            self.stats.queries += 1
            team = team_of(self.settings.prefix, str(query.key_expr), TeamLeaf.PLAN)
            if not self.owns(team):  # another instance answers: finalise without a reply
                self.stats.not_owned += 1
                quietly(query.drop)
                return
            payload = b"" if query.payload is None else query.payload.to_bytes()
            if query.payload is not None:
                check_encoding(query.encoding)
            if len(payload) > self.settings.max_payload_bytes:
                raise SchemaError(
                    "too_large",
                    f"payload: {len(payload)} bytes is over the limit of {self.settings.max_payload_bytes} bytes",
                )
            received = time.monotonic()
            deadline_ms = peek_deadline_ms(payload)
            answer = None if deadline_ms is None else ReplyOnce()
            job = Job(JobKind.QUERY, team, payload, received, query=query, answer=answer)
            self._jobs.put_query(job)
            if answer is not None:  # answered at the deadline if nothing was sent by then
                self._watch.watch(received + (deadline_ms - self.settings.deadline_margin_ms / 2) / 1e3, job)
        except SchemaError as exc:
            self._reply_error(query, exc)
        except Exception as exc:  # never let a callback die silently
            log.exception("plan query callback failed")
            self._reply_error(query, SchemaError("internal", f"callback: {type(exc).__name__}: {exc}"))

    def _on_belief(self, sample) -> None:
        try:
            team = team_of(self.settings.prefix, str(sample.key_expr), TeamLeaf.BELIEF)
            if not self.owns(team):
                self.stats.not_owned += 1
                return
            job = Job(JobKind.BELIEF, team, sample.payload.to_bytes(), time.monotonic(), encoding=sample.encoding)
            self.stats.beliefs += 1  # before the worker can plan it: beliefs >= cmds + dropped at any time
            if self._jobs.put_belief(job):
                self.stats.beliefs_dropped += 1
        except SchemaError as exc:
            self.stats.count_error(exc.code)  # no team to answer on
        except Exception:
            log.exception("belief callback failed")

    def _on_measurements(self, sample) -> None:
        try:
            team = team_of(self.settings.prefix, str(sample.key_expr), TeamLeaf.MEASUREMENTS)
            if not self.owns(team):
                self.stats.not_owned += 1
                return
            self.stats.measurements += 1
            job = Job(JobKind.MEASUREMENTS, team, sample.payload.to_bytes(), time.monotonic(), encoding=sample.encoding)
            self._jobs.put_measurements(job)
        except SchemaError as exc:
            if exc.code == "bad_key":
                self.stats.count_error(exc.code)  # no team to answer on
            else:
                self._publish_error(self._key(team, TeamLeaf.ERROR), exc)
        except Exception:
            log.exception("measurements callback failed")

    # ------------------------------------------------------------------ worker thread

    def _work(self, timeout_s: float) -> None:
        job = self._jobs.next(timeout_s)
        if isinstance(job, list) and job[0].kind is JobKind.RELEASE:
            self._handle_release(job)
        elif isinstance(job, list):
            self._handle_measurements(job)
        elif job is not None:
            self._handle(job)
        self._teams.release_idle()
        self._hand_over()
        if self._state is not None:
            self._state.flush()

    def _answer_at_deadline(self, job: Job) -> None:
        """The watch's answer to a query whose deadline came first (see :mod:`server.deadline`)."""
        started = job.answer.started
        queued = "" if started is None else f" ({(started - job.received) * 1e3:.1f} ms queued)"
        where = "waiting in the queue" if started is None else f"planning{queued}"
        deadline_ms = peek_deadline_ms(job.payload)
        self.stats.deadline_replies += 1
        message = f"deadline_ms: {deadline_ms:g} ms came while the request was {where}"
        self._reply_error(job.query, SchemaError("deadline_exceeded", message))
        self._note_lateness(job, "deadline_exceeded", deadline_ms)

    def _note_lateness(self, job: Job, outcome: str, deadline_ms: float | None = None) -> None:
        deadline_ms = peek_deadline_ms(job.payload) if deadline_ms is None else deadline_ms
        late_ms = (time.monotonic() - job.received) * 1e3 - deadline_ms
        self.stats.lateness_ms.append((outcome, late_ms))

    def _handle(self, job: Job) -> None:
        if job.answer is not None:
            if job.answer.answered:  # its deadline came while it waited: not planned at all
                self.stats.late_plans_dropped += 1
                return
            job.answer.started = time.monotonic()
        if job.kind is JobKind.BELIEF and not self.owns(job.team):  # moved while it waited: the owner plans it
            return
        try:
            if job.kind is JobKind.BELIEF:
                check_encoding(job.encoding)
            request = self.decode_request(job.payload)
            reply = self.plan_request(job.team, request, job.received)
        except SchemaError as exc:
            error = exc
        except Exception as exc:
            log.exception("planning failed")
            error = SchemaError("internal", f"{type(exc).__name__}: {exc}")
        else:
            error = None
        if job.kind is JobKind.QUERY:
            if job.answer is not None and not job.answer.claim():  # the watch answered at the deadline
                self.stats.late_plans_dropped += 1
                return
            if error is None:
                try:
                    job.query.reply(self._key(job.team, TeamLeaf.PLAN), reply.encode(), encoding=ENCODING)
                    self.stats.replies += 1
                    if self.recording is not None:
                        self.recording.planned(job.team, request, reply)
                finally:
                    quietly(job.query.drop)
            else:
                self._reply_error(job.query, error)
            if job.answer is not None:
                self._note_lateness(job, "ok" if error is None else error.code)
        elif error is None:
            self._put_cmd(job.team, reply, request)
        else:
            self._publish_error(self._key(job.team, TeamLeaf.ERROR), error)

    def _put_cmd(self, name: str, reply: PlanReply, request: PlanRequest) -> None:
        team = self._teams.get(name)
        if team is not None:  # gone if a close that stopped waiting for the worker released it
            team.cmd.put(reply.encode())
            self.stats.cmds += 1
            if self.recording is not None:
                self.recording.planned(name, request, reply)

    def _reply_error(self, query, error: SchemaError) -> None:
        self.stats.count_error(error.code)
        try:
            query.reply_err(error.payload(), encoding=ENCODING)
        except Exception:
            log.warning("could not send the error reply %s", error.code)
        finally:
            quietly(query.drop)

    # ------------------------------------------------------------------ planning

    def decode_request(self, payload: bytes) -> PlanRequest:
        """``payload`` as a :class:`PlanRequest` (raises :class:`SchemaError`)."""
        from solvers import PLANNERS

        return decode_plan_request(payload, self.settings.max_payload_bytes, methods=PLANNERS)

    def plan_payload(self, team_name: str, payload: bytes, received: float) -> PlanReply:
        """Decode ``payload`` and plan it for ``team_name`` (raises :class:`SchemaError`)."""
        return self.plan_request(team_name, self.decode_request(payload), received)

    def plan_request(self, team_name: str, request: PlanRequest, received: float) -> PlanReply:
        from occtrack.belief import target_cov_trace

        team = self._teams.team(team_name)
        if request.reset:
            self._teams.reset_planner(team, request.seed)
        started = time.monotonic()
        planner = self._teams.planner_for(team, request)
        if team.plans == 0 and self._state is not None:
            if resume_warm_start(self._state, team_name, planner, request):
                self.stats.warm_starts_resumed += 1
        name = getattr(planner, "name", "?")
        margin = self.settings.deadline_margin_ms
        budget = planning_budget_ms(request.deadline_ms, team.base_deadline_ms, received, started, name, margin)
        if hasattr(planner, "deadline_ms"):
            planner.deadline_ms = budget
        try:
            plan = planner.plan(request.mean, np.array(request.cov), request.t)
            controls = np.asarray(plan.controls, dtype=float)
        except Exception as exc:
            log.exception("planner %s failed", name)
            raise SchemaError("planner_failed", f"method: {name} raised {type(exc).__name__}: {exc}") from None
        if controls.ndim != 3 or controls.shape[1:] != (request.n_quads, 3) or controls.shape[0] < 1:
            raise SchemaError(
                "planner_failed",
                f"plan: the planner returned controls of shape {controls.shape}, expected (h, {request.n_quads}, 3)",
            )
        if not np.all(np.isfinite(controls)):
            raise SchemaError("planner_failed", "plan: the planner returned non-finite controls")
        team.last_used = time.monotonic()
        team.plans += 1
        stats = plan.stats
        reply = PlanReply(
            t=request.t,
            u=controls[0],
            plan=controls,
            status=str(stats.status),
            iterations=int(stats.iterations),
            solve_ms=max(0.0, float(stats.solve_ms)) if np.isfinite(stats.solve_ms) else 0.0,
            target_cov_trace=max(0.0, float(target_cov_trace(team.model, request.cov))),
        )
        if self._state is not None:
            self._state.note(team_name, plan=reply)
        return reply


def serve(
    zenoh_settings: ZenohSettings, settings: ServiceSettings, stop: threading.Event, on_ready=None
) -> ServiceStats:
    """Run a service until ``stop`` is set (by a signal handler), then close it."""
    with PlannerService(zenoh_settings, settings) as service:
        if on_ready is not None:
            on_ready(service)
        while not stop.wait(0.2):
            pass
    return service.stats
