"""Plans the quadrotors of a decentralised team announce to each other, over simulated links.

Every announcement of quadrotor ``j`` (its planned controls over the horizon, made at MPC step
``s`` in round ``r``) goes to every teammate separately: each delivery is lost with probability
``loss`` (one draw of a seeded :class:`numpy.random.Generator` per sender, receiver and
announcement, drawn whatever ``loss`` is, so that with one seed the losses at 10 % are a subset of
those at 30 %) and otherwise arrives ``delay`` steps later (``delay = 0``: at once, in time for
the next agent of the same round). A receiver keeps the newest plan it got from each teammate.

What a receiver assumes a teammate does at step ``k``: its newest plan, shifted by its age
``k - s`` steps with the last control held (a lost or late plan is replaced by the previous one
shifted one step, again and again); zero velocity (hover) for a teammate it never heard from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ExchangeSettings:
    """The simulated links between the quadrotors."""

    loss: float = field(default=0.0, metadata={"doc": "probability that one delivery of a plan is lost"})
    delay: int = field(default=0, metadata={"unit": "steps", "doc": "steps from announcement to delivery"})

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"plan_loss: must be in [0, 1], got {self.loss}")
        if self.delay < 0:
            raise ValueError(f"plan_delay: must be >= 0, got {self.delay}")


@dataclass(frozen=True)
class Announcement:
    """One plan as its sender announced it: controls ``(horizon, 3)`` in m/s from step ``step``."""

    sender: int
    step: int
    round: int
    controls: np.ndarray

    @property
    def order(self) -> tuple[int, int]:
        return self.step, self.round


def shifted(controls: np.ndarray, age: int) -> np.ndarray:
    """``controls`` (``(horizon, ...)``) as they apply ``age`` steps later: the first ``age`` rows
    dropped and the last one held."""
    h = len(controls)
    index = np.minimum(np.arange(h) + max(int(age), 0), h - 1)
    return controls[index]


class PlanExchange:
    """Simulated plan messages among ``n`` quadrotors (see the module doc)."""

    def __init__(self, n: int, horizon: int, settings: ExchangeSettings, rng: np.random.Generator) -> None:
        self.n, self.horizon, self.settings, self.rng = n, horizon, settings, rng
        self.reset()

    def reset(self) -> None:
        self._latest: dict[tuple[int, int], Announcement] = {}
        self._in_flight: list[tuple[int, int, Announcement]] = []  # (arrival step, receiver, plan)
        #: Deliveries attempted and lost since the reset.
        self.sent = self.lost = 0

    def announce(self, sender: int, step: int, round_: int, controls: np.ndarray) -> None:
        """Send ``sender``'s plan ``controls`` (``(horizon, 3)``) made at ``step``, round ``round_``."""
        message = Announcement(sender, step, round_, np.array(controls, float, copy=True))
        draws = self.rng.random(self.n)
        for receiver in range(self.n):
            if receiver == sender:
                continue
            self.sent += 1
            if draws[receiver] < self.settings.loss:
                self.lost += 1
                continue
            if self.settings.delay == 0:
                self._keep(receiver, message)
            else:
                self._in_flight.append((step + self.settings.delay, receiver, message))

    def deliver(self, step: int) -> None:
        """Hand over every plan due by ``step`` (call at the start of each MPC step)."""
        due = [m for m in self._in_flight if m[0] <= step]
        self._in_flight = [m for m in self._in_flight if m[0] > step]
        for _, receiver, message in due:
            self._keep(receiver, message)

    def _keep(self, receiver: int, message: Announcement) -> None:
        key = (receiver, message.sender)
        known = self._latest.get(key)
        if known is None or message.order > known.order:
            self._latest[key] = message

    def heard(self, receiver: int, sender: int) -> Announcement | None:
        """The newest plan ``receiver`` has from ``sender`` (None if none ever arrived)."""
        return self._latest.get((receiver, sender))

    def assumed(self, receiver: int, sender: int, step: int) -> np.ndarray:
        """What ``receiver`` assumes ``sender`` does from ``step`` on, ``(horizon, 3)`` m/s."""
        known = self.heard(receiver, sender)
        if known is None:
            return np.zeros((self.horizon, 3))
        return shifted(known.controls, step - known.step)
