"""``occtrack serve estimator --state PATH``: an estimator's particle set across restarts.

The SQLite database (standard library, WAL journal) holds one row per prefix, team and robot:
the time of the last iteration run, the robot sub-particles (M, N, 3) and the object
sub-particles (M, 3), written every ``interval_s`` (default 1 s) and on shutdown. A restarted
instance whose team, robots and particle count match starts its filter at that time with those
particles (object velocities and learnt noise factors start afresh), and drops what it holds
for earlier times; with no usable row it starts as usual (``docs/protocol.md``).
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

import numpy as np

SCHEMA = """CREATE TABLE IF NOT EXISTS estimators (
    prefix TEXT NOT NULL, team TEXT NOT NULL, robot INTEGER NOT NULL, state TEXT NOT NULL, updated REAL NOT NULL,
    PRIMARY KEY (prefix, team, robot))"""


class EstimatorStateStore:
    """One instance's row; used by its worker thread only."""

    def __init__(self, path: Path, prefix: str, team: str, robot: int, interval_s: float = 1.0) -> None:
        self.key = (prefix, team, int(robot))
        self.interval_s = interval_s
        try:
            self._db = sqlite3.connect(str(path), timeout=10.0, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(SCHEMA)
        except sqlite3.Error as exc:
            from occtrack.errors import InputError

            raise InputError(f"--state: {path} is not a usable SQLite database ({exc})") from None
        self._last = -float("inf")
        self.writes = 0

    def load(self, robot_ids: tuple[int, ...], particles: int) -> dict | None:
        """``{"t", "robots" (M, N, 3), "object" (M, 3)}`` if stored for this team and size."""
        row = self._db.execute(
            "SELECT state FROM estimators WHERE prefix = ? AND team = ? AND robot = ?", self.key
        ).fetchone()
        if row is None:
            return None
        state = json.loads(row[0])
        robots, obj = np.asarray(state["robots"], dtype=float), np.asarray(state["object"], dtype=float)
        if tuple(state["robot_ids"]) != tuple(robot_ids) or robots.shape != (particles, len(robot_ids), 3):
            return None  # another team or particle count: start afresh
        if obj.shape != (particles, 3) or not (np.all(np.isfinite(robots)) and np.all(np.isfinite(obj))):
            return None
        return {"t": float(state["t"]), "robots": robots, "object": obj}

    def save(self, t: float, robot_ids, robots: np.ndarray, obj: np.ndarray, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        self._last = now
        state = {"version": 1, "t": t, "robot_ids": list(robot_ids), "robots": robots.tolist(), "object": obj.tolist()}
        self._db.execute(
            "INSERT OR REPLACE INTO estimators VALUES (?, ?, ?, ?, ?)", (*self.key, json.dumps(state), time.time())
        )
        self.writes += 1

    def close(self) -> None:
        self._db.close()
