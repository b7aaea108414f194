"""The belief-space planning problem of Hausman et al. 2016 as CasADi functions (Eq. 6, Sec. III-C, III-D).

Decision variables: the velocity controls of all quadrotors over ``h`` steps, stacked step
by step, ``w = [u_0; ...; u_{h-1}]`` with ``u_k = [u_k^(1); ...; u_k^(n)]`` (m/s).
Parameters: the current belief (mean and covariance, Eq. 1), the availability slope and the
target's visibility margin (:func:`target_margin`; 0 is the paper's Eq. 7).

Belief dynamics (Eq. 5 with maximum-likelihood observations, Sec. III-A): the mean follows
``f(x, u, 0)``; the covariance is predicted (Eq. 5d) and then updated with every measurement
(global camera to each quadrotor, each quadrotor to each other and to the target), each
weighted by its soft availability ``delta`` (Eq. 7) at the predicted mean. ``delta`` comes
from the occlusion-aware signed distance of :mod:`occtrack.geometry.view`, so moving one
quadrotor changes, through its shadow, what the others see. The update is the batch
information form :func:`occtrack.belief.update_all_information`, algebraically equal to the
estimator's sequential fusion with ML observations.

Cost (Eq. 6): :func:`occtrack.objective.belief_space_cost`, the same function the numeric
side evaluates, here on CasADi symbols.

Derivatives are exact (CasADi's algorithmic differentiation of the closed-form signed
distance, which is piecewise smooth: the active piece of the boundary changes at kinks).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from occtrack.belief import measurement_weights
from occtrack.models import TeamModel
from occtrack.objective import CostWeights, belief_space_cost, collision_cost, guard_margin_of, guard_miss
from occtrack.visibility import availabilities, guard_availabilities


@dataclass(frozen=True)
class ProblemSpec:
    """Everything that fixes the structure of the CasADi functions (hashable, for caching)."""

    model: TeamModel
    horizon: int
    weights: CostWeights
    occlusions: bool = True

    @property
    def guard_occlusions(self) -> bool:
        """Whether the guard term's availabilities see the shadows (the planner's and the setting's)."""
        return self.occlusions and self.weights.guard_occlusions


class PlanningProblem:
    """CasADi functions ``cost(w, p)``, ``cost_and_gradient(w, p)`` and ``terms(w, p)``.

    ``p = [mean; vec(cov); slope]`` is built by :meth:`parameters`. ``terms`` returns the
    target covariance trace after each step, the collision cost and the control effort, for
    statistics and tests.

    Structure: the scalar-heavy part (signed distances, availabilities, noise variances and
    the collision cost at a planned mean) is one SX function of the mean; the covariance
    recursion is an MX graph of dense matrix operations around it. For ten quadrotors this
    evaluates the gradient about three times faster than one flat SX expression.
    """

    def __init__(self, spec: ProblemSpec) -> None:
        self.spec = spec
        model, h = spec.model, spec.horizon
        layout = model.layout
        n, dim = layout.n_quads, layout.dim
        self.n_controls = 3 * n * h
        self.n_parameters = dim + dim * dim + 2
        self.sensing = self._sensing_function(spec)

        w = ca.MX.sym("w", self.n_controls)
        p = ca.MX.sym("p", self.n_parameters)
        mean = p[:dim]
        cov = ca.reshape(p[dim : dim + dim * dim], dim, dim)
        slope, margin = p[-2], p[-1]
        controls = [w[3 * n * k : 3 * n * (k + 1)] for k in range(h)]
        self.guard = guard_function(spec, gradient=False) if spec.weights.guard else None
        terms = belief_space_cost(
            model,
            spec.weights,
            mean,
            cov,
            controls,
            lambda m: self.sensing(m, slope, margin),
            (lambda m: self.guard(m, slope)) if self.guard is not None else None,
        )
        traces, collision, effort, total = terms.traces, terms.collision, terms.effort, terms.total
        self.cost = ca.Function("cost", [w, p], [total], ["w", "p"], ["cost"])
        self.cost_and_gradient = ca.Function(
            "cost_and_gradient", [w, p], [total, ca.gradient(total, w)], ["w", "p"], ["cost", "gradient"]
        )
        self.terms = ca.Function(
            "terms", [w, p], [ca.vertcat(*traces), collision, effort], ["w", "p"], ["traces", "collision", "effort"]
        )
        self.symbols = (w, p, total)

    @staticmethod
    def _sensing_function(spec: ProblemSpec) -> ca.Function:
        """SX function ``(mean, slope, margin) -> (information weights, collision cost)`` (Eqs. 5c, 6, 7)."""
        model = spec.model
        layout = model.layout
        mean = ca.SX.sym("mean", layout.dim)
        slope = ca.SX.sym("slope")
        margin = ca.SX.sym("margin")
        deltas = availabilities(model, mean, slope, occlusions=spec.occlusions, target_margin=margin)
        weights = ca.vertcat(*measurement_weights(model, mean, deltas))
        quads = [mean[layout.quad(i)] for i in range(layout.n_quads)]
        collision = collision_cost(quads, spec.weights.collision_distance_sq)
        return ca.Function(
            "sensing",
            [mean, slope, margin],
            [weights, collision],
            ["mean", "slope", "margin"],
            ["weights", "collision"],
        )

    def parameters(self, mean: np.ndarray, cov: np.ndarray, slope: float, margin: float = 0.0) -> np.ndarray:
        """``p`` for the belief ``(mean, cov)``, availability ``slope`` (1/m) and target ``margin`` (m)."""
        return np.concatenate(
            [np.asarray(mean, float).ravel(), np.asarray(cov, float).ravel(order="F"), [slope, margin]]
        )

    def controls(self, w: np.ndarray) -> np.ndarray:
        """``w`` as ``(horizon, n_quads, 3)``."""
        return np.asarray(w, float).reshape(self.spec.horizon, self.spec.model.layout.n_quads, 3)


