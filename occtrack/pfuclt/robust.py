"""The outlier model of the observations, and their innovations (our choice; the paper has none).

Every landmark and object observation is, with a small probability ``eps`` (``outlier_probability``),
a gross outlier: a detection anywhere in the sensor's reach, uniform over a disc of radius
``R`` (``outlier_range``) around the observer, and for the object also over heights
[0, ``H``] (``outlier_height``). Otherwise it is the stated Gaussian. The likelihood of one
observation is the mixture (Thrun et al. 2005, Sec. 6.3, the "random measurements" term)

    p(z | x) = (1 - eps) N(z; h(x), Sigma) + eps u,     u = 1 / (pi R^2)  or  1 / (pi R^2 H).

Relative to the Gaussian's peak, its log is ``log(exp(-d^2 / 2) + exp(-c))`` with ``d^2`` the
Mahalanobis distance squared and the cut ``c = log((1 - eps) peak / (eps u))``, so a
sub-particle far from an observation loses at most ``c`` (not ``d^2 / 2``): a wrong observation,
or a lost object, cannot pull the robots away from what their other observations say.
``eps = 0`` gives the Gaussian of Eq. 10 (Algorithm 1 as published).

- Landmarks (line 13) use the mixture per sub-particle (:func:`robust_loglik`).
- Object observations are first *gated* (one test per observation, O(M), which keeps the
  M x M matrix of line 20 a single product): observation j is an outlier when ``eps u``
  exceeds ``(1 - eps)`` times its marginal likelihood under the predicted particles, estimated
  on the M row-aligned pairs of robot and object sub-particles (:func:`outliers_by_marginal`).
  Gated observations are left out of lines 20-22; line 22's weight of the others uses the
  mixture per row. Landmark observations are counted as outliers by the same test.

The normalised innovation squared ``nu^T S^-1 nu`` (NIS) of each observation, with the
predicted particles moment-matched to a Gaussian (:func:`object_innovations`,
:func:`landmark_innovations`), is what ``summary.json`` reports: its mean is the number of
observed axes (2 for landmarks, 3 for the object) when the stated noise is the true one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.kernels import compiled, object_kernel_arguments
from occtrack.pfuclt.relocalise import suspect_robots

LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class OutlierModel:
    """The mixture's parameters (SI units)."""

    probability: float = 0.05
    """eps, the prior probability that an observation is a gross outlier."""
    range: float = 4.0
    """R, m: outliers are uniform over a disc of this radius around the observer."""
    height: float = 2.0
    """H, m: an object outlier's height is uniform over [0, H]."""

    @property
    def enabled(self) -> bool:
        return self.probability > 0.0

    def _log_odds(self, area_volume: float) -> float:
        """log((1 - eps) / (eps u)) with u = 1 / ``area_volume``."""
        # math, not numpy: on scalars it is the same libm call without numpy's per-call overhead
        return math.log1p(-self.probability) - math.log(self.probability) + math.log(area_volume)

    def landmark_log_odds(self) -> float:
        """log((1 - eps) / (eps u)) of a landmark observation."""
        return self._log_odds(np.pi * self.range**2)

    def landmark_cut(self, cov: np.ndarray) -> np.ndarray:
        """c per landmark observation, ``cov`` (K, 3) = (var_x, var_y, cov_xy): (K,)."""
        det = cov[:, 0] * cov[:, 1] - cov[:, 2] ** 2
        return self.landmark_log_odds() - LOG_2PI - 0.5 * np.log(det)

    def object_log_odds(self) -> float:
        """log((1 - eps) / (eps u)) of an object observation."""
        return self._log_odds(np.pi * self.range**2 * self.height)

    def object_cut(self, var: np.ndarray) -> np.ndarray:
        """c per object observation with diagonal variances ``var`` (J, 3): (J,)."""
        return self.object_log_odds() - 1.5 * LOG_2PI - 0.5 * np.log(var.prod(axis=1))


