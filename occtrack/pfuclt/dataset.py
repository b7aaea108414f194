"""The PF-UCLT dataset folder: reader, writer and validation.

Over 400 lines: the format's schemas, reader, writer and validation are one job, and the
validation, which names the file, line and column of every problem, is most of it.

A dataset is a folder (issue 4, "Dataset format"):

- ``meta.json``: ``robots``, ``field``, ``odometry_noise``, ``initial_poses``,
  ``initial_pose_std``, ``initial_target``, ``initial_target_std``, ``target_accel_std``, the
  optional ``target_vertical_accel_std`` (other keys are kept verbatim in
  :attr:`DatasetMeta.extra`).
- ``landmarks.csv`` (``id,x,y``), ``odometry.csv`` (``t,robot,dx,dy,dtheta``),
  ``landmark_obs.csv`` (``t,robot,landmark,x,y,var_x,var_y,cov_xy``), and the optional
  ``target_obs.csv`` (``t,robot,x,y,z,var_x,var_y,var_z``; absent: localisation only, and the
  object keys of meta.json become optional), ``truth_robots.csv`` (``t,robot,x,y,theta``) and
  ``truth_target.csv`` (``t,x,y,z``).

Units are SI (m, s, rad). Readers reject malformed files with an
:class:`~occtrack.errors.InputError` naming the file, the line, the column and the problem, and
put the rows of each time stamp in a canonical order (:func:`canonical_order`), so that results
do not depend on how a writer ordered the rows within one ``t``.

In Python the tracked body is the *object* everywhere; the files and keys keep their names
(``target_obs.csv`` is :attr:`Dataset.object_obs`, ``initial_target`` is
:attr:`DatasetMeta.initial_object`, ...), mapped in :func:`read_meta`, :func:`meta_to_json` and
:func:`read_dataset`.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from occtrack.errors import InputError

#: Columns of each CSV file, in order, with ``True`` for integer columns.
SCHEMAS: dict[str, tuple[tuple[str, bool], ...]] = {
    "landmarks.csv": (("id", True), ("x", False), ("y", False)),
    "odometry.csv": (("t", False), ("robot", True), ("dx", False), ("dy", False), ("dtheta", False)),
    "landmark_obs.csv": (
        ("t", False),
        ("robot", True),
        ("landmark", True),
        ("x", False),
        ("y", False),
        ("var_x", False),
        ("var_y", False),
        ("cov_xy", False),
    ),
    "target_obs.csv": (
        ("t", False),
        ("robot", True),
        ("x", False),
        ("y", False),
        ("z", False),
        ("var_x", False),
        ("var_y", False),
        ("var_z", False),
    ),
    "truth_robots.csv": (("t", False), ("robot", True), ("x", False), ("y", False), ("theta", False)),
    "truth_target.csv": (("t", False), ("x", False), ("y", False), ("z", False)),
}
OPTIONAL_FILES = ("target_obs.csv", "truth_robots.csv", "truth_target.csv")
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


@dataclass(frozen=True)
class Table:
    """One CSV file as columns of numpy arrays (float64, integer columns as int64)."""

    name: str
    data: dict[str, np.ndarray]

    def __getitem__(self, column: str) -> np.ndarray:
        return self.data[column]

    def __len__(self) -> int:
        return len(next(iter(self.data.values())))

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self.data)

    def select(self, mask: np.ndarray) -> Table:
        """Rows where ``mask`` is true (or rows at the given indices)."""
        return Table(self.name, {k: v[mask] for k, v in self.data.items()})

    @staticmethod
    def from_columns(name: str, **columns) -> Table:
        """Build a table from named columns, in the schema's order and dtypes."""
        schema = SCHEMAS[name]
        missing = [c for c, _ in schema if c not in columns]
        if missing:
            raise ValueError(f"{name}: missing columns {missing}")
        data = {c: np.asarray(columns[c], dtype=np.int64 if is_int else np.float64) for c, is_int in schema}
        return Table(name, data)


@dataclass(frozen=True)
class Dataset:
    """A whole dataset folder in memory."""

    meta: DatasetMeta
    landmarks: Table
    odometry: Table
    landmark_obs: Table
    object_obs: Table
    """``target_obs.csv``."""
    truth_robots: Table | None = None
    truth_object: Table | None = None
    """``truth_target.csv``."""

    def landmark_xy(self) -> dict[int, tuple[float, float]]:
        """Landmark id -> map position (x, y), m, world frame."""
        return {
            int(i): (float(x), float(y))
            for i, x, y in zip(self.landmarks["id"], self.landmarks["x"], self.landmarks["y"], strict=True)
        }


# ----------------------------------------------------------------------------- meta.json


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


# ----------------------------------------------------------------------------- CSV files


