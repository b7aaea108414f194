"""The object's motion model with velocity in each sub-particle (Algorithm 1 line 9, Eq. 9's last line).

Each object sub-particle m carries a position ``p`` and a velocity ``v`` (world frame). One
prediction over an iteration's actual time step ``dt`` is the constant-velocity model with
white acceleration, the acceleration held over the step (the discrete white-noise
acceleration model, Bar-Shalom et al. 2001, Sec. 6.3.2):

    a ~ N(0, diag(sh^2, sh^2, sv^2)),   p <- p + v dt + a dt^2 / 2,   v <- v + a dt,

with ``sh`` the stated horizontal acceleration std (meta.json ``target_accel_std``) and ``sv``
the vertical one (``target_vertical_accel_std``). This is the paper's real-data model
(Section VI: "constant velocity with zero-mean Gaussian acceleration"), with the velocity in
the state, as in the EKF and MMG-O of its reference [5], instead of a regression over past
estimates.

The object stays on the field, above the ground and below ``max_height`` (our choice): a
sub-particle that leaves that box is mirrored back and that velocity component reversed (an
elastic bounce). Without the bounds, an object unseen for a few seconds would be believed tens
of metres up, where the vertical noise's random walk takes it.

Sudden changes of velocity (kicks, bounces) are not modelled: they leave the sub-particles on
the old course until the object is found lost and redrawn around its observations
(:mod:`occtrack.pfuclt.object_track`). A jump-diffusion (a small fraction of
sub-particles drawing a large velocity change at each step) was tried and removed: at
M = 250 too few jumped sub-particles land near the new velocity, and the object error grew
by 10-20 % on four simulated datasets.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from occtrack.pfuclt.kernels import compiled

#: Default vertical acceleration std, m/s^2, about 2 g. A ball in the air falls at g = 9.81 m/s^2
#: and a bounce reverses its vertical velocity at once; a constant-velocity model can only absorb
#: both as acceleration noise. Over seven simulated datasets of three simulators (the project's
#: generator, tests/team_writer.py and the authors' randgen_omni_dataset; docs/pfuclt.md) the
#: median object error was 10.6 / 9.4 / 9.0 / 8.8 cm at 9.81 / 15 / 20 / 30 m/s^2, the robots'
#: 2.4-2.6 cm at all of them.
VERTICAL_ACCEL_STD = 20.0


@dataclass(frozen=True)
class ObjectDynamics:
    """Parameters of :func:`predict_constant_velocity` (SI units)."""

    horizontal_accel_std: float
    """std of the white acceleration on x and y, m/s^2 (meta.json ``target_accel_std``)."""
    vertical_accel_std: float = VERTICAL_ACCEL_STD
    """std of the white acceleration on z, m/s^2 (meta.json ``target_vertical_accel_std``)."""
    field: tuple[float, float, float, float] | None = None
    """[xmin, xmax, ymin, ymax], m: sub-particles are mirrored back inside; ``None``: no walls."""
    max_height: float | None = 3.0
    """Height above the ground, m, below which sub-particles are mirrored back; ``None``: no ceiling."""

    def __post_init__(self):
        if self.field is not None:  # a tuple of floats: hashable, so its box is made once (_box)
            object.__setattr__(self, "field", tuple(float(v) for v in self.field))


def _mirror(p: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Mirror positions ``p`` (M, 3) (in place) back into the box [lo, hi] (3,) and reverse the
    velocity components ``v`` (M, 3) that crossed. Nothing is done when all are inside."""
    if (p.min(axis=0) >= lo).all() and (p.max(axis=0) <= hi).all():
        return
    below, above = p < lo, p > hi
    p[:] = np.where(below, 2.0 * lo - p, np.where(above, 2.0 * hi - p, p))
    v[below | above] *= -1.0
    np.clip(p, lo, hi, out=p)  # a step longer than the box would still be outside


def predict_constant_velocity(
    position: np.ndarray, velocity: np.ndarray, dt: float, dynamics: ObjectDynamics, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Predict object sub-particles (positions (M, 3), velocities (M, 3)) over ``dt`` s; new arrays.

    With numba the arithmetic after the draw is one compiled loop (:mod:`occtrack.pfuclt.kernels`),
    on the same draws: the result is that of :func:`predict_constant_velocity_numpy`.
    """
    kernels = compiled()
    if kernels is None:
        return predict_constant_velocity_numpy(position, velocity, dt, dynamics, rng)
    a = rng.standard_normal((len(position), 3))
    lo, hi = _box(dynamics)
    return kernels.predict_constant_velocity(
        np.ascontiguousarray(position, dtype=float),
        np.ascontiguousarray(velocity, dtype=float),
        a,
        float(dt),
        float(dynamics.horizontal_accel_std),
        float(dynamics.vertical_accel_std),
        lo,
        hi,
    )


@functools.lru_cache(maxsize=64)
def _box(dynamics: ObjectDynamics) -> tuple[np.ndarray, np.ndarray]:
    """The box [lo, hi] (3,) the sub-particles are kept in, m (read-only arrays, made once per dynamics)."""
    inf = np.inf
    x0, x1, y0, y1 = (-inf, inf, -inf, inf) if dynamics.field is None else dynamics.field
    top = inf if dynamics.max_height is None else dynamics.max_height
    lo, hi = np.array([x0, y0, 0.0]), np.array([x1, y1, top])
    lo.flags.writeable = hi.flags.writeable = False
    return lo, hi


def predict_constant_velocity_numpy(
    position: np.ndarray, velocity: np.ndarray, dt: float, dynamics: ObjectDynamics, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`predict_constant_velocity` in numpy."""
    M = len(position)
    a = rng.standard_normal((M, 3))
    a[:, :2] *= dynamics.horizontal_accel_std
    a[:, 2] *= dynamics.vertical_accel_std
    p = position + velocity * dt + (0.5 * dt * dt) * a
    v = velocity + a * dt
    _mirror(p, v, *_box(dynamics))
    return p, v
