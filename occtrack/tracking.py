"""Losing and finding the target: a criterion on the belief, and the workspace that bounds it.

The paper assumes that "the target tracking never experiences complete failure" (Sec. III-A);
a running team cannot. These rules make a failure visible and bounded, for every planner:

* **Loss criterion** (:func:`loss_episodes`): the target counts as *lost* from the first
  step at which the standard deviation of its position estimate, ``sqrt(tr(Sigma_targ) / 2)``
  (the RMS over the two axes), exceeds ``lost_std``, and as *found again* at the first later
  step at which it falls below ``found_std`` (hysteresis, so that one noisy step does not end
  an episode). The criterion reads the belief only, so a planner, the simulator and a service
  that receives beliefs all apply it the same way. Without target measurements the constant-
  velocity model's covariance grows like ``accel_std^2 t^3 / 3`` per axis, so with the
  defaults (0.15 m; ``accel_std`` 0.5 m/s^2) a target unseen for about 0.7 s counts as lost;
  while it is seen, the position std stays at a few centimetres.
* **Workspace** (:func:`bound_to_workspace`): the target moves inside a rectangle the
  scenario states (m). After each estimator step the target's mean is projected into it, its
  velocity along a clamped axis is set to zero (the target cannot leave), and the position
  variance per axis is capped at the variance of a uniform distribution over the rectangle's
  side, ``side^2 / 12``, by a congruence ``S Sigma S`` (which keeps the covariance positive
  definite). An estimate left without measurements therefore stays where the target can be,
  instead of coasting away at its last velocity.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class TrackingState(enum.StrEnum):
    TRACKING = "tracking"
    LOST = "lost"


@dataclass(frozen=True)
class LossEpisode:
    """Steps ``start <= k < end`` during which the target counted as lost; ``end`` is None when
    the run ended lost (a permanent loss)."""

    start: int
    end: int | None

    def duration_steps(self, steps: int) -> int:
        return (steps if self.end is None else self.end) - self.start


def position_std(cov_trace: float | np.ndarray) -> float | np.ndarray:
    """``sqrt(tr(Sigma_targ) / 2)``: the RMS position standard deviation over x and y (m)."""
    return np.sqrt(np.asarray(cov_trace, dtype=float) / 2.0)


def next_state(state: TrackingState, cov_trace: float, lost_std: float, found_std: float) -> TrackingState:
    """One step of the loss criterion's hysteresis."""
    std = float(position_std(cov_trace))
    if state is TrackingState.TRACKING and std > lost_std:
        return TrackingState.LOST
    if state is TrackingState.LOST and std < found_std:
        return TrackingState.TRACKING
    return state


def loss_episodes(cov_traces: Sequence[float], lost_std: float, found_std: float) -> list[LossEpisode]:
    """The loss episodes of a sequence of target position covariance traces (m^2)."""
    episodes, state, start = [], TrackingState.TRACKING, 0
    for k, trace in enumerate(cov_traces):
        new = next_state(state, trace, lost_std, found_std)
        if new is not state:
            if new is TrackingState.LOST:
                start = k
            else:
                episodes.append(LossEpisode(start, k))
        state = new
    if state is TrackingState.LOST:
        episodes.append(LossEpisode(start, None))
    return episodes


@dataclass(frozen=True)
class Workspace:
    """The rectangle ``[x_min, x_max] x [y_min, y_max]`` (m) the target moves in."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @classmethod
    def from_bounds(cls, bounds: Sequence[float]) -> Workspace:
        return cls(*map(float, bounds))

    @property
    def center(self) -> np.ndarray:
        return np.array([(self.x_min + self.x_max) / 2.0, (self.y_min + self.y_max) / 2.0])

    @property
    def sides(self) -> np.ndarray:
        return np.array([self.x_max - self.x_min, self.y_max - self.y_min])

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        return (
            (xy[..., 0] >= self.x_min - margin)
            & (xy[..., 0] <= self.x_max + margin)
            & (xy[..., 1] >= self.y_min - margin)
            & (xy[..., 1] <= self.y_max + margin)
        )

    def clip(self, xy: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(xy, dtype=float), [self.x_min, self.y_min], [self.x_max, self.y_max])


def bound_to_workspace(
    mean: np.ndarray, cov: np.ndarray, target: slice, workspace: Workspace
) -> tuple[np.ndarray, np.ndarray]:
    """The belief with the target (``mean[target] = [x, y, vx, vy]``) kept inside ``workspace``.

    See the module docstring. Returns new arrays; a belief already inside, with variances
    below the caps, comes back unchanged.
    """
    mean, cov = np.array(mean, dtype=float), np.array(cov, dtype=float)
    t = target.start
    low, high = np.array([workspace.x_min, workspace.y_min]), np.array([workspace.x_max, workspace.y_max])
    for axis in range(2):
        p, v = t + axis, t + 2 + axis
        if mean[p] < low[axis]:
            mean[p], mean[v] = low[axis], max(mean[v], 0.0)
        elif mean[p] > high[axis]:
            mean[p], mean[v] = high[axis], min(mean[v], 0.0)
    caps = workspace.sides**2 / 12.0
    scale = np.ones(len(mean))
    for axis in range(2):
        p = t + axis
        if cov[p, p] > caps[axis]:
            scale[p] = math.sqrt(caps[axis] / cov[p, p])
    if np.any(scale != 1.0):
        cov = scale[:, None] * cov * scale[None, :]
    return mean, cov
