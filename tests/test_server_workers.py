"""``occtrack serve planner --workers N``: N processes behind this one's endpoint share the
teams by the sharding rule; a worker that dies is started again; SIGTERM stops them all."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import zenoh

from server.config import client_settings, open_session
from server.keys import TeamLeaf, team_key
from server.schema import PlanRequest
from server.sharding import live_instances, owner_of
from server.testing import loopback_endpoint, reap, sample_belief, wait_for
from server.workers import default_workers, usable_cores

ROOT = Path(__file__).resolve().parents[1]
TEAMS = [f"w{k}" for k in range(16)]


def read_line(process, timeout):
    import selectors

    with selectors.DefaultSelector() as selector:
        selector.register(process.stdout, selectors.EVENT_READ)
        return process.stdout.readline() if selector.select(timeout) else None


def statuses(session, zids):
    out = []
    for zid in zids:
        for reply in session.get(f"occtrack/@planner/{zid}/status", timeout=2.0):
            if reply.ok is not None:
                out.append(json.loads(reply.ok.payload.to_bytes()))
    return out


def views(session, zids):
    return [status["instances"] for status in statuses(session, zids)]


def answers(session, team, timeout=10.0):
    mean, cov = sample_belief(3)
    payload = PlanRequest.from_belief(mean, cov, 0.0, method="chain").encode()
    handler = session.get(
        team_key("occtrack", team, TeamLeaf.PLAN),
        payload=payload,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=timeout,
    )
    return [str(reply.replier_id.zid) for reply in handler if reply.ok is not None]


def test_workers_share_the_teams_and_are_restarted(tmp_path):
    endpoint = loopback_endpoint()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    command = [sys.executable, "-m", "occtrack", "serve", "planner", "--workers", "2", "--listen", endpoint]
    log = tmp_path / "service.log"
    with open(log, "w") as err:
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        line = read_line(process, 90.0) or ""
        assert "2 workers" in line and endpoint in line, (line, log.read_text())
        zids = sorted(line.rsplit("zid ", 1)[1].split())
        assert len(zids) == 2
        with open_session(client_settings(endpoint)) as session:
            assert wait_for(lambda: views(session, zids) == [zids, zids], 30.0, poll_s=0.1)
            for team in TEAMS:
                assert answers(session, team) == [owner_of(team, zids)], team
            assert {owner_of(team, zids) for team in TEAMS} == set(zids)  # both work (chance of not: 2^-15)

            pids = [status["pid"] for status in statuses(session, zids)]
            children = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
            assert sorted(map(int, children)) == sorted(pids)  # the workers are this service's children
            os.kill(pids[0], signal.SIGKILL)  # a worker dies ...
            assert wait_for(lambda: len(set(live_instances(session, "occtrack")) - set(zids)) == 1, 60.0, 0.1)
            now = live_instances(session, "occtrack")  # ... and is started again, with a new id
            assert len(now) == 2 and zids[1] in now
            assert wait_for(lambda: views(session, now) == [now, now], 30.0, poll_s=0.1)
            for team in TEAMS:
                assert answers(session, team) == [owner_of(team, now)], team
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60.0) == 0
        assert "occtrack planner service stopped: 2 workers" in log.read_text()
    finally:
        reap(process)


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_the_default_is_one_worker_per_core_except_where_one_process_is_needed():
    """``--workers`` omitted: the usable cores; 1 with ``--config`` (workers need the built-in
    config) or ``--record`` (one file, as documented for the recording); an explicit N wins."""
    import argparse

    import pytest

    from occtrack.errors import InputError

    def given(**options):
        return default_workers(argparse.Namespace(**{"workers": None, "config": None, "record": None, **options}))

    assert usable_cores() == len(os.sched_getaffinity(0))
    assert given() == usable_cores()
    assert given(config=Path("c.json5")) == 1 and given(record=Path("r.mcap")) == 1
    assert given(workers=3, record=Path("r.mcap")) == 3
    with pytest.raises(InputError, match="--workers: must be >= 1, got 0"):
        given(workers=0)


def test_workers_stop_when_their_supervisor_is_killed(tmp_path):
    """SIGKILL leaves the supervising process no time to stop its workers: they notice that
    their parent is gone and stop themselves (no orphan keeps planning or holding its port)."""
    endpoint = loopback_endpoint()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    command = [sys.executable, "-m", "occtrack", "serve", "planner", "--listen", endpoint]
    count = usable_cores()  # the default: one worker per core ...
    if count < 2:  # ... which is one process on one core: ask for two
        command, count = command + ["--workers", "2"], 2
    log, workers = tmp_path / "service.log", []
    with open(log, "w") as err:
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        line = read_line(process, 90.0) or ""
        assert f"{count} workers" in line, (line, log.read_text())
        workers = [int(pid) for pid in Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()]
        assert len(workers) == count and all(_alive(pid) for pid in workers)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=20.0)
        assert wait_for(lambda: not any(_alive(pid) for pid in workers), 60.0, poll_s=0.1), log.read_text()
    finally:
        reap(process)
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
