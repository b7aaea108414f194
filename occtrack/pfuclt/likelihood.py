"""Observation log-likelihoods of Eq. 10 (Algorithm 1 lines 13, 20 and 22).

Observations are positions in the observing robot's frame: a landmark (x, y) with a full 2x2
covariance, the object (x, y, z) with diagonal variances (z is height above the ground, so it
does not depend on the robot's pose). Likelihoods are Gaussian and kept as logarithms without
their normalising constants: these are equal for every sub-particle of one observation and
cancel in the sorting, the argmax of line 20 and the normalisation of line 25.

Several robots' object likelihoods combine as Eq. 10's product (``combine="product"``, the
paper) or, as in the authors' code, as a sum of the unnormalised likelihoods (``"sum"``; see
:class:`~occtrack.pfuclt.choices.ObjectLikelihood`).

Observers are robot indices (0-based positions in ``meta.robots``), as in
:class:`~occtrack.pfuclt.estimator.StepInput`.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import ObjectLikelihood, values
from occtrack.pfuclt.kernels import compiled, object_kernel_arguments
from occtrack.pfuclt.robust import robust_loglik

OBJECT_LIKELIHOODS = values(ObjectLikelihood)


def _combine(per_robot: np.ndarray, combine: ObjectLikelihood) -> np.ndarray:
    """Log of the product (sum of logs) or of the sum (log-sum-exp) over axis 0."""
    if combine == ObjectLikelihood.PRODUCT:
        return per_robot.sum(axis=0)
    if combine == ObjectLikelihood.SUM:
        top = per_robot.max(axis=0)
        return top + np.log(np.exp(per_robot - top).sum(axis=0))
    raise ValueError(f"unknown object likelihood {combine!r}; choose one of {OBJECT_LIKELIHOODS}")


def heading_trig(robots: np.ndarray) -> np.ndarray:
    """(M, N, 2): cosine and sine of the headings of robot sub-particles ``robots`` (M, N, 3).

    The compiled kernels take them as an argument (``trig``) so that one iteration computes them
    once; the numpy versions compute their own.
    """
    kernels = compiled()
    if kernels is None:
        return np.stack([np.cos(robots[..., 2]), np.sin(robots[..., 2])], axis=-1)
    return kernels.heading_trig(np.ascontiguousarray(robots, dtype=np.float64))


def landmark_predictions(robots: np.ndarray, observer: np.ndarray, lm_xy: np.ndarray) -> np.ndarray:
    """(M, K, 2) predicted observations ``R(theta)^T (l - p)`` of K landmarks from every sub-particle.

    ``robots`` (M, N, 3) robot sub-particles; ``observer`` (K,) robot index n of each observer,
    ``lm_xy`` (K, 2) the landmark's map position.
    """
    p = robots[:, observer, :]  # (M, K, 3)
    rx = lm_xy[:, 0] - p[..., 0]
    ry = lm_xy[:, 1] - p[..., 1]
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    h = np.empty(p.shape[:2] + (2,))
    h[..., 0] = c * rx + s * ry
    h[..., 1] = c * ry - s * rx
    return h


def mahalanobis_2d(h: np.ndarray, z: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(M, K) Mahalanobis distances squared of observations ``z`` (K, 2) with covariances ``cov``
    (K, 3) = (var_x, var_y, cov_xy) from predictions ``h`` (M, K, 2)."""
    ex = z[:, 0] - h[..., 0]
    ey = z[:, 1] - h[..., 1]
    vx, vy, cxy = cov[:, 0], cov[:, 1], cov[:, 2]
    det = vx * vy - cxy * cxy
    return (vy * ex * ex - 2.0 * cxy * ex * ey + vx * ey * ey) / det


def landmark_mahalanobis(
    robots: np.ndarray, observer: np.ndarray, lm_xy: np.ndarray, z: np.ndarray, cov: np.ndarray
) -> np.ndarray:
    """(M, K) Mahalanobis distances squared of K landmark observations from every sub-particle.

    Arguments as :func:`landmark_predictions`, with ``z`` (K, 2) the measured position in the
    robot frame and ``cov`` (K, 3) = (var_x, var_y, cov_xy).
    """
    return mahalanobis_2d(landmark_predictions(robots, observer, lm_xy), z, cov)


