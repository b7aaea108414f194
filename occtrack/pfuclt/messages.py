"""Reusing a robot's latest observations until a newer message arrives (the authors' code).

In the authors' ROS implementation every robot's latest message is buffered and used again at
each iteration until it is replaced. A message from a robot is any row (odometry or
observation) with the iteration's ``t``: a robot that sent only odometry "saw nothing", and
that replaces its buffer (``reuse_messages=True``; docs/pfuclt.md).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from occtrack.pfuclt.estimator import StepInput


class MessageBuffer:
    """The latest observations of each robot index."""

    def __init__(self):
        self._messages: dict[int, tuple] = {}

    def fill(self, inp: StepInput) -> StepInput:
        """Robots heard from now replace their buffered observations; the buffered observations
        of the robots not heard from are appended to ``inp``."""
        heard = {n for n, _ in inp.odometry} | set(inp.landmark_observer.tolist()) | set(inp.object_observer.tolist())
        for n in heard:
            lm, ob = inp.landmark_observer == n, inp.object_observer == n
            self._messages[n] = (
                inp.landmark_id[lm],
                inp.landmark_z[lm],
                inp.landmark_cov[lm],
                inp.object_z[ob],
                inp.object_var[ob],
            )
        stale = [n for n in sorted(self._messages) if n not in heard]
        if not inp.has_observations or not stale:
            return inp
        parts = [(n, *self._messages[n]) for n in stale]
        cat = np.concatenate
        return replace(
            inp,
            landmark_observer=cat([inp.landmark_observer] + [np.full(len(p[1]), p[0], dtype=np.int64) for p in parts]),
            landmark_id=cat([inp.landmark_id] + [p[1] for p in parts]),
            landmark_z=cat([inp.landmark_z] + [p[2] for p in parts]),
            landmark_cov=cat([inp.landmark_cov] + [p[3] for p in parts]),
            object_observer=cat([inp.object_observer] + [np.full(len(p[4]), p[0], dtype=np.int64) for p in parts]),
            object_z=cat([inp.object_z] + [p[4] for p in parts]),
            object_var=cat([inp.object_var] + [p[5] for p in parts]),
        )
