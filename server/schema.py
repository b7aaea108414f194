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

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from occtrack.errors import InputError

#: The protocol version this module speaks; messages with another ``version`` are refused.
SCHEMA_VERSION = 1
#: Zenoh encoding of every payload.
ENCODING = "application/json"
#: Encodings accepted on input (``zenoh/bytes`` is what a client sends when it sets none).
ACCEPTED_ENCODINGS = ("application/json", "text/json", "zenoh/bytes", "")
#: Default limit of a request payload (bytes); services make it configurable.
DEFAULT_MAX_PAYLOAD_BYTES = 1 << 20
#: Largest team the planner accepts (the scenario's ``quadrotors.count`` maximum).
MAX_QUADS = 64
#: Largest planning horizon (the scenario's ``planner.horizon`` maximum), steps.
MAX_HORIZON = 100
#: Largest ``deadline_ms`` accepted, ms.
MAX_DEADLINE_MS = 60_000.0
#: Largest magnitude of a position (m), velocity (m/s) or time (s).
MAX_ABS_STATE = 1e6
#: Largest magnitude of a covariance entry (SI units squared).
MAX_ABS_COV = 1e12
#: Relative tolerance of the symmetry and positive-semidefiniteness checks of ``cov``.
COV_TOLERANCE = 1e-9

ERROR_CODES: dict[str, str] = {
    "not_json": "the payload is not UTF-8 JSON (or repeats a key, or nests too deep)",
    "bad_encoding": "the payload's Zenoh encoding is neither application/json nor unset",
    "too_large": "the payload is over the service's size limit",
    "bad_version": "the version field is missing, not 1, or not an integer",
    "missing_field": "a required field is absent",
    "unknown_field": "a field the schema does not define",
    "wrong_type": "a field has the wrong JSON type",
    "not_finite": "a number is NaN or infinite (or overflows a double)",
    "out_of_range": "a number is outside its allowed range",
    "wrong_dimension": "an array has the wrong length or shape",
    "cov_not_symmetric": "cov differs from its transpose beyond the tolerance",
    "cov_not_psd": "cov has a negative eigenvalue beyond the tolerance",
    "unknown_method": "method names no registered planner",
    "bad_scenario": "the scenario object fails scenario validation",
    "bad_key": "the key expression does not name one team (wildcards, bad characters)",
    "busy": "the service queue is full, or it serves its maximum number of teams",
    "deadline_exceeded": "deadline_ms ran out before planning started (queued, or building the team's planner)",
    "out_of_order": "a measurement or observation message is older than what the service already fused",
    "planner_failed": "the planner raised or returned non-finite controls",
    "shutting_down": "the service stopped before answering",
    "internal": "a bug in the service; the message says what happened",
}


class SchemaError(InputError):
    """A message that breaks the protocol: ``code`` (see :data:`ERROR_CODES`) and a message."""

    def __init__(self, code: str, message: str) -> None:
        if code not in ERROR_CODES:  # a bug in occtrack, not input
            raise ValueError(f"unknown error code {code!r}")
        super().__init__(message)
        self.code = code
        self.message = message

    def payload(self) -> bytes:
        return ErrorReply(self.code, self.message).encode()


# --------------------------------------------------------------------------- parsing helpers


def _reject_constant(name: str) -> Any:
    raise SchemaError("not_finite", f"payload: {name} is not a finite number (JSON has no NaN or infinity)")


def _unique_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise SchemaError("not_json", f"{key}: the key appears twice in one object")
        result[key] = value
    return result


