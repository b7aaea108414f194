"""Pair pruning: which measurements and occluders can matter within the horizon's reach (issue 12).

Hausman et al. 2016 (Sec. V) name the cost of checking every pair of quadrotors, n^2
measurements with n occluders each, and propose to "only check these pairs of the
quadrotors that are likely to observe each other in the time horizon". Before each plan:

* **Reach.** Over ``h`` steps the planned mean of quadrotor ``i`` stays inside
  ``mean_i +- (max_speed dt h + sigmas std_i)`` per axis (controls are bounded per axis, Eq. 2);
  the target's mean moves with its estimated velocity, from ``k = 1`` to ``k = h``, padded by
  ``sigmas`` of its position std. The padding is not needed for the plan itself (the planned
  mean is deterministic) but keeps the rule safe if a caller reuses one active set for a
  step or two.
* **Measurements.** Shadows only shrink the view, so the occlusion-aware signed distance is
  at least the frustum-only one, and :func:`occtrack.geometry.bounds.frustum_distance_lower_bound`
  over the reachable boxes bounds the availability of Eq. 7 from above:
  ``delta <= sigmoid(-a (sd_lo + m))`` with ``m`` the target margin for target measurements
  (0 otherwise) and ``a`` the smallest slope of the plan. A measurement whose bound is below
  ``threshold`` is dropped: its information weight ``delta^2 / r`` is at most
  ``threshold^2 = 1e-4`` of what the same measurement would give fully visible.
* **Occluders.** For a kept measurement, an occluder's term enters the signed distance as
  ``max(sd, term)``; it is dropped when it can never lie between camera and body within
  reach, or when the upper bound of its term is below the lower bound of the frustum's
  distance (then the maximum never picks it). Both rules are exact: the kept measurement's
  signed distance is unchanged at every reachable state.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from occtrack.geometry.bounds import frustum_distance_lower_bound, occluder_never_between, shadow_term_upper_bound
from occtrack.models import GLOBAL_CAMERA, TARGET, TeamModel
from occtrack.visibility import occluder_indices

#: ``auto`` prunes from this team size on. Below it the full CasADi problem is faster: its
#: one compiled function beats the structured evaluation's numpy and call overheads while
#: little can be pruned (docs/planner.md, "Large teams").
AUTO_MIN_QUADS = 10


class Pruning(enum.StrEnum):
    """Whether the planner drops the measurements and occluders that cannot matter."""

    ON = "on"
    OFF = "off"
    #: ``on`` for teams of at least :data:`AUTO_MIN_QUADS` quadrotors, ``off`` below.
    AUTO = "auto"

    def resolve(self, n_quads: int) -> Pruning:
        """``on`` or ``off`` for a team of ``n_quads``."""
        if self is Pruning.AUTO:
            return Pruning.ON if n_quads >= AUTO_MIN_QUADS else Pruning.OFF
        return self


@dataclass(frozen=True)
class PruningSettings:
    """How conservative pair pruning is (see the module doc)."""

    #: Availability (Eq. 7) below which a measurement is dropped; chosen by measuring the
    #: cost gap of the pruned plans (docs/planner.md, "Large teams").
    threshold: float = field(default=0.01, metadata={"unit": "1"})
    #: Padding of every reachable box in standard deviations of the belief's position.
    sigmas: float = field(default=3.0, metadata={"unit": "std"})

    def distance_threshold(self, slope: float) -> float:
        """Signed distance (m) beyond which ``delta < threshold`` at availability slope ``slope``."""
        return math.log(1.0 / self.threshold - 1.0) / slope


@dataclass(frozen=True)
class ActiveSet:
    """The measurements (indices into ``model.measurements``) and, per kept measurement, the
    quadrotors that may occlude it."""

    measurements: np.ndarray
    occluders: tuple[np.ndarray, ...]
    n_measurements: int

    @property
    def pruned_fraction(self) -> float:
        return 1.0 - len(self.measurements) / self.n_measurements

    @property
    def occluder_terms(self) -> int:
        return int(sum(len(o) for o in self.occluders))


@functools.lru_cache(maxsize=16)
def measurement_rows(model: TeamModel) -> tuple[np.ndarray, np.ndarray]:
    """Row of each measurement's camera and body in the position table of :func:`reach_boxes`:
    quadrotors ``0..n-1``, the target ``n``, the global camera ``n + 1``."""
    n = model.layout.n_quads
    cameras = np.array([n + 1 if m.camera == GLOBAL_CAMERA else m.camera for m in model.measurements])
    bodies = np.array([n if m.body == TARGET else m.body for m in model.measurements])
    return cameras, bodies


def full_active_set(model: TeamModel, occlusions: bool = True) -> ActiveSet:
    """Every measurement with every occluder: the unpruned problem."""
    occluders = tuple(np.array(occluder_indices(model, m) if occlusions else [], dtype=int) for m in model.measurements)
    count = len(model.measurements)
    return ActiveSet(np.arange(count), occluders, count)


def reach_boxes(
    model: TeamModel, mean: np.ndarray, cov: np.ndarray, horizon: int, sigmas: float
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes ``(lo, hi)``, shape ``(n + 2, 3)`` (m), holding every planned position within ``horizon``
    steps: the quadrotors, the target (on the ground) and the global camera (a point)."""
    layout = model.layout
    n = layout.n_quads
    mean, std = np.asarray(mean, float), np.sqrt(np.maximum(np.diag(np.asarray(cov, float)), 0.0))
    quads = mean[layout.quads].reshape(n, 3)
    pad = model.max_speed * model.dt * horizon + sigmas * std[layout.quads].reshape(n, 3)
    t = layout.target.start
    position, velocity = mean[t : t + 2], mean[t + 2 : t + 4]
    first, last = position + velocity * model.dt, position + velocity * model.dt * horizon
    target_pad = sigmas * std[t : t + 2]
    lo = np.vstack([quads - pad, [*(np.minimum(first, last) - target_pad), 0.0], model.global_camera])
    hi = np.vstack([quads + pad, [*(np.maximum(first, last) + target_pad), 0.0], model.global_camera])
    return lo, hi


