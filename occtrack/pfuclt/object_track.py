"""The object sub-particles of PF-UCLT: their motion (Algorithm 1 line 9) and their recovery.

:class:`ObjectTrack` holds the (M, 3) positions and, for ``constant-velocity``, the (M, 3)
velocities of the object sub-particles; rows are particles, permuted together by the swap of
lines 19-21 and by resampling. Three motion models (:class:`~occtrack.pfuclt.choices.ObjectModel`):

- ``constant-velocity`` (default): :func:`~occtrack.pfuclt.object_motion.predict_constant_velocity`,
  with meta.json's ``target_accel_std`` (horizontal) and ``target_vertical_accel_std``;
- ``random-acceleration`` (paper V): ``x += a dt^2 / 2`` on every axis, no velocity;
- ``regressed-velocity`` (paper VI's implementation): one velocity for all sub-particles, the
  slope of a line through the last estimates made while the object was seen, plus the
  random acceleration.

**Loss and recovery** (our choice; the paper gives no details). The object is *unexplained*
while no object observation passes the outlier gate of :mod:`occtrack.pfuclt.robust`:
because nobody sees it, or because every observation disagrees with the sub-particles (it is
lost, e.g. after a kick or a bounce the motion model did not foresee). When an observation
arrives after more than ``object_lost_after`` s unexplained, or after
``object_lost_iterations`` iterations in a row in which the object was observed and every
observation was an outlier, a fraction ``recovery_fraction`` of the sub-particles is redrawn
where that observation puts the object (:meth:`ObjectTrack.redraw`), before the gate and the
swap. The other sub-particles stay, so an outlier that caused a redraw costs a few iterations:
the next observations choose between the two groups. It is a *reacquisition* if nothing was observed meanwhile, a
*reset* if the object was observed but not explained.
"""

from __future__ import annotations

import numpy as np

from occtrack.pfuclt.choices import ObjectModel, ObjectRecovery
from occtrack.pfuclt.estimator import StepInput
from occtrack.pfuclt.motion import VelocityRegressor, random_acceleration
from occtrack.pfuclt.object_motion import VERTICAL_ACCEL_STD, ObjectDynamics, predict_constant_velocity
from occtrack.pfuclt.settings import FilterSettings


def silverman_shrinkage(particles: int, dim: int) -> float:
    """Liu-West shrinkage ``a = sqrt(1 - h^2)`` for Silverman's bandwidth of a Gaussian kernel,
    ``h = (4 / (M (d + 2)))^(1 / (d + 4))`` (the regularised particle filter's optimal bandwidth,
    Musso, Oudjane and Le Gland 2001), for ``M`` particles of a ``d``-dimensional state."""
    h = (4.0 / (particles * (dim + 2))) ** (1.0 / (dim + 4))
    return float(np.sqrt(max(0.0, 1.0 - h * h)))


