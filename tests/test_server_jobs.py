"""The parts of the planning service without a network: job queues, team cache, deadline
policy, and the shared session lifecycle closing what it opened when ``start`` fails."""

import time

import pytest

from server.config import service_settings
from server.deadline import planning_budget_ms
from server.errors import SchemaError
from server.jobs import Job, JobKind, JobQueues
from server.schema import PlanRequest
from server.service_base import ErrorCounts, ZenohService
from server.team_cache import TeamCache
from server.testing import loopback_endpoint, sample_belief


def job(kind: JobKind, team: str = "t", payload: bytes = b"") -> Job:
    return Job(kind, team, payload, time.monotonic())


def code_of(call) -> str:
    with pytest.raises(SchemaError) as caught:
        call()
    return caught.value.code


def test_queries_are_bounded_and_refused_once_closed():
    queues = JobQueues(max_queries=2, max_measurements=1)
    queues.put_query(job(JobKind.QUERY, payload=b"1"))
    queues.put_query(job(JobKind.QUERY, payload=b"2"))
    assert code_of(lambda: queues.put_query(job(JobKind.QUERY))) == "busy"
    assert queues.next(0.0).payload == b"1"
    queues.close()
    assert code_of(lambda: queues.put_query(job(JobKind.QUERY))) == "shutting_down"
    assert queues.next(0.0) is None
    assert [j.payload for j in queues.drain()] == [b"2"]
    assert queues.drain() == []


def test_latest_belief_wins_and_measurements_come_in_order():
    queues = JobQueues(max_queries=1, max_measurements=2)
    assert queues.put_belief(job(JobKind.BELIEF, payload=b"old")) is False
    assert queues.put_belief(job(JobKind.BELIEF, payload=b"new")) is True
    queues.put_measurements(job(JobKind.MEASUREMENTS, payload=b"m1"))
    queues.put_measurements(job(JobKind.MEASUREMENTS, payload=b"m2"))
    assert code_of(lambda: queues.put_measurements(job(JobKind.MEASUREMENTS))) == "busy"
    queues.put_measurements(job(JobKind.MEASUREMENTS, team="other"))  # the limit is per team
    queues.put_query(job(JobKind.QUERY, payload=b"q"))
    taken = [queues.next(0.0) for _ in range(4)]
    # One kind after the other (beliefs, measurements, queries), none waiting behind another.
    assert taken[0].payload == b"new"
    assert [j.payload for j in taken[1]] == [b"m1", b"m2"]
    assert taken[2].payload == b"q"
    assert [j.team for j in taken[3]] == ["other"]  # the teams' measurements oldest team first
    assert queues.next(0.0) is None


class Entity:
    def __init__(self) -> None:
        self.undeclared = 0

    def undeclare(self) -> None:
        self.undeclared += 1


class Stats:
    teams_released = 0


def test_team_cache_limit_expiry_and_release_count():
    opened = {}

    def open_team(name):
        opened[name] = (Entity(), Entity())
        return opened[name]

    stats = Stats()
    cache = TeamCache(open_team, stats, max_teams=2, idle_release_s=0.05, seed=0)
    first = cache.team("a")
    assert cache.team("a") is first and cache["a"] is first
    cache.team("b")
    assert code_of(lambda: cache.team("c")) == "busy"
    assert cache.names() == ["a", "b"] == list(cache) and len(cache) == 2 and "c" not in cache
    time.sleep(0.1)
    cache.team("b")  # used again: stays
    cache.release_idle()
    assert cache.names() == ["b"] and stats.teams_released == 1
    assert [e.undeclared for e in opened["a"]] == [1, 1] and [e.undeclared for e in opened["b"]] == [0, 0]
    cache.release_all()
    assert cache.names() == [] and stats.teams_released == 2


def test_team_cache_keeps_a_planner_until_the_method_changes_or_a_reset():
    cache = TeamCache(lambda name: (Entity(), Entity()), Stats(), max_teams=1, idle_release_s=60.0, seed=0)
    team = cache.team("t")
    mean, cov = sample_belief(3)
    chain = PlanRequest.from_belief(mean, cov, 0.0, method="chain")
    planner = cache.planner_for(team, chain)
    assert cache.planner_for(team, chain) is planner
    assert cache.planner_for(team, PlanRequest.from_belief(mean, cov, 0.0, method="hover")) is not planner
    again = cache.planner_for(team, chain)
    cache.reset_planner(team, seed=3)
    assert team.planner is None and cache.planner_for(team, chain) is not again
    unknown = PlanRequest(0.0, chain.quads, chain.target, chain.cov, method="no-such-planner")
    assert code_of(lambda: cache.planner_for(team, unknown)) == "unknown_method"


def test_deadline_counts_from_arrival():
    now = time.monotonic()
    assert planning_budget_ms(None, 40.0, now - 10.0, now, "x") == 40.0
    assert 900.0 < planning_budget_ms(1000.0, 40.0, now, now, "x") <= 1000.0
    with pytest.raises(SchemaError) as caught:
        planning_budget_ms(5.0, 40.0, now - 1.0, now - 0.5, "chain")
    assert caught.value.code == "deadline_exceeded"
    assert "(500.0 ms queued" in caught.value.message and "building the chain planner" in caught.value.message


class FailingService(ZenohService):
    def _declare(self) -> None:
        self._keep(self._session.declare_subscriber("occtrack/test/*", lambda sample: None))
        raise RuntimeError("declaring failed")


def test_a_start_that_fails_closes_the_session():
    service = FailingService(service_settings(None, [loopback_endpoint()]), ErrorCounts())
    with pytest.raises(RuntimeError, match="declaring failed"):
        service.start()
    assert service.session.is_closed() and service._entities == []
    service.close()  # idempotent
    counts = ErrorCounts()
    counts.count_error("busy")
    counts.count_error("busy")
    assert counts.errors == {"busy": 2}
