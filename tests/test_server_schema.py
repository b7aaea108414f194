"""The shared message schema of the Zenoh services: round trips and every error code."""

import json

import numpy as np
import pytest

from server.schema import (
    ERROR_CODES,
    ErrorReply,
    PlanReply,
    PlanRequest,
    SchemaError,
    check_encoding,
    decode_error_reply,
    decode_plan_reply,
    decode_plan_request,
)
from server.testing import sample_belief


def valid_object(n_quads=3, **extra):
    mean, cov = sample_belief(n_quads)
    request = PlanRequest.from_belief(mean, cov, 1.5)
    obj = request.to_object()
    obj.update(extra)
    return obj


def code_of(payload, **kwargs):
    if not isinstance(payload, (bytes, str)):
        payload = json.dumps(payload)
    with pytest.raises(SchemaError) as info:
        decode_plan_request(payload, **kwargs)
    return info.value


def test_round_trip_keeps_every_field():
    obj = valid_object(horizon=3, deadline_ms=20.0, method="chain", scenario={"camera": {"noise_std": 0.03}})
    request = decode_plan_request(json.dumps(obj).encode(), methods=["chain"])
    assert request.n_quads == 3 and request.horizon == 3 and request.deadline_ms == 20.0
    assert request.mean.shape == (13,)
    again = decode_plan_request(request.encode())
    assert np.array_equal(again.cov, request.cov) and again.to_object() == request.to_object()
    scenario = request.build_scenario()
    assert scenario.n_quads == 3 and scenario.planner.horizon == 3 and scenario.camera.noise_std == 0.03


def test_messages_are_immutable():
    request = decode_plan_request(json.dumps(valid_object()))
    with pytest.raises(ValueError):
        request.cov[0, 0] = 1.0
    with pytest.raises(AttributeError):
        request.t = 3.0


def test_reply_round_trip():
    reply = PlanReply(2.0, np.zeros((2, 3)), np.zeros((4, 2, 3)), "ok", 3, 1.25, 0.01)
    again = decode_plan_reply(reply.encode())
    assert again.to_object() == reply.to_object()
    assert set(json.loads(reply.encode())) == {
        "version",
        "t",
        "u",
        "plan",
        "status",
        "iterations",
        "solve_ms",
        "target_cov_trace",
    }


def test_error_reply_round_trip():
    error = SchemaError("cov_not_psd", "cov: bad")
    assert json.loads(error.payload()) == {"error": "cov_not_psd", "message": "cov: bad"}
    assert decode_error_reply(error.payload()) == ErrorReply("cov_not_psd", "cov: bad")
    assert decode_error_reply(b"\xff").error == "internal"


def asymmetric():
    obj = valid_object()
    obj["cov"][0][1] += 0.1
    return obj


def indefinite():
    obj = valid_object()
    obj["cov"][0][0] = -1.0
    return obj


def wrong_row():
    obj = valid_object()
    obj["cov"][2] = obj["cov"][2][:-1]
    return obj


CASES = [
    ("not_json", b"{not json"),
    ("not_json", b"\xff\xfe"),
    ("not_json", b"[" * 100_000),
    ("not_json", b'{"version": 1, "version": 1}'),
    ("not_json", b'{"version": 1, "t": ' + b"9" * 5000 + b"}"),
    ("wrong_type", b"[1, 2]"),
    ("bad_version", {"t": 0}),
    ("bad_version", {**valid_object(), "version": 2}),
    ("bad_version", {**valid_object(), "version": "1"}),
    ("bad_version", {**valid_object(), "version": True}),
    ("missing_field", {k: v for k, v in valid_object().items() if k != "cov"}),
    ("unknown_field", valid_object(speed=3)),
    ("wrong_type", valid_object(t="now")),
    ("wrong_type", valid_object(t=True)),
    ("wrong_type", valid_object(quads={"a": 1})),
    ("wrong_type", valid_object(method=3)),
    ("wrong_type", valid_object(scenario=[1])),
    ("wrong_type", valid_object(horizon=2.5)),
    ("not_finite", b'{"version": 1, "t": NaN}'),
    ("not_finite", b'{"version": 1, "t": -Infinity}'),
    ("not_finite", json.dumps(valid_object()).replace('"t": 1.5', '"t": 1e400')),
    ("out_of_range", valid_object(t=1e9)),
    ("out_of_range", valid_object(horizon=0)),
    ("out_of_range", valid_object(deadline_ms=0)),
    ("out_of_range", valid_object(deadline_ms=1e9)),
    ("wrong_dimension", valid_object(quads=[])),
    ("wrong_dimension", valid_object(quads=[[0, 0, 1]] * 65)),
    ("wrong_dimension", valid_object(target=[0, 0, 0])),
    ("wrong_dimension", valid_object(cov=[[1.0]])),
    ("wrong_dimension", wrong_row()),
    ("wrong_dimension", valid_object(scenario={"quadrotors": {"count": 2}})),
    ("cov_not_symmetric", asymmetric()),
    ("cov_not_psd", indefinite()),
    ("bad_scenario", valid_object(scenario={"camera": {"noise_std": -1}})),
    ("bad_scenario", valid_object(scenario={"nonsense": 1})),
    ("bad_scenario", valid_object(scenario={"quadrotors": 3})),
    ("missing_field", valid_object(seed=4)),
    ("missing_field", valid_object(seed=4, reset=False)),
]


@pytest.mark.parametrize("code, payload", CASES, ids=[f"{i}-{c}" for i, (c, _) in enumerate(CASES)])
def test_error_codes(code, payload):
    error = code_of(payload)
    assert error.code == code, error.message
    assert error.code in ERROR_CODES
    assert json.loads(error.payload())["error"] == code


def test_messages_name_the_field():
    assert code_of(valid_object(speed=3)).message.startswith("speed:")
    assert code_of(wrong_row()).message.startswith("cov[2]:")
    assert code_of(valid_object(quads=[[0, 0, "x"]] * 3)).message.startswith("quads[0][2]:")
    message = code_of(asymmetric()).message
    assert "cov[0][1]" in message and "np." not in message  # plain numbers, no numpy reprs
    assert code_of(valid_object(seed=4)).message.startswith("seed:")
    assert decode_plan_request(json.dumps(valid_object(seed=4, reset=True))).seed == 4


def test_too_large_and_unknown_method():
    payload = json.dumps(valid_object()).encode()
    assert code_of(payload, max_bytes=len(payload) - 1).code == "too_large"
    error = code_of(valid_object(method="teleport"), methods=["chain", "hover"])
    assert error.code == "unknown_method" and "chain, hover" in error.message


def test_encoding_check():
    check_encoding("application/json")
    check_encoding("zenoh/bytes")
    check_encoding(None)
    with pytest.raises(SchemaError) as info:
        check_encoding("text/plain")
    assert info.value.code == "bad_encoding"


def test_reply_validation():
    good = json.loads(PlanReply(0.0, np.zeros((1, 3)), np.zeros((2, 1, 3)), "ok", 0, 0.0, 0.0).encode())
    for change, code in [
        ({"u": [[0, 0]]}, "wrong_dimension"),
        ({"status": 1}, "wrong_type"),
        ({"extra": 1}, "unknown_field"),
    ]:
        with pytest.raises(SchemaError) as info:
            decode_plan_reply(json.dumps({**good, **change}).encode())
        assert info.value.code == code
