"""The MCAP file of a service's ``--record``, written by the recording process
(:mod:`server.record_process`): the frames the service sends it, the file opened without
overwriting, a file whose failure is one log line, non-decreasing log times, and a chunk ended
every ``flush_s`` while items come (so that a file left unfinished is readable up to then by
``mcap recover``)."""

from __future__ import annotations

import logging
import pickle
import struct
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("occtrack.server.recording")

#: Frames between the service and its recording process: an 8-byte little-endian length, a pickle.
_HEADER = struct.Struct("<Q")
#: What :func:`read_frame` gives at the end of the stream.
END = object()


def write_frame(stream, item) -> None:
    data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)


def read_frame(stream):
    """The next item, or :data:`END` at the end of the stream (also a truncated last frame)."""
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        return END
    (size,) = _HEADER.unpack(head)
    data = stream.read(size)
    return END if len(data) < size else pickle.loads(data)  # noqa: S301 (our own service's pipe)


@dataclass(frozen=True)
class RecordSettings:
    """Where and how a service records (``--record``, ``--overwrite-record``)."""

    path: Path
    overwrite: bool = False  # replace an existing file
    max_queued: int = 1024  # items waiting to go to the recording process; beyond, an item is dropped
    flush_s: float = 1.0  # s between ends of chunk while items come
    chunk_bytes: int = 262_144  # bytes: uncompressed size of a chunk
    start_timeout_s: float = 60.0  # s the service waits for the recording process to open the file
    close_timeout_s: float = 30.0  # s the close waits for the queued items to be written


@dataclass
class RecordingStats:
    recorded: int = 0  # items written
    dropped: int = 0  # items dropped because the queue was full (or the recording had failed)
    errors: int = 0  # items that could not be turned into messages
    failed: str | None = None  # why the file stopped being written


class GuardedFile:
    """The file under the MCAP writer: it keeps its first ``OSError`` instead of raising it
    (raised, the SDK would log one warning for every later message) and from then on only
    counts positions, so that the writer stays consistent; :class:`FileRecorder` checks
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
        return open(path, "wb" if overwrite else "xb")  # noqa: SIM115 (closed by FileRecorder.finish)
    except FileExistsError:
        raise InputError(f"{option} {path}: exists; remove it or pass --overwrite-record") from None
    except OSError as exc:
        raise InputError(f"{option} {path}: {exc.strerror or exc}") from None


class FileRecorder:
    """Items (``convert(sink, ns, kind, args)``) into the MCAP file of ``settings``."""

    def __init__(self, settings: RecordSettings, convert, metrics_schema: dict, metadata: dict[str, str]) -> None:
        from occtrack.recording.sink import Sink

        self.settings, self.convert = settings, convert
        self.stats = RecordingStats()
        self._file = GuardedFile(open_record_file(settings.path, settings.overwrite))
        try:
            self.sink = Sink(metrics_schema=metrics_schema)
            self.sink.record_to(self._file, settings.chunk_bytes)
            self.sink.metadata("occtrack", metadata)
        except BaseException:
            self._file.close()
            raise
        self._last_ns = 0
        self._pending = False
        self._next_flush = time.monotonic() + settings.flush_s

    @property
    def failed(self) -> bool:
        return self.stats.failed is not None

    def write(self, ns: int, kind: str, args: tuple) -> None:
        if self.failed:
            self.stats.dropped += 1
            return
        # Non-decreasing log times in the file, whichever service thread stamped first.
        ns = self._last_ns = max(int(ns), self._last_ns)
        try:
            self.convert(self.sink, ns, kind, args)
            self.stats.recorded += 1
        except BaseException as exc:  # also the SDK's PanicException: one bad item stops nothing
            self.stats.errors += 1
            if self.stats.errors == 1:
                log.warning("recording %s: could not record a %s item (%s: %s); later ones counted",
                            self.settings.path, kind, type(exc).__name__, exc)  # fmt: skip
        self._pending = True
        self._check_file()

    def tick(self) -> None:
        """End the current chunk if ``flush_s`` has passed since the last end and items came."""
        if self._pending and time.monotonic() >= self._next_flush and not self.failed:
            self._call(self.sink.flush)
            self._pending, self._next_flush = False, time.monotonic() + self.settings.flush_s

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

    def finish(self) -> None:
        """The summary and the footer: the file is complete (unless it failed)."""
        try:
            self._call(self.sink.close)
        finally:
            self._file.close()
            self._check_file()
