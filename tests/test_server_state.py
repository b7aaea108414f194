"""``serve planner --state PATH``: a service killed with SIGKILL mid-stream in measurement
mode and started again with the same database continues from the stored belief (no ``init``),
exactly as the uninterrupted EKF would."""

import contextlib
import json
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np

from server.client import PlannerClient
from server.measurements import default_belief, measurement_message
from server.state import StateStore
from server.testing import checkout_env, loopback_endpoint, reap, serve_planner_command, wait_for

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
    env = checkout_env()
    command = serve_planner_command("--listen", endpoint, "--state", str(state))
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


def plan_requests(count, t0=0.0):
    from server.schema import PlanRequest
    from server.testing import sample_belief

    return [
        PlanRequest.from_belief(*sample_belief(3, seed), t=round(t0 + 0.1 * seed, 10), method="ours")
        for seed in range(count)
    ]


def test_a_restarted_service_warm_starts_a_team_from_its_stored_plan(tmp_path, monkeypatch):
    """Plan queries (no measurement mode): the second instance's first plan for the team starts
    from the first instance's last plan (the stored ``cmd``), not from zero; a plan older than a
    horizon is not used."""
    from server.planner_settings import ServiceSettings
    from server.testing import running_service
    from solvers.mpc import BeliefSpacePlanner

    resumed = []
    original = BeliefSpacePlanner.resume_from
    monkeypatch.setattr(
        BeliefSpacePlanner, "resume_from", lambda self, controls: (resumed.append(controls), original(self, controls))
    )
    settings = ServiceSettings(state_path=tmp_path / "state.db")
    requests = plan_requests(6)
    with running_service(settings) as (_, endpoint), PlannerClient("warm", endpoint, release_on_close=False) as client:
        replies = [client.plan(request, timeout=60.0) for request in requests[:5]]
    assert not resumed
    with running_service(settings) as (service, endpoint), PlannerClient("warm", endpoint) as client:
        client.plan(requests[5], timeout=60.0)
        assert service.stats.warm_starts_resumed == 1
    assert len(resumed) == 1
    np.testing.assert_array_equal(resumed[0], replies[-1].plan)
    # The stored row is gone with the release of close(); a fresh row from a plan at t = 0.4 is
    # too old for a request at t = 5 s (more than the horizon of 2 steps of 0.1 s later).
    with running_service(settings) as (_, endpoint), PlannerClient("old", endpoint, release_on_close=False) as client:
        client.plan(requests[4], timeout=60.0)
    late = plan_requests(1, t0=5.0)[0]
    with running_service(settings) as (service, endpoint), PlannerClient("old", endpoint) as client:
        client.plan(late, timeout=60.0)
        assert service.stats.warm_starts_resumed == 0
    assert len(resumed) == 1


def test_resume_from_sets_the_next_warm_start_to_the_plan_shifted():
    from occtrack.models import TeamModel
    from occtrack.scenario import Scenario
    from solvers import make_planner

    scenario = Scenario()
    planner = make_planner("ours", scenario, TeamModel.from_scenario(scenario), np.random.default_rng(0))
    n = scenario.quadrotors.count
    controls = np.random.default_rng(1).uniform(-0.5, 0.5, size=(scenario.planner.horizon, n, 3))
    planner.resume_from(controls)
    shifted = np.concatenate([controls[1:], controls[-1:]]).ravel()
    np.testing.assert_array_equal(planner.warm_start(), shifted)
    try:
        planner.resume_from(controls[:, :1])
    except ValueError as exc:
        assert "shape" in str(exc)
    else:
        raise AssertionError("a plan of another shape was accepted")


def test_an_unreadable_stored_row_is_ignored_and_the_team_plans(tmp_path):
    """A row not written by the store (another program, a partial write) never keeps a team from
    planning: it is ignored, and the team's next write replaces it."""
    from server.planner_settings import ServiceSettings
    from server.testing import running_service

    path = tmp_path / "state.db"
    StateStore(path, "occtrack").close()
    with contextlib.closing(sqlite3.connect(path)) as db, db:
        db.execute("INSERT INTO teams VALUES ('occtrack', 'odd', '[1, 2', 0.0)")
        db.execute("INSERT INTO teams VALUES ('occtrack', 'list', '[1, 2]', 0.0)")
        db.execute("""INSERT INTO teams VALUES ('occtrack', 'badplan', '{"plan": "{\\"t\\": []}"}', 0.0)""")
    request = plan_requests(1)[0]
    with running_service(ServiceSettings(state_path=path)) as (service, endpoint):
        for team in ("odd", "list", "badplan"):
            with PlannerClient(team, endpoint, release_on_close=False) as client:
                assert client.plan(request, timeout=60.0).u.shape == (3, 3)
        assert service.stats.warm_starts_resumed == 0
    again = StateStore(path, "occtrack")
    assert json.loads(again.load("odd")["plan"])["t"] == request.t  # replaced by the new plan
    again.close()
