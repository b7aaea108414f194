"""Re-localising a lost robot from its own landmark observations (our choice; see docs/pfuclt.md).

Paper Section VI-B shows PF-UCLT recovering a teammate's pose once its communication or vision
comes back, but does not say how. Algorithm 1 alone cannot do it with M = 250: while a teammate
is unheard its sub-particles are not predicted and resampling collapses its column to a few
copies; spreading them when it is heard again (``robot_lost_after``) scatters M points over
metres and radians, the sharp landmark likelihoods then pick the best few, typically tens of
cm off, and the odometry noise of a 1-cm step is far too small (and mostly along the direction of
travel) to move the cloud back. The error stays at 0.3-0.9 m indefinitely.

The remedy here is sensor resetting (Lenser & Veloso, ICRA 2000), the robot counterpart of the
object recovery that the authors' code uses for the object: when the best sub-particle of robot
n explains half or more of its landmark observations badly (Mahalanobis distance squared above
``robot_lost_maha``), poses are drawn that explain one or two of the observations; if the best
of them explains the observations better than that sub-particle (by ``robot_reset_margin`` in
log-likelihood, with the outlier mixture of :mod:`occtrack.pfuclt.robust`), a fraction of the
robot's sub-particles is replaced by them, before the weighting of lines 11-15. The test keeps a
gross outlier from resetting a well-localised robot, and catches a robot that explains one
landmark well on the wrong side of it and treats the other as the outlier. Everything else of
Algorithm 1 is unchanged; Property 3 (each robot weighed by its own observations) is what makes
it possible to redraw one robot's column without touching the others.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.motion import wrap_angle


def suspect_robots(d2: np.ndarray, logw: np.ndarray, landmark_observer: np.ndarray, threshold: float) -> np.ndarray:
    """Robot indices of the robots that may be lost: at its best sub-particle, at least half of
    its landmark observations have a Mahalanobis distance squared above ``threshold``.

    ``d2`` (M, K) are the distances of the K landmark observations from every sub-particle,
    ``logw`` (M, N) line 13's log landmark likelihoods (whose column maximum is each robot's
    best sub-particle), ``landmark_observer`` (K,) the robot index of each observation. A
    suspect is lost only if poses drawn from its observations explain them better
    (:func:`better_poses`): one gross outlier among good observations is then told apart from a
    robot that explains one landmark on the wrong side of it.
    """
    N = logw.shape[1]
    best = np.argmax(logw, axis=0)  # (N,) best row per robot
    far = d2[best[landmark_observer], np.arange(len(landmark_observer))] > threshold
    counts = np.bincount(landmark_observer, minlength=N)
    return np.flatnonzero((counts > 0) & (np.bincount(landmark_observer, weights=far, minlength=N) >= 0.5 * counts))


def better_poses(candidate_loglik: np.ndarray, best_loglik: float, margin: float) -> bool:
    """The best of the candidate poses' log-likelihoods (k,) beats the current best by ``margin``."""
    return bool(len(candidate_loglik)) and float(candidate_loglik.max()) > best_loglik + margin


def _noisy(z: np.ndarray, cov: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Draws of (x, y) observations ``z`` (k, 2) with covariances ``cov`` (k, 3) = (vx, vy, cxy)."""
    l11 = np.sqrt(cov[:, 0])
    l21 = cov[:, 2] / l11
    l22 = np.sqrt(np.maximum(cov[:, 1] - l21 * l21, 0.0))
    e = rng.standard_normal(z.shape)
    return np.column_stack([z[:, 0] + l11 * e[:, 0], z[:, 1] + l21 * e[:, 0] + l22 * e[:, 1]])


def _place(lm: np.ndarray, z: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Robot positions (k, 2) at headings ``theta`` that see landmarks ``lm`` (k, 2) at ``z`` (k, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack([lm[:, 0] - (c * z[:, 0] - s * z[:, 1]), lm[:, 1] - (s * z[:, 0] + c * z[:, 1])])


def reset_poses(
    current: np.ndarray, lm_xy: np.ndarray, z: np.ndarray, cov: np.ndarray, heading_std: float, rng: np.random.Generator
) -> np.ndarray:
    """New poses (k, 3) for ``current`` sub-particles (k, 3) from K landmark observations of one robot.

    ``lm_xy`` (K, 2) map positions, ``z`` (K, 2) observations in the robot frame, ``cov`` (K, 3).
    Each pose uses a fresh draw of the observation noise. With two or more observations, each
    pose takes two of them at random: the heading is the angle between the landmarks' bearing in
    the map and in the robot frame, the position the mean of what the two imply. With one
    observation the pose keeps its own heading (plus ``heading_std`` noise; after a spread
    these headings cover the circle) and moves to where that heading puts the landmark, so the
    poses lie on the circle of possible poses around the landmark.
    """
    k, K = len(current), len(z)
    if K == 1:
        theta = wrap_angle(current[:, 2] + heading_std * rng.standard_normal(k))
        zz = _noisy(np.repeat(z, k, axis=0), np.repeat(cov, k, axis=0), rng)
        return np.column_stack([_place(np.repeat(lm_xy, k, axis=0), zz, theta), theta])
    a = rng.integers(K, size=k)
    b = (a + rng.integers(1, K, size=k)) % K  # a second, distinct observation
    za, zb = _noisy(z[a], cov[a], rng), _noisy(z[b], cov[b], rng)
    dl, dz = lm_xy[b] - lm_xy[a], zb - za
    theta = wrap_angle(np.arctan2(dl[:, 1], dl[:, 0]) - np.arctan2(dz[:, 1], dz[:, 0]))
    pos = 0.5 * (_place(lm_xy[a], za, theta) + _place(lm_xy[b], zb, theta))
    return np.column_stack([pos, theta])
