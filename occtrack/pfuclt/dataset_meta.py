"""``meta.json`` of a PF-UCLT dataset folder: :class:`DatasetMeta`, its reader (every problem
named with the line and column of its key) and its JSON form (docs/pfuclt.md, "Dataset format").

The keys keep the files' names (``initial_target``, ``target_accel_std``, ...); in Python the
tracked body is the *object* (:attr:`DatasetMeta.initial_object`, ...), mapped in
:func:`read_meta` and :func:`meta_to_json`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from occtrack.errors import InputError

#: meta.json keys of the object, optional when there is no ``target_obs.csv`` (localisation only).
OBJECT_META_KEYS = ("initial_target", "initial_target_std", "target_accel_std")
#: Their values when absent: the object starts at the field's centre on the ground, with a prior
#: std of half the field (m) and 1 m in height; its horizontal acceleration std is 2 m/s^2.
OBJECT_STD_Z = 1.0
OBJECT_ACCEL_STD = 2.0
#: Optional meta.json keys with their meaning when absent (docs/pfuclt.md, "Dataset format").
OPTIONAL_META_KEYS = ("target_vertical_accel_std",)
META_KEYS = (
    "robots",
    "field",
    "odometry_noise",
    "initial_poses",
    "initial_pose_std",
    "initial_target",
    "initial_target_std",
    "target_accel_std",
)


@dataclass(frozen=True)
class DatasetMeta:
    """Contents of ``meta.json``."""

    robots: tuple[int, ...]
    """Robot ids, in the order used for particle arrays (robot index n <-> robot id ``robots[n]``)."""
    field: tuple[float, float, float, float]
    """Field bounds [xmin, xmax, ymin, ymax] in m, world frame."""
    odometry_noise: dict[int, tuple[float, float, float, float]]
    """Per robot id: (a1, a2, a3, a4) of Probabilistic Robotics Table 5.6, variance form."""
    initial_poses: dict[int, tuple[float, float, float]]
    """Per robot id: prior mean pose [x m, y m, theta rad]."""
    initial_pose_std: tuple[float, float, float]
    """Prior standard deviations [sx m, sy m, stheta rad] of every robot pose."""
    initial_object: tuple[float, float, float]
    """``initial_target``: prior mean object position [x, y, z] in m (z: height above the ground)."""
    initial_object_std: tuple[float, float, float]
    """``initial_target_std``: prior standard deviations of the object position, m."""
    object_accel_std: float
    """``target_accel_std``: std of the object's horizontal white acceleration, m/s^2 (the
    constant-velocity model; the random-acceleration model takes it for every axis)."""
    object_vertical_accel_std: float | None = None
    """``target_vertical_accel_std`` (optional): std of its vertical acceleration, m/s^2;
    ``None`` (absent) means 20 (:data:`occtrack.pfuclt.object_motion.VERTICAL_ACCEL_STD`)."""
    extra: dict = field(default_factory=dict, compare=False)
    """Other keys of meta.json, kept verbatim (e.g. the generator's settings)."""


def _locate(text: str, key: str) -> tuple[int, int]:
    """Line and column (1-based) of the first ``"key"`` in a JSON text, for error messages."""
    pos = text.find(f'"{key}"')
    if pos < 0:
        return 1, 1
    line = text.count("\n", 0, pos) + 1
    col = pos - (text.rfind("\n", 0, pos) + 1) + 1
    return line, col


def _meta_error(path: Path, text: str, key: str, problem: str) -> InputError:
    line, col = _locate(text, key)
    return InputError(f"{path}: line {line}, column {col} (key '{key}'): {problem}")


def _number_list(value, length: int, *, positive: bool = False, nonneg: bool = False) -> tuple[float, ...] | str:
    """Validate a list of ``length`` finite numbers; return the tuple or a problem string."""
    if not isinstance(value, list) or len(value) != length:
        return f"expected a list of {length} numbers, found {json.dumps(value)}"
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return f"expected finite numbers, found {json.dumps(v)}"
        if positive and v <= 0:
            return f"expected positive numbers, found {v}"
        if nonneg and v < 0:
            return f"expected non-negative numbers, found {v}"
        out.append(float(v))
    return tuple(out)


def _per_robot(path, text, raw, key, robots, length, **checks) -> dict[int, tuple[float, ...]]:
    value = raw[key]
    if not isinstance(value, dict):
        raise _meta_error(path, text, key, "expected an object keyed by robot id")
    out = {}
    for rid in robots:
        if str(rid) not in value:
            raise _meta_error(path, text, key, f"no entry for robot {rid}")
        got = _number_list(value[str(rid)], length, **checks)
        if isinstance(got, str):
            raise _meta_error(path, text, key, f"robot {rid}: {got}")
        out[rid] = got
    unknown = sorted(set(value) - {str(r) for r in robots})
    if unknown:
        raise _meta_error(path, text, key, f"entries for unknown robot ids {unknown}")
    return out


def read_meta(path: Path, with_object: bool = True) -> DatasetMeta:
    """Read and validate ``meta.json``; without ``with_object`` (no ``target_obs.csv``) the
    :data:`OBJECT_META_KEYS` may be absent and take their defaults."""
    if not path.is_file():
        raise InputError(f"{path}: required file is missing")
    text = path.read_text(encoding="utf-8")
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: line {exc.lineno}, column {exc.colno}: invalid JSON: {exc.msg}") from None
    if not isinstance(raw, dict):
        raise InputError(f"{path}: line 1, column 1: expected a JSON object")
    for key in META_KEYS:
        if key not in raw and (with_object or key not in OBJECT_META_KEYS):
            raise InputError(f"{path} (key '{key}'): required key is missing")
    robots = raw["robots"]
    if (
        not isinstance(robots, list)
        or not robots
        or any(isinstance(r, bool) or not isinstance(r, int) for r in robots)
        or len(set(robots)) != len(robots)
    ):
        raise _meta_error(
            path, text, "robots", f"expected a non-empty list of distinct integer ids, found {json.dumps(robots)}"
        )
    robots = tuple(int(r) for r in robots)
    fld = _number_list(raw["field"], 4)
    if isinstance(fld, str) or not (fld[0] < fld[1] and fld[2] < fld[3]):
        raise _meta_error(path, text, "field", fld if isinstance(fld, str) else "expected xmin < xmax and ymin < ymax")
    if not with_object:
        raw = {**_object_defaults(fld), **raw}
    checked = {}
    for key, length, checks in (
        ("initial_pose_std", 3, {"nonneg": True}),
        ("initial_target", 3, {}),
        ("initial_target_std", 3, {"nonneg": True}),
    ):
        got = _number_list(raw[key], length, **checks)
        if isinstance(got, str):
            raise _meta_error(path, text, key, got)
        checked[key] = got
    accel = raw["target_accel_std"]
    if isinstance(accel, bool) or not isinstance(accel, (int, float)) or not math.isfinite(accel) or accel < 0:
        raise _meta_error(path, text, "target_accel_std", f"expected a non-negative number, found {json.dumps(accel)}")
    vertical = raw.get("target_vertical_accel_std")
    if vertical is not None and (
        isinstance(vertical, bool)
        or not isinstance(vertical, (int, float))
        or not math.isfinite(vertical)
        or vertical < 0
    ):
        raise _meta_error(
            path, text, "target_vertical_accel_std", f"expected a non-negative number, found {json.dumps(vertical)}"
        )
    return DatasetMeta(
        robots=robots,
        field=fld,
        odometry_noise=_per_robot(path, text, raw, "odometry_noise", robots, 4, nonneg=True),
        initial_poses=_per_robot(path, text, raw, "initial_poses", robots, 3),
        initial_pose_std=checked["initial_pose_std"],
        initial_object=checked["initial_target"],
        initial_object_std=checked["initial_target_std"],
        object_accel_std=float(accel),
        object_vertical_accel_std=None if vertical is None else float(vertical),
        extra={k: v for k, v in raw.items() if k not in META_KEYS + OPTIONAL_META_KEYS},
    )


def _object_defaults(fld: tuple[float, ...]) -> dict:
    """meta.json's object keys for a localisation-only dataset (see :data:`OBJECT_META_KEYS`)."""
    x0, x1, y0, y1 = fld
    return {
        "initial_target": [(x0 + x1) / 2, (y0 + y1) / 2, 0.0],
        "initial_target_std": [(x1 - x0) / 2, (y1 - y0) / 2, OBJECT_STD_Z],
        "target_accel_std": OBJECT_ACCEL_STD,
    }


def meta_to_json(meta: DatasetMeta) -> dict:
    out = {
        "robots": list(meta.robots),
        "field": list(meta.field),
        "odometry_noise": {str(r): list(meta.odometry_noise[r]) for r in meta.robots},
        "initial_poses": {str(r): list(meta.initial_poses[r]) for r in meta.robots},
        "initial_pose_std": list(meta.initial_pose_std),
        "initial_target": list(meta.initial_object),
        "initial_target_std": list(meta.initial_object_std),
        "target_accel_std": meta.object_accel_std,
    }
    if meta.object_vertical_accel_std is not None:
        out["target_vertical_accel_std"] = meta.object_vertical_accel_std
    out.update(meta.extra)
    return out
