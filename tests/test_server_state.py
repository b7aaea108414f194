"""``serve planner --state PATH``: a service killed with SIGKILL mid-stream in measurement
mode and started again with the same database continues from the stored belief (no ``init``),
exactly as the uninterrupted EKF would."""

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np

from server.client import PlannerClient
from server.measurements import default_belief, measurement_message
from server.state import StateStore
from server.testing import loopback_endpoint, reap, wait_for

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_server_measurements import local_ekf, synthetic_run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = {"dt": 0.1}


def read_line(process, timeout):
    import selectors

    with selectors.DefaultSelector() as selector:
        selector.register(process.stdout, selectors.EVENT_READ)
        return process.stdout.readline() if selector.select(timeout) else None


@contextlib.contextmanager
def service(endpoint, state, log):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    command = [sys.executable, "-m", "occtrack", "serve", "planner", "--listen", endpoint, "--state", str(state)]
    with open(log, "a") as err:
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        line = read_line(process, 60.0) or ""
        assert "occtrack planner service" in line, (line, Path(log).read_text())
        yield process
    finally:
        reap(process)


def stored_t(state, team):
    with contextlib.closing(sqlite3.connect(f"file:{state}?mode=ro", uri=True, timeout=5.0)) as db:
        try:
            row = db.execute("SELECT state FROM teams WHERE team = ?", (team,)).fetchone()
        except sqlite3.OperationalError:  # not created yet
            return None
    return None if row is None else json.loads(json.loads(row[0])["belief"])["t"]


def collect(stream, until_t):
    estimates = []
    while not estimates or estimates[-1].t < until_t:
        belief = stream.get_estimate(timeout=20.0)
        assert belief is not None, (len(estimates), list(stream.errors))
        estimates.append(belief)
    return estimates


def test_sigkill_and_restart_continue_from_the_stored_belief(tmp_path):
    scenario, model, messages = synthetic_run(steps=12)
    mean0, cov0 = default_belief(scenario, model)
    mean0[9:] = [0.3, 0.1, 0.2, 0.0]
    expected = local_ekf(model, mean0, cov0, messages)
    endpoint, state, log = loopback_endpoint(), tmp_path / "state.db", tmp_path / "service.log"
    with PlannerClient("keep", endpoint, connect_timeout=0.0, release_on_close=False) as client:
        with service(endpoint, state, log) as first:
            stream = client.measurement_stream()
            assert stream.wait_ready(20.0)
            stream.put(measurement_message(0.0, [], init=(mean0, cov0), method="chain", scenario=SCENARIO))
            for t, u, obs in messages[:6]:
                stream.put(measurement_message(t, obs, u=u, method="chain", scenario=SCENARIO))
            before = collect(stream, messages[5][0])
            assert wait_for(lambda: stored_t(state, "keep") == messages[5][0], 20.0, poll_s=0.05)
            first.send_signal(signal.SIGKILL)  # no shutdown: only what was written survives
            first.wait(20.0)
        with service(endpoint, state, log):
            assert wait_for(lambda: stream.wait_ready(0.1), 30.0)
            for t, u, obs in messages[6:]:  # no init
                stream.put(measurement_message(t, obs, u=u, method="chain", scenario=SCENARIO))
            after = collect(stream, messages[-1][0])
            assert not stream.errors, list(stream.errors)
    assert [e.t for e in before][-1] == messages[5][0] and [e.t for e in after] == [m[0] for m in messages[6:]]
    for belief, (_t, mean, cov) in zip(after, expected[6:], strict=True):
        np.testing.assert_allclose(belief.mean, mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(belief.cov, cov, rtol=0, atol=1e-12)


def test_store_writes_on_interval_reads_back_and_forgets(tmp_path):
    store = StateStore(tmp_path / "s.db", "occtrack", interval_s=3600.0)
    store.note("a", belief=b'{"t": 1}', options={"method": "chain"})
    assert store.load("a")["belief"] == b'{"t": 1}'  # pending, not yet written
    store.flush()  # the interval has not passed: nothing written
    assert StateStore(tmp_path / "s.db", "occtrack").load("a") is None
    store.flush(force=True)
    store.note("a", plan=b'{"u": 0}')
    store.close()  # writes what is left
    again = StateStore(tmp_path / "s.db", "occtrack")
    assert again.load("a") == {"belief": b'{"t": 1}', "options": {"method": "chain"}, "plan": b'{"u": 0}'}
    assert StateStore(tmp_path / "s.db", "other").load("a") is None  # per prefix
    again.forget("a")
    assert again.load("a") is None
    again.close()
