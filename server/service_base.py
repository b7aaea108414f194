"""What the planning and estimation services share: the session lifecycle and the error counts.

A :class:`ZenohService` opens its session from explicit settings, declares its entities and
starts one worker thread; :meth:`ZenohService.close` undeclares everything, stops and joins
the worker and closes the session on every path (also when ``start`` fails half-way: an open
session with callbacks keeps the interpreter from exiting). Subclasses fill in four hooks.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Any

from server.config import ZenohSettings, open_session, undeclare_all
from server.errors import ErrorCode, SchemaError
from server.schema import ENCODING

log = logging.getLogger("occtrack.server")


@dataclass
class ErrorCounts:
    """Errors by code (``server.schema.ERROR_CODES``); the base of each service's stats."""

    errors: dict[str, int] = field(default_factory=dict)

    def count_error(self, code: ErrorCode) -> None:
        self.errors[code] = self.errors.get(code, 0) + 1


def quietly(function, *args: Any, **kwargs: Any) -> None:
    """Call ``function``, logging (at debug level) instead of raising: for closing paths and
    error answers, which must go on whatever the peer or the session says."""
    try:
        function(*args, **kwargs)
    except Exception:
        log.debug("ignored error in %s", getattr(function, "__name__", function), exc_info=True)


class ZenohService:
    """One Zenoh session, its declarations and one worker thread. Use as a context manager.

    Hooks: :meth:`_declare` (declare what the service serves, keeping entities with
    :meth:`_keep`), :meth:`_work` (one worker iteration, waiting at most ``timeout_s``),
    :meth:`_wake` (make a waiting worker return) and :meth:`_drain` (after the worker has
    stopped, before the session closes).
    """

    worker_name = "occtrack-service-worker"
    worker_log = log

    def __init__(self, zenoh_settings: ZenohSettings, stats: ErrorCounts) -> None:
        self.zenoh_settings = zenoh_settings
        self.stats = stats
        self._session = None
        self._entities: list[Any] = []
        self._stopping = threading.Event()
        self._worker: threading.Thread | None = None
        self._closed = False

    @property
    def session(self):
        return self._session

    def start(self):
        self._session = open_session(self.zenoh_settings)
        try:
            self._declare()
            self._worker = threading.Thread(target=self._run, name=self.worker_name, daemon=True)
            self._worker.start()
        except BaseException:
            self.close()
            raise
        return self

    def close(self, join_timeout_s: float = 10.0) -> None:
        """Stop serving; idempotent, safe from any thread but the worker."""
        if self._closed:
            return
        self._closed = True
        undeclare_all(self._entities)
        self._stopping.set()
        self._wake()
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(join_timeout_s)
        try:
            self._drain()
        finally:
            if self._session is not None:
                quietly(self._session.close)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _keep(self, entity):
        """``entity``, undeclared by :meth:`close`."""
        self._entities.append(entity)
        return entity

    def _publish_error(self, key: str, error: SchemaError) -> None:
        """Count ``error`` and put its error payload on ``key`` (best effort)."""
        self.stats.count_error(error.code)
        quietly(self._session.put, key, error.payload(), encoding=ENCODING)

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                self._work(0.1)
            except Exception:  # keep serving whatever happens
                self.worker_log.exception("%s iteration failed", self.worker_name)

    # ------------------------------------------------------------------ hooks

    def _declare(self) -> None:
        raise NotImplementedError

    def _work(self, timeout_s: float) -> None:
        raise NotImplementedError

    def _wake(self) -> None:
        """Make a worker waiting in :meth:`_work` return soon (it then sees the stop)."""

    def _drain(self) -> None:
        """Answer or release what is left once the worker has stopped."""
