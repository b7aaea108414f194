"""``--record FILE.mcap`` of ``occtrack serve planner`` and ``occtrack serve estimator``: what the
service received and sent, in one MCAP file (topics in ``docs/visualisation.md``).

A service's threads only hand what they received or sent, with the wall-clock time, to
:meth:`ServiceRecording.submit`: a bounded queue that never waits (when it is full the item
is dropped and counted). One thread of the recording's own turns the items into Foxglove
messages (:mod:`server.recording_topics`) and writes the file, so planning and estimating
never wait for the disk. A file that fails (disk full, file size limit, ...) gives one error
line and the service goes on serving, unrecorded. :meth:`ServiceRecording.close` (normal
shutdown, SIGINT, SIGTERM) writes what is queued and finishes the file (summary and footer).
The current chunk is ended every ``flush_s`` while items come, so that a killed process
leaves a file ``mcap recover`` reads up to the last second.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger("occtrack.server.recording")

_STOP = object()


@dataclass(frozen=True)
class RecordSettings:
    """Where and how a service records (``--record``, ``--overwrite-record``)."""

    path: Path
    overwrite: bool = False  # replace an existing file
    max_queued: int = 4096  # items waiting for the recording thread; beyond, an item is dropped
    flush_s: float = 1.0  # s between ends of chunk while items come
    chunk_bytes: int = 262_144  # bytes: uncompressed size of a chunk
    close_timeout_s: float = 30.0  # s the close waits for the queued items to be written


@dataclass
class RecordingStats:
    recorded: int = 0  # items written
    dropped: int = 0  # items dropped because the queue was full (or the file had failed)
    errors: int = 0  # items that could not be turned into messages
    failed: str | None = None  # why the file stopped being written


class GuardedFile:
    """The file under the MCAP writer: it keeps its first ``OSError`` instead of raising it
    (raised, the SDK would log one warning for every later message) and from then on only
    counts positions, so that the writer stays consistent; the recording thread checks
    :attr:`error` after every item and then gives up the file with one line."""

    def __init__(self, handle) -> None:
        self.handle, self.error = handle, None
        self._position = self._end = handle.tell()

    def write(self, data) -> int:
        if self.error is None:
            try:
                self.handle.write(data)
            except OSError as exc:
                self.error = exc
        self._position += len(data)
        self._end = max(self._end, self._position)
        return len(data)

    def seek(self, offset: int, whence: int = 0) -> int:
        if self.error is None:
            try:
                self._position = self.handle.seek(offset, whence)
                return self._position
            except OSError as exc:
                self.error = exc
        self._position = (0, self._position, self._end)[whence] + offset
        return self._position

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        if self.error is None:
            try:
                self.handle.flush()
            except OSError as exc:
                self.error = exc

    def close(self) -> None:
        try:
            self.handle.close()  # flushes: the last error may come now
        except OSError as exc:
            if self.error is None:
                self.error = exc


def open_record_file(path: Path, overwrite: bool, option: str = "--record"):
    """``path`` opened for writing; an existing file is refused (one line naming ``option``) unless ``overwrite``."""
    from occtrack.errors import InputError

    try:
        return open(path, "wb" if overwrite else "xb")  # noqa: SIM115 (closed by the recording)
    except FileExistsError:
        raise InputError(f"{option} {path}: exists; remove it or pass --overwrite-record") from None
    except OSError as exc:
        raise InputError(f"{option} {path}: {exc.strerror or exc}") from None


class ServiceRecording:
    """The MCAP file of a service and the thread writing it; :meth:`close` on every path."""

    def __init__(self, settings: RecordSettings, metrics_schema: dict, metadata: dict[str, str]) -> None:
        from occtrack.recording.sink import Sink

        self.settings = settings
        self.stats = RecordingStats()
        self._file = GuardedFile(open_record_file(settings.path, settings.overwrite))
        try:
            self.sink = Sink(metrics_schema=metrics_schema)
            self.sink.record_to(self._file, settings.chunk_bytes)
            self.sink.metadata("occtrack", metadata)
        except BaseException:
            self._file.close()
            raise
        self._queue: queue.Queue = queue.Queue(maxsize=settings.max_queued)
        self._last_ns = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="occtrack-recorder", daemon=True)
        self._thread.start()

    @property
    def failed(self) -> bool:
        return self.stats.failed is not None

    def submit(self, function: Callable[..., None], ns: int, *args: Any) -> None:
        """Queue ``function(ns, *args)`` for the recording thread; never waits, never raises."""
        if self.failed or self._closed:
            return
        try:
            self._queue.put_nowait((function, ns, args))
        except queue.Full:
            self.stats.dropped += 1
            if self.stats.dropped == 1:
                log.warning("recording %s: the recorder is behind, items are dropped (counted)", self.settings.path)

    def _run(self) -> None:
        next_flush = time.monotonic() + self.settings.flush_s
        pending = False
        while True:
            try:
                item = self._queue.get(timeout=self.settings.flush_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None:
                pending |= self._write(*item)
            if pending and time.monotonic() >= next_flush and not self.failed:
                self._call(self.sink.flush)
                pending, next_flush = False, time.monotonic() + self.settings.flush_s
        self._finish()

    def _write(self, function, ns: int, args) -> bool:
        if self.failed:
            self.stats.dropped += 1
            return False
        # Non-decreasing log times in the file, whichever thread submitted first.
        ns = self._last_ns = max(int(ns), self._last_ns)
        try:
            function(self.sink, ns, *args)
            self.stats.recorded += 1
        except BaseException as exc:  # also the SDK's PanicException: recording never stops the service
            self.stats.errors += 1
            if self.stats.errors == 1:
                log.warning("recording %s: could not record an item (%s: %s); later ones counted",
                            self.settings.path, type(exc).__name__, exc)  # fmt: skip
        self._check_file()
        return True

    def _call(self, function) -> None:
        try:
            function()
        except BaseException as exc:  # also the SDK's PanicException
            if self._file.error is None:
                self._file.error = OSError(f"{type(exc).__name__}: {exc}")
        self._check_file()

    def _check_file(self) -> None:
        if self._file.error is not None and not self.failed:
            self.stats.failed = str(self._file.error)
            log.error(
                "recording %s failed: %s; the service goes on without recording (%d items before; the file is "
                "incomplete: `mcap recover` reads what it holds)",
                self.settings.path,
                self._file.error,
                self.stats.recorded,
            )

    def _finish(self) -> None:
        try:
            self._call(self.sink.close)  # the summary and the footer: the file is complete
        finally:
            self._file.close()
            self._check_file()

    def close(self) -> None:
        """Write what is queued, finish the file; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._queue.put(_STOP, timeout=self.settings.close_timeout_s)
        except queue.Full:
            log.error("recording %s: the recorder did not take the stop in time", self.settings.path)
        self._thread.join(self.settings.close_timeout_s)
        if self._thread.is_alive():
            log.error("recording %s: still writing after %g s; left unfinished", self.settings.path,
                      self.settings.close_timeout_s)  # fmt: skip
