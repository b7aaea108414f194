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
from server.testing import checkout_env, loopback_endpoint, reap, sample_belief, serve_planner_command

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
    env = checkout_env()
    process = subprocess.Popen(
        [sys.executable, "-m", "occtrack", "serve", "planner", "--workers", "1", "--listen", endpoint, *extra],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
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
        reap(process)


def test_a_burst_of_signals_still_stops_cleanly():
    """Signals arriving while the main thread waits, and during the handler itself, once
    deadlocked the service inside threading.Event; it must exit 0 promptly."""
    process, _ = start_service()
    try:
        started = time.monotonic()
        for _ in range(20):
            process.send_signal(signal.SIGINT)
            time.sleep(0.001)
        code = process.wait(timeout=10.0)
        assert code == 0 and time.monotonic() - started < 5.0
        assert "Traceback" not in process.stderr.read()
    finally:
        reap(process)


def test_unsafe_listen_endpoint_is_refused():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-m", "occtrack", "serve", "planner", "--listen", "tcp/0.0.0.0:7447"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    assert "non-loopback endpoint 'tcp/0.0.0.0:7447'" in result.stderr


def test_estimator_subprocess_serves_and_stops(tmp_path):
    import numpy as np

    from occtrack.pfuclt.dataset import write_dataset
    from occtrack.pfuclt.generator import GeneratorSettings, generate
    from server.estimator_client import EstimatorClient, RobotPublisher

    ds = generate(GeneratorSettings(robots=2, duration=0.3, landmarks=4), np.random.default_rng(0))
    folder = write_dataset(ds, tmp_path / "data")
    endpoint = loopback_endpoint()
    env = checkout_env()
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "occtrack",
            "serve",
            "estimator",
            "--team",
            "t",
            "--robot",
            "1",
            "--map",
            str(folder / "landmarks.csv"),
            "--particles",
            "50",
            "--listen",
            endpoint,
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = read_line(process, 30.0)
        assert line and "estimator service: robot 1 of team t" in line, (line, process.poll())
        with EstimatorClient("t", 1, endpoint) as client, RobotPublisher("t", 2, endpoint) as pub:
            assert pub.wait_ready(10.0)
            pub.odom(0.03, 0.01, 0.0, 0.0)
            pub.sync(0.04)
            estimate = client.get(timeout=10.0)
            assert estimate is not None and estimate.t == 0.03 and estimate.robot_ids == (1, 2)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10.0) == 0
        assert "stopped: 2 messages, 1 iterations" in process.stderr.read()
    finally:
        reap(process)


def test_bench_service_is_registered_and_runs(tmp_path, capsys):
    import json

    from occtrack.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "service", "--requests", "20", "--teams", "2", "--seconds", "0.3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "round trip over loopback" in text and "throughput with 2 teams" in text
    figures = json.loads(out.read_text())
    assert figures["throughput"]["replies"] > 0 and not figures["throughput"]["failures"]
    assert figures["round_trip"]["round_trip"]["median_ms"] > 0


def test_bench_sharding_cost_runs_its_three_set_ups(tmp_path, capsys):
    """Each set-up is served without failures; in ``two_owner_a`` every team is the first
    instance's by the sharding rule, so the second only drops (its cost per query reported)."""
    import json

    from occtrack.cli import main

    out = tmp_path / "sharding.json"
    argv = ["bench", "service", "--sharding-cost", "--teams", "3", "--seconds", "0.5", "--json", str(out)]
    assert main(argv) == 0
    rows = {row["setup"]: row for row in json.loads(out.read_text())}
    assert list(rows) == ["one", "two_owner_a", "two_shared"]
    assert all(row["plans_per_s"] > 0 and not row["failures"] for row in rows.values())
    assert rows["one"]["teams_owned_by_a"] == rows["two_owner_a"]["teams_owned_by_a"] == 3
    assert rows["two_owner_a"]["non_owner_cpu_us_per_dropped_query"] >= 0
    assert "B drops every query at" in capsys.readouterr().out
    assert main([*argv, "--workers", "2"]) == 2
    assert "--sharding-cost: takes one --teams count, not --workers or --with-record" in capsys.readouterr().err


