"""How far each robot's stream is known complete: the estimator's watermark from ``seq``.

A robot numbers every message it sends on any of its keys (``seq``); Zenoh keeps the order of
one key only, so a message at ``t`` proves the robot's progress up to ``t`` only once every
lower ``seq`` has arrived. :class:`StreamOrder` keeps that for one robot, with three rules
for an instance that joins or rejoins a running stream (``docs/protocol.md``):

* the stream starts at the first message received, not at ``seq`` 0, unless that message is
  one of the stream's first :data:`START_SLACK` (then it starts at 0, waiting for the ones
  overtaken on other keys); a lower ``seq`` arriving later (a straggler) is data only;
* a gap in ``seq`` (a message that will never come: lost before the instance subscribed,
  or dropped) is skipped once it has been open ``gap_s`` seconds or ``max_ahead`` messages
  wait behind it, so nothing waits behind a gap for ever and the buffer is bounded;
* ``seq`` 0 (more than :data:`START_SLACK` messages into the stream), or a ``seq`` more than
  ``max_ahead`` below the next one expected, is the robot restarting its counter.

:func:`merge_rows` is how an instance that is behind catches up: consecutive iterations run as one.
"""

from __future__ import annotations

import math

from server.keys import RobotLeaf

#: A first message with a ``seq`` up to this starts the stream at 0 (the lower ones were only
#: overtaken on other keys); a ``seq`` 0 this far into a stream is a restart.
START_SLACK = 8


class StreamOrder:
    """The watermark of one robot's stream: the newest ``t`` up to which it is complete."""

    def __init__(self, gap_s: float, max_ahead: int = 256) -> None:
        self.gap_s = gap_s
        self.max_ahead = max_ahead
        self.watermark = -math.inf
        self.skipped = 0  # seq numbers given up on (gaps skipped)
        self._next: int | None = None  # next seq expected; None before the first message
        self._first = 0  # seq the stream started at
        self._ahead: dict[int, float] = {}  # seq -> t, waiting behind a gap
        self._gap_since: float | None = None  # wall time the current gap opened

    def __len__(self) -> int:
        """Messages waiting behind a gap."""
        return len(self._ahead)

    def add(self, seq: int | None, t: float, now: float) -> None:
        """Record a message (``now``: wall time, s)."""
        if seq is None:  # no order information: its own time is the progress
            self.watermark = max(self.watermark, t)
            return
        restarted = seq == 0 and self._next is not None and self._next - self._first > START_SLACK
        if self._next is None or restarted or seq < self._next - self.max_ahead:
            # (Re)start of the stream: from 0 if this is one of its first messages (a stream
            # followed from its start stays exact), else from this one (joined late).
            self._next = self._first = 0 if seq <= START_SLACK else seq
            self._gap_since = None
            self._ahead.clear()
        if seq < self._next:  # a straggler of a gap already skipped, or overtaken at the start
            return
        self._ahead[seq] = t
        self._release()
        if self._ahead and self._gap_since is None:
            self._gap_since = now
        self.expire(now)

    def expire(self, now: float) -> None:
        """Skip the gap in front if it is older than ``gap_s`` or too much waits behind it."""
        while self._ahead and (
            len(self._ahead) > self.max_ahead or self._gap_since is not None and now - self._gap_since >= self.gap_s
        ):
            first = min(self._ahead)
            self.skipped += first - self._next
            self._next = first
            self._release()
            self._gap_since = now if self._ahead else None

    def _release(self) -> None:
        while self._next in self._ahead:
            self.watermark = max(self.watermark, self._ahead.pop(self._next))
            self._next += 1
        if not self._ahead:
            self._gap_since = None


def merge_rows(groups: list[list]) -> tuple[list, list[list]]:
    """The rows of one iteration from the rows of consecutive time stamps ``groups`` (oldest
    first): every odometry row in time order (increments must not be lost) and, per robot and
    kind, the observations of the newest time stamp that has them. Returns ``(rows, groups)``."""
    if len(groups) == 1:
        return groups[0], groups
    newest: dict[tuple, int] = {}
    for g, rows in enumerate(groups):
        for index, kind, _ in rows:
            if kind != RobotLeaf.ODOM:
                newest[(index, kind)] = g
    merged = [row for g, rows in enumerate(groups) for row in rows if row[1] == RobotLeaf.ODOM or newest[row[:2]] == g]
    return merged, groups
