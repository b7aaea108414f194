"""Communication and vision failures of paper Section VI-B (``--drop-comm``, ``--drop-vision``).

The rows are removed before the run, giving the dataset as the running robot receives it: a
communication failure removes all of a teammate's rows in the interval, a vision failure only
its observations (its odometry still arrives).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from occtrack.errors import InputError
from occtrack.pfuclt.choices import DropKind, parse_choice
from occtrack.pfuclt.dataset import Dataset

_NUM = r"(?:\d+(?:\.\d*)?|\.\d+)"
_DROP = re.compile(rf"^\s*(-?\d+)\s*:\s*({_NUM})\s*-\s*({_NUM}|end|inf)\s*$")


@dataclass(frozen=True)
class Drop:
    """Data of robot ``robot_id`` removed for ``t0 <= t <= t1`` s: all of it (comm) or its observations (vision)."""

    kind: DropKind
    robot_id: int
    """The dataset's robot id (the ROBOT of ``ROBOT:T0-T1``), not a robot index."""
    t0: float
    """Start of the failure, s."""
    t1: float
    """End of the failure, s (inf: until the end)."""

    def __post_init__(self):
        object.__setattr__(self, "kind", parse_choice(DropKind, self.kind, "drop kind"))

    @staticmethod
    def parse(kind: DropKind | str, text: str) -> Drop:
        """Parse ``ROBOT:T0-T1`` (T1 may be ``end``)."""
        kind = parse_choice(DropKind, kind, "drop kind")
        m = _DROP.match(text)
        if not m:
            raise InputError(f"--drop-{kind} {text!r}: expected ROBOT:T0-T1, e.g. 2:80-120 or 2:80-end")
        t1 = float("inf") if m.group(3) in ("end", "inf") else float(m.group(3))
        t0 = float(m.group(2))
        if not t0 <= t1:
            raise InputError(f"--drop-{kind} {text!r}: T0 must not exceed T1")
        return Drop(kind, int(m.group(1)), t0, t1)


def apply_drops(ds: Dataset, drops: list[Drop]) -> Dataset:
    """The dataset as received by the running robot under the given failures."""
    if not drops:
        return ds

    def keep(table, kinds):
        mask = np.ones(len(table), dtype=bool)
        for d in drops:
            if d.kind in kinds:
                mask &= ~((table["robot"] == d.robot_id) & (table["t"] >= d.t0) & (table["t"] <= d.t1))
        return table.select(mask)

    every = (DropKind.COMM, DropKind.VISION)
    return Dataset(
        ds.meta,
        ds.landmarks,
        keep(ds.odometry, (DropKind.COMM,)),
        keep(ds.landmark_obs, every),
        keep(ds.object_obs, every),
        ds.truth_robots,
        ds.truth_object,
    )
