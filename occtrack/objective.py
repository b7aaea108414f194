"""The belief-space objective of Hausman et al. 2016, Eq. 6, on numbers or CasADi symbols.

    J = sum_{k=1..h} [alpha tr(Sigma_k^targ) + beta c_col(x_k)] + sum_{k=0..h-1} gamma |u_k|^2,
    c_col(x) = sum_{i<j} max(d_max - |x_j - x_i|^2, 0),

plus, an extension of the paper, ``w_alt sum_{k=1..h} c_alt(x_k)`` (:func:`altitude_penalty`),
which keeps planned altitudes between the ground clearance and the ceiling;

along the maximum-likelihood belief trajectory (Sec. III-A, after Platt et al.): the mean
follows ``f(x, u, 0)``, the covariance is predicted (Eq. 5d) and updated with every
measurement weighted by its availability (Eqs. 5b, 5c, 7). The terms at ``k = 0`` of the
paper's sum do not depend on the controls and are left out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from occtrack.backend import ops_for
from occtrack.belief import information_update, measurement_weights, predict, target_cov_trace
from occtrack.models import TeamModel


@dataclass(frozen=True)
class CostWeights:
    """Weights of Eq. 6 (paper Sec. IV: alpha = 1e6, beta = 1e2, gamma = 1)."""

    alpha: float = field(default=1e6, metadata={"unit": "1/m^2", "doc": "weight of tr(Sigma_targ)"})
    beta: float = field(default=1e2, metadata={"unit": "1/m^2", "doc": "weight of the collision cost"})
    gamma: float = field(default=1.0, metadata={"unit": "s^2/m^2", "doc": "weight of |u|^2"})
    collision_distance_sq: float = field(default=0.5, metadata={"unit": "m^2", "doc": "d_max"})
    altitude: float = field(default=0.0, metadata={"unit": "1/m^2", "doc": "weight of altitude_penalty"})
    guard: float = field(default=0.0, metadata={"doc": "weight of guard_miss (cost units; 0: off)"})
    guard_time: float = field(default=0.0, metadata={"unit": "s", "doc": "guard_miss's margin time"})
    guard_occlusions: bool = field(default=True, metadata={"doc": "guard availabilities through the shadows"})

    @classmethod
    def from_settings(cls, planner) -> CostWeights:
        guard_time = planner.guard_time
        guard = planner.alpha * planner.guard_weight if guard_time > 0 else 0.0
        return cls(
            planner.alpha,
            planner.beta,
            planner.gamma,
            planner.collision_distance_sq,
            planner.altitude_weight,
            guard,
            guard_time if guard > 0 else 0.0,
            planner.guard_occlusions,
        )


@dataclass(frozen=True)
class CostTerms:
    """Eq. 6 and its parts: ``total = alpha sum(traces) + beta collision + gamma effort``."""

    total: Any
    traces: list = field(metadata={"unit": "m^2", "doc": "tr(Sigma_k^targ) for k = 1..h"})
    collision: Any = field(metadata={"unit": "m^2", "doc": "sum over k = 1..h of c_col(x_k)"})
    effort: Any = field(metadata={"unit": "m^2/s^2", "doc": "sum over k = 0..h-1 of |u_k|^2"})
    altitude: Any = field(default=0.0, metadata={"unit": "m^2", "doc": "sum over k = 1..h of altitude_penalty"})
    guard: Any = field(default=0.0, metadata={"doc": "sum over k = 1..h of guard_miss"})


#: ``sensing(mean) -> (information weights, c_col)`` at a planned mean: the weight
#: ``delta_m^2 / r_m`` of every measurement (Eqs. 5c, 7) and the collision cost.
Sensing = Callable[[Any], tuple[Any, Any]]


def collision_cost(quads: Sequence[Any], d_max: float) -> Any:
    """``c_col = sum_{i<j} max(d_max - |x_j - x_i|^2, 0)`` (Eq. 6) over quadrotor positions."""
    total = 0.0
    for i in range(len(quads)):
        for j in range(i + 1, len(quads)):
            gap = quads[j] - quads[i]
            ops = ops_for(gap)
            total = total + ops.maximum(d_max - ops.mm(gap.T, gap), 0.0)
    return total


def altitude_penalty(model: TeamModel, mean: Any) -> Any:
    """``sum_i max(z_min - z_i, 0)^2 + max(z_i - z_max, 0)^2`` (m^2) over the quadrotors' altitudes
    in ``mean``, with the model's altitude bounds: zero inside them and continuously
    differentiable, so the SQP keeps planned altitudes inside (an infinite bound adds nothing)."""
    n = model.layout.n_quads
    z = mean[2 : 3 * n : 3]
    ops = ops_for(z)
    total = 0.0
    for bound, sign in ((model.min_altitude, 1.0), (model.max_altitude, -1.0)):
        if math.isfinite(bound):
            excess = ops.maximum(sign * (bound - z), 0.0)
            total = total + ops.mm(excess.T, excess)
    return total


#: The guard's margin never exceeds this share of the widest view's half-width at its far plane.
GUARD_MAX_SHARE = 1.0


def guard_margin_of(model: TeamModel, mean: Any, guard_time: float) -> Any:
    """The guard's margin (m): the distance the target covers in ``guard_time`` at the speed of
    ``mean``, at most :data:`GUARD_MAX_SHARE` of the widest view's half-width (numbers or SX)."""
    velocity = mean[model.layout.target][2:4]
    ops = ops_for(velocity)
    # The same smooth norm in both forms (1e-12 m^2/s^2 keeps its gradient finite at rest).
    speed = ops.sqrt(ops.mm(velocity.T, velocity) + 1e-12) if ops.symbolic else math.sqrt(velocity @ velocity + 1e-12)
    cap = GUARD_MAX_SHARE * max(view.far * min(view.tan_half_x, view.tan_half_y) for view in model.quad_views)
    return ops.minimum(guard_time * speed, cap)


