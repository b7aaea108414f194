"""The recording process of a service's ``--record`` (``python -m server.record_process``,
started by :class:`server.recording.ServiceRecording`).

It turns the service's items into Foxglove messages and writes the MCAP file
(:class:`server.record_file.FileRecorder`), in a process of its own so that the conversion
never takes the service's interpreter lock. Protocol on its pipes: frames on stdin, each an
8-byte little-endian length and a pickle, first the configuration ``{"settings", "kind",
"options", "log_level"}``, then items ``(ns, kind, args)``; JSON lines on stdout:
``{"ready": true}`` or ``{"error": "..."}`` once the file is open, ``{"stats": {...}}`` after
the end of stdin, when the file is finished. It ignores SIGINT and SIGTERM (a Ctrl-C reaches
the whole process group): the service's close, or its death, ends stdin, and the file is
finished then. Log lines go to the service's stderr.
"""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import signal
import sys
import threading

from server.record_file import END, read_frame

#: Niceness added to the recording process (Linux: 0 to 19, higher yields more).
NICE = 10


def _answer(values: dict) -> None:
    sys.stdout.write(json.dumps(values) + "\n")
    sys.stdout.flush()


def main() -> int:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    # A file size limit (RLIMIT_FSIZE) is then a write error, reported in one line, not a crash.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    # The service first: on a busy machine the recording takes what CPU is left (and drops, counted,
    # what it cannot keep up with); on one with a core to spare this changes nothing.
    os.nice(NICE)
    import logging

    stdin = sys.stdin.buffer
    config = read_frame(stdin)
    if config is END:
        return 2
    logging.basicConfig(level=config["log_level"], format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from occtrack.errors import InputError
    from server.record_file import FileRecorder
    from server.recording_topics import converter

    try:
        convert, schema, metadata = converter(config["kind"], config["options"])
        recorder = FileRecorder(config["settings"], convert, schema, metadata)
    except InputError as exc:
        _answer({"error": str(exc)})
        return 2
    _answer({"ready": True})
    items: queue.Queue = queue.Queue(maxsize=1024)

    def read() -> None:  # a thread, so that the writer can end chunks while no item comes
        try:
            while (item := read_frame(stdin)) is not END:
                items.put(item)
        except Exception:  # a broken pipe ends the recording as the end of stdin does
            logging.getLogger("occtrack.server.recording").exception("recording: reading the service's items")
        items.put(END)

    threading.Thread(target=read, name="occtrack-record-reader", daemon=True).start()
    try:
        while True:
            try:
                item = items.get(timeout=recorder.settings.flush_s)
            except queue.Empty:
                item = None
            if item is END:
                break
            if item is not None:
                recorder.write(*item)
            recorder.tick()
    finally:
        recorder.finish()
        _answer({"stats": dataclasses.asdict(recorder.stats)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
