"""The planning service's settings (``occtrack serve planner`` options) and its counters."""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from pathlib import Path

from server.keys import DEFAULT_PREFIX, is_prefix
from server.schema import DEFAULT_MAX_PAYLOAD_BYTES
from server.service_base import ErrorCounts


@dataclass(frozen=True)
class ServiceSettings:
    """Behaviour of the planning service (times in s, sizes in bytes)."""

    prefix: str = DEFAULT_PREFIX
    idle_release_s: float = 300.0  # s without traffic before a team's planner and token go
    max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES  # bytes; larger requests get too_large
    max_teams: int = 64  # teams served at once; a new team beyond evicts an idle one, else gets busy
    evict_idle_s: float = 10.0  # s without traffic after which a team may be evicted for a new one
    max_queued_queries: int = 256  # queries waiting for the worker; beyond, busy
    max_queued_measurements: int = 1024  # measurement messages waiting per team; beyond, busy
    seed: int = 0  # seed of the random generator handed to each team's planner
    state_path: Path | None = None  # SQLite file of the teams' state (server.state); None: none kept
    state_interval_s: float = 0.5  # s between writes of the changed teams' state
    deadline_margin_ms: float = 2.0  # ms of a deadline kept for the reply (server.deadline)
    record: Path | None = None  # MCAP file of what each team received and sent (server.recording); None: off
    overwrite_record: bool = False  # replace an existing record file

    def __post_init__(self) -> None:
        from occtrack.errors import InputError

        if not is_prefix(self.prefix):
            raise InputError(
                f"--prefix: {self.prefix!r} must be key chunks of letters, digits, '_', '.', '-' separated by '/'"
            )
        if not self.idle_release_s > 0:
            raise InputError(f"--idle-release: must be > 0 s, got {self.idle_release_s}")
        if not self.state_interval_s > 0:
            raise InputError(f"state_interval_s: must be > 0 s, got {self.state_interval_s}")
        if not self.deadline_margin_ms >= 0:
            raise InputError(f"deadline_margin_ms: must be >= 0 ms, got {self.deadline_margin_ms}")
        if not self.evict_idle_s >= 0:
            raise InputError(f"--evict-idle: must be >= 0 s, got {self.evict_idle_s}")
        for name in ("max_payload_bytes", "max_teams", "max_queued_queries", "max_queued_measurements"):
            if getattr(self, name) < 1:
                raise InputError(f"{name}: must be >= 1, got {getattr(self, name)}")


@dataclass
class ServiceStats(ErrorCounts):
    """Counters, read by tests and printed at shutdown (``errors``: by code)."""

    queries: int = 0
    replies: int = 0
    beliefs: int = 0
    beliefs_dropped: int = 0
    cmds: int = 0
    teams_released: int = 0
    teams_evicted: int = 0  # released to make room for a new team (also counted in teams_released)
    releases: int = 0  # release messages and queries received
    not_owned: int = 0  # messages and queries left to the instance owning their team (sharding)
    teams_resumed: int = 0  # teams opened from their stored belief (--state)
    warm_starts_resumed: int = 0  # team planners started from their stored plan (--state)
    teams_handed_over: int = 0  # served teams released because another instance owns them now
    deadline_replies: int = 0  # deadline_exceeded answered by the watch at a query's deadline
    late_plans_dropped: int = 0  # queries answered by the watch, then skipped or their plan dropped
    #: (outcome, ms) of the newest answers to queries with a deadline: the answer's sending time
    #: minus the deadline (arrival + deadline_ms; negative: in time); outcome "ok" or the error code.
    lateness_ms: collections.deque = field(default_factory=lambda: collections.deque(maxlen=100_000))
    measurements: int = 0  # measurement messages received
    measurements_fused: int = 0
    estimates: int = 0