def guard_miss(model: TeamModel, target_deltas: Sequence[Any]) -> Any:
    """``prod_i (1 - delta_i)`` over the quadrotor cameras' availabilities of the target, each
    with the guard's margin (Eq. 7 with ``guard_margin_of``): the probability, in the soft
    model, that no camera holds the target that far inside its view. An extension of the
    paper: Eq. 6 values accuracy along the predicted path only, so the team flies low; a turn
    the filter has not seen yet then leaves every view within a few steps (docs/planner.md)."""
    miss = 1.0
    for delta in target_deltas:
        miss = miss * (1.0 - delta)
    return miss


def availability_sensing(
    model: TeamModel, weights: CostWeights, availability: Callable[[Any], Sequence[Any]]
) -> Sensing:
    """A :data:`Sensing` from ``availability(mean) -> deltas`` (one per measurement, Eq. 7)."""
    layout = model.layout

    def sensing(mean):
        quads = [mean[layout.quad(i)] for i in range(layout.n_quads)]
        return measurement_weights(model, mean, availability(mean)), collision_cost(
            quads, weights.collision_distance_sq
        )

    return sensing


def belief_space_cost(
    model: TeamModel,
    weights: CostWeights,
    mean: Any,
    cov: Any,
    controls: Sequence[Any],
    sensing: Sensing,
    guard: Callable[[Any], Any] | None = None,
) -> CostTerms:
    """Eq. 6 for the stacked controls ``controls[k]`` (3 n each, m/s) from the belief ``(mean, cov)``.

    Each step predicts (Eq. 5d) and fuses every measurement with the maximum-likelihood
    observation, which leaves the mean in place, so the sequential updates of Eqs. 5b-5c are
    one information-form update (:func:`occtrack.belief.information_update`).
    """
    traces, collision, effort, altitude, missed = [], 0.0, 0.0, 0.0, 0.0
    for u in controls:
        mean, cov = predict(model, mean, cov, u)
        information_weights, step_collision = sensing(mean)
        cov = information_update(model, cov, information_weights)
        traces.append(target_cov_trace(model, cov))
        collision = collision + step_collision
        effort = effort + ops_for(u).mm(u.T, u)
        if weights.altitude:
            altitude = altitude + altitude_penalty(model, mean)
        if weights.guard and guard is not None:
            missed = missed + guard(mean)
    total = weights.alpha * sum(traces) + weights.beta * collision + weights.gamma * effort
    if weights.altitude:  # a separate sum, so that the other terms' rounding is as without it
        total = total + weights.altitude * altitude
    if weights.guard and guard is not None:
        total = total + weights.guard * missed
    return CostTerms(total, traces, collision, effort, altitude, missed)
