"""``occtrack serve planner --workers N``: N planning processes on one machine (``docs/protocol.md``).

Each worker is an ordinary ``occtrack serve planner --workers 1`` in client mode; they share
the teams by the sharding rule of :mod:`server.sharding` (each is one instance). With
``--mode client`` the workers connect to the given router themselves and this process only
supervises them. Otherwise this process opens a router session on the service's endpoints
(what clients connect to, as for one process) and on a private loopback port the workers
connect to. A worker that exits is started again (its teams are served by the others
meanwhile). SIGINT or SIGTERM stops the workers (SIGTERM, bounded wait), then the router.

With ``--record FILE.mcap`` each worker records the teams it serves into its own file,
:func:`worker_record_path`: ``FILE_w<k>.mcap`` for worker k, ``FILE_w<k>_r<r>.mcap`` for its
r-th restart (a worker that exits leaves its file as it was). Only the workers see the query
replies, so the recording cannot be made in this process.
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

from occtrack.errors import InputError
from server.signals import SUPERVISOR_PID_ENV

log = logging.getLogger("occtrack.server.workers")


def default_workers(args: argparse.Namespace) -> int:
    """``--workers`` as given, else the cores this process may use, but 1 with ``--config``
    (workers need the built-in config) or ``--record`` (one file, as without workers)."""
    if args.workers is not None:
        if args.workers < 1:
            raise InputError(f"--workers: must be >= 1, got {args.workers}")
        return args.workers
    if args.config is not None or args.record is not None:
        return 1
    return usable_cores()


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity mask where the system has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def worker_record_path(path: Path, k: int, restart: int = 0) -> Path:
    """Worker ``k``'s ``--record`` file: ``FILE_w<k>.mcap``, ``FILE_w<k>_r<restart>.mcap`` after a restart."""
    tail = f"_w{k}" if restart == 0 else f"_w{k}_r{restart}"
    return path.with_name(f"{path.stem}{tail}{path.suffix}")


def _worker_record(args: argparse.Namespace, k: int, restart: int) -> list[str]:
    """``--record`` options of worker ``k``'s ``restart``-th start (a restart takes the next free name)."""
    if getattr(args, "record", None) is None:
        return []
    path = worker_record_path(args.record, k, restart)
    while restart > 0 and path.exists():
        restart += 1
        path = worker_record_path(args.record, k, restart)
    return ["--record", str(path)] + (["--overwrite-record"] if getattr(args, "overwrite_record", False) else [])


def worker_command(args: argparse.Namespace, connect: list[str]) -> list[str]:
    """The command line of one worker: this service's settings, one process, client mode."""
    command = [sys.executable, "-m", "occtrack", "serve", "planner", "--workers", "1", "--mode", "client"]
    for endpoint in connect:
        command += ["--connect", endpoint]
    command += ["--prefix", args.prefix, "--idle-release", repr(args.idle_release), "--max-teams", str(args.max_teams)]
    command += ["--evict-idle", repr(args.evict_idle), "--seed", str(args.seed), "--log-level", args.log_level]
    if args.state is not None:
        command += ["--state", str(args.state)]
    if args.max_payload_bytes:
        command += ["--max-payload-bytes", str(args.max_payload_bytes)]
    return command


def _start(command: list[str]) -> tuple[subprocess.Popen, str]:
    # The worker stops when this process is gone (server.signals), also after a SIGKILL here.
    env = {**os.environ, SUPERVISOR_PID_ENV: str(os.getpid())}
    child = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)
    line = child.stdout.readline()
    if "occtrack planner service" not in line:
        child.kill()
        child.wait(10.0)
        raise ConnectionError(f"a worker did not start (exit status {child.poll()})")
    return child, line.rsplit("zid ", 1)[-1].strip()


def _stop(children: list[subprocess.Popen]) -> None:
    for child in children:
        if child.poll() is None:
            child.terminate()
    deadline = time.monotonic() + 20.0
    for child in children:
        try:
            child.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(5.0)
        if child.stdout is not None:
            child.stdout.close()


def serve_workers(args: argparse.Namespace, zenoh_settings, stop, on_ready) -> int:
    """Run ``args.workers`` worker processes until ``stop`` is set; ``on_ready(zids)`` once all run."""
    from server.config import ZenohSettings, open_session
    from server.testing import loopback_endpoint

    session = None
    if zenoh_settings.mode == "client":
        connect = list(zenoh_settings.connect)
    else:
        private = loopback_endpoint()
        hub = ZenohSettings(mode="router", listen=(*zenoh_settings.listen, private), connect=zenoh_settings.connect)
        session = open_session(hub)
        connect = [private]
    children: list[subprocess.Popen] = []
    try:
        command = worker_command(args, connect)
        zids = []
        starts = [0] * args.workers
        for k in range(args.workers):
            child, zid = _start(command + _worker_record(args, k, 0))
            children.append(child)
            zids.append(zid)
        on_ready(zids)
        while not stop.wait(0.2):
            for k, child in enumerate(children):
                if child.poll() is not None and not stop.is_set():
                    log.warning("worker %s exited with %s; starting it again", zids[k], child.returncode)
                    if child.stdout is not None:
                        child.stdout.close()
                    starts[k] += 1
                    children[k], zids[k] = _start(command + _worker_record(args, k, starts[k]))
        return 0
    finally:
        _stop(children)
        if session is not None:
            session.close()
