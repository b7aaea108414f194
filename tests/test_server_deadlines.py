"""Deadlines kept: a query is answered by its deadline, with the plan or with
``deadline_exceeded`` sent at the deadline by the watch, never after (``server.deadline``)."""

import threading
import time

import numpy as np
import pytest

from server.client import PlannerClient
from server.deadline import DeadlineWatch, ReplyOnce, peek_deadline_ms
from server.planner_service import ServiceSettings
from server.schema import PlanRequest, decode_error_reply
from server.testing import running_service, sample_belief, wait_for
from solvers import PLANNERS, Plan, PlanStats


class Item:
    def __init__(self) -> None:
        self.answer = ReplyOnce()


def test_the_watch_answers_what_nobody_claimed_and_only_that():
    fired: list[tuple[Item, float]] = []
    done = threading.Event()

    def on_due(item):
        fired.append((item, time.monotonic()))
        if len(fired) == 2:
            done.set()

    watch = DeadlineWatch(on_due).start()
    try:
        now = time.monotonic()
        late, claimed, later = Item(), Item(), Item()
        assert claimed.answer.claim() and not claimed.answer.claim()  # exactly one answers
        watch.watch(now + 0.2, later)
        watch.watch(now + 0.05, late)
        watch.watch(now + 0.01, claimed)
        assert done.wait(10.0)
        assert [item for item, _ in fired] == [late, later]  # in due order, the claimed one skipped
        assert all(at >= now + due for (_, at), due in zip(fired, (0.05, 0.2), strict=True))
        assert late.answer.answered and not late.answer.claim()  # the worker then loses
    finally:
        watch.close()


def test_answered_items_do_not_pile_up():
    watch = DeadlineWatch(lambda item: None, max_items=8)  # not started: nothing fires
    far = time.monotonic() + 3600.0
    for _ in range(100):
        item = Item()
        watch.watch(far, item)
        assert item.answer.claim()  # answered at once, its deadline an hour away
    assert len(watch) <= 8
    waiting = [Item() for _ in range(20)]
    for item in waiting:
        watch.watch(far, item)
    assert len(watch) >= 20  # unanswered ones are all kept
    watch.close()


def test_peek_deadline():
    assert peek_deadline_ms(b'{"deadline_ms": 20}') == 20.0
    for payload in (b"{}", b"not json", b'{"deadline_ms": "20"}', b'{"deadline_ms": -1}', b'{"deadline_ms": true}'):
        assert peek_deadline_ms(payload) is None
    assert peek_deadline_ms(b"[1]") is None


class SleepingPlanner:
    """Ignores its budget: sleeps until ``release`` is set (a planner overrunning its deadline)."""

    def __init__(self, model, release: threading.Event) -> None:
        self.n = model.layout.n_quads
        self.release = release
        self.deadline_ms = 0.0

    def plan(self, mean, cov, t):
        self.release.wait(30.0)
        return Plan(np.full((1, self.n, 3), 0.1), PlanStats("ok", iterations=1, solve_ms=1.0))


@pytest.fixture
def sleeping(monkeypatch):
    release = threading.Event()
    monkeypatch.setitem(PLANNERS, "sleeping-test", lambda scenario, model, rng: SleepingPlanner(model, release))
    yield release
    release.set()


def test_an_overrunning_plan_and_a_queued_query_are_answered_at_their_deadline(sleeping):
    mean, cov = sample_belief(3)
    with running_service(ServiceSettings(deadline_margin_ms=2.0)) as (svc, endpoint):
        with PlannerClient("team1", endpoint) as client:
            assert client.wait_for_service(5.0)
            overrun = PlanRequest.from_belief(mean, cov, 0.0, method="sleeping-test", deadline_ms=300.0)
            queued = PlanRequest.from_belief(mean, cov, 1.0, method="sleeping-test", deadline_ms=600.0)
            sent = time.monotonic()
            first = client.session.get(client.plan_key, payload=overrun.encode(), timeout=20.0)
            second = client.session.get(client.plan_key, payload=queued.encode(), timeout=20.0)
            answers = []
            for handler in (first, second):
                replies = list(handler)
                answers.append((time.monotonic() - sent, replies))
            # Both answered while the planner still sleeps (it would answer only once released),
            # not before their deadlines (less the half margin, and the time between the two gets).
            for (elapsed, replies), deadline_s in zip(answers, (0.3, 0.6), strict=True):
                assert len(replies) == 1 and replies[0].err is not None
                error = decode_error_reply(replies[0].err.payload.to_bytes())
                assert error.error == "deadline_exceeded", error
                assert elapsed >= deadline_s - 0.01
            assert "planning" in decode_error_reply(answers[0][1][0].err.payload.to_bytes()).message
            assert "waiting in the queue" in decode_error_reply(answers[1][1][0].err.payload.to_bytes()).message
            assert not sleeping.is_set() and svc.stats.deadline_replies == 2
            sleeping.set()
            assert wait_for(lambda: svc.stats.late_plans_dropped == 2, 20.0)  # one dropped, one skipped
            assert svc.stats.replies == 0
            # A request that can be met is planned and answered as before.
            ok = client.plan(PlanRequest.from_belief(mean, cov, 2.0, method="chain", deadline_ms=5000.0), timeout=20.0)
            assert ok.t == 2.0
