"""Motion models: robot odometry (Algorithm 1 line 7) and the object (line 9).

Odometry arrives as a body-frame pose increment (dx, dy, dtheta) since the previous odometry
row. It is decomposed as in Probabilistic Robotics (Thrun et al. 2005, Table 5.6):
``rot1 = atan2(dy, dx)``, ``trans = |(dx, dy)|``, ``rot2 = dtheta - rot1``, and each robot
sub-particle draws its own noisy (rot1, trans, rot2). A step backwards (dx < 0) is a
translation of negative sign, not a half turn: ``rot1 = atan2(-dy, -dx)``, ``trans = -|(dx, dy)|``
(see :func:`decompose`).

Two noise models are offered (:class:`~occtrack.pfuclt.choices.OdometryModel`):

- ``"variance"`` (default, the issue's and the textbook's): variances
  ``a1 rot1^2 + a2 trans^2``, ``a3 trans^2 + a4 (rot1^2 + rot2^2)``, ``a1 rot2^2 + a2 trans^2``.
- ``"linear-std"`` (the authors' code): standard deviations ``a1|rot1| + a2 trans``,
  ``a3 trans + a4|rot1 + rot2|``, ``a1|rot2| + a2 trans``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from occtrack.pfuclt.choices import ObjectModel, OdometryModel, values
from occtrack.pfuclt.kernels import compiled

ODOMETRY_MODELS = values(OdometryModel)
OBJECT_MODELS = values(ObjectModel)
#: The authors' linear-std alphas, used with ``linear-std`` when no alphas are given.
AUTHORS_LINEAR_STD_ALPHAS = (0.015, 0.1, 0.5, 0.001)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


#: Below this translation, m, an increment counts as a rotation in place (rot1 = 0).
MIN_TRANS = 1e-3


def decompose(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split body-frame increments (..., 3) into (rot1, trans, rot2) of Table 5.6.

    ``trans`` carries the sign of the step: a step with dx < 0 (backwards) has
    ``rot1 = atan2(-dy, -dx)`` in (-pi/2, pi/2] and ``trans = -|(dx, dy)|``. Taking atan2 of a
    backward step instead gives rot1 near +-pi and rot2 near -+pi: the same pose change, but
    Table 5.6's rot1- and rot2-proportional noise then spreads the heading by tens of mrad per
    step (a real odometry row of 12 mm with 6 mm noise is backwards 2 % of the time).

    For a rotation in place, atan2 of a noise-sized (dx, dy) is an arbitrary angle and would
    put a large spurious rot1 (and rot1-proportional noise) on every sub-particle, so below
    :data:`MIN_TRANS` the rotation is all in rot2 (as ROS amcl does).
    """
    d = np.asarray(d, dtype=float)
    backward = d[..., 0] < 0.0
    sign = np.where(backward, -1.0, 1.0)
    length = np.hypot(d[..., 0], d[..., 1])
    rot1 = np.where(length >= MIN_TRANS, np.arctan2(sign * d[..., 1], sign * d[..., 0]), 0.0)
    rot2 = wrap_angle(d[..., 2] - rot1)
    return rot1, sign * length, rot2


def compose(rot1: np.ndarray, trans: np.ndarray, rot2: np.ndarray) -> np.ndarray:
    """Inverse of :func:`decompose`: body-frame increment (..., 3)."""
    return np.stack([trans * np.cos(rot1), trans * np.sin(rot1), wrap_angle(rot1 + rot2)], axis=-1)


def team_alphas(meta, robot_ids, model: OdometryModel, alphas=None) -> np.ndarray:
    """(N, 4) odometry alphas of the robots ``robot_ids``, in that order.

    ``alphas`` given: the same for every robot; else the authors' for ``linear-std``, else
    meta.json's ``odometry_noise`` of each robot id.
    """
    N = len(robot_ids)
    if alphas is not None:
        return np.tile(np.asarray(alphas, dtype=float), (N, 1))
    if model == OdometryModel.LINEAR_STD:
        return np.tile(np.asarray(AUTHORS_LINEAR_STD_ALPHAS), (N, 1))
    return np.asarray([meta.odometry_noise[int(r)] for r in robot_ids], dtype=float)


def odometry_std(rot1, trans, rot2, alphas: np.ndarray, model: OdometryModel = OdometryModel.VARIANCE):
    """Noise standard deviations of (rot1, trans, rot2); ``alphas`` (..., 4) broadcasts.

    They depend on the length of the step, not its sign (``trans`` < 0 is a step backwards).
    """
    trans = np.abs(trans)
    a = np.asarray(alphas, dtype=float)
    a1, a2, a3, a4 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    if model == OdometryModel.VARIANCE:
        s1 = np.sqrt(a1 * rot1**2 + a2 * trans**2)
        st = np.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2))
        s2 = np.sqrt(a1 * rot2**2 + a2 * trans**2)
    elif model == OdometryModel.LINEAR_STD:
        s1 = a1 * np.abs(rot1) + a2 * trans
        st = a3 * trans + a4 * np.abs(rot1 + rot2)
        s2 = a1 * np.abs(rot2) + a2 * trans
    else:
        raise ValueError(f"unknown odometry model {model!r}; choose one of {ODOMETRY_MODELS}")
    return s1, st, s2


