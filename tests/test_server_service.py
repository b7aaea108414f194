"""The planning service on a free loopback port, talked to through :class:`PlannerClient`.

Every wait is bounded (client timeouts, bounded polls); every session is closed by context
managers, so a failing test cannot hang the run.
"""

import json
import threading
import time

import numpy as np
import pytest

from occtrack.models import TeamModel
from server.client import PlannerClient, ServiceError, ServiceTimeout
from server.planner_service import ServiceSettings
from server.schema import PlanRequest, decode_error_reply
from server.testing import loopback_endpoint, running_service, sample_belief, wait_for
from solvers import PLANNERS, Plan, PlanStats, make_planner


class SlowPlanner:
    name = "slow-test"

    def __init__(self, model, delay_s, fail=False):
        self.n = model.layout.n_quads
        self.delay_s = delay_s
        self.fail = fail

    def reset(self):
        pass

    def plan(self, mean, cov, t):
        if self.fail:
            raise RuntimeError("planner exploded")
        time.sleep(self.delay_s)
        return Plan(np.full((1, self.n, 3), 0.1), PlanStats("ok", iterations=1, solve_ms=self.delay_s * 1e3))


@pytest.fixture
def slow(monkeypatch):
    monkeypatch.setitem(PLANNERS, "slow-test", lambda scenario, model, rng: SlowPlanner(model, 0.05))
    monkeypatch.setitem(PLANNERS, "broken-test", lambda scenario, model, rng: SlowPlanner(model, 0.0, fail=True))


@pytest.fixture
def service():
    with running_service(ServiceSettings(max_payload_bytes=200_000)) as (svc, endpoint):
        yield svc, endpoint


def in_process(method, request):
    scenario = request.build_scenario()
    model = TeamModel.from_scenario(scenario)
    planner = make_planner(method, scenario, model, np.random.default_rng(0))
    return planner.plan(request.mean, np.array(request.cov), request.t)


@pytest.mark.parametrize("method", ["chain", "hover"])
def test_plan_matches_in_process_planner(service, method):
    svc, endpoint = service
    with PlannerClient("team1", endpoint) as client:
        for seed in range(3):
            mean, cov = sample_belief(3, seed)
            request = PlanRequest.from_belief(mean, cov, 0.1 * seed, method=method)
            reply = client.plan(request, timeout=5.0)
            expected = in_process(method, request)
            np.testing.assert_allclose(reply.u, expected.first, rtol=0, atol=1e-12)
            assert reply.plan.shape == expected.controls.shape
            assert reply.t == request.t and reply.status == "ok"
            assert reply.target_cov_trace == pytest.approx(cov[9, 9] + cov[10, 10])


def test_ours_if_registered(service):
    if "ours" not in PLANNERS:
        pytest.skip("the 'ours' planner is not registered in solvers.PLANNERS yet")
    svc, endpoint = service
    mean, cov = sample_belief(3)
    with PlannerClient("team1", endpoint) as client:
        reply = client.plan(PlanRequest.from_belief(mean, cov, 0.0, method="ours"), timeout=60.0)
        assert reply.u.shape == (3, 3) and np.all(np.abs(reply.u) <= 1.0 + 1e-9)
        reply = client.plan(PlanRequest.from_belief(mean, cov, 0.1), timeout=30.0)  # default method
        assert reply.u.shape == (3, 3)


def test_malformed_requests_get_errors_and_service_keeps_serving(service, slow):
    svc, endpoint = service
    mean, cov = sample_belief(2)
    valid = PlanRequest.from_belief(mean, cov, 0.0, method="chain")
    bad = [
        (b"", "not_json"),
        (b"not json", "not_json"),
        (b'{"version": 1, "t": NaN}', "not_finite"),
        (json.dumps({**valid.to_object(), "method": "teleport"}).encode(), "unknown_method"),
        (json.dumps({**valid.to_object(), "method": "broken-test"}).encode(), "planner_failed"),
        (b" " * 300_000, "too_large"),
    ]
    with PlannerClient("team1", endpoint) as client:
        for payload, code in bad:
            ok, answer = client.plan_raw(payload, timeout=5.0)
            assert not ok and decode_error_reply(answer).error == code, answer[:200]
            assert client.plan(valid, timeout=5.0).u.shape == (2, 3)
        ok, answer = client.plan_raw(valid.encode(), encoding="text/plain", timeout=5.0)
        assert not ok and decode_error_reply(answer).error == "bad_encoding"
        ok, answer = client.plan_raw(valid.encode(), key="occtrack/*/plan", timeout=5.0)
        assert not ok and decode_error_reply(answer).error == "bad_key"
        with pytest.raises(ServiceError) as info:
            client.plan(PlanRequest.from_belief(mean, cov, 0.0, method="teleport"), timeout=5.0)
        assert info.value.code == "unknown_method" and "teleport" in info.value.message
        assert client.plan(valid, timeout=5.0).status == "ok"
    assert svc.stats.errors["not_json"] == 2


