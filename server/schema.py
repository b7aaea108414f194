"""Messages of the occtrack Zenoh services, shared by the clients and the services.

Every message is a JSON object (encoding ``application/json``) with ``"version": 1``.
:func:`decode_plan_request` and :func:`decode_plan_reply` turn payload bytes into frozen,
validated dataclasses; ``encode`` turns them back into bytes. Anything wrong raises a
:class:`SchemaError` whose ``code`` is one of :data:`ERROR_CODES` and whose message names the
field and the problem; :meth:`SchemaError.payload` is the error reply
``{"error": "<code>", "message": "..."}``. ``docs/protocol.md`` documents every field.

Frames and units: positions in metres in the world frame (z up, the target on z = 0),
velocities in m/s, times in seconds, the covariance in SI units over the joint state of
``occtrack.models`` (each quadrotor's x, y, z, then the target's x, y, vx, vy).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from occtrack.errors import InputError
from server.errors import ERROR_CODES as ERROR_CODES  # the aliases re-export server.errors for importers
from server.errors import ErrorCode as ErrorCode
from server.errors import ErrorReply as ErrorReply
from server.errors import SchemaError as SchemaError
from server.errors import decode_error_reply as decode_error_reply
from server.json_fields import (  # noqa: F401  (re-exported: the messages' vocabulary)
    ACCEPTED_ENCODINGS,
    COV_TOLERANCE,
    DEFAULT_MAX_PAYLOAD_BYTES,
    ENCODING,
    MAX_ABS_COV,
    MAX_ABS_STATE,
    MAX_DEADLINE_MS,
    MAX_HORIZON,
    MAX_QUADS,
    SCHEMA_VERSION,
    _encode,
    _json_type,
    _reject_constant,
    _unique_object,
    array,
    check_covariance,
    check_fields,
    number,
    parse_json_object,
)


def planning_options(obj: dict, methods) -> tuple:
    """The optional ``horizon``, ``deadline_ms``, ``method`` and ``scenario`` of a message
    that asks for a plan (plan requests, beliefs and measurement messages)."""
    horizon = obj.get("horizon")
    if horizon is not None:
        horizon = number(horizon, "horizon", 1, MAX_HORIZON, integer=True)
    deadline = obj.get("deadline_ms")
    if deadline is not None:
        deadline = number(deadline, "deadline_ms", 0.0, MAX_DEADLINE_MS)
        if deadline <= 0.0:
            raise SchemaError(
                "out_of_range", f"deadline_ms: must be > 0 ms (leave it out for no deadline), got {deadline!r}"
            )
    method = obj.get("method")
    if method is not None:
        if not isinstance(method, str):
            raise SchemaError("wrong_type", f"method: expected a string, got {_json_type(method)}")
        if methods is not None and method not in set(methods):
            raise SchemaError(
                "unknown_method", f"method: unknown planner {method[:64]!r} (known: {', '.join(sorted(methods))})"
            )
    scenario = obj.get("scenario")
    if scenario is not None and not isinstance(scenario, dict):
        raise SchemaError("wrong_type", f"scenario: expected an object, got {_json_type(scenario)}")
    return horizon, deadline, method, scenario


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """A belief to plan on: the request of ``<prefix>/<team>/plan`` and the ``belief`` stream.

    ``quads`` (n, 3) m and ``target`` [x, y (m), vx, vy (m/s)] are the joint mean in the world
    frame; ``cov`` (3n+4, 3n+4) its covariance; ``t`` the belief's time (s). Optional: ``horizon``
    (steps), ``deadline_ms`` (time budget from arrival at the service, ms), ``method`` (a planner
    name), ``scenario`` (a scenario mapping, camera and cost parameters; defaults are the paper's).
    """

    t: float
    quads: np.ndarray
    target: np.ndarray
    cov: np.ndarray
    horizon: int | None = None
    deadline_ms: float | None = None
    method: str | None = None
    scenario: Mapping[str, Any] | None = None
    reset: bool | None = None
    seed: int | None = None

    REQUIRED = ("t", "quads", "target", "cov")
    OPTIONAL = ("horizon", "deadline_ms", "method", "scenario", "reset", "seed")

    @property
    def n_quads(self) -> int:
        return int(self.quads.shape[0])

    @property
    def mean(self) -> np.ndarray:
        """The joint mean ``[x_1, ..., x_n, x_targ]`` (dim 3n+4)."""
        return np.concatenate([self.quads.reshape(-1), self.target])

    @classmethod
    def from_belief(cls, mean: Any, cov: Any, t: float, **options: Any) -> PlanRequest:
        """A request from a joint mean (3n+4) and covariance, validated like a decoded one."""
        mean = np.asarray(mean, dtype=float).reshape(-1)
        n = (mean.size - 4) // 3
        obj = {
            "version": SCHEMA_VERSION,
            "t": t,
            "quads": mean[: 3 * n].reshape(n, 3).tolist(),
            "target": mean[3 * n :].tolist(),
            "cov": np.asarray(cov, dtype=float).tolist(),
        }
        obj.update({k: v for k, v in options.items() if v is not None})
        return cls.from_object(obj)

    @classmethod
    def from_object(cls, obj: Mapping[str, Any], methods: Iterable[str] | None = None) -> PlanRequest:
        """Validate a parsed JSON object; ``methods``, if given, are the acceptable planner names."""
        check_fields(obj, cls.REQUIRED, cls.OPTIONAL)
        t = number(obj["t"], "t", -MAX_ABS_STATE, MAX_ABS_STATE)
        if not isinstance(obj["quads"], list):
            raise SchemaError("wrong_type", f"quads: expected an array, got {_json_type(obj['quads'])}")
        n = len(obj["quads"])
        if not 1 <= n <= MAX_QUADS:
            raise SchemaError("wrong_dimension", f"quads: expected 1 to {MAX_QUADS} quadrotors, got {n}")
        quads = array(obj["quads"], "quads", (n, 3), MAX_ABS_STATE)
        target = array(obj["target"], "target", (4,), MAX_ABS_STATE)
        dim = 3 * n + 4
        if isinstance(obj["cov"], list) and obj["cov"] and len(obj["cov"]) != dim:
            raise SchemaError(
                "wrong_dimension", f"cov: expected {dim} rows (3 x {n} quadrotors + 4), got {len(obj['cov'])}"
            )
        cov = array(obj["cov"], "cov", (dim, dim), MAX_ABS_COV)
        check_covariance(cov)
        horizon, deadline, method, scenario = planning_options(obj, methods)
        reset = obj.get("reset")
        if reset is not None and not isinstance(reset, bool):
            raise SchemaError("wrong_type", f"reset: expected a boolean, got {_json_type(reset)}")
        seed = obj.get("seed")
        if seed is not None:
            seed = number(seed, "seed", 0, 2**63 - 1, integer=True)
            if reset is not True:
                raise SchemaError(
                    "missing_field",
                    'seed: given without "reset": true; a seed only seeds the fresh planner a reset builds',
                )
        request = cls(t, quads, target, cov, horizon, deadline, method, scenario, reset, seed)
        if scenario is not None:
            request.build_scenario()  # validates now, so a bad scenario is a request error
        return request

    def build_scenario(self):
        """The :class:`~occtrack.scenario.Scenario` to plan with: the request's ``scenario`` with
        ``quadrotors.count`` set to the number of quads, and ``horizon`` applied."""
        return build_scenario(self.scenario, self.n_quads, self.horizon)

    def to_object(self) -> dict[str, Any]:
        obj: dict[str, Any] = {
            "version": SCHEMA_VERSION,
            "t": self.t,
            "quads": self.quads.tolist(),
            "target": self.target.tolist(),
            "cov": self.cov.tolist(),
        }
        for name in self.OPTIONAL:
            value = getattr(self, name)
            if value is not None:
                obj[name] = dict(value) if name == "scenario" else value
        return obj

    def encode(self) -> bytes:
        return _encode(self.to_object())


def build_scenario(mapping: Mapping[str, Any] | None, n_quads: int | None, horizon: int | None = None):
    """The scenario of a message's ``scenario`` field with ``quadrotors.count`` = ``n_quads``
    (``None``: the mapping's or the default count) and ``horizon`` applied; raises
    :class:`SchemaError` (``bad_scenario``, ``wrong_dimension``)."""
    from occtrack.scenario import Scenario, scenario_from_mapping

    data = dict(mapping or {})
    quads = data.get("quadrotors", {})
    if not isinstance(quads, dict):
        raise SchemaError("bad_scenario", f"scenario.quadrotors: expected an object, got {_json_type(quads)}")
    if n_quads is not None:
        count = quads.get("count", n_quads)
        if count != n_quads or isinstance(count, bool):
            raise SchemaError(
                "wrong_dimension", f"scenario.quadrotors.count: is {count!r} but the message has {n_quads} quads"
            )
        data["quadrotors"] = {**quads, "count": n_quads}
    try:
        scenario = scenario_from_mapping(data) if data else Scenario()
    except InputError as exc:
        raise SchemaError("bad_scenario", f"scenario.{exc}") from None
    except (TypeError, ValueError, RecursionError) as exc:
        raise SchemaError("bad_scenario", f"scenario: {exc}") from None
    if horizon is not None:
        scenario = scenario.replace(planner=_replace(scenario.planner, horizon=horizon))
    return scenario


def _replace(settings: Any, **changes: Any) -> Any:
    import dataclasses

    return dataclasses.replace(settings, **changes)


def decode_plan_request(
    payload: bytes, max_bytes: int | None = DEFAULT_MAX_PAYLOAD_BYTES, methods: Iterable[str] | None = None
) -> PlanRequest:
    """Parse and validate a plan request (or a streamed belief)."""
    return PlanRequest.from_object(parse_json_object(payload, max_bytes), methods)


@dataclass(frozen=True, eq=False)
class PlanReply:
    """The answer to a plan request, also published on ``<prefix>/<team>/cmd``.

    ``u`` (n, 3) m/s is the control to execute now, ``plan`` (h, n, 3) m/s the planned controls
    over the horizon (``plan[0] == u``); ``t`` echoes the request's time (s); ``status``,
    ``iterations`` and ``solve_ms`` (ms) come from the planner; ``target_cov_trace`` (m^2) is
    the trace of the target position covariance of the belief planned on.
    """

    t: float
    u: np.ndarray
    plan: np.ndarray
    status: str
    iterations: int
    solve_ms: float
    target_cov_trace: float

    FIELDS = ("t", "u", "plan", "status", "iterations", "solve_ms", "target_cov_trace")

    @classmethod
    def from_object(cls, obj: Mapping[str, Any]) -> PlanReply:
        check_fields(obj, cls.FIELDS, ())
        t = number(obj["t"], "t")
        if not isinstance(obj["u"], list):
            raise SchemaError("wrong_type", f"u: expected an array, got {_json_type(obj['u'])}")
        n = len(obj["u"])
        u = array(obj["u"], "u", (n, 3), MAX_ABS_STATE)
        plan = array(obj["plan"], "plan", (None, n, 3), MAX_ABS_STATE)
        if not np.array_equal(plan[0], u):
            raise SchemaError("out_of_range", "plan: plan[0] differs from u")
        if not isinstance(obj["status"], str):
            raise SchemaError("wrong_type", f"status: expected a string, got {_json_type(obj['status'])}")
        iterations = number(obj["iterations"], "iterations", 0, None, integer=True)
        solve_ms = number(obj["solve_ms"], "solve_ms", 0.0)
        trace = number(obj["target_cov_trace"], "target_cov_trace", 0.0)
        return cls(t, u, plan, obj["status"], iterations, solve_ms, trace)

    def to_object(self) -> dict[str, Any]:
        return {
            "version": SCHEMA_VERSION,
            "t": self.t,
            "u": self.u.tolist(),
            "plan": self.plan.tolist(),
            "status": self.status,
            "iterations": int(self.iterations),
            "solve_ms": float(self.solve_ms),
            "target_cov_trace": float(self.target_cov_trace),
        }

    def encode(self) -> bytes:
        return _encode(self.to_object())


def decode_plan_reply(payload: bytes) -> PlanReply:
    return PlanReply.from_object(parse_json_object(payload))


def check_encoding(encoding: Any) -> None:
    """Refuse a payload whose Zenoh encoding says it is not JSON."""
    text = "" if encoding is None else str(encoding)
    base = text.split(";", 1)[0]
    if base not in ACCEPTED_ENCODINGS:
        raise SchemaError("bad_encoding", f"encoding: expected {ENCODING}, got {text[:64]!r}")