def noisy_increment(
    d: np.ndarray, alphas: np.ndarray, model: OdometryModel, rng: np.random.Generator, size: tuple[int, ...] = ()
) -> np.ndarray:
    """Draw noisy versions of increments ``d`` (K, 3): result ``size + (K, 3)``.

    This is ``sample_motion_model_odometry`` of Table 5.6 before it is applied to a pose;
    the generator uses it to corrupt true odometry, the filter to spread sub-particles.
    """
    rot1, trans, rot2 = decompose(d)
    s1, st, s2 = odometry_std(rot1, trans, rot2, alphas, model)
    shape = tuple(size) + rot1.shape
    r1 = rot1 + s1 * rng.standard_normal(shape)
    tr = trans + st * rng.standard_normal(shape)
    r2 = rot2 + s2 * rng.standard_normal(shape)
    return np.stack([r1, tr, r2], axis=-1)


def apply_rtr(poses: np.ndarray, rtr: np.ndarray) -> np.ndarray:
    """Move poses (..., 3) by (rot1, trans, rot2) triples (..., 3); returns new poses."""
    heading = poses[..., 2] + rtr[..., 0]
    out = np.empty_like(poses)
    out[..., 0] = poses[..., 0] + rtr[..., 1] * np.cos(heading)
    out[..., 1] = poses[..., 1] + rtr[..., 1] * np.sin(heading)
    out[..., 2] = wrap_angle(heading + rtr[..., 2])
    return out


def sample_odometry(
    poses: np.ndarray, d: np.ndarray, alphas: np.ndarray, model: OdometryModel, rng: np.random.Generator
) -> np.ndarray:
    """Line 7, ``sample_robot_motion_model``: predict robot sub-particles ``poses`` (M, K, 3) of K
    robots with their increments ``d`` (K, 3) (Eq. 9, one robot's line each); new array.

    ``alphas`` is (K, 4), one row per robot. Every sub-particle draws independent noise. With
    numba the decomposition and the arithmetic after the draw are one compiled loop
    (:mod:`occtrack.pfuclt.kernels`), on the same draws: the result is that of
    :func:`sample_odometry_numpy`.
    """
    out = np.array(poses, dtype=float)
    predict_robots(out, np.arange(out.shape[1]), d, alphas, model, rng)
    return out


def predict_robots(
    robots: np.ndarray,
    idx: np.ndarray,
    d: np.ndarray,
    alphas: np.ndarray,
    model: OdometryModel,
    rng: np.random.Generator,
) -> None:
    """:func:`sample_odometry` in place on the columns ``idx`` (K,) of ``robots`` (M, N, 3), a
    C-contiguous float array; ``d`` (K, 3) and ``alphas`` (K, 4) per column."""
    kernels = compiled()
    if kernels is None:
        robots[:, idx, :] = sample_odometry_numpy(robots[:, idx, :], d, alphas, model, rng)
        return
    if model not in ODOMETRY_MODELS:
        raise ValueError(f"unknown odometry model {model!r}; choose one of {ODOMETRY_MODELS}")
    e = rng.standard_normal((3, robots.shape[0], len(idx)))  # the draws of noisy_increment, in its order
    kernels.predict_robots(
        robots,
        np.asarray(idx, dtype=np.int64),
        np.ascontiguousarray(d, dtype=float),
        np.ascontiguousarray(alphas, dtype=float),
        model == OdometryModel.LINEAR_STD,
        MIN_TRANS,
        e,
    )


def sample_odometry_numpy(
    poses: np.ndarray, d: np.ndarray, alphas: np.ndarray, model: OdometryModel, rng: np.random.Generator
) -> np.ndarray:
    """:func:`sample_odometry` in numpy."""
    rtr = noisy_increment(d, alphas, model, rng, size=(poses.shape[0],))
    return apply_rtr(poses, rtr)


def random_acceleration(
    object_particles: np.ndarray,
    dt: float,
    accel_std: float,
    rng: np.random.Generator,
    velocity: np.ndarray | None = None,
) -> np.ndarray:
    """Line 9, ``sample_object_motion_model`` (Eq. 9's last line): ``x += v dt + a dt^2 / 2`` with
    ``a ~ N(0, accel_std^2)`` per axis, for object sub-particles (M, 3).

    Without ``velocity`` this is the paper's simulation model (Section V: "adding a zero mean
    Gaussian acceleration"); with it, the real-data model of Section VI (constant velocity
    plus Gaussian acceleration).
    """
    out = object_particles + (0.5 * accel_std * dt * dt) * rng.standard_normal(object_particles.shape)
    if velocity is not None:
        out += np.asarray(velocity, dtype=float) * dt
    return out


class VelocityRegressor:
    """Object velocity from a least-squares line through recent object estimates (Section VI).

    Only estimates made while some robot saw the object are used; when the newest is older than
    ``max_age`` s the velocity is taken as zero, so an unseen object is not extrapolated forever.
    """

    def __init__(self, window: int = 10, max_age: float = 0.5):
        self.window = int(window)
        self.max_age = float(max_age)
        self._t: deque[float] = deque(maxlen=self.window)
        self._x: deque[np.ndarray] = deque(maxlen=self.window)

    def add(self, t: float, estimate: np.ndarray) -> None:
        self._t.append(float(t))
        self._x.append(np.asarray(estimate, dtype=float).copy())

    def velocity(self, t_now: float) -> np.ndarray:
        if len(self._t) < 2 or t_now - self._t[-1] > self.max_age:
            return np.zeros(3)
        t = np.asarray(self._t)
        x = np.asarray(self._x)
        tc = t - t.mean()
        denom = float(tc @ tc)
        if denom <= 0.0:
            return np.zeros(3)
        return tc @ (x - x.mean(axis=0)) / denom