def _cell_error(path: Path, line: int, col: int, name: str, problem: str) -> InputError:
    return InputError(f"{path}: line {line}, column {col} ({name}): {problem}")


def _parse_rows(path: Path, body: list[str], names: list[str]) -> np.ndarray:
    """Parse the data lines into a float array; on failure, find and name the first bad cell."""
    if not body:
        return np.zeros((0, len(names)))
    try:
        # Fast path: numpy's C parser. It cannot say which cell is wrong in our words,
        # so on failure the slow loop below finds the first bad cell.
        arr = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", dtype=np.float64, ndmin=2, comments=None)
        if arr.shape == (len(body), len(names)):
            return arr
    except ValueError:
        pass
    for i, line in enumerate(body):
        cells = line.split(",")
        if len(cells) != len(names):
            col = min(len(cells), len(names)) + (len(cells) < len(names))
            name = names[col - 1] if col <= len(names) else "?"
            raise _cell_error(path, i + 2, col, name, f"expected {len(names)} values, found {len(cells)}")
        for j, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                problem = "empty value" if not cell.strip() else f"'{cell.strip()}' is not a number"
                raise _cell_error(path, i + 2, j + 1, names[j], problem) from None
    raise InputError(f"{path}: could not be parsed")  # pragma: no cover - loadtxt and the loop agree


def _first_bad(path: Path, bad: np.ndarray, names: list[str], problem: str, column: str | None = None) -> None:
    """Raise for the first true cell of ``bad`` (rows x columns, or rows for ``column``)."""
    if not bad.any():
        return
    if column is not None:
        row, col = int(np.argmax(bad)), names.index(column)
    else:
        flat = int(np.argmax(bad.ravel()))
        row, col = divmod(flat, bad.shape[1])
    raise _cell_error(path, row + 2, col + 1, names[col], problem)


def read_table(path: Path, name: str) -> Table:
    """Read one CSV file of the dataset and check its syntax and per-cell values."""
    schema = SCHEMAS[name]
    names = [c for c, _ in schema]
    if not path.is_file():
        raise InputError(f"{path}: required file is missing")
    lines = path.read_text(encoding="utf-8-sig").splitlines()
    while lines and not lines[-1].strip():
        lines.pop()  # trailing blank lines are harmless
    if not lines:
        raise InputError(f"{path}: line 1, column 1: empty file, expected the header {','.join(names)}")
    header = [h.strip() for h in lines[0].split(",")]
    for j, expected in enumerate(names):
        found = header[j] if j < len(header) else None
        if found != expected:
            raise _cell_error(
                path,
                1,
                j + 1,
                expected,
                f"header should be '{expected}', found {found!r} (expected header: {','.join(names)})",
            )
    if len(header) > len(names):
        raise _cell_error(
            path, 1, len(names) + 1, header[len(names)], f"unexpected extra column (expected header: {','.join(names)})"
        )
    body = lines[1:]
    for i, line in enumerate(body):
        if not line.strip():
            raise InputError(f"{path}: line {i + 2}, column 1: empty line")
    arr = _parse_rows(path, body, names)
    _first_bad(path, ~np.isfinite(arr), names, "value is not finite")
    int_cols = [j for j, (_, is_int) in enumerate(schema) if is_int]
    if int_cols:
        bad = np.zeros_like(arr, dtype=bool)
        bad[:, int_cols] = arr[:, int_cols] != np.round(arr[:, int_cols])
        _first_bad(path, bad, names, "expected an integer")
    data = {c: (arr[:, j].astype(np.int64) if is_int else arr[:, j].copy()) for j, (c, is_int) in enumerate(schema)}
    table = Table(name, data)
    _check_values(path, table, names)
    return table


def _check_values(path: Path, table: Table, names: list[str]) -> None:
    """Checks that need a whole column: time order, positive variances."""
    if "t" in table.data and len(table):
        t = table["t"]
        _first_bad(path, t < 0, names, "time must be non-negative", column="t")
        decreasing = np.zeros(len(t), dtype=bool)
        decreasing[1:] = np.diff(t) < 0
        _first_bad(path, decreasing, names, "time decreases: rows must be sorted by t", column="t")
    for var in ("var_x", "var_y", "var_z"):
        if var in table.data:
            _first_bad(path, table[var] <= 0, names, "variance must be positive", column=var)
    if "cov_xy" in table.data:
        bad = table["cov_xy"] ** 2 >= table["var_x"] * table["var_y"]
        _first_bad(path, bad, names, "covariance is not positive definite (cov_xy^2 >= var_x*var_y)", column="cov_xy")


