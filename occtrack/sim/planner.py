"""The planner interface the simulator drives (paper Sec. III-C: plan, execute the first control,
re-plan), owned here so that the simulator never depends on who implements it.

A planner maps the current belief (joint mean and covariance, paper Eq. 1) to controls for
every quadrotor over its horizon. Implementations are contributed by other packages and
found by name through :mod:`occtrack.sim.planner_registry`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class PlanStatus(enum.StrEnum):
    """How one :meth:`Planner.plan` call ended; the value is the wire and ``summary.json`` string."""

    #: A planner that does not iterate (heuristics, sampling) returned its plan.
    OK = "ok"
    #: SQP: first-order optimality or no further decrease within tolerance.
    CONVERGED = "converged"
    #: SQP: the step became shorter than the step tolerance.
    SMALL_STEP = "small_step"
    #: SQP: the iteration limit was reached; the best iterate is returned.
    MAX_ITER = "max_iter"
    #: The wall-clock budget ran out; the best iterate so far is returned.
    DEADLINE = "deadline"
    #: A QP subproblem failed; the best iterate so far is returned.
    QP_FAILED = "qp_failed"
    #: The cost was not finite at some iterate.
    NON_FINITE = "non_finite"
    #: The solver failed for another reason (CasADi backend).
    FAILED = "failed"
    #: The solver failed; the previous plan shifted by one step is returned.
    FALLBACK_WARM_START = "fallback:warm_start"
    #: The solver failed and no finite plan was known: zero velocity.
    FALLBACK_HOVER = "fallback:hover"
    #: The belief says the target was lost at this step (:mod:`occtrack.tracking`); a search starts.
    LOST = "lost"
    #: Searching for the lost target (climb, spread the cameras over its probable region, sweep).
    RECOVERING = "recovering"

    @classmethod
    def parse(cls, text: str) -> PlanStatus:
        """The status named ``text``; ``ValueError`` naming the known values otherwise."""
        try:
            return cls(text)
        except ValueError:
            raise ValueError(f"status: unknown {text!r} (known: {', '.join(s.value for s in cls)})") from None


@dataclass(frozen=True)
class PlanStats:
    """What one call of :meth:`Planner.plan` did."""

    status: PlanStatus = field(metadata={"doc": "how the call ended"})
    iterations: int = field(default=0, metadata={"doc": "outer (SQP) iterations"})
    qp_iterations: int = field(default=0, metadata={"doc": "QP solver iterations over all SQP steps"})
    solve_ms: float = field(default=0.0, metadata={"unit": "ms", "doc": "wall time of the call"})
    cost: float = field(default=float("nan"), metadata={"doc": "objective of Eq. 6 at the returned plan"})
    #: A planner whose quadrotors plan each for itself: each one's compute time in this call,
    #: by quadrotor (empty for a planner that plans for the whole team at once).
    agent_solve_ms: tuple[float, ...] = field(default=(), metadata={"unit": "ms", "doc": "per-quadrotor time"})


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
