"""Faults: a client killed mid-stream, a service restarted while a client streams (the client
recovers and says so). Every wait is bounded; every session is closed."""

import os
import subprocess
import sys
import time
from pathlib import Path

from server.client import PlannerClient, ServiceTimeout
from server.config import service_settings
from server.planner_service import PlannerService
from server.schema import PlanRequest
from server.testing import loopback_endpoint, reap, running_service, sample_belief

ROOT = Path(__file__).resolve().parent.parent

STREAMER = r"""
import sys, time
import numpy as np
from server.client import PlannerClient
from server.measurements import measurement_message
from server.schema import PlanRequest
from server.testing import sample_belief
mean, cov = sample_belief(3)
with (
    PlannerClient("doomed", sys.argv[1], connect_timeout=10.0) as client,
    client.stream() as beliefs,
    client.measurement_stream() as meas,
):
    assert beliefs.wait_ready(10.0) and meas.wait_ready(10.0)
    print("streaming", flush=True)
    k = 0
    while True:  # until killed
        beliefs.put(PlanRequest.from_belief(mean, cov, 0.01 * k, method="chain"))
        meas.put(measurement_message(0.1 * (k + 1), [("global->q0", mean[:3])], u=np.zeros(9), method="chain"))
        k += 1
        time.sleep(0.002)
"""


def test_client_killed_mid_stream_does_not_disturb_the_service():
    with running_service() as (svc, endpoint):
        env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        child = subprocess.Popen(
            [sys.executable, "-c", STREAMER, endpoint],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 30.0
            while svc.stats.cmds < 20 and time.monotonic() < deadline and child.poll() is None:
                time.sleep(0.02)
            assert svc.stats.cmds >= 20, child.stderr.read() if child.poll() is not None else "no cmds"
            child.kill()  # SIGKILL: no undeclare, no session close
            child.wait(timeout=10.0)
        finally:
            reap(child)
        mean, cov = sample_belief(3)
        with PlannerClient("survivor", endpoint) as client:
            for i in range(5):
                assert client.plan(
                    PlanRequest.from_belief(mean, cov, float(i), method="chain"), timeout=5.0
                ).t == float(i)
        assert "doomed" in svc.teams()  # released later by the idle timer, not by the crash
        assert "internal" not in svc.stats.errors and svc.stats.measurements_fused >= 1


def test_service_restarted_while_client_streams_recovers_and_reports():
    endpoint = loopback_endpoint()
    mean, cov = sample_belief(3)
    statuses = []
    service = PlannerService(service_settings(None, [endpoint])).start()
    try:
        with (
            PlannerClient("team1", endpoint, on_status=lambda event, message: statuses.append(event)) as client,
            client.stream(keep=10) as stream,
        ):
            assert stream.wait_ready(5.0)
            k = 0

            def stream_until(predicate, timeout):
                nonlocal k
                got = 0
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    stream.put(PlanRequest.from_belief(mean, cov, float(k), method="chain"))
                    k += 1
                    if stream.get(timeout=0.05) is not None:
                        got += 1
                    if predicate(got):
                        return True
                return False

            assert stream_until(lambda got: got >= 5, 10.0)
            service.close()
            assert stream_until(lambda got: client.service_lost, 10.0), "the client did not notice the service going"
            try:
                client.plan(PlanRequest.from_belief(mean, cov, 0.0, method="chain"), timeout=0.2)
                raise AssertionError("a plan succeeded with no service")
            except ServiceTimeout:
                pass
            while stream.get(timeout=0.0) is not None:  # drop replies sent before the restart
                pass
            service = PlannerService(service_settings(None, [endpoint])).start()
            assert stream_until(lambda got: got >= 3, 20.0), f"no cmds after the restart; events {list(client.events)}"
            assert client.plan(PlanRequest.from_belief(mean, cov, 1.0, method="chain"), timeout=5.0).t == 1.0
            events = [event for _, event, _ in client.events]
            assert events == ["available", "lost", "recovered"], list(client.events)
            assert statuses == events and client.recoveries == 1 and not client.service_lost
            assert "back after" in client.events[-1][2]
    finally:
        service.close()
