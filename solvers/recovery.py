"""Finding a lost target again: a search that any planner hands over to and takes back from.

The belief-space planner of the paper assumes tracking never fails (Sec. III-A) and looks
only ``h`` steps ahead; once the target has left every camera's view, the availabilities of
Eq. 7 are flat and nothing pulls the team back. :class:`RecoveringPlanner` wraps a planner
and applies the loss criterion of :mod:`occtrack.tracking` to each belief it is given:

* while the target is tracked, the wrapped planner plans as usual;
* when the target's position std exceeds ``lost_std`` (status ``lost`` on that step), the
  team searches (status ``recovering``): every quadrotor climbs to the search altitude, where
  its camera sees the widest patch of ground, the team lines its footprints up side by side,
  and the line sweeps outwards from where the target was last known along a spiral whose turns
  are one line apart (:meth:`TargetSearch.goals`), at ``sweep_speed``, inside the workspace.
  The constant-velocity estimate of a target nobody sees coasts on at its last velocity, so
  the search is anchored on the last estimate that measurements supported, and re-anchored on
  every new sighting;
* a sighting during the search (the target's std shrinking by 10 % in one step) hands the
  team to the wrapped planner, which closes in on the target (descends, centres the views)
  while the search waits, re-anchored on the new estimate; if no further sighting comes for
  ``hold_s``, the search resumes from there. The episode stays ``recovering`` until the std
  falls below ``found_std``; then the wrapped planner carries on as usual. Each switch starts
  the wrapped planner afresh (its warm start is stale).

Every quantity is computed from the belief and the team model, so a service that receives
beliefs searches the same way as the simulator.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from occtrack.models import TeamModel
from occtrack.tracking import TrackingState, Workspace, next_state
from solvers.base import Plan, Planner, PlanStats, PlanStatus


@dataclass(frozen=True)
class SearchSettings:
    """How the team searches for a lost target (SI units)."""

    lost_std: float = 0.15  # m, see occtrack.tracking
    found_std: float = 0.1  # m
    altitude: float = 2.9  # m, of the highest quadrotor; the others 0.2 m below each other
    workspace: tuple[float, float, float, float] = (-5.0, 5.0, -5.0, 5.0)  # m
    sweep_speed: float = 0.8  # m/s of the line of footprints along its lanes
    gain: float = 2.0  # 1/s, proportional gain towards each quadrotor's search point
    altitude_step: float = 0.2  # m between the quadrotors' search altitudes
    sighting_drop: float = 0.1  # relative drop of the target's std in one step that counts as a sighting
    hold_s: float = 1.0  # s after a sighting during which the wrapped planner tracks the target
    chase_coverage: float = 0.8  # follow the estimate while the line would cover this share of the belief

    @classmethod
    def from_scenario(cls, scenario) -> SearchSettings:
        tracking = scenario.tracking
        return cls(
            lost_std=tracking.lost_std,
            found_std=tracking.found_std,
            altitude=scenario.search_altitude,
            workspace=tuple(tracking.workspace),
            sweep_speed=scenario.quadrotors.max_speed,
        )


def spiral_point(spacing: float, travelled: float) -> tuple[float, float]:
    """Point at arc length ``travelled`` (m) of the Archimedean spiral ``r = spacing theta / (2 pi)``
    out of the origin (successive turns ``spacing`` apart); with ``s ~ b theta^2 / 2`` for
    ``b = spacing / (2 pi)``, a point moving at speed v along the spiral covers a band of width
    ``spacing`` at ``v spacing`` m^2/s."""
    b = spacing / (2.0 * math.pi)
    theta = math.sqrt(2.0 * max(travelled, 0.0) / b)
    return b * theta, theta


#: Standard-normal samples on a fixed 16 x 16 grid of quantiles, for coverage shares.
_QUANTILES = [NormalDist().inv_cdf((k + 0.5) / 16.0) for k in range(16)]
_NORMAL_SAMPLES = np.array([[a, b] for a in _QUANTILES for b in _QUANTILES])


class TargetSearch:
    """The search controls of :class:`RecoveringPlanner` (module docstring)."""

    def __init__(self, model: TeamModel, settings: SearchSettings) -> None:
        self.model, self.settings = model, settings
        n = model.layout.n_quads
        self.altitudes = settings.altitude - settings.altitude_step * np.arange(n)
        view = model.view
        # Half-width of the smallest footprint of the line (the lowest quadrotor's), m.
        self.half_width = max(float(self.altitudes.min()) * min(view.tan_half_x, view.tan_half_y), 1e-3)
        self.line_width = 2.0 * self.half_width * n
        self.workspace = Workspace.from_bounds(settings.workspace)
        self.max_radius = float(np.linalg.norm(self.workspace.sides))
        self.anchor = np.zeros(2)
        self.anchor_t = 0.0
        self.sighted_t = -math.inf
        self.spiral_t: float | None = None
        self._last_std = math.inf

    def _std(self, cov: np.ndarray) -> float:
        p = self.model.layout.target_position
        return math.sqrt(float(np.trace(np.asarray(cov)[p, p])) / 2.0)

    def start(self, mean: np.ndarray, cov: np.ndarray, t: float) -> None:
        """Start a search from the target's estimate at ``t`` (s), where it was last known."""
        self.anchor = self.workspace.clip(np.asarray(mean, float)[self.model.layout.target_position])
        self.anchor_t, self.sighted_t, self._last_std = t, -math.inf, self._std(cov)
        self.spiral_t: float | None = None

    def observe(self, mean: np.ndarray, cov: np.ndarray, t: float) -> bool:
        """Whether the belief at ``t`` shows a sighting: the target's std shrank by more than
        ``sighting_drop`` in one step, which a target measurement does and a prediction cannot.
        A sighting moves the anchor to the new estimate and restarts the spiral there."""
        std = self._std(cov)
        sighted = std < (1.0 - self.settings.sighting_drop) * self._last_std
        self._last_std = std
        if sighted:
            self.anchor = self.workspace.clip(np.asarray(mean, float)[self.model.layout.target_position])
            self.anchor_t = self.sighted_t = t
        return sighted

    def _line(self, centre: np.ndarray, direction: np.ndarray, quads: np.ndarray) -> np.ndarray:
        """Search points ``(n, 3)``: the footprints side by side along ``direction`` about
        ``centre``, each quadrotor to the slot in its own order along the line (no crossings)."""
        n, a = self.model.layout.n_quads, self.half_width
        offsets = (np.arange(n) - (n - 1) / 2.0) * 2.0 * a
        slots = centre + offsets[:, None] * direction[None, :]
        goals = np.empty((n, 3))
        goals[np.argsort(quads[:, :2] @ direction, kind="stable"), :2] = self.workspace.clip(slots)
        goals[:, 2] = self.altitudes
        return goals

    def covered_fraction(self, goals: np.ndarray, mean_xy: np.ndarray, cov_xy: np.ndarray) -> float:
        """Share of the target's Gaussian position belief inside the footprints at ``goals``
        (fixed quasi-random samples of the standard normal, so the rule is deterministic)."""
        chol = np.linalg.cholesky(0.5 * (cov_xy + cov_xy.T) + 1e-12 * np.eye(2))
        points = mean_xy + _NORMAL_SAMPLES @ chol.T
        inside = np.zeros(len(points), dtype=bool)
        view = self.model.view
        for x, y, z in goals:
            hx, hy = z * view.tan_half_x, z * view.tan_half_y
            inside |= (np.abs(points[:, 0] - x) <= hx) & (np.abs(points[:, 1] - y) <= hy)
        return float(inside.mean())

    def goals(self, mean: np.ndarray, cov: np.ndarray, t: float) -> np.ndarray:
        """Search point of every quadrotor, ``(n, 3)`` (m), at time ``t`` (s).

        While the line of footprints, centred on the estimate and laid along the major axis of
        its covariance, would cover at least ``chase_coverage`` of the target's position belief,
        the team follows the estimate (right after a loss the belief is still narrow). Beyond
        that the belief is too wide to watch at once, and the centre of the line runs out of the
        anchor (the last sighting) along a spiral whose turns are one line width apart; the line
        lies along the radius, so the spiral's turns tile the plane around the anchor."""
        layout = self.model.layout
        mean = np.asarray(mean, float)
        quads = mean[layout.quads].reshape(-1, 3)
        p = layout.target_position
        mean_xy, cov_xy = mean[p], np.asarray(cov, float)[p, p]
        values, vectors = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
        chase = self._line(self.workspace.clip(mean_xy), vectors[:, 1], quads)
        if self.covered_fraction(chase, mean_xy, cov_xy) >= self.settings.chase_coverage:
            self.spiral_t = t
            return chase
        if self.spiral_t is None:
            self.spiral_t = t
        travelled = self.settings.sweep_speed * (t - max(self.anchor_t, self.spiral_t))
        radius, angle = spiral_point(self.line_width, travelled)
        if radius > self.max_radius:  # the whole workspace was swept: start over
            period = 0.5 * self.max_radius**2 * 2.0 * math.pi / self.line_width
            radius, angle = spiral_point(self.line_width, travelled % period)
        radial = np.array([math.cos(angle), math.sin(angle)])
        return self._line(self.anchor + radius * radial, radial, quads)

    def controls(self, mean: np.ndarray, cov: np.ndarray, t: float) -> np.ndarray:
        """Velocity commands ``(1, n, 3)`` (m/s) towards the search points, inside the bounds."""
        quads = np.asarray(mean, float)[self.model.layout.quads].reshape(-1, 3)
        return self.model.clip_controls(self.settings.gain * (self.goals(mean, cov, t) - quads))[None]


