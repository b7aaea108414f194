"""Measurement mode of the planning service: messages and the per-team joint EKF.

A client without an estimator of its own puts :class:`MeasurementMessage` objects on
``<prefix>/<team>/measurements``. For each message, in arrival order (FIFO, every message is
fused), :class:`TeamEstimator` does what the simulator does in one step
(``occtrack/sim/run.py``): predict with the applied controls ``u`` (if given), then fuse the
measurements one by one with ``update(model, mean, cov, measurement, 1.0, z)`` in the order
of the message, then keep the target's estimate inside the scenario's ``tracking.workspace``
(``occtrack.tracking.bound_to_workspace``). The result is the team's belief, published on ``<prefix>/<team>/estimate``
with the belief schema (:class:`~server.schema.PlanRequest` fields ``t``, ``quads``,
``target``, ``cov``) and planned on.

Initial belief: the ``init`` field of the first message (or of any later message, which
re-initialises); without one, the documented default of :func:`default_belief`: the
scenario's start positions for the quadrotors, the target at rest at the origin, and the
scenario's initial covariance (``occtrack.belief.initial_covariance``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.schema import (
    MAX_ABS_COV,
    MAX_ABS_STATE,
    MAX_QUADS,
    PlanRequest,
    SchemaError,
    _json_type,
    array,
    build_scenario,
    check_covariance,
    check_fields,
    number,
    parse_json_object,
    planning_options,
)

MAX_MEASUREMENTS = 4096  # per message
_BODY = re.compile(r"^q(0|[1-9][0-9]{0,2})$")


@dataclass(frozen=True, eq=False)
class Observation:
    """One camera-body measurement: ``camera`` ``"global"`` or ``"q<i>"``, ``body`` ``"q<j>"``
    or ``"target"``, ``z`` (3,) m in world-aligned axes (``z = H x + noise`` of
    ``occtrack.models.measurement_matrix``)."""

    camera: str
    body: str
    z: np.ndarray

    @property
    def label(self) -> str:
        return f"{self.camera}->{self.body}"


@dataclass(frozen=True, eq=False)
class MeasurementMessage:
    """``{"version": 1, "t", "u"?, "measurements", "init"?, "horizon"?, "deadline_ms"?,
    "method"?, "scenario"?}``; see ``docs/protocol.md``."""

    t: float
    u: np.ndarray | None
    measurements: tuple[Observation, ...]
    init: PlanRequest | None = None
    horizon: int | None = None
    deadline_ms: float | None = None
    method: str | None = None
    scenario: Mapping[str, Any] | None = None

    REQUIRED = ("t", "measurements")
    OPTIONAL = ("u", "init", "horizon", "deadline_ms", "method", "scenario")

    @classmethod
    def from_object(cls, obj: Mapping[str, Any], methods=None) -> MeasurementMessage:
        check_fields(obj, cls.REQUIRED, cls.OPTIONAL)
        t = number(obj["t"], "t", -MAX_ABS_STATE, MAX_ABS_STATE)
        init = None
        if obj.get("init") is not None:
            raw = obj["init"]
            if not isinstance(raw, dict):
                raise SchemaError("wrong_type", f"init: expected an object, got {_json_type(raw)}")
            check_fields(raw, ("quads", "target", "cov"), (), where="init.")
            init = PlanRequest.from_object({"version": 1, "t": t, **raw})
        u = None
        if obj.get("u") is not None:
            if not isinstance(obj["u"], list) or not 1 <= len(obj["u"]) <= MAX_QUADS:
                raise SchemaError("wrong_dimension", f"u: expected 1 to {MAX_QUADS} rows of [vx, vy, vz]")
            u = array(obj["u"], "u", (len(obj["u"]), 3), MAX_ABS_STATE)
            if init is not None and u.shape[0] != init.n_quads:
                raise SchemaError("wrong_dimension", f"u: {u.shape[0]} rows but init has {init.n_quads} quads")
        raw_list = obj["measurements"]
        if not isinstance(raw_list, list):
            raise SchemaError("wrong_type", f"measurements: expected an array, got {_json_type(raw_list)}")
        if len(raw_list) > MAX_MEASUREMENTS:
            raise SchemaError(
                "wrong_dimension", f"measurements: at most {MAX_MEASUREMENTS} per message, got {len(raw_list)}"
            )
        observations = []
        for i, item in enumerate(raw_list):
            where = f"measurements[{i}]."
            if not isinstance(item, dict):
                raise SchemaError("wrong_type", f"measurements[{i}]: expected an object, got {_json_type(item)}")
            check_fields(item, ("camera", "body", "z"), (), where=where)
            camera, body = item["camera"], item["body"]
            if not isinstance(camera, str) or not (camera == "global" or _BODY.match(camera)):
                raise SchemaError(
                    "out_of_range", f'{where}camera: expected "global" or "q<i>", got {str(camera)[:32]!r}'
                )
            if not isinstance(body, str) or not (body == "target" or _BODY.match(body)):
                raise SchemaError("out_of_range", f'{where}body: expected "target" or "q<j>", got {str(body)[:32]!r}')
            if camera == body:
                raise SchemaError("out_of_range", f"{where}body: a camera does not measure itself ({camera})")
            observations.append(Observation(camera, body, array(item["z"], f"{where}z", (3,), MAX_ABS_STATE)))
        horizon, deadline, method, scenario = planning_options(obj, methods)
        return cls(t, u, tuple(observations), init, horizon, deadline, method, scenario)

    def to_object(self) -> dict[str, Any]:
        obj: dict[str, Any] = {
            "version": 1,
            "t": self.t,
            "measurements": [{"camera": m.camera, "body": m.body, "z": m.z.tolist()} for m in self.measurements],
        }
        if self.u is not None:
            obj["u"] = np.asarray(self.u).tolist()
        if self.init is not None:
            obj["init"] = {
                "quads": self.init.quads.tolist(),
                "target": self.init.target.tolist(),
                "cov": self.init.cov.tolist(),
            }
        for name in ("horizon", "deadline_ms", "method", "scenario"):
            if getattr(self, name) is not None:
                obj[name] = getattr(self, name)
        return obj

    def encode(self) -> bytes:
        return json.dumps(self.to_object(), allow_nan=False, separators=(",", ":")).encode()


def decode_measurements(payload: bytes, max_bytes: int | None = None, methods=None) -> MeasurementMessage:
    return MeasurementMessage.from_object(parse_json_object(payload, max_bytes), methods)


def measurement_message(
    t: float, labels_and_z, u=None, init: tuple[Any, Any] | None = None, **options: Any
) -> MeasurementMessage:
    """A message from ``[("global->q0", z), ...]`` pairs; ``init`` is a ``(mean, cov)`` pair."""
    obj: dict[str, Any] = {"version": 1, "t": t, "measurements": []}
    for label, z in labels_and_z:
        camera, _, body = label.partition("->")
        obj["measurements"].append({"camera": camera, "body": body, "z": np.asarray(z, dtype=float).tolist()})
    if u is not None:
        obj["u"] = np.asarray(u, dtype=float).reshape(-1, 3).tolist()
    if init is not None:
        mean, cov = np.asarray(init[0], dtype=float), np.asarray(init[1], dtype=float)
        n = (mean.size - 4) // 3
        obj["init"] = {
            "quads": mean[: 3 * n].reshape(n, 3).tolist(),
            "target": mean[3 * n :].tolist(),
            "cov": cov.tolist(),
        }
    obj.update({k: v for k, v in options.items() if v is not None})
    return MeasurementMessage.from_object(obj)


def default_belief(scenario, model) -> tuple[np.ndarray, np.ndarray]:
    """Quadrotors at the scenario's start positions, target at rest at the origin, the
    scenario's initial covariance."""
    from occtrack.belief import initial_covariance

    mean = np.concatenate([np.asarray(scenario.quadrotors.start_positions(), dtype=float).reshape(-1), np.zeros(4)])
    return mean, initial_covariance(model, scenario)


