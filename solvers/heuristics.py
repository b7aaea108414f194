"""Simple honest controllers: no optimisation, no belief-space reasoning.

They exist as stand-ins and sanity baselines for the optimising planners of this package.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from occtrack.models import TeamModel
from solvers.base import Plan, PlanStats, PlanStatus


@dataclass(frozen=True)
class ChainSettings:
    """Geometry of the relay chain kept by :class:`ChainFollower` (m, 1/s)."""

    top_altitude: float = 2.6
    bottom_altitude: float = 1.4
    gain: float = 2.0


class ChainFollower:
    """Keeps the team on a relay chain from below the global camera to above the estimated target.

    Quadrotor ``i`` of ``n`` flies to the point a fraction ``i / (n - 1)`` of the way from the
    global camera's axis to the target estimate, at an altitude falling linearly from
    ``top_altitude`` (inside the global camera's view) to ``bottom_altitude`` (above the
    target), with a proportional velocity command plus the target's estimated velocity
    scaled by the same fraction. It knows nothing of occlusions or uncertainty: when the
    target passes under the global camera the chain stacks up and the quadrotors hide each
    other, which is what the occlusion-aware planner is meant to avoid.
    """

    name = "chain"

    def __init__(self, model: TeamModel, settings: ChainSettings = ChainSettings()) -> None:
        self.model = model
        self.settings = settings
        n = model.layout.n_quads
        self._fractions = np.linspace(0.0, 1.0, n) if n > 1 else np.ones(1)
        self._altitudes = (
            np.linspace(settings.top_altitude, settings.bottom_altitude, n)
            if n > 1
            else np.array([settings.bottom_altitude])
        )

    def reset(self) -> None:
        pass

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        start = time.perf_counter()
        layout = self.model.layout
        target = mean[layout.target]
        axis = np.asarray(self.model.global_camera[:2])
        goals = axis + np.outer(self._fractions, target[:2] - axis)
        quads = mean[layout.quads].reshape(-1, 3)
        controls = np.empty_like(quads)
        controls[:, :2] = self.settings.gain * (goals - quads[:, :2]) + np.outer(self._fractions, target[2:4])
        controls[:, 2] = self.settings.gain * (self._altitudes - quads[:, 2])
        controls = self.model.clip_controls(controls)[None]
        elapsed = (time.perf_counter() - start) * 1e3
        return Plan(controls, PlanStats(PlanStatus.OK, solve_ms=elapsed))


class Hover:
    """Zero velocity for every quadrotor: the team stays where it is (apart from motion noise)."""

    name = "hover"

    def __init__(self, model: TeamModel) -> None:
        self.model = model

    def reset(self) -> None:
        pass

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        return Plan(np.zeros((1, self.model.layout.n_quads, 3)), PlanStats(PlanStatus.OK))