def active_set(
    model: TeamModel,
    mean: np.ndarray,
    cov: np.ndarray,
    horizon: int,
    slope: float,
    margin: float,
    settings: PruningSettings = PruningSettings(),
    occlusions: bool = True,
) -> ActiveSet:
    """The measurements whose availability can exceed ``settings.threshold`` somewhere in reach,
    each with the occluders that can change its signed distance there (module doc)."""
    lo, hi = reach_boxes(model, mean, cov, horizon, settings.sigmas)
    cameras, bodies = measurement_rows(model)
    n = model.layout.n_quads
    sd_lo = frustum_distance_lower_bound(lo[cameras], hi[cameras], lo[bodies], hi[bodies], model.measurement_views)
    shifted = sd_lo + np.where(bodies == n, margin, 0.0)
    kept = np.flatnonzero(shifted <= settings.distance_threshold(slope))
    if not occlusions or n < 2:
        return ActiveSet(kept, tuple(np.array([], dtype=int) for _ in kept), len(cameras))
    c, b = cameras[kept][:, None], bodies[kept][:, None]
    quads = np.arange(n)[None, :]
    c_lo, c_hi, b_lo, b_hi = lo[c], hi[c], lo[b], hi[b]
    o_lo, o_hi = lo[:n][None, :, :], hi[:n][None, :, :]
    never = occluder_never_between(c_lo, c_hi, b_lo, b_hi, o_lo, o_hi)
    term = shadow_term_upper_bound(c_lo, c_hi, b_lo, b_hi, o_lo, o_hi, model.body_radius)
    matters = ~never & (term > sd_lo[kept][:, None]) & (quads != c) & (quads != b)
    return ActiveSet(kept, tuple(np.flatnonzero(row) for row in matters), len(cameras))