@functools.lru_cache(maxsize=32)
def guard_function(spec: ProblemSpec, gradient: bool = True) -> ca.Function:
    """SX function ``(mean, slope) -> miss`` (and, with ``gradient``, its gradient in the mean)
    of :func:`occtrack.objective.guard_miss` with the margin of ``spec.weights.guard_time`` at
    the mean's target speed, over every occluder (the pruned planner uses it unpruned), or through
    the frusta alone without ``spec.occlusions`` or with ``weights.guard_occlusions`` false."""
    model = spec.model
    mean = ca.SX.sym("mean", model.layout.dim)
    slope = ca.SX.sym("slope")
    margin = guard_margin_of(model, mean, spec.weights.guard_time)
    miss = guard_miss(model, guard_availabilities(model, mean, slope, margin, spec.guard_occlusions))
    outputs, names = ([miss, ca.gradient(miss, mean)], ["miss", "gradient"]) if gradient else ([miss], ["miss"])
    return ca.Function("guard", [mean, slope], outputs, ["mean", "slope"], names)


#: The margin never exceeds this share of the widest view's half-width (at the far plane): a
#: margin the cameras cannot offer would flatten every target availability and lose the target.
MAX_MARGIN_SHARE = 0.5


def target_margin(model: TeamModel, mean: np.ndarray, margin_time: float) -> float:
    """How far inside a view the target must be to count as visible (m): the distance it covers
    in ``margin_time`` (s) at its estimated speed, at most :data:`MAX_MARGIN_SHARE` of the widest
    footprint's half-width. A target that turns while the estimate still extrapolates its old
    heading departs from the prediction by about that much before the estimator notices, so
    views that keep this margin do not lose it in a turn; a slow target costs no margin and is
    watched from as close as the noise model makes best."""
    if margin_time <= 0:
        return 0.0
    velocity = np.asarray(mean, float)[model.layout.target][2:4]
    cap = MAX_MARGIN_SHARE * max(view.far * min(view.tan_half_x, view.tan_half_y) for view in model.quad_views)
    return float(min(margin_time * np.linalg.norm(velocity), cap))


@functools.lru_cache(maxsize=16)
def planning_problem(spec: ProblemSpec) -> PlanningProblem:
    """The :class:`PlanningProblem` of ``spec``, built once per process (for 10 quadrotors the
    symbolic construction takes seconds)."""
    return PlanningProblem(spec)


def spec_from_scenario(scenario, horizon: int | None = None, occlusions: bool = True) -> ProblemSpec:
    return ProblemSpec(
        model=TeamModel.from_scenario(scenario),
        horizon=scenario.planner.horizon if horizon is None else horizon,
        weights=CostWeights.from_settings(scenario.planner),
        occlusions=occlusions,
    )
