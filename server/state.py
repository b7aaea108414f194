"""``occtrack serve planner --state PATH``: team state that survives a restart or a failover.

An SQLite database (standard library, WAL journal, so that the worker processes of
``--workers`` and the instances of one machine can share it) with one row per team: its newest
plan reply (``cmd``), and in measurement mode also its newest belief (the ``estimate``
message, belief schema) and the options of the newest message (``method``, ``horizon``,
``scenario``). The worker writes the rows that changed every ``interval_s`` (default 0.5 s)
and on shutdown or handover. An instance that opens a team (after a restart, or taking it
over) and finds a row resumes from it: a measurement-mode team from the stored belief instead
of the default one (the next message needs no ``init``), and every team's planner from the
stored plan as its warm start. A ``release`` deletes the team's row.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import threading
import time
from pathlib import Path

log = logging.getLogger(__name__)

SCHEMA = """CREATE TABLE IF NOT EXISTS teams (
    prefix TEXT NOT NULL, team TEXT NOT NULL, state TEXT NOT NULL, updated REAL NOT NULL,
    PRIMARY KEY (prefix, team))"""


class StateStore:
    """The rows of one prefix; safe from any thread (one connection behind a lock)."""

    def __init__(self, path: Path, prefix: str, interval_s: float = 0.5) -> None:
        self.path, self.prefix, self.interval_s = Path(path), prefix, interval_s
        try:
            self._db = sqlite3.connect(str(self.path), timeout=10.0, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute(SCHEMA)
        except sqlite3.Error as exc:
            from occtrack.errors import InputError

            raise InputError(f"--state: {self.path} is not a usable SQLite database ({exc})") from None
        self._lock = threading.Lock()
        self._dirty: dict[str, dict] = {}
        self._last_flush = time.monotonic()
        self.writes = 0  # rows written

    def load(self, team: str) -> dict | None:
        """The stored state of ``team`` (``{"belief": bytes | None, "options": {...}, "plan": bytes | None}``)."""
        with self._lock:
            return self._load(team)

    def _load(self, team: str) -> dict | None:
        if team in self._dirty:
            state = self._dirty[team]
            return {**state, "belief": _encoded(state["belief"]), "plan": _encoded(state["plan"])}
        row = self._db.execute("SELECT state FROM teams WHERE prefix = ? AND team = ?", (self.prefix, team)).fetchone()
        if row is None:
            return None
        try:
            state = json.loads(row[0])
            return {
                "belief": state["belief"].encode() if state.get("belief") else None,
                "options": dict(state.get("options") or {}),
                "plan": state["plan"].encode() if state.get("plan") else None,
            }
        except (ValueError, TypeError, AttributeError, KeyError) as exc:  # not a row this module wrote
            log.warning("team %s: its stored state is not readable and is ignored (%s)", team, exc)
            return None

    def note(self, team: str, belief=None, options: dict | None = None, plan=None):
        """Record a change of ``team`` (written at the next :meth:`flush`). ``belief`` and ``plan``
        are bytes or messages with ``encode()``, encoded only when written or read: a team that
        plans at 10 Hz is encoded twice a second, not at every plan."""
        with self._lock:
            state = self._dirty.get(team) or self._load(team) or {"belief": None, "options": {}, "plan": None}
            if belief is not None:
                state["belief"] = belief
            if options is not None:
                state["options"] = options
            if plan is not None:
                state["plan"] = plan
            self._dirty[team] = state

    def flush(self, force: bool = False) -> None:
        """Write the changed rows if ``interval_s`` has passed since the last write (or ``force``)."""
        now = time.monotonic()
        with self._lock:
            if not self._dirty or (not force and now - self._last_flush < self.interval_s):
                return
            rows = []
            for team, state in self._dirty.items():
                if state["belief"] is None and state["plan"] is None:
                    continue
                text = {
                    "version": 1,
                    "belief": _encoded(state["belief"]).decode() if state["belief"] else None,
                    "options": state["options"],
                    "plan": _encoded(state["plan"]).decode() if state["plan"] else None,
                }
                rows.append((self.prefix, team, json.dumps(text), time.time()))
            self._dirty.clear()
            self._last_flush = now
            self._db.execute("BEGIN")
            self._db.executemany("INSERT OR REPLACE INTO teams VALUES (?, ?, ?, ?)", rows)
            self._db.execute("COMMIT")
            self.writes += len(rows)

    def forget(self, team: str) -> None:
        with self._lock:
            self._dirty.pop(team, None)
            self._db.execute("DELETE FROM teams WHERE prefix = ? AND team = ?", (self.prefix, team))

    def close(self) -> None:
        self.flush(force=True)
        with self._lock:
            self._db.close()


def _encoded(message) -> bytes | None:
    """``message`` as bytes: itself, or its ``encode()``."""
    return message if message is None or isinstance(message, bytes) else message.encode()


def resume_warm_start(store: StateStore, team_name: str, planner, request) -> bool:
    """Warm-start a team's first plan on this instance from its stored plan: True when done
    (the plan has the planner's shape and is at most a horizon older than ``request``)."""
    from server.schema import PlanReply, SchemaError

    resume_from = getattr(planner, "resume_from", None)
    stored = store.load(team_name)
    if resume_from is None or stored is None or stored["plan"] is None:
        return False
    try:
        previous = PlanReply.from_object(json.loads(stored["plan"]))
        scenario = request.build_scenario()
        age = request.t - previous.t
        if not 0 < age <= scenario.planner.horizon * scenario.dt + 1e-9:
            return False
        resume_from(previous.plan)
    except (ValueError, SchemaError) as exc:  # another shape or settings: plan from scratch
        log.info("team %s: the stored plan is not used (%s)", team_name, exc)
        return False
    except Exception as exc:  # a row written by something else: never keeps a team from planning
        log.warning("team %s: the stored plan is not readable (%s: %s)", team_name, type(exc).__name__, exc)
        return False
    log.info("team %s resumes its planner from the stored plan of t = %g", team_name, previous.t)
    return True
