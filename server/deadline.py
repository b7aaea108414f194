"""The planning service's deadline policy: how long a planner may plan one request, and the
watch that answers a query whose deadline has come before its plan (``docs/protocol.md``).

A request's ``deadline_ms`` counts from its arrival at the service. The planner gets what is
left of it minus ``margin_ms`` (the time to encode and send the reply); a query still
unanswered ``margin_ms / 2`` before its deadline (waiting in the queue, or its planner
overrunning the budget) is answered ``deadline_exceeded`` then by :class:`DeadlineWatch`, and
whatever the worker computes for it later is dropped. :class:`ReplyOnce` decides who answers.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from server.errors import SchemaError


def planning_budget_ms(
    deadline_ms: float | None,
    default_ms: float,
    received: float,
    started: float,
    planner_name: str,
    margin_ms: float = 0.0,
) -> float:
    """The planner's time budget (ms) for a request that arrived at ``received`` and that the
    worker took up at ``started`` (both ``time.monotonic()``).

    Without ``deadline_ms`` the budget is ``default_ms`` (the scenario's planner deadline). A
    request's ``deadline_ms`` counts from arrival: the time queued and the time building the
    team's planner (a team's first request, or a new method, horizon or scenario: tens of ms)
    come out of it, and so does ``margin_ms`` (for the reply); a request whose budget is gone
    by now is refused with ``deadline_exceeded`` rather than answered late.
    """
    if deadline_ms is None:
        return default_ms
    queued_ms = (started - received) * 1e3
    elapsed_ms = (time.monotonic() - received) * 1e3
    remaining = deadline_ms - elapsed_ms - margin_ms
    if remaining <= 0:
        raise SchemaError(
            "deadline_exceeded",
            f"deadline_ms: {deadline_ms:g} ms passed before planning started ({queued_ms:.1f} ms queued, "
            f"{elapsed_ms - queued_ms:.1f} ms building the {planner_name} planner)",
        )
    return remaining


def peek_deadline_ms(payload: bytes) -> float | None:
    """The ``deadline_ms`` of a request payload if it has a usable one (else ``None``; the
    worker's full decoding reports what is wrong)."""
    try:
        value = json.loads(payload).get("deadline_ms")
    except Exception:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        return None
    return float(value)


class ReplyOnce:
    """Who answers one query: the first to :meth:`claim` it (the worker with its plan or
    error, or the watch at the deadline). ``started``: when the worker took it up."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._taken = False
        self.started: float | None = None

    @property
    def answered(self) -> bool:
        return self._taken

    def claim(self) -> bool:
        with self._lock:
            if self._taken:
                return False
            self._taken = True
            return True


class DeadlineWatch:
    """One thread calling ``on_due(item)`` at each watched time unless the item's ``answer``
    (a :class:`ReplyOnce`) was claimed first. Safe from any thread; :meth:`close` joins."""

    def __init__(
        self, on_due: Callable[[Any], None], name: str = "occtrack-deadline-watch", max_items: int = 1024
    ) -> None:
        self._on_due = on_due
        self.max_items = max_items  # beyond, the answered items are pruned (bounded memory)
        self._heap: list[tuple[float, int, Any]] = []
        self._order = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> DeadlineWatch:
        self._thread.start()
        return self

    def watch(self, due: float, item: Any) -> None:
        """Call ``on_due(item)`` at ``due`` (``time.monotonic()``) if nobody answered it by then."""
        with self._cond:
            if len(self._heap) >= self.max_items:  # answered long before their deadline: forget them
                self._heap = [entry for entry in self._heap if not entry[2].answer.answered]
                heapq.heapify(self._heap)
            heapq.heappush(self._heap, (due, next(self._order), item))
            self._cond.notify()

    def __len__(self) -> int:
        with self._cond:
            return len(self._heap)

    def close(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._closed = True
            self._heap.clear()
            self._cond.notify()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic()):
                    wait = self._heap[0][0] - time.monotonic() if self._heap else None
                    self._cond.wait(wait)
                if self._closed:
                    return
                _, _, item = heapq.heappop(self._heap)
            if item.answer.claim():
                try:
                    self._on_due(item)
                except Exception:  # the watch must go on
                    import logging

                    logging.getLogger("occtrack.server").exception("deadline answer failed")
