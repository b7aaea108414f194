"""Property test: hostile and malformed requests interleaved with valid ones, against one
running service. Every bad request must get an error reply with the code the schema gives,
every valid one the in-process planner's answer, and the service must keep serving.

600 examples by default, derandomised (the same ones every run). Each example is a batch of
a hostile request, a valid one, a hostile one and up to two more of either, so the default
run sends at least 1,200 hostile and 600 valid requests whatever Hypothesis draws (about
20 s); ``OCCTRACK_HYPOTHESIS_EXAMPLES`` changes the number of examples. A module-level
counter checks the thousand at the end of the run.
"""

import json
import os
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from occtrack.models import TeamModel
from server.client import PlannerClient
from server.planner_service import ServiceSettings
from server.schema import (
    ERROR_CODES,
    PlanRequest,
    SchemaError,
    decode_error_reply,
    decode_plan_reply,
    decode_plan_request,
)
from server.testing import running_service, sample_belief, wait_for
from solvers import PLANNERS, make_planner

EXAMPLES = int(os.environ.get("OCCTRACK_HYPOTHESIS_EXAMPLES", "600"))
SENT = {"hostile": 0, "valid": 0}
LIMIT = 50_000


@pytest.fixture(scope="module")
def client():
    with running_service(ServiceSettings(max_payload_bytes=LIMIT)) as (svc, endpoint):
        with PlannerClient("fuzz", endpoint) as client:
            assert client.wait_for_service(5.0)
            yield client


def expected_u(request):
    scenario = request.build_scenario()
    planner = make_planner(request.method, scenario, TeamModel.from_scenario(scenario), np.random.default_rng(0))
    return planner.plan(request.mean, np.array(request.cov), request.t).first


@st.composite
def valid_objects(draw):
    n = draw(st.integers(1, 4))
    mean, cov = sample_belief(n, draw(st.integers(0, 1000)))
    obj = PlanRequest.from_belief(
        mean, cov, draw(st.floats(-100, 100)), method=draw(st.sampled_from(["chain", "hover"]))
    ).to_object()
    if draw(st.booleans()):
        obj["horizon"] = draw(st.integers(1, 5))
    return obj


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20,
)


