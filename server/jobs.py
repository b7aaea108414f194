"""The planning service's work waiting for its worker thread: three bounded queues.

* queries (``plan``): FIFO, at most ``max_queries``; beyond, ``busy``;
* beliefs (``belief`` stream): only the latest unplanned belief of each team (latest wins);
* measurement messages (measurement mode): a FIFO per team, at most ``max_measurements``
  each; every message is fused, so none is dropped silently (beyond the limit, ``busy``);
* releases (``release`` put or query): one per team, taken before anything else; taking one
  drops the team's pending belief and measurements (sent before the release).

Zenoh callbacks put, the worker takes with :meth:`JobQueues.next`, which turns between the
three kinds so that none starves the others; teams are served oldest first.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from server.errors import SchemaError


class JobKind(StrEnum):
    """Where a job came from, which says how its answer goes out."""

    QUERY = "query"  # answered by a reply to the query
    BELIEF = "belief"  # answered on cmd (errors on error)
    MEASUREMENTS = "measurements"  # fused, answered on estimate and cmd
    RELEASE = "release"  # the team is forgotten (a query is answered)


#: The order :meth:`JobQueues.next` turns through.
TURNS = (JobKind.QUERY, JobKind.BELIEF, JobKind.MEASUREMENTS)


@dataclass(frozen=True)
class Job:
    """One message for the worker; ``received`` is ``time.monotonic()`` at arrival."""

    kind: JobKind
    team: str
    payload: bytes
    received: float
    query: Any = None  # the Zenoh query to answer (QUERY only)
    encoding: Any = None  # the sample's Zenoh encoding (BELIEF, MEASUREMENTS)
    answer: Any = None  # server.deadline.ReplyOnce of a query with a deadline: who answers it


class JobQueues:
    """The three queues behind one condition; safe from any thread."""

    def __init__(self, max_queries: int, max_measurements: int) -> None:
        self.max_queries = max_queries
        self.max_measurements = max_measurements
        self._queries: collections.deque[Job] = collections.deque()
        self._beliefs: dict[str, Job] = {}  # latest unplanned belief per team, oldest team first
        self._measurements: dict[str, collections.deque[Job]] = {}  # FIFO per team, oldest team first
        self._releases: dict[str, list[Job]] = {}  # per team, answered together
        self._cond = threading.Condition()
        self._closed = False
        self._turn = 0

    def put_query(self, job: Job) -> None:
        """Queue a query; ``shutting_down`` once closed, ``busy`` when full."""
        with self._cond:
            if self._closed:
                raise SchemaError("shutting_down", "the planner service is stopping")
            if len(self._queries) >= self.max_queries:
                raise SchemaError("busy", f"queue: {len(self._queries)} requests are waiting, try again later")
            self._queries.append(job)
            self._cond.notify()

    def put_belief(self, job: Job) -> bool:
        """Make ``job`` its team's pending belief; whether it replaced an unplanned one."""
        with self._cond:
            replaced = job.team in self._beliefs
            self._beliefs[job.team] = job
            self._cond.notify()
            return replaced

    def put_measurements(self, job: Job) -> None:
        """Queue a measurement message behind its team's others; ``busy`` when that queue is full."""
        with self._cond:
            queue = self._measurements.setdefault(job.team, collections.deque())
            if len(queue) >= self.max_measurements:
                waiting = f"{len(queue)} messages of team {job.team} wait to be fused"
                raise SchemaError("busy", f"measurements: {waiting}; this one is refused")
            queue.append(job)
            self._cond.notify()

    def put_release(self, job: Job) -> None:
        """Queue a release of ``job.team`` (with the team's other waiting releases)."""
        with self._cond:
            if self._closed:
                raise SchemaError("shutting_down", "the planner service is stopping")
            waiting = self._releases.setdefault(job.team, [])
            if len(waiting) >= self.max_queries:
                raise SchemaError("busy", f"release: {len(waiting)} releases of team {job.team} are waiting")
            waiting.append(job)
            self._cond.notify()

    def next(self, timeout_s: float) -> Job | list[Job] | None:
        """A query, a belief, every queued measurement message of one team (a list, in arrival
        order) or every queued release of one team (a list, taken first); ``None`` after
        ``timeout_s`` s without work or once closed."""
        with self._cond:
            idle = not self._queries and not self._beliefs and not self._measurements and not self._releases
            if idle and not self._closed:
                self._cond.wait(timeout_s)
            if self._closed:
                return None
            if self._releases:
                jobs = self._releases.pop(next(iter(self._releases)))
                self._beliefs.pop(jobs[0].team, None)
                self._measurements.pop(jobs[0].team, None)
                return jobs
            self._turn = (self._turn + 1) % len(TURNS)
            for i in range(len(TURNS)):
                kind = TURNS[(self._turn + i) % len(TURNS)]
                if kind is JobKind.QUERY and self._queries:
                    return self._queries.popleft()
                if kind is JobKind.BELIEF and self._beliefs:
                    return self._beliefs.pop(next(iter(self._beliefs)))
                if kind is JobKind.MEASUREMENTS and self._measurements:
                    return list(self._measurements.pop(next(iter(self._measurements))))
            return None

    def close(self) -> None:
        """Refuse new queries and wake the worker, whose :meth:`next` returns ``None`` from now on."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def drain(self) -> list[Job]:
        """Empty every queue; the queries that were waiting (they still need an answer)."""
        with self._cond:
            leftover, self._queries = list(self._queries), collections.deque()
            leftover += [job for jobs in self._releases.values() for job in jobs if job.query is not None]
            self._releases.clear()
            self._beliefs.clear()
            self._measurements.clear()
            return leftover