def robust_loglik(d2: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """Mixture log-likelihood relative to the Gaussian peak: ``log(exp(-d2/2) + exp(-cut))``.

    ``d2`` (K, ...) Mahalanobis distances squared, ``cut`` (K,) per observation.
    """
    return np.logaddexp(-0.5 * d2, -cut.reshape((-1,) + (1,) * (d2.ndim - 1)))


def _moments(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (K, D) and covariance (K, D, D) over axis 0 of ``samples`` (M, K, D)."""
    mean = np.add.reduce(samples, axis=0) / len(samples)
    dev = (samples - mean).transpose(1, 2, 0)  # (K, D, M): one batched product
    return mean, dev @ dev.transpose(0, 2, 1) / len(samples)


def object_innovations(
    robots: np.ndarray, object_particles: np.ndarray, observer: np.ndarray, z: np.ndarray, var: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Innovations of J object observations against the predicted particles, world frame.

    For observation j of robot n, ``q_m = p_m + R(theta_m) z_xy`` is where robot sub-particle m
    puts the object. The innovation is ``nu = (mean q - mean o_xy, z_z - mean o_z)`` with
    covariance ``S = Cov(q) + Cov(o) + R(mean theta) D R^T`` (D the observation's variances).
    Returns ``nu`` (J, 3) and ``S`` (J, 3, 3).
    """
    p = robots[:, observer, :]  # (M, J, 3)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    q = np.stack([p[..., 0] + c * z[:, 0] - s * z[:, 1], p[..., 1] + s * z[:, 0] + c * z[:, 1]], axis=-1)
    q_mean, q_cov = _moments(q)  # (J, 2), (J, 2, 2)
    o_mean, o_cov = _moments(object_particles[:, None, :])
    o_mean, o_cov = o_mean[0], o_cov[0]  # (3,), (3, 3)
    nu = np.column_stack([q_mean - o_mean[:2], z[:, 2] - o_mean[2]])
    heading = np.arctan2(s.mean(axis=0), c.mean(axis=0))
    ch, sh = np.cos(heading), np.sin(heading)
    S = np.broadcast_to(o_cov, (len(observer), 3, 3)).copy()
    S[:, :2, :2] += q_cov
    S[:, 0, 0] += ch * ch * var[:, 0] + sh * sh * var[:, 1]
    S[:, 1, 1] += sh * sh * var[:, 0] + ch * ch * var[:, 1]
    cross = ch * sh * (var[:, 0] - var[:, 1])
    S[:, 0, 1] += cross
    S[:, 1, 0] += cross
    S[:, 2, 2] += var[:, 2]
    return nu, S


def landmark_innovations(
    h_mean: np.ndarray, h_cov: np.ndarray, z: np.ndarray, cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Innovations of K landmark observations in the observer's frame: ``nu`` (K, 2), ``S`` (K, 2, 2).

    ``h_mean`` (K, 2) and ``h_cov`` (K, 2, 2) are the mean and covariance of the observations
    predicted by the observer's sub-particles (:func:`occtrack.pfuclt.likelihood.landmark_terms`),
    ``z`` (K, 2) the measured ones, ``cov`` (K, 3) their covariances: ``nu = z - h_mean``,
    ``S = h_cov + Q``.
    """
    S = h_cov.copy()
    S[:, 0, 0] += cov[:, 0]
    S[:, 1, 1] += cov[:, 1]
    S[:, 0, 1] += cov[:, 2]
    S[:, 1, 0] += cov[:, 2]
    return z - h_mean, S


def nis(nu: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Normalised innovation squared ``nu^T S^-1 nu`` per row: (K,)."""
    if nu.shape[1] == 2:  # closed form: numpy's batched solve costs more than it computes here
        a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
        x, y = nu[:, 0], nu[:, 1]
        return (c * x * x - 2.0 * b * x * y + a * y * y) / (a * c - b * b)
    return np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[..., None])[..., 0])


def _logdet(S: np.ndarray) -> np.ndarray:
    if S.shape[1] == 2:
        return np.log(S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0])
    return np.linalg.slogdet(S)[1]