class TeamEstimator:
    """The joint EKF of one team in measurement mode (not thread-safe: the worker owns it)."""

    def __init__(self) -> None:
        self.model = None
        self.scenario = None
        self.model_key: str | None = None
        self.mean: np.ndarray | None = None
        self.cov: np.ndarray | None = None
        self.t: float | None = None
        self.fused = 0  # messages fused
        self.adaptation = None  # occtrack.maneuver.ManeuverAdaptation of the target's acceleration noise
        #: The adaptation's ``log_scale`` to start from with the next ``init`` (a team resumed from
        #: a stored belief, which carries its learnt factor; 0: the stated noise).
        self.resume_log_scale = 0.0

    def fuse(self, message: MeasurementMessage) -> PlanRequest:
        """Apply one message; returns the belief after it (``SchemaError`` on a bad message,
        in which case the state is unchanged)."""
        from dataclasses import replace

        from occtrack.maneuver import ManeuverAdaptation, ManeuverSettings, predict_adapted, update_adapted
        from occtrack.models import TeamModel
        from occtrack.tracking import Workspace, bound_to_workspace

        n = (
            message.init.n_quads
            if message.init is not None
            else (self.model.layout.n_quads if self.model is not None and message.scenario is None else None)
        )
        scenario = build_scenario(message.scenario, n, message.horizon)
        key = json.dumps(
            [
                scenario.n_quads,
                scenario.dt,
                repr(scenario.camera),
                repr(scenario.quadrotors),
                repr(scenario.target),
                repr(scenario.global_camera),
            ]
        )
        model = self.model if key == self.model_key else TeamModel.from_scenario(scenario)
        fresh = ManeuverAdaptation(ManeuverSettings.from_scenario(scenario))
        if message.init is not None:
            mean, cov = message.init.mean, np.array(message.init.cov)
            adaptation = replace(fresh, log_scale=self.resume_log_scale)
        elif self.mean is None or key != self.model_key:
            mean, cov = default_belief(scenario, model)
            adaptation = fresh
        else:
            if self.t is not None and message.t <= self.t:
                raise SchemaError(
                    "out_of_order",
                    f"t: {float(message.t)!r} is not after the last fused message's t = {float(self.t)!r}",
                )
            mean, cov = self.mean, self.cov
            # A copy: a message refused half-way must leave the team's state unchanged.
            adaptation = replace(self.adaptation) if self.adaptation is not None else fresh
        n = model.layout.n_quads
        by_label = {m.label: m for m in model.measurements}
        for i, obs in enumerate(message.measurements):
            if obs.label not in by_label:
                raise SchemaError(
                    "out_of_range", f"measurements[{i}]: {obs.label} names a quadrotor outside q0..q{n - 1}"
                )
        if message.u is not None:
            if message.u.shape != (n, 3):
                raise SchemaError("wrong_dimension", f"u: expected {n} rows of [vx, vy, vz], got {message.u.shape[0]}")
            mean, cov = predict_adapted(model, mean, cov, np.asarray(message.u, dtype=float).reshape(-1), adaptation)
        for obs in message.measurements:
            z = np.asarray(obs.z, dtype=float)
            mean, cov = update_adapted(model, mean, cov, by_label[obs.label], z, adaptation)
        if np.all(np.isfinite(mean)) and np.all(np.isfinite(cov)):
            mean, cov = bound_to_workspace(
                mean, cov, model.layout.target, Workspace.from_bounds(scenario.tracking.workspace)
            )
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))) or np.max(np.abs(cov)) > MAX_ABS_COV:
            raise SchemaError(
                "not_finite",
                "measurements: fusing them made the belief non-finite (check z and u); the belief is unchanged",
            )
        self.model, self.scenario, self.model_key = model, scenario, key
        self.mean, self.cov, self.t = mean, cov, message.t
        self.adaptation, self.resume_log_scale = adaptation, 0.0
        self.fused += 1
        return self.belief()

    def belief(self) -> PlanRequest:
        n = self.model.layout.n_quads
        quads = self.mean[: 3 * n].reshape(n, 3).copy()
        return PlanRequest(self.t, quads, self.mean[3 * n :].copy(), self.cov.copy())


__all__ = [
    "MeasurementMessage",
    "Observation",
    "TeamEstimator",
    "decode_measurements",
    "default_belief",
    "measurement_message",
    "check_covariance",
]