class ObjectTrack:
    """Object sub-particles and their motion model, for one PF-UCLT instance."""

    def __init__(self, meta, settings: FilterSettings, rng: np.random.Generator, t0: float):
        self.settings, self.rng = settings, rng
        M = settings.particles
        self.model = settings.object_model
        self.accel_std = meta.object_accel_std if settings.accel_std is None else float(settings.accel_std)
        vertical = settings.vertical_accel_std
        if vertical is None:
            vertical = VERTICAL_ACCEL_STD if meta.object_vertical_accel_std is None else meta.object_vertical_accel_std
        self.dynamics = ObjectDynamics(
            horizontal_accel_std=self.accel_std,
            vertical_accel_std=float(vertical),
            field=tuple(meta.field) if settings.object_in_field else None,
            max_height=settings.object_max_height if settings.object_in_field else None,
        )
        self.position = np.asarray(meta.initial_object) + np.asarray(meta.initial_object_std) * rng.standard_normal(
            (M, 3)
        )
        """(M, 3) object sub-particles (x, y, z), m, world frame."""
        self.velocity = None
        """(M, 3) their velocities, m/s (``constant-velocity`` only, else ``None``)."""
        if self.model == ObjectModel.CONSTANT_VELOCITY:
            self.velocity = settings.object_velocity_std * rng.standard_normal((M, 3))
        dim = 3 if self.velocity is None else 6
        self.shrinkage = silverman_shrinkage(M, dim) if settings.object_shrinkage is None else settings.object_shrinkage
        """Liu-West shrinkage ``a`` of :meth:`regularise` (1: none)."""
        self.regressor = VelocityRegressor(settings.velocity_window, max_age=settings.object_lost_after)
        self.last_explained = float(t0)
        """Time of the last iteration in which an object observation passed the gate, s."""
        self.observed_since_explained = False
        self.unexplained_iterations = 0
        """Consecutive iterations with object observations that were all outliers."""
        self.resets = 0
        """Redraws after the object was observed but not explained (lost)."""
        self.reacquisitions = 0
        """Redraws after the object was not observed (unseen)."""

    def predict(self, t_prev: float, dt: float) -> None:
        """Line 9 over ``dt`` s (Eq. 9's last line)."""
        if dt <= 0.0:
            return
        if self.model == ObjectModel.CONSTANT_VELOCITY:
            self.position, self.velocity = predict_constant_velocity(
                self.position, self.velocity, dt, self.dynamics, self.rng
            )
            return
        velocity = self.regressor.velocity(t_prev) if self.model == ObjectModel.REGRESSED_VELOCITY else None
        self.position = random_acceleration(self.position, dt, self.accel_std, self.rng, velocity)

    def permute(self, order: np.ndarray) -> None:
        """Rows ``order`` of the sub-particles (the swap of lines 19-21, or resampling)."""
        self.position = self.position[order]
        if self.velocity is not None:
            self.velocity = self.velocity[order]

    def regularise(self, resampled: np.ndarray) -> None:
        """Liu-West kernel shrinkage of the resampled sub-particles (positions and velocities):
        ``x <- a x + (1 - a) mean + sqrt(1 - a^2) L n``, ``L L^T`` their covariance, ``n`` standard
        normal. It keeps the cloud's mean and covariance and spreads the copies that resampling
        made of one row, which the object's own process noise (small for a slow object) would
        not do (Liu and West 2001, the regularised particle filter's moment-preserving form).
        ``resampled`` are the rows resampling kept; without a copied row nothing is done."""
        a = self.shrinkage
        state = self.position if self.velocity is None else np.hstack([self.position, self.velocity])
        if a >= 1.0 or len(state) <= state.shape[1] or np.bincount(resampled, minlength=1).max() <= 1:
            return
        mean = state.mean(axis=0)
        centred = state - mean
        cov = centred.T @ centred / (len(state) - 1)
        cov[np.diag_indices_from(cov)] += 1e-12
        try:
            L = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:  # a degenerate cloud (NaN or not positive): leave it
            return
        moved = mean + a * centred + self.rng.standard_normal(state.shape) @ (np.sqrt(1.0 - a * a) * L.T)
        self.position = np.ascontiguousarray(moved[:, :3])
        if self.velocity is not None:
            self.velocity = np.ascontiguousarray(moved[:, 3:])

    def needs_redraw(self, t: float) -> bool:
        """An observation arrived after more than ``object_lost_after`` s unexplained, or after
        ``object_lost_iterations`` iterations in a row whose observations were all outliers."""
        k = self.settings.object_lost_iterations
        return t - self.last_explained > self.settings.object_lost_after or (0 < k <= self.unexplained_iterations)

    def redraw(self, robots: np.ndarray, inp: StepInput) -> None:
        """Redraw a fraction of the sub-particles around this iteration's object observations.

        Each redrawn row m takes one observing robot at random and places the object where that
        row's robot sub-particle says the observation is (so robot uncertainty carries over),
        plus the observation noise (``gaussian``) or a uniform box (``box``, authors' code). Its
        velocity is drawn from N(0, ``object_velocity_std``^2).
        """
        s = self.settings
        if self.observed_since_explained:
            self.resets += 1
        else:
            self.reacquisitions += 1
        self.unexplained_iterations = 0
        M = len(self.position)
        k = int(round(s.recovery_fraction * M))
        if k == 0:
            return
        rows = self.rng.choice(M, size=k, replace=False)
        pick = self.rng.integers(len(inp.object_observer), size=k)
        pose = robots[rows, inp.object_observer[pick], :]
        z = inp.object_z[pick].copy()
        if s.recovery == ObjectRecovery.GAUSSIAN:
            z += np.sqrt(inp.object_var[pick]) * self.rng.standard_normal((k, 3))
        c, si = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        world = np.column_stack(
            [pose[:, 0] + c * z[:, 0] - si * z[:, 1], pose[:, 1] + si * z[:, 0] + c * z[:, 1], z[:, 2]]
        )
        if s.recovery == ObjectRecovery.BOX:
            world += self.rng.uniform(-s.recovery_box, s.recovery_box, (k, 3))
        self.position[rows] = world
        if self.velocity is not None:
            self.velocity[rows] = s.object_velocity_std * self.rng.standard_normal((k, 3))

    def observed(self, t: float, explained: bool) -> None:
        """Record an iteration with object observations, some of which passed the gate or not."""
        if explained:
            self.last_explained = t
            self.observed_since_explained = False
            self.unexplained_iterations = 0
        else:
            self.observed_since_explained = True
            self.unexplained_iterations += 1

    def estimate(self) -> np.ndarray:
        """Mean position (3,) of the (equally weighted) sub-particles."""
        return np.add.reduce(self.position, axis=0) / len(self.position)
