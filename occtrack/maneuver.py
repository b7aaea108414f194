"""A target that manoeuvres harder than stated: the filter notices and widens its belief.

The joint EKF (Eq. 5) models the target as constant velocity driven by white acceleration of a
stated std (``target.accel_std``). A path that turns harder than that (a fast figure eight
peaks at 1.6 m/s^2 against the default 0.5) leaves the filter overconfident: its estimate lags
every turn, the planner keeps the cameras on the lagging estimate, and the target slips out
of view. Measured over 30 seeds of the fast figure eight: 5 runs with a loss at the stated
0.5 m/s^2, none when the true acceleration is stated.

This is the noise-level adjustment of Bar-Shalom, Li and Kirubarajan, *Estimation with
Applications to Tracking and Navigation* (2001), Sec. 11.2: a consistent filter's normalised
innovation squared (NIS) of a target measurement, ``eps = nu^T S^-1 nu``, has mean ``dof``
(here 2: the planar components); a mean above that says the process noise is too small. The filter keeps a factor
``s >= 1`` on the target's acceleration variance and moves ``log s`` by
``gain * (min(eps / dof, nis_cap) - 1)`` per target measurement, so it settles where the
NIS is consistent, with a leak back to the stated value (time constant ``memory_s``) so that
a calm target returns to the user's model. ``s`` never drops below 1: the stated value is a
floor, never overruled downwards. Capping each term bounds what one gross outlier can do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occtrack.belief import predict, update
from occtrack.models import TARGET, Measurement, TeamModel

#: Degrees of freedom of the planar part of one target measurement: the target moves on the
#: ground, so the vertical component says nothing about its acceleration and would only dilute.
TARGET_MEASUREMENT_DOF = 2


@dataclass(frozen=True)
class ManeuverSettings:
    """How the filter adapts the target's acceleration noise (see module docs)."""

    enabled: bool = True
    gain: float = 0.05  # change of log s per target measurement per unit of excess normalised NIS
    memory_s: float = 30.0  # s, time constant of the return of s to 1
    max_scale: float = 100.0  # largest factor on the acceleration variance (10x the std)
    nis_cap: float = 10.0  # largest NIS / dof one measurement counts for

    @classmethod
    def from_scenario(cls, scenario) -> ManeuverSettings:
        return cls(enabled=scenario.target.adapt_accel)


@dataclass
class ManeuverAdaptation:
    """The factor ``s`` on the target's acceleration variance, learnt from target innovations."""

    settings: ManeuverSettings
    log_scale: float = 0.0

    @property
    def scale(self) -> float:
        """Factor on the stated acceleration *variance* (``sqrt`` of it on the std)."""
        return math.exp(self.log_scale)

    def elapse(self, dt: float) -> None:
        """The leak towards the stated noise over ``dt`` seconds."""
        self.log_scale *= math.exp(-dt / self.settings.memory_s)

    def observe(self, nis: float, dof: int = TARGET_MEASUREMENT_DOF) -> None:
        """Count one target measurement's NIS."""
        if not self.settings.enabled or not math.isfinite(nis):
            return
        excess = min(nis / dof, self.settings.nis_cap) - 1.0
        upper = math.log(self.settings.max_scale)
        self.log_scale = min(max(self.log_scale + self.settings.gain * excess, 0.0), upper)


def innovation_nis(
    model: TeamModel,
    mean: np.ndarray,
    cov: np.ndarray,
    measurement: Measurement,
    z: np.ndarray,
    variance: float | None = None,
) -> float:
    """``nu^T S^-1 nu`` over the planar components (x, y) of observation ``z``, with
    ``S = H Sigma H^T + R`` (Eqs. 5a-5b, delta = 1)."""
    H = measurement.H[:2]
    if variance is None:
        variance = model.measurement_variance(mean, measurement)
    S = H @ cov @ H.T + variance * np.eye(2)
    nu = z[:2] - H @ mean
    return float(nu @ np.linalg.solve(S, nu))


def predict_adapted(
    model: TeamModel, mean: np.ndarray, cov: np.ndarray, u: np.ndarray, adaptation: ManeuverAdaptation | None
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5d with the target's block of ``V Q V^T`` scaled by ``s``."""
    mean, cov = predict(model, mean, cov, u)
    if adaptation is not None and adaptation.log_scale > 0.0:
        block = model.layout.target
        extra = (adaptation.scale - 1.0) * model.process_noise[block, block]
        cov = cov.copy()
        cov[block, block] += extra
    if adaptation is not None:
        adaptation.elapse(model.dt)
    return mean, cov


def update_adapted(
    model: TeamModel,
    mean: np.ndarray,
    cov: np.ndarray,
    measurement: Measurement,
    z: np.ndarray,
    adaptation: ManeuverAdaptation | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 5a-5c for an observed ``z``; a target measurement's NIS first feeds ``adaptation``."""
    if adaptation is None or measurement.body != TARGET:
        return update(model, mean, cov, measurement, 1.0, z)
    # R at the prior mean, as update() evaluates it (Eq. 5f), computed once for both.
    variance = model.measurement_variance(mean, measurement)
    adaptation.observe(innovation_nis(model, mean, cov, measurement, z, variance))
    return update(model, mean, cov, measurement, 1.0, z, noise_variance=variance)


__all__ = [
    "ManeuverAdaptation",
    "ManeuverSettings",
    "TARGET_MEASUREMENT_DOF",
    "innovation_nis",
    "predict_adapted",
    "update_adapted",
]
