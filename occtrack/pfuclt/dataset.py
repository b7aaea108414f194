"""The PF-UCLT dataset folder: its CSV files' reader, writer and validation (``meta.json``:
:mod:`occtrack.pfuclt.dataset_meta`).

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occtrack.errors import InputError
from occtrack.pfuclt.dataset_meta import OBJECT_META_KEYS, DatasetMeta, _locate, meta_to_json, read_meta  # noqa: F401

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
