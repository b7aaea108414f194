"""The Python examples of docs/protocol.md run as they are, against a planning service on a free
loopback port (the only change: the endpoint)."""

import contextlib
import io
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from server.testing import running_service

PAGE = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
DOC_ENDPOINT = '"tcp/127.0.0.1:7447"'


def _blocks(section: str) -> list[str]:
    """The ```python blocks of the ``## section`` of the page."""
    text = PAGE.read_text(encoding="utf-8")
    body = text.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", body, flags=re.S)


def _run(code: str, endpoint: str, namespace: dict) -> str:
    assert DOC_ENDPOINT in code or "ENDPOINT" in code
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code.replace(DOC_ENDPOINT, f'"{endpoint}"'), str(PAGE), "exec"), namespace)
    return out.getvalue()


def test_the_client_examples_run():
    plan, stream = _blocks("Examples")[:2]
    assert "PlannerClient" in plan and "client.stream()" in stream
    with running_service() as (_, endpoint):
        namespace: dict = {}
        printed = _run(plan, endpoint, namespace)
        assert namespace["reply"].u.shape == (3, 3) and namespace["reply"].status == "ok", printed
        printed = _run(stream, endpoint, namespace)
    assert printed.strip() == "deque([], maxlen=100)"  # stream.errors: no belief was refused


def test_the_measurement_mode_example_runs_and_fuses():
    (code,) = [b for b in _blocks("Measurement mode") if "measurement_stream" in b]
    with running_service() as (_, endpoint):
        namespace: dict = {}
        printed = _run(code, endpoint, namespace)
    lines = printed.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("t = 0.0:") and lines[1].startswith("t = 0.1:"), printed
    belief = namespace["belief"]
    # one Kalman update of the prior x = 0.4 m towards the global camera's 0.41 m: strictly between
    assert 0.4 < belief.mean[0] < 0.41
    # u = 0 and a diagonal prior: the other quadrotors stay put; the target moves on at its velocity
    np.testing.assert_allclose(belief.mean[3:9], namespace["mean"][3:9], atol=1e-12)
    np.testing.assert_allclose(belief.mean[9:11], namespace["mean"][9:11] + 0.1 * namespace["mean"][11:13], atol=1e-9)
    assert namespace["cmd"].u.shape == (3, 3)


def _sh_lines(section: str) -> list[str]:
    """The commands of the ```sh blocks of the ``## section`` (comments and continuations joined)."""
    text = PAGE.read_text(encoding="utf-8")
    body = text.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", body, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            command = line.split("#", 1)[0].strip()
            if command:
                commands.append(command)
    return commands


def test_the_tls_example_runs_against_the_documented_service_command(tmp_path, monkeypatch):
    """The shell commands of "Security: mTLS and access control" (certificates, then the service
    with --listen on another port) and the Python client, run as written in a working directory
    of their own; the only changes: the port and where the checkout's server/configs/ is."""
    import shlex
    import signal
    import subprocess
    import sys

    from server.testing import free_port, reap
    from tests.test_server_cli import ROOT, read_line

    certs_command, _, listen_command = _sh_lines("Security: mTLS and access control")[:3]
    assert certs_command == "python -m server.certs certs --rogue", certs_command
    assert "--listen tls/localhost:7460" in listen_command, listen_command
    (code,) = [b for b in _blocks("Security: mTLS and access control") if "PlannerClient" in b]
    port = free_port()
    configs = f"{ROOT}/server/configs/"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    argv = [sys.executable, *shlex.split(certs_command)[1:]]
    subprocess.run(argv, cwd=tmp_path, env=env, check=True, timeout=120, capture_output=True)
    assert (tmp_path / "certs" / "robot.pem").is_file() and (tmp_path / "certs" / "rogue" / "robot.pem").is_file()
    argv = shlex.split(listen_command.replace("server/configs/", configs).replace(":7460", f":{port}"))
    assert argv[0] == "occtrack"
    service = subprocess.Popen(
        [sys.executable, "-m", "occtrack", *argv[1:]],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = read_line(service, 60.0)
        assert line and "planner service" in line and f"tls/localhost:{port}" in line, (line, service.poll())
        monkeypatch.chdir(tmp_path)  # the configs' certs/ paths are relative to the working directory
        assert "PORT = 7447" in code
        code = code.replace("PORT = 7447", f"PORT = {port}").replace('"server/configs/', f'"{configs}')
        namespace: dict = {}
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code, str(PAGE), "exec"), namespace)
        reply = namespace["reply"]
        assert reply.status == "ok" and reply.u.shape == (3, 3), out.getvalue()
        assert out.getvalue().strip().endswith("ok")
        service.send_signal(signal.SIGTERM)
        assert service.wait(timeout=30.0) == 0
        assert "stopped: 1 plan replies" in service.stderr.read()
    finally:
        reap(service)


def test_the_play_dataset_example_streams_a_dataset_without_robot_3(tmp_path, monkeypatch):
    """The ``play_dataset`` example of "Estimation service", as written, into an estimator of
    robot 1 on a free loopback port: every time stamp gets an estimate, robot 3 is never heard,
    and the estimates are the in-process filter's on the dataset without robot 3 (same seed)."""
    from occtrack.pfuclt.dataset import read_dataset, write_dataset
    from occtrack.pfuclt.drops import Drop, apply_drops
    from occtrack.pfuclt.generator import GeneratorSettings, generate
    from occtrack.pfuclt.runner import run_method, step_times
    from server.config import service_settings
    from server.estimator_client import EstimatorClient
    from server.estimator_service import EstimatorService, EstimatorSettings
    from server.testing import loopback_endpoint

    (code,) = [b for b in _blocks("Estimation service") if "play_dataset(" in b]
    assert 'read_dataset("data/r4")' in code and '"tcp/127.0.0.1:7448"' in code
    generated = generate(GeneratorSettings(robots=4, duration=1.5, landmarks=6), np.random.default_rng(11))
    write_dataset(generated, tmp_path / "data" / "r4")
    ds = read_dataset(tmp_path / "data" / "r4")
    assert tuple(ds.meta.robots) == (1, 2, 3, 4)
    endpoint = loopback_endpoint()
    settings = EstimatorSettings(team="t1", robot=1, particles=100, seed=0, latency_s=1.0, catch_up_s=None)
    monkeypatch.chdir(tmp_path)  # read_dataset("data/r4") is relative to the working directory
    with (
        EstimatorService(service_settings(None, [endpoint]), settings, ds.meta, ds.landmark_xy()) as service,
        EstimatorClient("t1", 1, endpoint) as client,
    ):
        namespace: dict = {}
        exec(compile(code.replace('"tcp/127.0.0.1:7448"', f'"{endpoint}"'), str(PAGE), "exec"), namespace)
        expected_times = step_times(ds)
        estimates = []
        while len(estimates) < len(expected_times):
            estimate = client.get(timeout=30.0)
            assert estimate is not None, f"{len(estimates)} of {len(expected_times)} estimates; {service.stats}"
            estimates.append(estimate)
        assert not client.errors and not service.stats.errors, service.stats
    last = estimates[-1]
    heard = dict(zip(last.robot_ids, last.heard, strict=True))
    assert heard[3] is None and all(heard[r] == pytest.approx(ds.odometry["t"][-1]) for r in (1, 2, 4)), heard
    expected = run_method(apply_drops(ds, [Drop("comm", 3, 0.0, math.inf)]), "pfuclt", seed=0, particles=100)
    assert [e.t for e in estimates] == expected.t.tolist()
    np.testing.assert_allclose(np.array([e.poses for e in estimates]), expected.robots, rtol=0, atol=1e-9)
