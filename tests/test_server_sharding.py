"""Several planning services on one prefix behind a router (``server.sharding``): every team
is planned by exactly one live instance, the one rendezvous hashing names; after SIGKILL of an
instance its teams are answered again within 1 s; a joining instance takes its share."""

import contextlib
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from server.client import PlannerClient
from server.config import open_session
from server.keys import TeamLeaf, team_key
from server.schema import PlanRequest, decode_plan_reply
from server.sharding import live_instances, owner_of
from server.testing import (
    checkout_env,
    hub_client,
    reap,
    running_router,
    sample_belief,
    serve_planner_command,
    wait_for,
)

ROOT = Path(__file__).resolve().parents[1]
TEAMS = [f"shard{k}" for k in range(16)]
pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")


def read_line(process, timeout):
    import selectors

    with selectors.DefaultSelector() as selector:
        selector.register(process.stdout, selectors.EVENT_READ)
        return process.stdout.readline() if selector.select(timeout) else None


@contextlib.contextmanager
def instance(hub, log_path):
    env = checkout_env()
    command = serve_planner_command("--mode", "client", "--connect", hub)
    with open(log_path, "w") as log:
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        line = read_line(process, 60.0) or ""
        assert "occtrack planner service" in line, (line, log_path.read_text())
        yield process, line.rsplit("zid ", 1)[1].strip()
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=20.0)
        reap(process)


