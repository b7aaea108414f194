"""Team lifecycle: a client releases its team (query, put, or on close), and a full service
evicts its least recently used idle team for a new one before it refuses with ``busy``."""

import time

import pytest

from server.client import PlannerClient
from server.errors import SchemaError
from server.jobs import Job, JobKind, JobQueues
from server.keys import TeamLeaf, team_key
from server.planner_service import ServiceSettings
from server.schema import PlanRequest
from server.team_cache import TeamCache
from server.testing import running_service, sample_belief, wait_for


class Entity:
    def __init__(self) -> None:
        self.undeclared = 0

    def undeclare(self) -> None:
        self.undeclared += 1


class Stats:
    teams_released = 0
    teams_evicted = 0


def request(t=0.0):
    mean, cov = sample_belief(3)
    return PlanRequest.from_belief(mean, cov, t, method="chain")


def test_the_least_recently_used_idle_team_is_evicted_else_busy():
    opened = {}

    def open_team(name):
        opened[name] = (Entity(), Entity())
        return opened[name]

    stats = Stats()
    cache = TeamCache(open_team, stats, max_teams=2, idle_release_s=600.0, seed=0, evict_idle_s=30.0)
    a, b = cache.team("a"), cache.team("b")
    now = time.monotonic()
    a.last_used, b.last_used = now - 20.0, now - 10.0  # both used within 30 s
    with pytest.raises(SchemaError) as caught:
        cache.team("c")
    assert caught.value.code == "busy" and "20.0 s ago" in caught.value.message
    a.last_used, b.last_used = now - 40.0, now - 50.0  # b is the least recently used
    cache.team("c")
    assert cache.names() == ["a", "c"] and stats.teams_evicted == 1 and stats.teams_released == 1
    assert [e.undeclared for e in opened["b"]] == [1, 1] and [e.undeclared for e in opened["a"]] == [0, 0]


def test_a_release_goes_first_and_drops_what_the_team_sent_before():
    queues = JobQueues(max_queries=4, max_measurements=4)
    queues.put_belief(Job(JobKind.BELIEF, "a", b"b", time.monotonic()))
    queues.put_measurements(Job(JobKind.MEASUREMENTS, "a", b"m", time.monotonic()))
    queues.put_belief(Job(JobKind.BELIEF, "other", b"b", time.monotonic()))
    queues.put_release(Job(JobKind.RELEASE, "a", b"", time.monotonic()))
    queues.put_release(Job(JobKind.RELEASE, "a", b"", time.monotonic()))
    taken = queues.next(0.0)
    assert [j.kind for j in taken] == [JobKind.RELEASE] * 2
    assert queues.next(0.0).team == "other" and queues.next(0.0) is None


def test_release_by_query_by_put_and_on_close():
    with running_service() as (svc, endpoint):
        with PlannerClient("alpha", endpoint) as alpha:
            assert alpha.wait_for_service(5.0)
            alpha.plan(request(), timeout=10.0)
            assert alpha.alive() and svc.teams() == ["alpha"]
            assert alpha.release(timeout=5.0) is True
            assert svc.teams() == [] and wait_for(lambda: not alpha.alive(timeout=0.5), 10.0)
            assert alpha.release(timeout=5.0) is False  # nothing to release any more
            alpha.plan(request(1.0), timeout=10.0)  # a new message opens it afresh
            assert svc.teams() == ["alpha"]
            alpha.session.put(team_key("occtrack", "alpha", TeamLeaf.RELEASE), b"")  # a release message
            assert wait_for(lambda: svc.teams() == [], 10.0)
        with PlannerClient("beta", endpoint) as beta:
            beta.plan(request(), timeout=10.0)
            assert svc.teams() == ["beta"]
        assert svc.teams() == []  # PlannerClient.close released it
        with PlannerClient("gamma", endpoint, release_on_close=False) as gamma:
            gamma.plan(request(), timeout=10.0)
        assert svc.teams() == ["gamma"]
        assert svc.stats.releases == 5 and svc.stats.teams_released == 3 and not svc.stats.errors


def test_a_full_service_evicts_its_idle_team_for_a_new_one():
    settings = ServiceSettings(max_teams=2, evict_idle_s=0.0)  # any team may go: the oldest does
    with running_service(settings) as (svc, endpoint):
        clients = [PlannerClient(name, endpoint, release_on_close=False) for name in ("a", "b", "c")]
        try:
            for client in clients:
                client.plan(request(), timeout=10.0)
            assert svc.teams() == ["b", "c"] and svc.stats.teams_evicted == 1
            assert wait_for(lambda: not clients[0].alive(timeout=0.5), 10.0)
            clients[0].plan(request(1.0), timeout=10.0)  # evicts b, the least recently used now
            assert svc.teams() == ["a", "c"] and svc.stats.teams_evicted == 2
        finally:
            for client in clients:
                client.close()