def parse_json_object(payload: bytes | bytearray | memoryview | str, max_bytes: int | None = None) -> dict[str, Any]:
    """The JSON object in ``payload``, with ``version`` checked; NaN, infinity and repeated keys refused."""
    if isinstance(payload, str):
        payload = payload.encode("utf-8", errors="surrogatepass")
    data = bytes(payload)
    if max_bytes is not None and len(data) > max_bytes:
        raise SchemaError("too_large", f"payload: {len(data)} bytes is over the limit of {max_bytes} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SchemaError("not_json", f"payload: not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        value = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_object)
    except SchemaError:
        raise
    except RecursionError:
        raise SchemaError("not_json", "payload: nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise SchemaError("not_json", f"payload: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except ValueError as exc:  # e.g. an integer literal with more than 4300 digits
        raise SchemaError("not_json", f"payload: not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise SchemaError("wrong_type", f"payload: expected a JSON object, got {_json_type(value)}")
    if "version" not in value:
        raise SchemaError("bad_version", f"version: required field is missing (this is version {SCHEMA_VERSION})")
    version = value["version"]
    if isinstance(version, bool) or not isinstance(version, int) or version != SCHEMA_VERSION:
        raise SchemaError("bad_version", f"version: unsupported version {version!r}, this service speaks {SCHEMA_VERSION}")
    return value


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def check_fields(obj: Mapping[str, Any], required: Iterable[str], optional: Iterable[str], where: str = "") -> None:
    """Refuse missing required fields and fields outside ``required`` and ``optional``."""
    required = tuple(required)
    allowed = set(required) | set(optional) | {"version"}
    for name in required:
        if name not in obj:
            raise SchemaError("missing_field", f"{where}{name}: required field is missing")
    for name in obj:
        if name not in allowed:
            raise SchemaError("unknown_field", f"{where}{name}: unknown field (allowed: {', '.join(sorted(allowed))})")


def number(value: Any, field: str, lo: float | None = None, hi: float | None = None, integer: bool = False) -> float:
    """A finite JSON number (not a boolean) inside ``[lo, hi]``; an ``int`` when ``integer``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SchemaError("wrong_type", f"{field}: expected a number, got {_json_type(value)}")
    if integer:
        if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
            raise SchemaError("wrong_type", f"{field}: expected an integer, got {value!r}")
        value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:
            raise SchemaError("not_finite", f"{field}: {str(value)[:20]}... overflows a double") from None
        if not math.isfinite(value):
            raise SchemaError("not_finite", f"{field}: must be finite, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise SchemaError("out_of_range", f"{field}: must be in [{lo}, {hi}], got {value!r}")
    return value


def array(value: Any, field: str, shape: tuple[int | None, ...], bound: float) -> np.ndarray:
    """A nested JSON array of finite numbers with ``shape`` (``None``: any length >= 1)."""

    def walk(item: Any, depth: int, path: str) -> Any:
        if depth == len(shape):
            return number(item, path, -bound, bound)
        if not isinstance(item, list):
            raise SchemaError("wrong_type", f"{path}: expected an array, got {_json_type(item)}")
        want = shape[depth]
        if (want is None and not item) or (want is not None and len(item) != want):
            expected = "at least 1" if want is None else str(want)
            raise SchemaError("wrong_dimension", f"{path}: expected {expected} items, got {len(item)}")
        return [walk(x, depth + 1, f"{path}[{i}]") for i, x in enumerate(item)]

    result = np.array(walk(value, 0, field), dtype=float)
    result.flags.writeable = False
    return result


def check_covariance(cov: np.ndarray, field: str = "cov") -> None:
    """Refuse a covariance that is not symmetric positive semidefinite (relative tolerance)."""
    scale = max(1.0, float(np.max(np.abs(cov))))
    asym = float(np.max(np.abs(cov - cov.T)))
    if asym > COV_TOLERANCE * scale:
        i, j = np.unravel_index(int(np.argmax(np.abs(cov - cov.T))), cov.shape)
        raise SchemaError("cov_not_symmetric", f"{field}: not symmetric, {field}[{i}][{j}] = {float(cov[i, j])!r} but {field}[{j}][{i}] = {float(cov[j, i])!r}")
    smallest = float(np.linalg.eigvalsh(0.5 * (cov + cov.T))[0])
    if smallest < -COV_TOLERANCE * scale * cov.shape[0]:
        raise SchemaError("cov_not_psd", f"{field}: not positive semidefinite, smallest eigenvalue {smallest:.6g}")


def _encode(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")


# --------------------------------------------------------------------------------- messages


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
            raise SchemaError("out_of_range", f"deadline_ms: must be > 0 ms (leave it out for no deadline), got {deadline!r}")
    method = obj.get("method")
    if method is not None:
        if not isinstance(method, str):
            raise SchemaError("wrong_type", f"method: expected a string, got {_json_type(method)}")
        if methods is not None and method not in set(methods):
            raise SchemaError("unknown_method", f"method: unknown planner {method[:64]!r} (known: {', '.join(sorted(methods))})")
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
    def from_belief(cls, mean: Any, cov: Any, t: float, **options: Any) -> "PlanRequest":
        """A request from a joint mean (3n+4) and covariance, validated like a decoded one."""
        mean = np.asarray(mean, dtype=float).reshape(-1)
        n = (mean.size - 4) // 3
        obj = {"version": SCHEMA_VERSION, "t": t, "quads": mean[: 3 * n].reshape(n, 3).tolist(), "target": mean[3 * n :].tolist(), "cov": np.asarray(cov, dtype=float).tolist()}
        obj.update({k: v for k, v in options.items() if v is not None})
        return cls.from_object(obj)

    @classmethod
    def from_object(cls, obj: Mapping[str, Any], methods: Iterable[str] | None = None) -> "PlanRequest":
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
            raise SchemaError("wrong_dimension", f"cov: expected {dim} rows (3 x {n} quadrotors + 4), got {len(obj['cov'])}")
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
                raise SchemaError("missing_field", "seed: given without \"reset\": true; a seed only seeds the fresh planner a reset builds")
        request = cls(t, quads, target, cov, horizon, deadline, method, scenario, reset, seed)
        if scenario is not None:
            request.build_scenario()  # validates now, so a bad scenario is a request error
        return request

    def build_scenario(self):
        """The :class:`~occtrack.scenario.Scenario` to plan with: the request's ``scenario`` with
        ``quadrotors.count`` set to the number of quads, and ``horizon`` applied."""
        return build_scenario(self.scenario, self.n_quads, self.horizon)

    def to_object(self) -> dict[str, Any]:
        obj: dict[str, Any] = {"version": SCHEMA_VERSION, "t": self.t, "quads": self.quads.tolist(), "target": self.target.tolist(), "cov": self.cov.tolist()}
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
            raise SchemaError("wrong_dimension", f"scenario.quadrotors.count: is {count!r} but the message has {n_quads} quads")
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


def decode_plan_request(payload: bytes, max_bytes: int | None = DEFAULT_MAX_PAYLOAD_BYTES, methods: Iterable[str] | None = None) -> PlanRequest:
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
    def from_object(cls, obj: Mapping[str, Any]) -> "PlanReply":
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


@dataclass(frozen=True)
class ErrorReply:
    """``{"error": "<code>", "message": "..."}``: the payload of every error (no version field,
    so that it can be produced before the request's version is known)."""

    error: str
    message: str

    def encode(self) -> bytes:
        return _encode({"error": self.error, "message": self.message})


def decode_error_reply(payload: bytes) -> ErrorReply:
    """The error in an error reply; a payload that is not one becomes ``internal``."""
    try:
        obj = json.loads(bytes(payload).decode("utf-8"))
        if isinstance(obj, dict) and isinstance(obj.get("error"), str) and isinstance(obj.get("message"), str):
            return ErrorReply(obj["error"], obj["message"])
    except (ValueError, RecursionError):
        pass
    return ErrorReply("internal", f"malformed error reply: {bytes(payload)[:200]!r}")


def check_encoding(encoding: Any) -> None:
    """Refuse a payload whose Zenoh encoding says it is not JSON."""
    text = "" if encoding is None else str(encoding)
    base = text.split(";", 1)[0]
    if base not in ACCEPTED_ENCODINGS:
        raise SchemaError("bad_encoding", f"encoding: expected {ENCODING}, got {text[:64]!r}")