def status(session, zid):
    for reply in session.get(f"occtrack/@planner/{zid}/status", timeout=2.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return None


def converged(session, zids):
    """Every instance sees exactly ``zids`` (and a client sees their tokens)."""
    views = [status(session, zid) for zid in zids]
    return live_instances(session, "occtrack") == sorted(zids) and all(
        v is not None and v["instances"] == sorted(zids) for v in views
    )


def plan_replies(session, team, t=0.0, timeout=10.0):
    """Every reply to one plan query (consolidation off): [(ok, replier id)]."""
    mean, cov = sample_belief(3)
    payload = PlanRequest.from_belief(mean, cov, t, method="chain").encode()
    key = team_key("occtrack", team, TeamLeaf.PLAN)
    handler = session.get(key, payload=payload, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout)
    return [(reply.ok is not None, str(reply.replier_id.zid) if reply.replier_id else None) for reply in handler]


def alive_tokens(session, team):
    replies = session.liveliness().get(team_key("occtrack", team, TeamLeaf.ALIVE), timeout=1.0)
    return sum(reply.ok is not None for reply in replies)


def check_each_team_once(session, zids, t):
    for team in TEAMS:
        replies = plan_replies(session, team, t)
        assert replies == [(True, owner_of(team, zids))], (team, replies, zids)


def test_teams_are_planned_once_fail_over_on_sigkill_and_move_to_a_joiner(tmp_path):
    with running_router() as hub, contextlib.ExitStack() as stack:
        session = stack.enter_context(open_session(hub_client(hub)))
        a, zid_a = stack.enter_context(instance(hub, tmp_path / "a.log"))
        b, zid_b = stack.enter_context(instance(hub, tmp_path / "b.log"))
        assert wait_for(lambda: converged(session, [zid_a, zid_b]), 30.0, poll_s=0.1)
        owners = {team: owner_of(team, [zid_a, zid_b]) for team in TEAMS}
        assert set(owners.values()) == {zid_a, zid_b}  # 16 teams: both instances own some

        # Queries: exactly one reply, from the owner. Beliefs: at most one cmd per t, from one instance.
        check_each_team_once(session, [zid_a, zid_b], 0.0)
        assert wait_for(lambda: all(alive_tokens(session, team) == 1 for team in TEAMS), 10.0, poll_s=0.1)
        cmds: dict[tuple[str, float], int] = {}
        lock = threading.Lock()

        def on_cmd(sample):
            team = str(sample.key_expr).split("/")[1]
            with lock:
                key = (team, decode_plan_reply(sample.payload.to_bytes()).t)
                cmds[key] = cmds.get(key, 0) + 1

        stack.enter_context(session.declare_subscriber("occtrack/*/cmd", on_cmd))
        clients = {team: stack.enter_context(PlannerClient(team, hub_client(hub))) for team in TEAMS[:6]}
        streams = {team: stack.enter_context(client.stream()) for team, client in clients.items()}
        assert all(stream.wait_ready(10.0) for stream in streams.values())
        mean, cov = sample_belief(3)
        for step in range(20):
            for stream in streams.values():
                stream.put(PlanRequest.from_belief(mean, cov, float(step + 1), method="chain"))
            time.sleep(0.01)

        # Beliefs are best effort (latest wins, dropped under congestion): until each team has a
        # cmd for a later belief, put new ones (every t distinct, so duplicates still show).
        def answered_late(team):
            with lock:
                return any(k[0] == team and k[1] >= 100.0 for k in cmds)

        for team, stream in streams.items():
            t = 100.0
            while not answered_late(team) and t < 400.0:
                stream.put(PlanRequest.from_belief(mean, cov, t, method="chain"))
                wait_for(lambda team=team: answered_late(team), 1.0)
                t += 1.0
            assert t < 400.0, team
        with lock:
            assert max(cmds.values()) == 1, {k: v for k, v in cmds.items() if v > 1}

        # SIGKILL of one instance: its teams are answered again within 1 s by the other.
        victim, survivor = (a, zid_b) if owners[TEAMS[0]] == zid_a else (b, zid_a)
        moved = [team for team in TEAMS if owners[team] != survivor]
        victim.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        pending = set(moved)
        while pending and time.monotonic() - killed < 10.0:
            for team in sorted(pending):
                if plan_replies(session, team, 1.0, timeout=0.25) == [(True, survivor)]:
                    pending.discard(team)
        failover_s = time.monotonic() - killed
        assert not pending and failover_s < 1.0, (sorted(pending), failover_s)
        check_each_team_once(session, [survivor], 2.0)

        # A third instance joins: it takes the teams rendezvous hashing gives it, without duplicates.
        c, zid_c = stack.enter_context(instance(hub, tmp_path / "c.log"))
        assert wait_for(lambda: converged(session, [survivor, zid_c]), 30.0, poll_s=0.1)
        check_each_team_once(session, [survivor, zid_c], 3.0)
        taken = [team for team in TEAMS if owner_of(team, [survivor, zid_c]) == zid_c]
        assert taken  # about half of 16 teams (the chance of none is 2^-16)
        assert wait_for(lambda: all(alive_tokens(session, team) == 1 for team in TEAMS), 10.0, poll_s=0.1)
        assert status(session, survivor)["teams"] == sorted(set(TEAMS) - set(taken))  # handed over


def test_rendezvous_hashing_moves_only_what_it_must():
    from server.sharding import Membership, instance_key, instance_of

    teams = [f"team{k}" for k in range(600)]
    three = ["a1", "b2", "c3"]
    owners = {team: owner_of(team, three) for team in teams}
    counts = {i: list(owners.values()).count(i) for i in three}
    assert all(150 < n < 250 for n in counts.values()), counts  # about a third each
    two = {team: owner_of(team, ["a1", "c3"]) for team in teams}  # b2 leaves: only its teams move
    assert all(two[team] == owners[team] for team in teams if owners[team] != "b2")
    four = {team: owner_of(team, [*three, "d4"]) for team in teams}  # d4 joins: teams move only to it
    assert all(four[team] in (owners[team], "d4") for team in teams)
    assert owner_of("x", []) is None and owner_of("x", ["b2", "a1"]) == owner_of("x", ["a1", "b2"])
    membership = Membership("p/q", "a1")
    assert membership.owns("anything") and membership.instances() == ["a1"]
    assert membership.update(instance_key("p/q", "b2"), True) and membership.version == 1
    assert not membership.update(instance_key("p/q", "b2"), True)  # no change
    assert not membership.update(instance_key("p/q", "a1"), False)  # itself: always there
    assert not membership.update("p/q/team1/alive/planner", True) and instance_of("p/q", "p/q/@planner/x/y") is None
    assert membership.owns("team7") == (owner_of("team7", ["a1", "b2"]) == "a1")
    assert membership.update(instance_key("p/q", "b2"), False) and membership.instances() == ["a1"]