def landmark_terms(
    robots: np.ndarray,
    observer: np.ndarray,
    lm_xy: np.ndarray,
    z: np.ndarray,
    cov: np.ndarray,
    cut=None,
    trig: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Line 13 and what it is made of, for K landmark observations: the Mahalanobis distances
    squared d2 (M, K), the log weights (M, N) of :func:`landmark_loglik` (with the outlier
    mixture when ``cut`` (K,) is given), and the mean (K, 2) and covariance (K, 2, 2) over the
    sub-particles of the predicted observations (for the innovations,
    :func:`occtrack.pfuclt.robust.landmark_innovations`). One compiled pass with numba
    (:mod:`occtrack.pfuclt.kernels`; ``trig``: :func:`heading_trig` of ``robots`` if already
    known), else :func:`landmark_terms_numpy`."""
    kernels = compiled()
    if kernels is None:
        return landmark_terms_numpy(robots, observer, lm_xy, z, cov, cut)
    robust = cut is not None
    return kernels.landmark_terms(
        np.ascontiguousarray(robots),
        heading_trig(robots) if trig is None else trig,
        np.ascontiguousarray(observer, dtype=np.int64),
        np.ascontiguousarray(lm_xy, dtype=np.float64),
        np.ascontiguousarray(z, dtype=np.float64),
        np.ascontiguousarray(cov, dtype=np.float64),
        np.ascontiguousarray(cut if robust else np.zeros(len(observer)), dtype=np.float64),
        robust,
        robots.shape[1],
    )


def landmark_terms_numpy(robots, observer, lm_xy, z, cov, cut=None):
    """:func:`landmark_terms` in numpy."""
    h = landmark_predictions(robots, observer, lm_xy)
    d2 = mahalanobis_2d(h, z, cov)
    ll = -0.5 * d2 if cut is None else robust_loglik(d2.T, cut).T
    mean = np.add.reduce(h, axis=0) / len(h)
    dev = (h - mean).transpose(1, 2, 0)
    return d2, per_robot_sum(ll, observer, robots.shape[1]), mean, dev @ dev.transpose(0, 2, 1) / len(h)


def per_robot_sum(values: np.ndarray, observer: np.ndarray, robots: int) -> np.ndarray:
    """(M, N): ``values`` (M, K) of K observations summed per observing robot index."""
    # A one-hot (K, N) product avoids a Python loop over robots.
    onehot = np.zeros((len(observer), robots))
    onehot[np.arange(len(observer)), observer] = 1.0
    return values @ onehot


def landmark_loglik(
    robots: np.ndarray,
    observer: np.ndarray,
    lm_xy: np.ndarray,
    z: np.ndarray,
    cov: np.ndarray,
    cut: np.ndarray | None = None,
) -> np.ndarray:
    """Line 13 (Eq. 13): ``log w^{[m], r_n} = sum_l log p(z^{r_n, l} | x^{[m], r_n}, L_map)``.

    Arguments as :func:`landmark_mahalanobis`. With ``cut`` (K,) each observation's likelihood
    is the outlier mixture of :mod:`occtrack.pfuclt.robust`, else the Gaussian.
    Returns (M, N); robots without observations get 0 (a neutral weight).
    """
    M, N, _ = robots.shape
    if len(observer) == 0:
        return np.zeros((M, N))
    d2 = landmark_mahalanobis(robots, observer, lm_xy, z, cov)
    ll = -0.5 * d2 if cut is None else robust_loglik(d2.T, cut).T
    return per_robot_sum(ll, observer, N)


def object_mahalanobis_pairs(
    robots: np.ndarray, object_particles: np.ndarray, observer: np.ndarray, z: np.ndarray, var: np.ndarray
) -> np.ndarray:
    """(J, M) Mahalanobis distances squared of J object observations on row-aligned pairs.

    Row m pairs robot sub-particles ``robots[m]`` with object sub-particle ``object_particles[m]``
    (M, 3); ``observer`` (J,) robot indices, ``z`` (J, 3) in the robot frame, ``var`` (J, 3).
    """
    p = robots[:, observer, :]  # (M, J, 3)
    rx, ry = object_particles[:, None, 0] - p[..., 0], object_particles[:, None, 1] - p[..., 1]
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    ex = z[:, 0] - (c * rx + s * ry)
    ey = z[:, 1] - (c * ry - s * rx)
    ez = z[:, 2] - object_particles[:, None, 2]
    return (ex * ex / var[:, 0] + ey * ey / var[:, 1] + ez * ez / var[:, 2]).T


def object_loglik_pairs(
    robots: np.ndarray,
    object_particles: np.ndarray,
    observer: np.ndarray,
    z: np.ndarray,
    var: np.ndarray,
    combine: ObjectLikelihood = ObjectLikelihood.PRODUCT,
    cut: np.ndarray | None = None,
    trig: np.ndarray | None = None,
) -> np.ndarray:
    """Line 22 (Eq. 14) on row-aligned pairs: ``sum_n log p(z^{r_n, O} | x^{[m], r_n}, x^{[m], O})`` (M,).

    Arguments as :func:`object_mahalanobis_pairs`; with ``cut`` (J,) the outlier mixture of
    :mod:`occtrack.pfuclt.robust` per observation, else the Gaussian. With numba and the product
    one compiled pass (:mod:`occtrack.pfuclt.kernels`; ``trig`` as in :func:`landmark_terms`), else
    :func:`object_loglik_pairs_numpy`.
    """
    if len(observer) == 0:
        return np.zeros(robots.shape[0])
    kernels = compiled()
    if kernels is not None and combine == ObjectLikelihood.PRODUCT:
        robust = cut is not None
        return kernels.object_pairs(
            *object_kernel_arguments(kernels, robots, trig, object_particles, observer, z, var),
            np.ascontiguousarray(cut if robust else np.zeros(len(observer)), dtype=np.float64),
            robust,
        )
    return object_loglik_pairs_numpy(robots, object_particles, observer, z, var, combine, cut)


def object_loglik_pairs_numpy(robots, object_particles, observer, z, var, combine=ObjectLikelihood.PRODUCT, cut=None):
    """:func:`object_loglik_pairs` in numpy."""
    if len(observer) == 0:
        return np.zeros(robots.shape[0])
    d2 = object_mahalanobis_pairs(robots, object_particles, observer, z, var)
    per = -0.5 * d2 if cut is None else robust_loglik(d2, cut)
    return _combine(per, combine)


def object_loglik_matrix(
    robots: np.ndarray,
    object_particles: np.ndarray,
    observer: np.ndarray,
    z: np.ndarray,
    var: np.ndarray,
    combine: ObjectLikelihood = ObjectLikelihood.PRODUCT,
) -> np.ndarray:
    """The (M, M) matrix ``LL[m, m'] = sum_n log p(z^{r_n, O} | x^{[m], r_n}, x^{[m'], O})`` (line 20).

    For robot pose (p, theta) and object o, the error in the robot frame is
    ``e_xy = R^T (q - o_xy)`` with ``q = p + R z_xy`` the object position that robot
    sub-particle m implies. Hence ``e^T D^-1 e = (q - o)^T A (q - o)`` with
    ``A = R D^-1 R^T``: a quadratic form in o. Expanding it,
    ``LL = G F^T`` with object features ``F = [1, ox, oy, ox^2, ox oy, oy^2, oz, oz^2]`` (M, 8)
    and per-row coefficients ``G`` (M, 8) summed over the observing robots: one (M, 8) x (8, M)
    product whatever N, and no (M, M, 3) temporaries. With ``combine="sum"`` each robot's
    (M, M) matrix is made from its own coefficients and the likelihoods are summed.
    """
    M = robots.shape[0]
    # Centre coordinates on the object cloud so the expanded form does not lose digits.
    centre = object_particles.mean(axis=0)
    o = object_particles - centre
    if combine not in OBJECT_LIKELIHOODS:
        raise ValueError(f"unknown object likelihood {combine!r}; choose one of {OBJECT_LIKELIHOODS}")
    per_robot = combine == ObjectLikelihood.SUM
    Gs = np.zeros((max(len(observer), 1) if per_robot else 1, M, 8))
    for j, n in enumerate(observer):
        G = Gs[j if per_robot else 0]
        p = robots[:, n, :]
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        zx, zy, zz = z[j]
        qx = p[:, 0] + c * zx - s * zy - centre[0]
        qy = p[:, 1] + s * zx + c * zy - centre[1]
        ivx, ivy, ivz = 1.0 / var[j, 0], 1.0 / var[j, 1], 1.0 / var[j, 2]
        a11 = c * c * ivx + s * s * ivy
        a22 = s * s * ivx + c * c * ivy
        a12 = c * s * (ivx - ivy)
        aqx = a11 * qx + a12 * qy
        aqy = a12 * qx + a22 * qy
        dz = zz - centre[2]
        G[:, 0] += qx * aqx + qy * aqy + dz * dz * ivz
        G[:, 1] -= 2.0 * aqx
        G[:, 2] -= 2.0 * aqy
        G[:, 3] += a11
        G[:, 4] += 2.0 * a12
        G[:, 5] += a22
        G[:, 6] -= 2.0 * dz * ivz
        G[:, 7] += ivz
    F = np.empty((M, 8))
    F[:, 0] = 1.0
    F[:, 1] = o[:, 0]
    F[:, 2] = o[:, 1]
    F[:, 3] = o[:, 0] * o[:, 0]
    F[:, 4] = o[:, 0] * o[:, 1]
    F[:, 5] = o[:, 1] * o[:, 1]
    F[:, 6] = o[:, 2]
    F[:, 7] = o[:, 2] * o[:, 2]
    Gs *= -0.5  # on the (M, 8) coefficients, not the (M, M) product
    if not per_robot:
        return Gs[0] @ F.T
    return _combine(Gs @ F.T, ObjectLikelihood.SUM)
