"""Helpers for tests and examples of the services: free loopback ports, a service running in
this process, and a sample belief. Everything here is bounded in time and closes what it opens."""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from server.config import service_settings
from server.planner_service import PlannerService, ServiceSettings

#: The checkout this module is in (child processes import the project from it).
CHECKOUT = Path(__file__).resolve().parents[1]


def checkout_env() -> dict[str, str]:
    """This process's environment with the checkout first on ``PYTHONPATH``, for ``occtrack`` child processes."""
    return {**os.environ, "PYTHONPATH": str(CHECKOUT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def serve_planner_command(*options: str) -> list[str]:
    """``python -m occtrack serve planner --workers 1 OPTIONS...``: one planning process."""
    return [sys.executable, "-m", "occtrack", "serve", "planner", "--workers", "1", *options]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def loopback_endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{port or free_port()}"


@contextlib.contextmanager
def running_service(
    settings: ServiceSettings = ServiceSettings(), endpoint: str | None = None
) -> Iterator[tuple[PlannerService, str]]:
    """A :class:`PlannerService` listening on a free loopback port; closed on exit."""
    endpoint = endpoint or loopback_endpoint()
    service = PlannerService(service_settings(None, [endpoint]), settings)
    service.start()
    try:
        yield service, endpoint
    finally:
        service.close()


def sample_belief(n_quads: int = 3, seed: int = 0, target=(0.5, 0.2, 0.1, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A joint mean (the scenario's start positions, a moving target) and a random SPD covariance."""
    from occtrack.belief import initial_covariance
    from occtrack.models import TeamModel
    from occtrack.scenario import QuadrotorSettings, Scenario

    scenario = Scenario(quadrotors=QuadrotorSettings(count=n_quads))
    model = TeamModel.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    mean = np.concatenate(
        [np.asarray(scenario.quadrotors.start_positions()).reshape(-1), np.asarray(target, dtype=float)]
    )
    mean[: 3 * n_quads] += rng.normal(scale=0.05, size=3 * n_quads)
    root = rng.normal(scale=0.01, size=(model.layout.dim, model.layout.dim))
    cov = initial_covariance(model, scenario) + root @ root.T
    return mean, 0.5 * (cov + cov.T)


def reap(process, timeout: float = 10.0) -> None:
    """Kill a test's child process if it still runs, wait for it and close its pipes."""
    if process.poll() is None:
        process.kill()
        process.wait(timeout=timeout)
    for stream in (process.stdin, process.stdout, process.stderr):
        if stream is not None:
            stream.close()


def wait_for(predicate, timeout: float = 5.0, poll_s: float = 0.01) -> bool:
    """Poll ``predicate`` until it is true (returns True) or ``timeout`` s pass (False)."""
    import time

    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll_s)
    return True


def example_config(name: str, certs, port: int, cert: str | None = None, wait: float = 3.0, folder=None):
    """The example config ``server/configs/<name>`` rewritten for a test: its ``certs/`` paths
    pointed at the folder ``certs`` (e.g. from :func:`server.certs.make_pki`), its client
    certificate (``certs/robot.*`` or ``certs/robot1.*``) replaced by ``cert``, and port 7447
    by ``port``. The file is written beside ``certs``; returns its :class:`ZenohSettings`."""
    import re
    from pathlib import Path

    from server.config import ZenohSettings

    certs = Path(certs)
    text = (Path(__file__).resolve().parent / "configs" / name).read_text(encoding="utf-8")
    if cert is not None:
        text = re.sub(r"certs/robot1?\.(pem|key)", rf"certs/{cert}.\1", text)
    text = text.replace('"certs/', f'"{Path(folder or certs)}/').replace("7447", str(port))
    path = certs.parent / f"{cert or 'default'}-{port}-{name}"
    path.write_text(text, encoding="utf-8")
    return ZenohSettings(config_file=path, connect_wait_s=wait)


@contextlib.contextmanager
def running_router(endpoint: str | None = None) -> Iterator[str]:
    """A Zenoh session in router mode on a free loopback port (the hub); yields its endpoint."""
    from server.config import open_session

    endpoint = endpoint or loopback_endpoint()
    session = open_session(service_settings(None, [endpoint], mode="router"))
    try:
        yield endpoint
    finally:
        session.close()


def hub_client(endpoint: str):
    """Settings of a client-mode session of the hub at ``endpoint`` (what services use behind a router)."""
    from server.config import ZenohSettings

    return ZenohSettings(mode="client", listen=(), connect=(endpoint,), connect_wait_s=5.0)
