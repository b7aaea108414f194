"""``occtrack serve planner --workers N``: N planning processes on one machine (``docs/protocol.md``).

Each worker is an ordinary ``occtrack serve planner --workers 1`` in client mode; they share
the teams by the sharding rule of :mod:`server.sharding` (each is one instance). With
``--mode client`` the workers connect to the given router themselves and this process only
supervises them. Otherwise this process opens a router session on the service's endpoints
(what clients connect to, as for one process) and on a private loopback port the workers
connect to. A worker that exits is started again (its teams are served by the others
meanwhile). SIGINT or SIGTERM stops the workers (SIGTERM, bounded wait), then the router.
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import time

log = logging.getLogger("occtrack.server.workers")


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
    child = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=dict(os.environ))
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
        for _ in range(args.workers):
            child, zid = _start(command)
            children.append(child)
            zids.append(zid)
        on_ready(zids)
        while not stop.wait(0.2):
            for k, child in enumerate(children):
                if child.poll() is not None and not stop.is_set():
                    log.warning("worker %s exited with %s; starting it again", zids[k], child.returncode)
                    if child.stdout is not None:
                        child.stdout.close()
                    children[k], zids[k] = _start(command)
        return 0
    finally:
        _stop(children)
        if session is not None:
            session.close()
