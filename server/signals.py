"""Stopping a long-running command cleanly on SIGINT and SIGTERM."""

from __future__ import annotations

from typing import Any

#: Set by ``serve planner --workers N`` for its workers: the supervising process's id.
SUPERVISOR_PID_ENV = "OCCTRACK_SUPERVISOR_PID"


class SignalStop:
    """A stop flag that signal handlers may set: ``threading.Event.set`` takes a plain lock,
    and a handler that runs while the main thread holds it (inside ``Event.wait``), or a
    second signal arriving during the first handler, deadlocks the process. Here the
    handler only assigns a boolean and ``wait`` polls."""

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float) -> bool:
        import time

        deadline = time.monotonic() + timeout
        while not self._set and time.monotonic() < deadline:
            time.sleep(min(0.02, timeout))
        return self._set


def serve_until_signal(run) -> Any:
    """Run ``run(stop)`` with SIGINT and SIGTERM setting ``stop`` (a :class:`SignalStop`).

    The first signal starts the shutdown and makes both signals ignored from then on: a
    second one (a double Ctrl-C, or ``timeout`` forwarding the signal ``pkill`` also sent)
    must neither interrupt the close nor, once Python's finalisation has put the default
    handlers back, kill the process with a non-zero status. The close itself is bounded.
    """
    import signal

    stop = SignalStop()

    def on_signal(signum, frame) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    stop_when_supervisor_exits(stop)
    return run(stop)


def stop_when_supervisor_exits(stop: SignalStop, poll_s: float = 0.2) -> None:
    """For a worker of ``serve planner --workers N``: set ``stop`` once its supervising process
    (:data:`SUPERVISOR_PID_ENV`) is no longer its parent, e.g. after a SIGKILL that left the
    supervisor no time to stop its workers. Nothing for a process started otherwise."""
    import os
    import threading

    value = os.environ.pop(SUPERVISOR_PID_ENV, "")  # not inherited by this process's own children
    if not value.isdigit():
        return
    supervisor = int(value)

    def watch() -> None:
        while not stop.wait(poll_s):
            if os.getppid() != supervisor:
                stop.set()
                return

    threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()