@st.composite
def hostile(draw):
    """(payload bytes, expected error code or None to use the schema's verdict, key team)."""
    kind = draw(
        st.sampled_from(
            [
                "bytes",
                "json",
                "drop",
                "add",
                "replace",
                "nan",
                "asym",
                "indefinite",
                "huge",
                "method",
                "version",
                "rows",
                "key",
            ]
        )
    )
    if kind == "bytes":
        return draw(st.binary(max_size=500)), None, "fuzz"
    if kind == "json":
        return json.dumps(draw(json_values)).encode(), None, "fuzz"
    obj = draw(valid_objects())
    if kind == "drop":
        del obj[draw(st.sampled_from(["t", "quads", "target", "cov"]))]
        return json.dumps(obj).encode(), "missing_field", "fuzz"
    if kind == "add":
        name = draw(st.text(min_size=1, max_size=10).filter(lambda k: k not in obj and k not in PlanRequest.OPTIONAL))
        obj[name] = draw(json_values)
        return json.dumps(obj).encode(), "unknown_field", "fuzz"
    if kind == "replace":
        obj[draw(st.sampled_from(["t", "quads", "target", "cov", "horizon", "deadline_ms", "method", "scenario"]))] = (
            draw(json_values)
        )
        return json.dumps(obj).encode(), None, "fuzz"
    if kind == "nan":
        obj["target"][draw(st.integers(0, 3))] = "__X__"
        return (
            json.dumps(obj)
            .replace('"__X__"', draw(st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999"])))
            .encode(),
            "not_finite",
            "fuzz",
        )
    if kind == "asym":
        dim = len(obj["cov"])
        i, j = draw(st.integers(0, dim - 1)), draw(st.integers(0, dim - 1))
        if i == j:
            j = (i + 1) % dim
        obj["cov"][i][j] += draw(st.floats(0.01, 10.0))
        return json.dumps(obj).encode(), "cov_not_symmetric", "fuzz"
    if kind == "indefinite":
        i = draw(st.integers(0, len(obj["cov"]) - 1))
        obj["cov"][i][i] = -draw(st.floats(0.1, 100.0))
        return json.dumps(obj).encode(), "cov_not_psd", "fuzz"
    if kind == "huge":
        return json.dumps(obj).encode() + b" " * LIMIT, "too_large", "fuzz"
    if kind == "method":
        obj["method"] = draw(st.text(max_size=20).filter(lambda m: m not in PLANNERS))
        return json.dumps(obj).encode(), "unknown_method", "fuzz"
    if kind == "version":
        obj["version"] = draw(json_values.filter(lambda v: v != 1 or isinstance(v, bool)))
        return json.dumps(obj).encode(), "bad_version", "fuzz"
    if kind == "rows":
        obj["cov"] = obj["cov"][: draw(st.integers(1, len(obj["cov"]) - 1))]
        return json.dumps(obj).encode(), "wrong_dimension", "fuzz"
    return json.dumps(obj).encode(), "bad_key", draw(st.sampled_from(["*", "**", "-lead", "x" * 65, "_private"]))


def schema_verdict(payload):
    try:
        decode_plan_request(payload, LIMIT, methods=PLANNERS)
    except SchemaError as exc:
        return exc.code
    return None


def check_valid_by_chance(payload, ok, answer):
    """A mutation that happens to be valid gets the planner's answer; if it carries a
    ``deadline_ms`` (a replacement may draw 0.25 ms), ``deadline_exceeded`` is also correct:
    on a loaded machine planning may not start within it (docs/protocol.md)."""
    request = decode_plan_request(payload, LIMIT, methods=PLANNERS)
    if ok:
        np.testing.assert_allclose(decode_plan_reply(answer).u, expected_u(request), rtol=0, atol=1e-12)
        return
    error = decode_error_reply(answer)
    assert request.deadline_ms is not None and error.error == "deadline_exceeded", error


def test_valid_by_chance_accepts_a_missed_deadline_only_with_one():
    mean, cov = sample_belief(2, 0)
    obj = PlanRequest.from_belief(mean, cov, 0.0, method="chain").to_object()
    missed = json.dumps({"error": "deadline_exceeded", "message": "deadline_ms ran out"}).encode()
    with pytest.raises(AssertionError):
        check_valid_by_chance(json.dumps(obj).encode(), False, missed)
    obj["deadline_ms"] = 0.25
    check_valid_by_chance(json.dumps(obj).encode(), False, missed)


hostile_messages = hostile().map(lambda h: ("hostile", h))
valid_messages = valid_objects().map(lambda obj: ("valid", json.dumps(obj).encode()))
messages = st.one_of(valid_messages, hostile_messages)


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    batch=st.tuples(hostile_messages, valid_messages, hostile_messages, st.lists(messages, max_size=2)).map(
        lambda b: [*b[:3], *b[3]]
    )
)
def test_hostile_requests_interleaved_with_valid_ones(client, batch):
    for kind, item in batch:
        SENT[kind] += 1
        if kind == "valid":
            ok, answer = client.plan_raw(item, timeout=5.0)
            assert ok, answer[:300]
            reply = decode_plan_reply(answer)
            np.testing.assert_allclose(reply.u, expected_u(decode_plan_request(item)), rtol=0, atol=1e-12)
            continue
        payload, code, team = item
        ok, answer = client.plan_raw(payload, timeout=5.0, key=f"occtrack/{team}/plan")
        verdict = code or schema_verdict(payload)
        if verdict is None:  # a random replacement that happens to be valid
            check_valid_by_chance(payload, ok, answer)
            continue
        assert not ok, f"expected {verdict}, got a plan"
        error = decode_error_reply(answer)
        assert error.error == verdict and error.error in ERROR_CODES, error
        assert error.message


def test_a_thousand_hostile_requests_were_sent():
    """Runs after the property test in this module (pytest keeps file order)."""
    if EXAMPLES < 600:
        pytest.skip("OCCTRACK_HYPOTHESIS_EXAMPLES lowered below the default")
    assert SENT["hostile"] >= 1000 and SENT["valid"] >= 500, SENT


@pytest.fixture(scope="module")
def streams():
    """A second service for the pub/sub keys: a belief stream and a measurement stream."""
    with running_service(ServiceSettings(max_payload_bytes=LIMIT)) as (svc, endpoint):
        with (
            PlannerClient("fuzzs", endpoint) as client,
            client.stream(keep=100) as beliefs,
            client.measurement_stream() as measurements,
        ):
            assert beliefs.wait_ready(5.0) and measurements.wait_ready(5.0)
            yield svc, client, beliefs, measurements


STREAM_T = [0.0]


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(batch=st.lists(hostile_messages, min_size=1, max_size=3), on_measurements=st.booleans())
def test_hostile_stream_messages_never_stop_the_service(streams, batch, on_measurements):
    """Hostile payloads on ``belief`` or ``measurements`` (the latter FIFO: every one gets an
    error on ``error``), then a valid belief: its ``cmd`` still comes back."""
    svc, client, beliefs, measurements = streams
    target = measurements if on_measurements else beliefs
    errors_before = measurements.error_count
    for _, (payload, _, _) in batch:
        target.put(payload)
    if on_measurements:  # none of these is a measurement message: one error each, in order
        assert wait_for(lambda: measurements.error_count >= errors_before + len(batch), 5.0, poll_s=0.002), list(
            measurements.errors
        )[-3:]
    STREAM_T[0] += 1.0
    mean, cov = sample_belief(2)
    valid = PlanRequest.from_belief(mean, cov, STREAM_T[0], method="chain")
    # The belief publisher drops under congestion (latest wins, docs/protocol.md), and a large
    # hostile payload can fill its queue: the valid belief is re-sent until its cmd comes back.
    reply, deadline = None, time.monotonic() + 10.0
    while (reply is None or reply.t != STREAM_T[0]) and time.monotonic() < deadline:
        beliefs.put(valid)
        while (reply := beliefs.get(timeout=0.5)) is not None and reply.t != STREAM_T[0]:
            pass  # replies to earlier beliefs
    assert reply is not None, f"no cmd within 10 s; service errors {svc.stats.errors}"
    assert reply.t == STREAM_T[0] and reply.u.shape == (2, 3)
