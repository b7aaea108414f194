"""Messages of the estimation service (``occtrack serve estimator``), see ``docs/protocol.md``.

They mirror the PF-UCLT dataset format of ``docs/pfuclt.md``: one message is the rows one
robot has for one time stamp ``t`` (s from the start), in its own body frame.

* ``<prefix>/<team>/robot/<id>/odom``: ``{"version": 1, "t", "robot", "dx", "dy", "dtheta"}``,
  the pose increment since this robot's previous odometry (m, m, rad), body frame at that
  previous pose (a row of ``odometry.csv``);
* ``.../landmarks``: ``{"version": 1, "t", "robot", "observations": [{"landmark", "x", "y",
  "var_x", "var_y", "cov_xy"}, ...]}`` (rows of ``landmark_obs.csv``; m, m^2);
* ``.../target``: ``{"version": 1, "t", "robot", "x", "y", "z", "var_x", "var_y", "var_z"}``
  (a row of ``target_obs.csv``; z is the height above the ground);
* ``.../sync``: ``{"version": 1, "t", "robot"}``, optional: "this robot has sent everything
  up to ``t``" (lets the instance close iteration ``t`` without waiting, e.g. at the end of
  a stream or when a robot has nothing to say);
* every robot message may carry ``"seq"``: a counter the robot increments for each message
  on any of its keys (0 first). Zenoh keeps order per key, not across keys, so the instance
  uses it to know that everything a robot sent before a message has arrived;
* ``<prefix>/<team>/robot/<K>/estimate`` (published by robot K's instance):
  :class:`EstimateMessage`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.keys import RobotLeaf
from server.schema import (
    MAX_ABS_COV,
    MAX_ABS_STATE,
    SchemaError,
    _json_type,
    array,
    check_fields,
    number,
    parse_json_object,
)

MAX_ROBOT_ID = 2**31 - 1
MAX_OBSERVATIONS = 4096
#: The kinds of robot message, each on the key leaf of its name.
LEAVES = (RobotLeaf.ODOM, RobotLeaf.LANDMARKS, RobotLeaf.TARGET)
SYNC = RobotLeaf.SYNC


def _encode(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")


def _positive(value: Any, field: str) -> float:
    value = number(value, field, 0.0, MAX_ABS_COV)
    if value <= 0.0:
        raise SchemaError("out_of_range", f"{field}: a variance must be > 0, got {value!r}")
    return value


@dataclass(frozen=True, eq=False)
class RobotMessage:
    """One robot's rows for one time: ``kind`` is ``odom``, ``landmarks``, ``target`` or ``sync``.

    ``values``: odom (3,) ``dx, dy, dtheta``; target (6,) ``x, y, z, var_x, var_y, var_z``;
    landmarks (k, 5) ``x, y, var_x, var_y, cov_xy`` with ``landmarks_ids`` (k,)."""

    kind: RobotLeaf
    t: float
    robot: int
    values: np.ndarray
    landmark_ids: np.ndarray | None = None
    seq: int | None = None

    def to_object(self) -> dict[str, Any]:
        obj: dict[str, Any] = {"version": 1, "t": self.t, "robot": self.robot}
        if self.seq is not None:
            obj["seq"] = int(self.seq)
        v = np.asarray(self.values, dtype=float)
        if self.kind == SYNC:
            pass
        elif self.kind == RobotLeaf.ODOM:
            obj.update(dx=v[0], dy=v[1], dtheta=v[2])
        elif self.kind == RobotLeaf.TARGET:
            obj.update(zip(("x", "y", "z", "var_x", "var_y", "var_z"), v.tolist(), strict=True))
        else:
            obj["observations"] = [
                {"landmark": int(i), **dict(zip(("x", "y", "var_x", "var_y", "cov_xy"), row.tolist(), strict=True))}
                for i, row in zip(self.landmark_ids, v.reshape(-1, 5), strict=True)
            ]
        return {k: float(x) if isinstance(x, np.floating) else x for k, x in obj.items()}

    def encode(self) -> bytes:
        return _encode(self.to_object())


def decode_robot_message(kind: RobotLeaf, payload: bytes, max_bytes: int | None = None) -> RobotMessage:
    """Parse and validate an ``odom``, ``landmarks`` or ``target`` message."""
    obj = parse_json_object(payload, max_bytes)
    if kind == RobotLeaf.ODOM:
        check_fields(obj, ("t", "robot", "dx", "dy", "dtheta"), ("seq",))
    elif kind == RobotLeaf.TARGET:
        check_fields(obj, ("t", "robot", "x", "y", "z", "var_x", "var_y", "var_z"), ("seq",))
    elif kind == RobotLeaf.LANDMARKS:
        check_fields(obj, ("t", "robot", "observations"), ("seq",))
    elif kind == SYNC:
        check_fields(obj, ("t", "robot"), ("seq",))
    else:
        raise ValueError(kind)
    t = number(obj["t"], "t", 0.0, MAX_ABS_STATE)
    robot = number(obj["robot"], "robot", -MAX_ROBOT_ID, MAX_ROBOT_ID, integer=True)
    seq = None if obj.get("seq") is None else number(obj["seq"], "seq", 0, 2**63 - 1, integer=True)
    if kind == SYNC:
        return RobotMessage(kind, t, robot, np.zeros(0), seq=seq)
    if kind == RobotLeaf.ODOM:
        values = np.array([number(obj[k], k, -MAX_ABS_STATE, MAX_ABS_STATE) for k in ("dx", "dy", "dtheta")])
        return RobotMessage(kind, t, robot, values, seq=seq)
    if kind == RobotLeaf.TARGET:
        xyz = [number(obj[k], k, -MAX_ABS_STATE, MAX_ABS_STATE) for k in ("x", "y", "z")]
        var = [_positive(obj[k], k) for k in ("var_x", "var_y", "var_z")]
        return RobotMessage(kind, t, robot, np.array(xyz + var), seq=seq)
    rows = obj["observations"]
    if not isinstance(rows, list):
        raise SchemaError("wrong_type", f"observations: expected an array, got {_json_type(rows)}")
    if len(rows) > MAX_OBSERVATIONS:
        raise SchemaError("wrong_dimension", f"observations: at most {MAX_OBSERVATIONS}, got {len(rows)}")
    ids, values = [], []
    for i, row in enumerate(rows):
        where = f"observations[{i}]."
        if not isinstance(row, dict):
            raise SchemaError("wrong_type", f"observations[{i}]: expected an object, got {_json_type(row)}")
        check_fields(row, ("landmark", "x", "y", "var_x", "var_y", "cov_xy"), (), where=where)
        ids.append(number(row["landmark"], where + "landmark", -MAX_ROBOT_ID, MAX_ROBOT_ID, integer=True))
        vx, vy = _positive(row["var_x"], where + "var_x"), _positive(row["var_y"], where + "var_y")
        cxy = number(row["cov_xy"], where + "cov_xy", -MAX_ABS_COV, MAX_ABS_COV)
        if vx * vy - cxy * cxy <= 0.0:
            raise SchemaError("cov_not_psd", f"{where}cov_xy: the 2x2 covariance is not positive definite")
        values.append(
            [
                number(row["x"], where + "x", -MAX_ABS_STATE, MAX_ABS_STATE),
                number(row["y"], where + "y", -MAX_ABS_STATE, MAX_ABS_STATE),
                vx,
                vy,
                cxy,
            ]
        )
    return RobotMessage(
        kind, t, robot, np.array(values, dtype=float).reshape(-1, 5), np.array(ids, dtype=np.int64), seq
    )


@dataclass(frozen=True, eq=False)
class EstimateMessage:
    """What robot ``robot``'s PF-UCLT instance believes after the iteration at ``t`` (s).

    ``robot_ids`` (N,) and ``poses`` (N, 3) [x m, y m, theta rad], world frame, for every
    team member (``pose`` is the instance's own); ``target`` (3,) m and ``target_cov`` (3, 3)
    m^2 (the spread of the object sub-particles); ``updated``: observations were processed
    (a full Algorithm 1 iteration, else predict only); ``late``: messages that arrived after
    their iteration had run, so far (fused into the next one); ``heard`` (N,): the time of
    the newest message from each robot (``null`` if none yet)."""

    t: float
    robot: int
    robot_ids: tuple[int, ...]
    poses: np.ndarray
    target: np.ndarray
    target_cov: np.ndarray
    updated: bool
    late: int = 0
    heard: tuple[float | None, ...] = ()

    @property
    def pose(self) -> np.ndarray:
        return self.poses[self.robot_ids.index(self.robot)]

    def to_object(self) -> dict[str, Any]:
        return {
            "version": 1,
            "t": self.t,
            "robot": self.robot,
            "pose": self.pose.tolist(),
            "robots": [
                {"id": int(r), "pose": p.tolist(), "heard": h}
                for r, p, h in zip(self.robot_ids, self.poses, self.heard or [None] * len(self.robot_ids), strict=True)
            ],
            "target": self.target.tolist(),
            "target_cov": self.target_cov.tolist(),
            "updated": bool(self.updated),
            "late": int(self.late),
        }

    def encode(self) -> bytes:
        return _encode(self.to_object())


def decode_estimate(payload: bytes) -> EstimateMessage:
    obj = parse_json_object(payload)
    check_fields(obj, ("t", "robot", "pose", "robots", "target", "target_cov", "updated", "late"), ())
    t = number(obj["t"], "t")
    robot = number(obj["robot"], "robot", integer=True)
    if not isinstance(obj["robots"], list) or not obj["robots"]:
        raise SchemaError("wrong_type", "robots: expected a non-empty array")
    ids, poses, heard = [], [], []
    for i, item in enumerate(obj["robots"]):
        if not isinstance(item, dict):
            raise SchemaError("wrong_type", f"robots[{i}]: expected an object")
        check_fields(item, ("id", "pose", "heard"), (), where=f"robots[{i}].")
        ids.append(number(item["id"], f"robots[{i}].id", integer=True))
        poses.append(array(item["pose"], f"robots[{i}].pose", (3,), MAX_ABS_STATE))
        heard.append(None if item["heard"] is None else number(item["heard"], f"robots[{i}].heard"))
    if not isinstance(obj["updated"], bool):
        raise SchemaError("wrong_type", "updated: expected a boolean")
    return EstimateMessage(
        t,
        robot,
        tuple(ids),
        np.array(poses),
        array(obj["target"], "target", (3,), MAX_ABS_STATE),
        array(obj["target_cov"], "target_cov", (3, 3), MAX_ABS_COV),
        obj["updated"],
        number(obj["late"], "late", 0, None, integer=True),
        tuple(heard),
    )
