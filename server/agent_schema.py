"""Messages of decentralised agents (``occtrack serve agent``, ``docs/protocol.md``).

* :class:`AgentPlan` on ``<prefix>/<team>/agent/<i>/plan``: one best response of agent ``i``,
  made on the belief of time ``t`` in round ``round``: its planned controls and the positions
  they lead to over the horizon.
* :class:`AgentCommand` on ``<prefix>/<team>/agent/<i>/cmd``: the control agent ``i``'s
  quadrotor executes now, after its last round, with what it assumed of its teammates.

JSON objects with ``"version": 1`` (encoding ``application/json``); decoding refuses unknown
fields and bad values with a :class:`~server.errors.SchemaError` naming the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.errors import SchemaError
from server.json_fields import (
    DEFAULT_MAX_PAYLOAD_BYTES,
    MAX_ABS_STATE,
    MAX_HORIZON,
    MAX_QUADS,
    SCHEMA_VERSION,
    _encode,
    _json_type,
    array,
    check_fields,
    number,
    parse_json_object,
)

#: Most rounds per step an agent may report.
MAX_ROUNDS = 100


def _horizon_rows(value: Any, field: str) -> np.ndarray:
    """An ``h x 3`` array, 1 <= h <= MAX_HORIZON."""
    if isinstance(value, list) and not 1 <= len(value) <= MAX_HORIZON:
        raise SchemaError("wrong_dimension", f"{field}: expected 1 to {MAX_HORIZON} rows, got {len(value)}")
    return array(value, field, (None, 3), MAX_ABS_STATE)


def _header(obj: Mapping[str, Any]) -> tuple[float, int]:
    t = number(obj["t"], "t", -MAX_ABS_STATE, MAX_ABS_STATE)
    agent = number(obj["agent"], "agent", 0, MAX_QUADS - 1, integer=True)
    return t, int(agent)


@dataclass(frozen=True, eq=False)
class AgentPlan:
    """Agent ``agent``'s plan of round ``round`` on the belief of time ``t`` (s): ``controls``
    ``(h, 3)`` m/s in the world frame from ``t`` on, and ``positions`` ``(h, 3)`` m, its mean
    position after each control."""

    t: float
    agent: int
    round: int
    controls: np.ndarray
    positions: np.ndarray

    REQUIRED = ("t", "agent", "round", "controls", "positions")

    @classmethod
    def from_object(cls, obj: Mapping[str, Any]) -> AgentPlan:
        check_fields(obj, cls.REQUIRED, ())
        t, agent = _header(obj)
        round_ = int(number(obj["round"], "round", 0, MAX_ROUNDS - 1, integer=True))
        controls = _horizon_rows(obj["controls"], "controls")
        positions = _horizon_rows(obj["positions"], "positions")
        if positions.shape != controls.shape:
            raise SchemaError(
                "wrong_dimension", f"positions: expected {len(controls)} rows like controls, got {len(positions)}"
            )
        return cls(t, agent, round_, controls, positions)

    def encode(self) -> bytes:
        return _encode(
            {
                "version": SCHEMA_VERSION,
                "t": float(self.t),
                "agent": int(self.agent),
                "round": int(self.round),
                "controls": np.asarray(self.controls, float).tolist(),
                "positions": np.asarray(self.positions, float).tolist(),
            }
        )


def _teammates(value: Any) -> tuple[tuple[float, int] | None, ...]:
    if not isinstance(value, list):
        raise SchemaError("wrong_type", f"teammates: expected an array, got {_json_type(value)}")
    if not 1 <= len(value) <= MAX_QUADS:
        raise SchemaError("wrong_dimension", f"teammates: expected 1 to {MAX_QUADS} entries, got {len(value)}")
    out: list[tuple[float, int] | None] = []
    for j, entry in enumerate(value):
        if entry is None:
            out.append(None)
            continue
        if not isinstance(entry, dict):
            raise SchemaError("wrong_type", f"teammates[{j}]: expected null or an object, got {_json_type(entry)}")
        check_fields(entry, ("t", "round"), (), f"teammates[{j}].")
        t = number(entry["t"], f"teammates[{j}].t", -MAX_ABS_STATE, MAX_ABS_STATE)
        out.append((t, int(number(entry["round"], f"teammates[{j}].round", 0, MAX_ROUNDS - 1, integer=True))))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class AgentCommand:
    """What agent ``agent`` commands its quadrotor on the belief of time ``t`` (s): ``u`` (3,) m/s
    now, and its last plan (``controls``, ``positions``, as in :class:`AgentPlan`); ``rounds`` it
    ran, its planner ``status``, SQP ``iterations`` and ``solve_ms`` (its own compute, without
    the waits for teammates); ``teammates[j]`` is the ``(t, round)`` of agent ``j``'s plan held in
    its last round, or None where it assumed ``j`` hovers (itself included)."""

    t: float
    agent: int
    u: np.ndarray
    controls: np.ndarray
    positions: np.ndarray
    rounds: int
    status: str
    iterations: int
    solve_ms: float
    teammates: tuple[tuple[float, int] | None, ...]

    REQUIRED = ("t", "agent", "u", "controls", "positions", "rounds", "status", "iterations", "solve_ms", "teammates")

    @classmethod
    def from_object(cls, obj: Mapping[str, Any]) -> AgentCommand:
        check_fields(obj, cls.REQUIRED, ())
        t, agent = _header(obj)
        u = array(obj["u"], "u", (3,), MAX_ABS_STATE)
        controls = _horizon_rows(obj["controls"], "controls")
        positions = _horizon_rows(obj["positions"], "positions")
        rounds = int(number(obj["rounds"], "rounds", 0, MAX_ROUNDS, integer=True))
        status = obj["status"]
        if not isinstance(status, str) or not 0 < len(status) <= 64:
            raise SchemaError(
                "wrong_type", f"status: expected a string of 1 to 64 characters, got {_json_type(status)}"
            )
        iterations = int(number(obj["iterations"], "iterations", 0, 1e9, integer=True))
        solve_ms = number(obj["solve_ms"], "solve_ms", 0.0, 1e9)
        teammates = _teammates(obj["teammates"])
        if agent >= len(teammates):
            raise SchemaError("wrong_dimension", f"teammates: {len(teammates)} entries, but agent is {agent}")
        return cls(t, agent, u, controls, positions, rounds, status, iterations, solve_ms, teammates)

    def encode(self) -> bytes:
        return _encode(
            {
                "version": SCHEMA_VERSION,
                "t": float(self.t),
                "agent": int(self.agent),
                "u": np.asarray(self.u, float).tolist(),
                "controls": np.asarray(self.controls, float).tolist(),
                "positions": np.asarray(self.positions, float).tolist(),
                "rounds": int(self.rounds),
                "status": str(self.status),
                "iterations": int(self.iterations),
                "solve_ms": float(self.solve_ms),
                "teammates": [None if e is None else {"t": float(e[0]), "round": int(e[1])} for e in self.teammates],
            }
        )


def decode_agent_plan(payload: bytes, max_bytes: int | None = DEFAULT_MAX_PAYLOAD_BYTES) -> AgentPlan:
    return AgentPlan.from_object(parse_json_object(payload, max_bytes))


def decode_agent_command(payload: bytes, max_bytes: int | None = DEFAULT_MAX_PAYLOAD_BYTES) -> AgentCommand:
    return AgentCommand.from_object(parse_json_object(payload, max_bytes))