def outliers_by_marginal(d2: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """Observations (K,) more likely outliers than not under the predicted particles, by a Monte
    Carlo estimate of their marginal likelihood.

    ``d2`` (K, M) are each observation's Mahalanobis distances squared from M particles (one
    sample each of the prediction), ``cut`` (K,) the mixture's cuts. The Gaussian part of the
    marginal likelihood, relative to its peak, is ``mean_m exp(-d2 / 2)``; the observation is an
    outlier when that is below ``exp(-cut)``. Unlike a Gaussian fitted to the particles, this
    holds for a cloud of several modes (half of the object sub-particles just redrawn around the
    observation, half where the object was believed).
    """
    top = (-0.5 * d2).max(axis=1)
    log_mean = top + np.log(np.exp(-0.5 * d2 - top[:, None]).mean(axis=1))
    return log_mean < -cut


def outliers_by_moments(nu: np.ndarray, S: np.ndarray, log_odds: float) -> tuple[np.ndarray, np.ndarray]:
    """(outlier mask (K,), NIS (K,)) of innovations ``nu`` (K, D) with covariances ``S`` (K, D, D):
    an outlier when ``eps u > (1 - eps) N(nu; 0, S)``, ``log_odds = log((1 - eps) / (eps u))``.

    Where the particles are spread much wider than the observation noise, few of them fall near
    it and the Monte Carlo estimate of :func:`outliers_by_marginal` is mostly zero; the Gaussian
    fitted to them is then the better estimate. The gate calls an observation an outlier only
    when both estimates do.
    """
    d2 = nis(nu, S)
    return 0.5 * d2 + 0.5 * (nu.shape[1] * LOG_2PI + _logdet(S)) > log_odds, d2


def landmark_checks(
    d2: np.ndarray,
    logw: np.ndarray,
    h_mean: np.ndarray,
    h_cov: np.ndarray,
    observer: np.ndarray,
    z: np.ndarray,
    cov: np.ndarray,
    log_odds: float,
    lost_maha: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What line 13's terms (``d2`` (M, K), ``logw`` (M, N), ``h_mean``, ``h_cov`` of
    :func:`occtrack.pfuclt.likelihood.landmark_terms`) tell about K landmark observations: their
    NIS (K,), which are outliers by their moments (:func:`outliers_by_moments` with ``log_odds``,
    (K,)) and which robots are suspect of being lost (:func:`occtrack.pfuclt.relocalise.suspect_robots`
    with ``lost_maha``, (N,) bool). One compiled call with numba, else :func:`landmark_checks_numpy`."""
    kernels = compiled()
    if kernels is None:
        return landmark_checks_numpy(d2, logw, h_mean, h_cov, observer, z, cov, log_odds, lost_maha)
    return kernels.landmark_checks(
        d2, logw, h_mean, h_cov, np.ascontiguousarray(observer, dtype=np.int64), z, cov, float(log_odds), lost_maha
    )


def landmark_checks_numpy(d2, logw, h_mean, h_cov, observer, z, cov, log_odds, lost_maha):
    """:func:`landmark_checks` in numpy."""
    nu, S = landmark_innovations(h_mean, h_cov, z, cov)
    far, d2_nis = outliers_by_moments(nu, S, log_odds)
    suspect = np.zeros(logw.shape[1], dtype=bool)
    suspect[suspect_robots(d2, logw, observer, lost_maha)] = True
    return d2_nis, far, suspect


def object_gate(
    robots: np.ndarray,
    object_particles: np.ndarray,
    observer: np.ndarray,
    z: np.ndarray,
    var: np.ndarray,
    log_odds: float,
    trig: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(outliers by their moments (J,), NIS (J,)) of J object observations: :func:`outliers_by_moments`
    of :func:`object_innovations` (arguments as there). One compiled call with numba (``trig``:
    the headings' cosine and sine, :func:`occtrack.pfuclt.likelihood.heading_trig`, if already
    known), else :func:`object_gate_numpy`."""
    kernels = compiled()
    if kernels is None:
        return object_gate_numpy(robots, object_particles, observer, z, var, log_odds)
    arguments = object_kernel_arguments(kernels, robots, trig, object_particles, observer, z, var)
    return kernels.object_gate(*arguments, float(log_odds))


def object_gate_numpy(robots, object_particles, observer, z, var, log_odds):
    """:func:`object_gate` in numpy."""
    nu, S = object_innovations(robots, object_particles, observer, z, var)
    return outliers_by_moments(nu, S, log_odds)