class RecoveringPlanner:
    """``inner`` while the target is tracked, :class:`TargetSearch` while it is lost."""

    def __init__(self, inner: Planner, model: TeamModel, settings: SearchSettings) -> None:
        self.inner, self.model, self.settings = inner, model, settings
        self.name = inner.name
        self.search = TargetSearch(model, settings)
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.state = TrackingState.TRACKING
        self._inner_active = True

    def plan(self, mean: np.ndarray, cov: np.ndarray, t: float) -> Plan:
        started = time.perf_counter()
        mean, cov = np.asarray(mean, float), np.asarray(cov, float)
        p = self.model.layout.target_position
        trace = float(np.trace(cov[p, p]))
        previous, self.state = (
            self.state,
            next_state(self.state, trace, self.settings.lost_std, self.settings.found_std),
        )
        if self.state is TrackingState.TRACKING:
            if previous is TrackingState.LOST and not self._inner_active:
                self.inner.reset()
            self._inner_active = True
            return self.inner.plan(mean, cov, t)
        if previous is TrackingState.TRACKING:
            self.search.start(mean, cov, t)
            self._inner_active = False
            controls, status = self.search.controls(mean, cov, t), PlanStatus.LOST
        elif self.search.observe(mean, cov, t) or t - self.search.sighted_t <= self.settings.hold_s:
            if not self._inner_active:
                self.inner.reset()
                self._inner_active = True
            inner = self.inner.plan(mean, cov, t)
            stats = inner.stats
            return Plan(
                inner.controls,
                PlanStats(PlanStatus.RECOVERING, stats.iterations, stats.qp_iterations, stats.solve_ms, stats.cost),
            )
        else:
            self._inner_active = False
            controls, status = self.search.controls(mean, cov, t), PlanStatus.RECOVERING
        return Plan(controls, PlanStats(status, solve_ms=(time.perf_counter() - started) * 1e3))
