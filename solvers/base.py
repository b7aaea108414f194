"""The planner interface every controller of occtrack implements.

A planner maps the current belief (joint mean and covariance, paper Eq. 1) to controls for
every quadrotor over its horizon; the caller executes the first control and plans again
(MPC, paper Sec. III-C). Planners are created by name through :func:`solvers.make_planner`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class PlanStats:
    """What one call of :meth:`Planner.plan` did."""

    status: str = field(metadata={"doc": "solver outcome, e.g. 'ok', 'max_iter', 'deadline', 'fallback'"})
    iterations: int = field(default=0, metadata={"doc": "outer (SQP) iterations"})
    qp_iterations: int = field(default=0, metadata={"doc": "QP solver iterations over all SQP steps"})
    solve_ms: float = field(default=0.0, metadata={"unit": "ms", "doc": "wall time of the call"})
    cost: float = field(default=float("nan"), metadata={"doc": "objective of Eq. 6 at the returned plan"})


@dataclass(frozen=True)
class Plan:
    """Controls over the horizon, shape ``(horizon, n_quads, 3)`` in m/s, inside the bounds."""

    controls: np.ndarray
    stats: PlanStats

    @property
    def first(self) -> np.ndarray:
        """The control to execute now, shape ``(n_quads, 3)``."""
        return self.controls[0]


class Planner(Protocol):
    """Anything with a name that turns a belief into a :class:`Plan`."""

    name: str

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        """Controls for the belief ``(mean, cov)`` at time ``t`` (s)."""
        ...

    def reset(self) -> None:
        """Forget warm starts and internal state (start of a new run)."""
        ...
