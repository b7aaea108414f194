"""Sampling baselines of paper Sec. IV-A.2: random sampling and a lattice of maximal controls.

Both evaluate the same cost (Eq. 6, :mod:`solvers.problem`) on ``K`` candidate control
sequences at once (a mapped CasADi function) and return the cheapest; ``K`` is set so their
time per step matches the SQP planner's (the experiments calibrate it, paper Sec. IV-A.2).
"""

from __future__ import annotations

import enum
import itertools
import time

import numpy as np

from solvers.base import Plan, PlanStats, PlanStatus
from solvers.problem import ProblemSpec, planning_problem, target_margin


class SamplingKind(enum.StrEnum):
    """How :class:`SamplingPlanner` draws its candidates (the value is the planner's name)."""

    RANDOM = "random"
    LATTICE = "lattice"


def lattice_directions() -> np.ndarray:
    """The 26 unit directions from the centre of a 3 x 3 x 3 grid to its other points."""
    points = np.array([p for p in itertools.product((-1, 0, 1), repeat=3) if any(p)], dtype=float)
    return points / np.linalg.norm(points, axis=1, keepdims=True)


class SamplingPlanner:
    """Cheapest of ``samples`` candidates drawn by ``kind``:

    * ``random``: every control uniform in the box ``[-max_speed, max_speed]^3`` (random sampling, [6]);
    * ``lattice``: every control on the sphere of radius ``max_speed`` (the maximum control
      effort, paper Sec. IV-A.2), along one of 26 lattice directions; controls of the same
      magnitude make the team overshoot, as the paper observes.
    """

    def __init__(
        self,
        name: str,
        kind: SamplingKind | str,
        spec: ProblemSpec,
        max_speed: float,
        slope: float,
        samples: int,
        rng: np.random.Generator,
        margin_time: float = 0.0,
    ) -> None:
        try:
            kind = SamplingKind(kind)
        except ValueError:
            raise ValueError(f"kind: unknown sampling {kind!r} ({', '.join(SamplingKind)})") from None
        if samples < 1:
            raise ValueError(f"samples: must be >= 1, got {samples}")
        self.name, self.kind = name, kind
        self.problem = planning_problem(spec)
        self.max_speed, self.slope, self.samples, self.rng = max_speed, slope, samples, rng
        self.margin_time = margin_time
        self._batch_cost = self.problem.cost.map(samples, "serial")
        self._directions = lattice_directions()
        self._steps = spec.horizon * spec.model.layout.n_quads

    def reset(self) -> None:
        pass

    def candidates(self) -> np.ndarray:
        """Candidate control vectors, shape ``(n_controls, samples)``."""
        if self.kind is SamplingKind.RANDOM:
            return self.rng.uniform(-self.max_speed, self.max_speed, size=(self.problem.n_controls, self.samples))
        picks = self.rng.integers(0, len(self._directions), size=(self.samples, self._steps))
        return (self.max_speed * self._directions[picks]).reshape(self.samples, -1).T

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started = time.perf_counter()
        p = self.problem.parameters(
            mean, cov, self.slope, target_margin(self.problem.spec.model, mean, self.margin_time)
        )
        candidates = self.candidates()
        costs = np.asarray(self._batch_cost(candidates, p)).ravel()
        costs = np.where(np.isfinite(costs), costs, np.inf)
        best = int(np.argmin(costs))
        status = PlanStatus.OK if np.isfinite(costs[best]) else PlanStatus.FALLBACK_HOVER
        w = candidates[:, best] if status is PlanStatus.OK else np.zeros(self.problem.n_controls)
        elapsed = (time.perf_counter() - started) * 1e3
        return Plan(self.problem.controls(w), PlanStats(status, 1, 0, elapsed, float(costs[best])))
