"""``occtrack serve planner`` as a subprocess: serves, then exits promptly with 0 on SIGTERM/SIGINT."""

import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.client import PlannerClient
from server.schema import PlanRequest
from server.testing import loopback_endpoint, sample_belief

ROOT = Path(__file__).resolve().parent.parent


def read_line(process, timeout):
    """One line of the child's stdout, or None after ``timeout`` s (never blocks longer)."""
    with selectors.DefaultSelector() as selector:
        selector.register(process.stdout, selectors.EVENT_READ)
        if not selector.select(timeout):
            return None
        return process.stdout.readline()


def start_service(*extra):
    endpoint = loopback_endpoint()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    process = subprocess.Popen(
        [sys.executable, "-m", "occtrack", "serve", "planner", "--listen", endpoint, *extra],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    line = read_line(process, 30.0)
    if not line or "planner service" not in line:
        process.kill()
        _, err = process.communicate(timeout=10)
        pytest.fail(f"service did not start: {line!r} {err[-2000:]}")
    return process, endpoint


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_service_subprocess_serves_and_stops_on_signal(signum):
    process, endpoint = start_service("--prefix", "occtrack")
    try:
        mean, cov = sample_belief(3)
        with PlannerClient("team1", endpoint, connect_timeout=10.0) as client:
            reply = client.plan(PlanRequest.from_belief(mean, cov, 0.0, method="chain"), timeout=10.0)
            assert reply.u.shape == (3, 3)
            ok, _ = client.plan_raw(b"garbage", timeout=5.0)
            assert not ok
            with client.stream() as stream:  # a subscriber and a publisher alive at shutdown
                assert stream.wait_ready(5.0)
                started = time.monotonic()
                process.send_signal(signum)
                code = process.wait(timeout=10.0)
        assert code == 0
        assert time.monotonic() - started < 5.0
        err = process.stderr.read()
        assert "stopped: 1 plan replies" in err and "not_json 1" in err, err
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
        process.stdout.close()
        process.stderr.close()


def test_unsafe_listen_endpoint_is_refused():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-m", "occtrack", "serve", "planner", "--listen", "tcp/0.0.0.0:7447"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=30,
    )
    assert result.returncode == 2
    assert "non-loopback endpoint 'tcp/0.0.0.0:7447'" in result.stderr
