"""``--record FILE.mcap`` of ``occtrack serve planner`` and ``occtrack serve estimator``: what the
service received and sent, in one MCAP file (topics in ``docs/visualisation.md``).

A service's threads only hand what they received or sent, stamped with the wall-clock time,
to :meth:`ServiceRecording.submit`: a bounded queue that never waits (when it is full the item
is dropped and counted). A thread sends the items down a pipe to the recording process
(:mod:`server.record_process`), which turns them into Foxglove messages
(:mod:`server.recording_topics`) and writes the file: planning and estimating wait neither for
the conversion (a process of its own, not this interpreter's lock) nor for the disk. A file
that fails (disk full, a file size limit, ...) gives one error line and the service goes on
serving, unrecorded; so does a recording process that dies. :meth:`ServiceRecording.close`
(normal shutdown, SIGINT, SIGTERM) sends what is queued, ends the pipe and waits for the file
to be finished (summary and footer); if the service itself is killed, the end of the pipe
makes the recording process finish the file all the same.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import queue
import selectors
import subprocess
import sys
import threading
import time
from typing import Any

from server.record_file import RecordingStats, RecordSettings, write_frame

log = logging.getLogger("occtrack.server.recording")

_STOP = object()

__all__ = ["RecordSettings", "RecordingStats", "ServiceRecording"]


def _read_answer(stream, timeout_s: float) -> dict | None:
    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        if not selector.select(timeout_s):
            return None
        line = stream.readline()
    try:
        return json.loads(line) if line else None
    except ValueError:
        return None


class ServiceRecording:
    """The recording process of a service and the queue feeding it; :meth:`close` on every path.

    ``kind`` and ``options`` choose the converter (:func:`server.recording_topics.converter`)."""

    def __init__(self, settings: RecordSettings, kind: str, options: dict[str, Any]) -> None:
        from occtrack.errors import InputError

        self.settings = settings
        self.stats = RecordingStats()
        self._closed = False
        self._child = subprocess.Popen(
            [sys.executable, "-m", "server.record_process"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=dict(os.environ),
        )
        config = {"settings": settings, "kind": kind, "options": options,
                  "log_level": logging.getLevelName(logging.getLogger().getEffectiveLevel())}  # fmt: skip
        try:
            write_frame(self._child.stdin, config)
            self._child.stdin.flush()
            answer = _read_answer(self._child.stdout, settings.start_timeout_s)
        except OSError:
            answer = None
        if answer is None or "ready" not in answer:
            self._stop_child()
            why = (answer or {}).get("error") or f"--record {settings.path}: the recording process did not start"
            raise InputError(why)
        self._queue: queue.Queue = queue.Queue(maxsize=settings.max_queued)
        self._sender = threading.Thread(target=self._send, name="occtrack-record-sender", daemon=True)
        self._sender.start()

    @property
    def failed(self) -> bool:
        return self.stats.failed is not None

    def submit(self, kind: str, *args: Any) -> None:
        """Queue item ``kind`` with ``args`` (plain data, pickled), stamped now; never waits, never raises."""
        if self.failed or self._closed:
            return
        try:
            self._queue.put_nowait((time.time_ns(), kind, args))
        except queue.Full:
            self.stats.dropped += 1
            if self.stats.dropped == 1:
                log.warning("recording %s: the recorder is behind, items are dropped (counted)", self.settings.path)

    def _send(self) -> None:
        stream = self._child.stdin
        while True:
            item = self._queue.get()
            if item is _STOP:
                break
            if self.failed:
                continue
            try:
                write_frame(stream, item)
                if self._queue.empty():
                    stream.flush()
            except Exception as exc:  # the recording process is gone: the service goes on
                self.stats.failed = f"the recording process stopped ({type(exc).__name__}: {exc})"
                log.error("recording %s failed: %s; the service goes on without recording", self.settings.path,
                          self.stats.failed)  # fmt: skip
        try:
            stream.close()  # the end of the items: the recording process finishes the file
        except OSError:
            pass

    def close(self) -> None:
        """Send what is queued, finish the file, collect the recording process's counts; idempotent."""
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + self.settings.close_timeout_s
        try:
            self._queue.put(_STOP, timeout=self.settings.close_timeout_s)
        except queue.Full:  # the sender is stuck on a recording process that takes nothing
            self._child.kill()
        self._sender.join(max(0.1, deadline - time.monotonic()))
        answer = _read_answer(self._child.stdout, max(0.1, deadline - time.monotonic()))
        if answer is not None and "stats" in answer:
            child = RecordingStats(**answer["stats"])
            dropped = self.stats.dropped + child.dropped
            self.stats = dataclasses.replace(child, dropped=dropped, failed=child.failed or self.stats.failed)
        elif not self.failed:
            self.stats.failed = "the recording process did not finish the file in time"
            log.error("recording %s: %s", self.settings.path, self.stats.failed)
        self._stop_child(max(0.1, deadline - time.monotonic()))

    def _stop_child(self, timeout_s: float = 5.0) -> None:
        try:
            self._child.stdin.close()  # the end of the items, if the sender has not ended them
        except OSError:
            pass
        try:
            self._child.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._child.kill()
            self._child.wait(5.0)
        self._child.stdout.close()