def test_streaming_latest_wins(service, slow):
    """A burst faster than the planner is thinned to the latest belief; every belief the
    service received is either planned (one ``cmd``) or counted as dropped.

    The burst's publisher uses congestion control ``drop`` (docs/protocol.md), so the transport
    may also discard some of it on a loaded machine; only a belief sent on an idle link is sure
    to arrive, so the final one is sent after the burst has settled."""
    svc, endpoint = service
    mean, cov = sample_belief(3)
    with PlannerClient("team1", endpoint) as client, client.stream(keep=100) as stream:
        assert stream.wait_ready(5.0)
        for i in range(30):
            stream.put(PlanRequest.from_belief(mean, cov, float(i), method="slow-test"))
        times = []
        while (reply := stream.get(timeout=1.0)) is not None:  # the slow planner takes 0.05 s
            times.append(reply.t)
        assert times, "no cmd for a burst of 30 beliefs"
        stream.put(PlanRequest.from_belief(mean, cov, 30.0, method="slow-test"))
        reply = stream.get(timeout=5.0)
        assert reply is not None and reply.t == 30.0, reply
        times.append(reply.t)
    assert times == sorted(times) and len(times) < 31, times
    stats = svc.stats
    assert wait_for(lambda: stats.cmds == len(times), 2.0), (stats, times)  # counted just after the put
    assert 1 + len(times) <= stats.beliefs <= 31
    assert stats.beliefs == stats.cmds + stats.beliefs_dropped
    assert stats.beliefs_dropped >= 1
    assert not stream.errors


def test_stream_errors_are_published(service):
    svc, endpoint = service
    with PlannerClient("team1", endpoint) as client, client.stream() as stream:
        assert stream.wait_ready(5.0)
        stream.put(b'{"version": 1}')
        assert wait_for(lambda: stream.errors, 5.0)
        assert stream.errors[0][0] == "missing_field"
        mean, cov = sample_belief(3)
        stream.put(PlanRequest.from_belief(mean, cov, 1.0, method="chain"))
        assert stream.get(timeout=5.0).t == 1.0


def test_liveliness_token_while_served_and_idle_release():
    # Long enough that a loaded machine does not release alpha while beta's request runs.
    with running_service(ServiceSettings(idle_release_s=2.0)) as (svc, endpoint):
        mean, cov = sample_belief(3)
        with PlannerClient("alpha", endpoint) as alpha, PlannerClient("beta", endpoint) as beta:
            assert alpha.wait_for_service(5.0)
            assert not alpha.alive()
            alpha.plan(PlanRequest.from_belief(mean, cov, 0.0, method="chain"), timeout=5.0)
            beta.plan(PlanRequest.from_belief(mean, cov, 0.0, method="hover"), timeout=5.0)
            assert alpha.alive() and beta.alive()
            assert svc.teams() == ["alpha", "beta"]
            assert svc._teams["alpha"].planner is not svc._teams["beta"].planner
            assert wait_for(lambda: not alpha.alive(timeout=0.5), 10.0)
            assert wait_for(lambda: svc.teams() == [], 10.0)
            assert svc.stats.teams_released == 2


def test_each_team_keeps_its_planner_between_requests(service):
    svc, endpoint = service
    mean, cov = sample_belief(3)
    with PlannerClient("team1", endpoint) as client:
        client.plan(PlanRequest.from_belief(mean, cov, 0.0, method="chain"), timeout=5.0)
        first = svc._teams["team1"].planner
        client.plan(PlanRequest.from_belief(mean, cov, 0.1, method="chain"), timeout=5.0)
        assert svc._teams["team1"].planner is first  # warm start kept
        client.plan(PlanRequest.from_belief(mean, cov, 0.2, method="hover"), timeout=5.0)
        assert svc._teams["team1"].planner is not first  # method changed: new instance


def test_deadline_that_cannot_be_met(service, slow):
    svc, endpoint = service
    mean, cov = sample_belief(3)
    with PlannerClient("team1", endpoint) as client:
        assert client.wait_for_service(5.0)
        slow_request = PlanRequest.from_belief(mean, cov, 0.0, method="slow-test")
        urgent = PlanRequest.from_belief(mean, cov, 0.0, method="slow-test", deadline_ms=10.0)
        first = client.session.get(client.plan_key, payload=slow_request.encode(), timeout=5.0)
        second = client.session.get(client.plan_key, payload=urgent.encode(), timeout=5.0)
        assert [r.ok is not None for r in first] == [True]
        replies = list(second)
        assert len(replies) == 1 and replies[0].err is not None
        assert decode_error_reply(replies[0].err.payload.to_bytes()).error == "deadline_exceeded"


def test_no_service_times_out_quickly():
    endpoint = loopback_endpoint()
    with pytest.raises(ConnectionError):
        PlannerClient("team1", endpoint, connect_timeout=0.3)
    with running_service(ServiceSettings(prefix="other")) as (svc, endpoint):
        with PlannerClient("team1", endpoint) as client:
            mean, cov = sample_belief(3)
            started = time.monotonic()
            with pytest.raises(ServiceTimeout):
                client.plan(PlanRequest.from_belief(mean, cov, 0.0), timeout=0.3)
            assert time.monotonic() - started < 2.0


def test_close_from_another_thread_answers_queued_queries(slow):
    with running_service() as (svc, endpoint):
        mean, cov = sample_belief(3)
        with PlannerClient("team1", endpoint) as client:
            assert client.wait_for_service(5.0)
            request = PlanRequest.from_belief(mean, cov, 0.0, method="slow-test").encode()
            pending = [client.session.get(client.plan_key, payload=request, timeout=5.0) for _ in range(5)]
            time.sleep(0.02)
            closer = threading.Thread(target=svc.close)
            closer.start()
            closer.join(10.0)
            assert not closer.is_alive()
            answers = [list(handler) for handler in pending]
            assert all(len(a) <= 1 for a in answers)
            codes = [
                decode_error_reply(a[0].err.payload.to_bytes()).error for a in answers if a and a[0].err is not None
            ]
            assert set(codes) <= {"shutting_down"}