def _check_ids(path: Path, table: Table, column: str, known, what: str, where: str) -> None:
    names = list(table.columns)
    bad = ~np.isin(table[column], np.asarray(sorted(known), dtype=np.int64))
    if bad.any():
        row = int(np.argmax(bad))
        raise _cell_error(
            path, row + 2, names.index(column) + 1, column, f"unknown {what} {int(table[column][row])} ({where})"
        )


def canonical_order(table: Table) -> Table:
    """``table`` with its rows sorted by ``t``, then by every other column in the schema's order
    (robot, landmark, values): a stable order of the rows within one time stamp, whatever the writer's."""
    if "t" not in table.data or len(table) < 2:
        return table
    # np.lexsort sorts by its last key first; ``t`` is the first column of every schema that has it.
    order = np.lexsort([table[c] for c in reversed(table.columns)])
    if np.array_equal(order, np.arange(len(order))):
        return table
    return table.select(order)


def empty_table(name: str) -> Table:
    """A table of ``name`` with no rows."""
    return Table.from_columns(name, **{c: [] for c, _ in SCHEMAS[name]})


def _check_robots_have_data(folder: Path, meta: DatasetMeta, tables: dict[str, Table | None]) -> None:
    """Every robot of meta.json has odometry or observations: a robot without any would be carried
    through the filter as a pure prior, which is always a mistake in the dataset."""
    seen: set[int] = set()
    for name in ("odometry.csv", "landmark_obs.csv", "target_obs.csv"):
        if tables[name] is not None:
            seen.update(int(r) for r in np.unique(tables[name]["robot"]))
    idle = [r for r in meta.robots if r not in seen]
    if idle:
        path = folder / "meta.json"
        line, col = _locate(path.read_text(encoding="utf-8"), "robots")
        raise InputError(
            f"{path}: line {line}, column {col} (key 'robots'): robot {idle[0]} has no rows in odometry.csv, "
            "landmark_obs.csv or target_obs.csv; remove it from robots or add its data"
        )


def read_dataset(folder: str | Path) -> Dataset:
    """Read a dataset folder: missing optional truth files give ``None``, a missing
    ``target_obs.csv`` an empty table (localisation only); rows in :func:`canonical_order`."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: dataset folder does not exist")
    with_object = (folder / "target_obs.csv").exists()
    meta = read_meta(folder / "meta.json", with_object=with_object)
    tables: dict[str, Table | None] = {}
    for name in SCHEMAS:
        path = folder / name
        if name in OPTIONAL_FILES and not path.exists():
            tables[name] = None
            continue
        tables[name] = read_table(path, name)
    landmarks = tables["landmarks.csv"]
    ids = landmarks["id"]
    dup = np.zeros(len(ids), dtype=bool)
    if len(ids):
        _, first = np.unique(ids, return_index=True)
        dup[:] = True
        dup[first] = False
    _first_bad(folder / "landmarks.csv", dup, list(landmarks.columns), "duplicate landmark id", column="id")
    for name, table in tables.items():
        if table is not None and "robot" in table.data:
            _check_ids(folder / name, table, "robot", meta.robots, "robot id", "not in meta.json robots")
    _check_ids(
        folder / "landmark_obs.csv",
        tables["landmark_obs.csv"],
        "landmark",
        set(ids.tolist()),
        "landmark id",
        "not in landmarks.csv",
    )
    _check_robots_have_data(folder, meta, tables)
    ordered = {name: None if table is None else canonical_order(table) for name, table in tables.items()}
    return Dataset(
        meta=meta,
        landmarks=landmarks,
        odometry=ordered["odometry.csv"],
        landmark_obs=ordered["landmark_obs.csv"],
        object_obs=ordered["target_obs.csv"] if with_object else empty_table("target_obs.csv"),
        truth_robots=ordered["truth_robots.csv"],
        truth_object=ordered["truth_target.csv"],
    )


def write_table(path: Path, table: Table) -> None:
    schema = SCHEMAS[table.name]
    fmt = ["%d" if is_int else "%.10g" for _, is_int in schema]
    cols = [table[c] for c, _ in schema]
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(c for c, _ in schema) + "\n")
        if len(table):
            # savetxt with one format per column keeps integer ids as integers.
            np.savetxt(fh, np.column_stack(cols).astype(np.float64), fmt=fmt, delimiter=",")


def write_dataset(dataset: Dataset, folder: str | Path) -> Path:
    """Write a dataset folder (creating it); truth files only when present."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "meta.json").write_text(json.dumps(meta_to_json(dataset.meta), indent=2) + "\n", encoding="utf-8")
    for table in (
        dataset.landmarks,
        dataset.odometry,
        dataset.landmark_obs,
        dataset.object_obs,
        dataset.truth_robots,
        dataset.truth_object,
    ):
        if table is not None:
            write_table(folder / table.name, table)
    return folder