def test_simulate_via_a_separately_started_service_matches_in_process(tmp_path):
    """``occtrack simulate --via-zenoh`` against ``occtrack serve planner`` in another process."""
    from occtrack.cli import main
    from occtrack.sim.runlog import read_run_csv

    process, endpoint = start_service()
    try:
        remote, local = tmp_path / "remote", tmp_path / "local"
        args = ["simulate", "spiral", "--method", "ours", "--steps", "6", "--seed", "3", "--quiet"]
        assert main([*args, "--via-zenoh", endpoint, "--out", str(remote)]) == 0
        assert main([*args, "--out", str(local)]) == 0
        a, b = read_run_csv(remote / "run_3.csv"), read_run_csv(local / "run_3.csv")
        for column in a:
            if column != "solve_ms":
                assert a[column] == pytest.approx(b[column], abs=1e-9), column
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=10)
        finally:
            reap(process)


def test_router_subprocess_forwards_between_clients_and_stops_on_signal():
    """``occtrack serve router``: two client-mode sessions, which only talk through a router,
    exchange a sample through it; SIGTERM then stops it with 0."""
    import threading

    from server.config import ZenohSettings, open_session

    endpoint = loopback_endpoint()
    env = checkout_env()
    process = subprocess.Popen(
        [sys.executable, "-m", "occtrack", "serve", "router", "--listen", endpoint],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = read_line(process, 30.0)
        assert line and "occtrack router: listening on " + endpoint in line, (
            line,
            process.stderr.read() if process.poll() is not None else "",
        )
        client = ZenohSettings(mode="client", listen=(), connect=(endpoint,))
        got = threading.Event()
        received = []
        with open_session(client) as listener, open_session(client) as talker:
            subscriber = listener.declare_subscriber(
                "occtrack/test/hello", lambda sample: (received.append(sample.payload.to_bytes()), got.set())
            )
            publisher = talker.declare_publisher("occtrack/test/hello")
            deadline = time.monotonic() + 5.0
            while not publisher.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            publisher.put(b"through the router")
            assert got.wait(5.0) and received == [b"through the router"]
            subscriber.undeclare()
            publisher.undeclare()
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10.0) == 0
        assert "occtrack router stopped" in process.stderr.read()
    finally:
        reap(process)


def test_planner_in_client_mode_serves_through_a_router():
    """The README's hub set-up: `serve router`, a client-mode `serve planner --connect` to it,
    and a PlannerClient that only knows the router's endpoint."""
    router_endpoint = loopback_endpoint()
    env = checkout_env()
    router = subprocess.Popen(
        [sys.executable, "-m", "occtrack", "serve", "router", "--listen", router_endpoint],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    planner = None
    try:
        assert "occtrack router: listening on " + router_endpoint in (read_line(router, 30.0) or "")
        planner = subprocess.Popen(
            serve_planner_command("--mode", "client", "--connect", router_endpoint),
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = read_line(planner, 30.0) or ""
        assert "listening on nothing, connected to " + router_endpoint in line, (line, planner.poll())
        mean, cov = sample_belief(3)
        with PlannerClient("team1", router_endpoint, connect_timeout=10.0) as client:
            assert client.wait_for_service(10.0)
            assert client.plan(PlanRequest.from_belief(mean, cov, 0.5, method="chain"), timeout=10.0).t == 0.5
        for process in (planner, router):
            process.send_signal(signal.SIGTERM)
            assert process.wait(timeout=10.0) == 0
    finally:
        for process in (planner, router):
            if process is not None:
                reap(process)


def test_mode_client_without_connect_is_refused():
    result = subprocess.run(
        [sys.executable, "-m", "occtrack", "serve", "planner", "--mode", "client"],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "--mode client: needs --connect" in result.stderr, result.stderr
