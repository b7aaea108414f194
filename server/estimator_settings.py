"""The estimation service's settings (``occtrack serve estimator`` options), counters and team files."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

from server.keys import DEFAULT_PREFIX, is_prefix, is_team_name
from server.schema import DEFAULT_MAX_PAYLOAD_BYTES
from server.service_base import ErrorCounts

#: The filters an instance can run (``occtrack.pfuclt.runner.PF_METHODS``).
EstimatorMethod = Literal["pfuclt", "naive"]


@dataclass(frozen=True)
class EstimatorSettings:
    prefix: str = DEFAULT_PREFIX
    team: str = "team1"
    robot: int = 1  # id of the robot this instance runs on (in meta.robots)
    particles: int = 250
    method: EstimatorMethod = "pfuclt"
    seed: int = 0
    t0: float = 0.0  # s, time of the priors
    latency_s: float = 0.5  # wall s of silence after which a robot is not waited for
    join_after_s: float = 1.0  # data s after t0: a first iteration later than this joins a running stream
    join_wait_s: float = 1.0  # wall s a joining instance waits for another instance's estimate
    # Catching up: once an iteration has waited catch_up_s wall s, the ready iterations within
    # merge_s data s after it run as one (every odometry row, each robot's newest observations);
    # None: never (every time stamp its own iteration, the exact replay of a dataset).
    catch_up_s: float | None = 0.25
    merge_s: float = 0.1
    max_pending: int = 5000  # messages waiting for their iteration; beyond, the oldest iteration runs
    max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES
    state_path: Path | None = None  # SQLite file of the particle set (server.estimator_state); None: none kept
    filter_options: dict = field(default_factory=dict)  # extra FilterSettings fields
    record: Path | None = None  # MCAP file of what the instance received and sent (server.recording); None: off
    overwrite_record: bool = False  # replace an existing record file

    def __post_init__(self) -> None:
        from occtrack.errors import InputError

        if not is_prefix(self.prefix):
            raise InputError(f"--prefix: {self.prefix!r} must be key chunks separated by '/'")
        if not is_team_name(self.team):
            raise InputError(f"--team: {self.team!r} must be letters, digits, '_', '.', '-'")
        if self.method not in get_args(EstimatorMethod):
            raise InputError(f"--method: {self.method!r} is not pfuclt or naive")
        if not self.latency_s > 0:
            raise InputError(f"--latency: must be > 0 s, got {self.latency_s}")
        if self.particles < 1:
            raise InputError(f"--particles: must be >= 1, got {self.particles}")
        if self.catch_up_s is not None and not self.catch_up_s > 0:
            raise InputError(f"catch_up_s: must be > 0 s or None, got {self.catch_up_s}")
        if not self.merge_s >= 0:
            raise InputError(f"merge_s: must be >= 0 s, got {self.merge_s}")
        if self.max_pending < 1:
            raise InputError(f"max_pending: must be >= 1, got {self.max_pending}")


@dataclass
class EstimatorStats(ErrorCounts):
    """Counters, read by tests and printed at shutdown (``errors``: by code)."""

    messages: int = 0
    iterations: int = 0
    late: int = 0
    merged: int = 0  # iterations merged into a later one while catching up
    forced: int = 0  # iterations run early because max_pending messages were waiting
    refused: int = 0  # messages refused (busy) because the worker was far behind
    joined_from: int | None = None  # the teammate whose estimate started a late-joining instance
    resumed_at: float | None = None  # time of the stored particle set a restarted instance started from
    joined_skipped: int = 0  # time stamps a joining instance dropped, already in that estimate
    last_late: tuple | None = None  # (kind, robot, t, newest processed t) of the newest late message


def load_team(meta_path: Path, map_path: Path):
    """``(DatasetMeta, {landmark id: (x, y)})`` from ``meta.json`` and ``landmarks.csv``.

    The object keys of ``meta.json`` may be left out, as for a localisation-only dataset: they
    then take the dataset reader's defaults (the object anywhere in the field, its documented
    acceleration std), and object observations that do arrive are fused with those priors."""
    from occtrack.pfuclt.dataset import read_meta, read_table

    meta = read_meta(Path(meta_path), with_object=False)
    table = read_table(Path(map_path), "landmarks.csv")
    landmarks = {int(i): (float(x), float(y)) for i, x, y in zip(table["id"], table["x"], table["y"], strict=True)}
    return meta, landmarks
