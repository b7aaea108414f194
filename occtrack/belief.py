"""Joint EKF with sensing discontinuities (paper Eq. 5), one formulation for numbers and symbols.

The same functions run on numpy arrays (the simulator's estimator, the services) and on
CasADi expressions (the planner), so the planner optimises exactly the belief dynamics the
estimator runs. Measurements are fused one at a time (the Markov assumption of Sec. III-B.2).

Availability. For one 3-D measurement with availability ``delta`` (the same for its three
axes) the gain of Eq. 5c is ``K = Sigma H^T delta (delta H Sigma H^T delta + R)^-1 delta
= delta^2 G`` with ``G = Sigma H^T S^-1`` and ``S = delta^2 H Sigma H^T + R``. This is the
optimal gain for the same measurement with noise ``R / delta^2``: ``delta = 0`` leaves the
belief unchanged, ``delta = 1`` is the plain Kalman update and a soft ``delta`` (planning,
Sec. III-D) interpolates smoothly.

Numerical robustness. ``joseph=True`` (the estimator's default) updates the covariance in
Joseph form ``(I - K H) Sigma (I - K H)^T + delta^2 G R G^T``, which is symmetric positive
definite for any gain because it is a sum of a congruence of a positive definite matrix and
a positive semidefinite one; the result is symmetrised to remove rounding asymmetry.
``joseph=False`` (the planner's, for cost: O(dim^2) instead of O(dim^3) per measurement)
uses ``Sigma - delta^2 P S^-1 P^T`` with ``P = Sigma H^T``, algebraically the same.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from occtrack.backend import ops_for
from occtrack.models import Measurement, TeamModel


def _sym(matrix: Any) -> Any:
    return 0.5 * (matrix + matrix.T)


def predict(model: TeamModel, mean: Any, cov: Any, u: Any) -> tuple[Any, Any]:
    """Prediction of Eq. 5d: ``mean+ = A mean + B u``, ``Sigma+ = A Sigma A^T + V Q V^T``."""
    ops = ops_for(mean, cov, u)
    A = ops.constant(model.transition)
    mean_next = ops.mm(A, mean) + ops.mm(ops.constant(model.control_matrix), u)
    cov_next = ops.mm(ops.mm(A, cov), A.T) + ops.constant(model.process_noise)
    return mean_next, _sym(cov_next)


def update(
    model: TeamModel,
    mean: Any,
    cov: Any,
    measurement: Measurement,
    delta: Any,
    z: Any = None,
    noise_variance: Any = None,
    joseph: bool = True,
) -> tuple[Any, Any]:
    """Fuse one measurement with availability ``delta`` (Eqs. 5a-5c).

    ``z`` is the observed value; ``None`` means the maximum-likelihood observation
    ``z = H mean`` of belief-space planning (Sec. III-A), which leaves the mean unchanged.
    ``noise_variance`` is the per-axis variance of ``R``; by default it is evaluated at the
    current mean (Eq. 5f).
    """
    ops = ops_for(mean, cov, delta, z)
    H = ops.constant(measurement.H)
    if noise_variance is None:
        noise_variance = model.measurement_variance(mean, measurement)
    P = ops.mm(cov, H.T)
    d2 = delta * delta
    S = d2 * ops.mm(H, P) + noise_variance * ops.eye(3)
    G = ops.solve(S, P.T).T
    if z is not None:
        mean = mean + d2 * ops.mm(G, z - ops.mm(H, mean))
    if joseph:
        I_KH = ops.eye(model.layout.dim) - d2 * ops.mm(G, H)
        cov = ops.mm(ops.mm(I_KH, cov), I_KH.T) + d2 * noise_variance * ops.mm(G, G.T)
    else:
        cov = cov - d2 * ops.mm(G, P.T)
    return mean, _sym(cov)


def update_all(
    model: TeamModel,
    mean: Any,
    cov: Any,
    deltas: Sequence[Any],
    observations: Sequence[Any] | None = None,
    joseph: bool = True,
) -> tuple[Any, Any]:
    """Fuse every measurement of ``model.measurements`` in order, each with its ``delta``.

    A numeric ``delta`` of exactly 0 is skipped (its update is the identity); ``observations``
    holds ``z`` per measurement or ``None`` for maximum-likelihood observations.
    """
    symbolic = ops_for(mean, cov, *deltas).symbolic
    for index, measurement in enumerate(model.measurements):
        delta = deltas[index]
        if not symbolic and delta == 0.0:
            continue
        z = None if observations is None else observations[index]
        mean, cov = update(model, mean, cov, measurement, delta, z, joseph=joseph)
    return mean, cov


def measurement_weights(model: TeamModel, mean: Any, deltas: Sequence[Any]) -> list[Any]:
    """``delta_m^2 / r_m`` per measurement, with ``r_m`` the per-axis noise variance at ``mean``:
    the weight with which measurement ``m`` adds ``H_m^T H_m`` to the information matrix."""
    return [
        delta * delta / model.measurement_variance(mean, m) for m, delta in zip(model.measurements, deltas, strict=True)
    ]


def information_update(model: TeamModel, cov: Any, weights: Any) -> Any:
    """``(I + Sigma Lambda)^-1 Sigma`` with ``Lambda = sum_m weights_m H_m^T H_m``.

    ``weights`` is a sequence (numpy) or a column (CasADi); ``Lambda`` is one product of the
    stacked patterns :attr:`TeamModel.information_patterns` with it.
    """
    ops = ops_for(cov, *(weights if isinstance(weights, (list, tuple)) else [weights]))
    dim = model.layout.dim
    if ops.symbolic:
        import casadi

        column = casadi.vertcat(*weights) if isinstance(weights, (list, tuple)) else weights
        information = casadi.reshape(ops.mm(ops.constant(model.information_patterns), column), dim, dim)
    else:
        information = (model.information_patterns @ np.asarray(weights, dtype=float)).reshape(dim, dim, order="F")
    return _sym(ops.solve(ops.eye(dim) + ops.mm(cov, information), cov))


def update_all_information(model: TeamModel, mean: Any, cov: Any, deltas: Sequence[Any]) -> Any:
    """Covariance after fusing every measurement with maximum-likelihood observations, in batch.

    With ``z = H mean`` the mean does not move during sequential fusion, so every ``R`` and
    ``delta`` is evaluated at the same mean and the sequential updates of :func:`update_all`
    equal one information-form update (the soft-availability update is the Kalman update with
    noise ``R / delta^2``, Eq. 5c):

        Sigma+ = (Sigma^-1 + Lambda)^-1 = (I + Sigma Lambda)^-1 Sigma,
        Lambda = sum_m delta_m^2 / r_m  H_m^T H_m.

    One ``dim x dim`` solve instead of a rank-3 update per measurement: the planner's form,
    several times cheaper to differentiate for ten quadrotors. ``I + Sigma Lambda`` has
    eigenvalues >= 1, so the solve is well conditioned.
    """
    return information_update(model, cov, measurement_weights(model, mean, deltas))


def belief_step(
    model: TeamModel,
    mean: Any,
    cov: Any,
    u: Any,
    deltas: Sequence[Any],
    observations: Sequence[Any] | None = None,
    joseph: bool = True,
) -> tuple[Any, Any]:
    """One EKF step: predict with controls ``u`` (stacked, 3 n), then fuse (Eq. 5)."""
    mean, cov = predict(model, mean, cov, u)
    return update_all(model, mean, cov, deltas, observations, joseph=joseph)


def target_cov_trace(model: TeamModel, cov: Any) -> Any:
    """``tr(Sigma_targ)`` over the target's position block (m^2), the cost term of Eq. 6.

    The velocity variances are left out: they have other units, and the paper's figures show
    the target's position covariance (Fig. 1).
    """
    t = model.layout.target.start
    return cov[t, t] + cov[t + 1, t + 1]


def initial_covariance(model: TeamModel, scenario) -> np.ndarray:
    """Diagonal prior covariance from the scenario's initial standard deviations."""
    layout = model.layout
    variances = np.empty(layout.dim)
    variances[layout.quads] = scenario.quadrotors.initial_std**2
    variances[layout.target_position] = scenario.target.initial_std**2
    t = layout.target.start
    variances[t + 2 : t + 4] = scenario.target.initial_velocity_std**2
    return np.diag(variances)
