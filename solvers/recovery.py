"""Finding a lost target again: a search that any planner hands over to and takes back from.

The belief-space planner of the paper assumes tracking never fails (Sec. III-A) and looks
only ``h`` steps ahead; once the target has left every camera's view, the availabilities of
Eq. 7 are flat and nothing pulls the team back. :class:`RecoveringPlanner` wraps a planner
and applies the loss criterion of :mod:`occtrack.tracking` to each belief it is given:

* while the target is tracked, the wrapped planner plans as usual;
* when the target's position std exceeds ``lost_std`` (status ``lost`` on that step), the
  team searches (status ``recovering``): every quadrotor climbs to the search altitude, where
  its camera sees the widest patch of ground, and the team lines its footprints up side by
  side. The probable region holds the belief's ``coverage_sigmas`` box about its mean and about
  the last confident estimate (a coasting estimate runs on at the last velocity; a target that
  turned is near where it was seen), inside the workspace. A line that covers the region holds
  over it; otherwise it sweeps the region in lawnmower passes at ``sweep_speed``, each pass
  planned over the region of its start (:meth:`TargetSearch.goals`);
* a sighting during the search (the target's std shrinking by 10 % in one step) hands the
  team to the wrapped planner, which closes in on the target (descends, centres the views);
  if no further sighting comes for ``hold_s``, the search resumes with a pass planned over
  the belief of that moment. The episode stays ``recovering`` until the std
  falls below ``found_std``; then the wrapped planner carries on as usual. Each switch starts
  the wrapped planner afresh (its warm start is stale).

Every quantity is computed from the belief and the team model, so a service that receives
beliefs searches the same way as the simulator.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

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
    coverage_sigmas: float = 2.0  # half-sizes of the swept region, in standard deviations of the belief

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


@dataclass(frozen=True)
class SweepPass:
    """One lawnmower pass of the line of footprints over a rectangle (m, world frame).

    The line lies along ``across`` and moves along ``along``; ``waypoints`` are the successive
    positions of its centre (the first is where the line was when the pass was planned)."""

    waypoints: np.ndarray
    along: np.ndarray
    across: np.ndarray

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())

    def point(self, travelled: float) -> np.ndarray:
        """The line's centre after ``travelled`` metres (the last waypoint beyond the end)."""
        segments = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)
        for k, length in enumerate(segments):
            if travelled <= length and length > 0.0:
                return self.waypoints[k] + (travelled / length) * (self.waypoints[k + 1] - self.waypoints[k])
            travelled -= length
        return self.waypoints[-1].copy()


def plan_pass(
    start: np.ndarray,
    centre: np.ndarray,
    axes: np.ndarray,
    half_sizes: np.ndarray,
    line_length: float,
    workspace: Workspace,
) -> SweepPass:
    """A pass over the rectangle ``centre + [-h_long, h_long] e_long x [-h_short, h_short] e_short``.

    ``axes`` holds the rectangle's unit axes as columns (long side first). The line lies
    across the long side and sweeps along it in lanes ``line_length`` apart, as many as the
    short side needs; the pass starts at the corner nearest to ``start``. Waypoints are kept
    inside the workspace."""
    along, across = axes[:, 0], axes[:, 1]
    h_long, h_short = max(float(half_sizes[0]), 0.0), max(float(half_sizes[1]), 0.0)
    spare = max(h_short - line_length / 2.0, 0.0)
    lanes = 1 if spare == 0.0 else int(math.ceil(2.0 * spare / line_length)) + 1
    offsets = np.linspace(-spare, spare, lanes)
    ends = []
    for index, offset in enumerate(offsets):
        first, last = (-h_long, h_long) if index % 2 == 0 else (h_long, -h_long)
        ends += [(first, offset), (last, offset)]
    local = np.array(ends)
    candidates = [local * np.array([sx, sy]) for sx in (1, -1) for sy in (1, -1)]
    corners = [centre + c[0, 0] * along + c[0, 1] * across for c in candidates]
    best = candidates[int(np.argmin([np.linalg.norm(c - start) for c in corners]))]
    points = np.array([workspace.clip(centre + a * along + b * across) for a, b in best])
    return SweepPass(np.vstack([start, points]), along, across)


class TargetSearch:
    """The search controls of :class:`RecoveringPlanner` (module docstring)."""

    def __init__(self, model: TeamModel, settings: SearchSettings) -> None:
        self.model, self.settings = model, settings
        n = model.layout.n_quads
        # Large teams share half the search altitude at most, so that nobody flies low.
        step = min(settings.altitude_step, 0.5 * settings.altitude / max(n - 1, 1))
        self.altitudes = settings.altitude - step * np.arange(n)
        # Half-width of the smallest footprint of the line (the lowest quadrotor's, the narrowest camera's), m.
        tan = min(min(view.tan_half_x, view.tan_half_y) for view in model.quad_views)
        self.half_width = max(float(self.altitudes.min()) * tan, 1e-3)
        self.line_length = 2.0 * self.half_width * n
        self.workspace = Workspace.from_bounds(settings.workspace)
        self.sighted_t = -math.inf
        self.last_seen = np.zeros(2)
        self._pass: SweepPass | None = None
        self._pass_t = 0.0
        self._last_std = math.inf

    def _std(self, cov: np.ndarray) -> float:
        p = self.model.layout.target_position
        return math.sqrt(float(np.trace(np.asarray(cov)[p, p])) / 2.0)

    def start(self, mean: np.ndarray, cov: np.ndarray, t: float, last_seen: np.ndarray | None = None) -> None:
        """Start a search at ``t`` (s) from the belief of that moment; ``last_seen`` (m) is the
        target's estimate when it was last tracked with confidence (default: the mean now)."""
        p = self.model.layout.target_position
        self.last_seen = self.workspace.clip(np.asarray(mean, float)[p] if last_seen is None else last_seen)
        self.sighted_t, self._last_std, self._pass = -math.inf, self._std(cov), None

    def observe(self, mean: np.ndarray, cov: np.ndarray, t: float) -> bool:
        """Whether the belief at ``t`` shows a sighting: the target's std shrank by more than
        ``sighting_drop`` in one step, which a target measurement does and a prediction cannot.
        A sighting ends the current pass: the next one is planned on the new belief."""
        std = self._std(cov)
        sighted = std < (1.0 - self.settings.sighting_drop) * self._last_std
        self._last_std = std
        if sighted:
            self.sighted_t, self._pass = t, None
            self.last_seen = self.workspace.clip(np.asarray(mean, float)[self.model.layout.target_position])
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

    def goals(self, mean: np.ndarray, cov: np.ndarray, t: float) -> np.ndarray:
        """Search point of every quadrotor, ``(n, 3)`` (m), at time ``t`` (s).

        The probable region is the smallest axis-aligned box, inside the workspace, that holds
        the ``coverage_sigmas`` box of the belief about its mean *and* about the last sighting:
        the estimate of a target nobody sees coasts on at its last velocity, while a target that
        turned is still near where it was seen. While the line of footprints covers the region
        the team holds it over the region's centre (right after a loss); otherwise the line sweeps
        the region in a lawnmower pass at ``sweep_speed``, and at the end of a pass the next is
        planned over the region of that moment, which has grown meanwhile."""
        layout = self.model.layout
        mean = np.asarray(mean, float)
        quads = mean[layout.quads].reshape(-1, 3)
        p = layout.target_position
        mean_xy, cov_xy = self.workspace.clip(mean[p]), np.asarray(cov, float)[p, p]
        centre, sizes = self.probable_region(mean_xy, cov_xy)
        if np.all(sizes <= [self.line_length / 2.0, self.half_width]) or np.all(
            sizes <= [self.half_width, self.line_length / 2.0]
        ):
            self._pass = None
            direction = np.array([1.0, 0.0]) if sizes[0] >= sizes[1] else np.array([0.0, 1.0])
            return self._line(centre, direction, quads)
        speed = self.settings.sweep_speed
        if self._pass is None or speed * (t - self._pass_t) >= self._pass.length:
            axes = np.eye(2) if sizes[0] >= sizes[1] else np.eye(2)[:, ::-1]
            ordered = sizes if sizes[0] >= sizes[1] else sizes[::-1]
            start = quads[:, :2].mean(axis=0)
            self._pass, self._pass_t = plan_pass(start, centre, axes, ordered, self.line_length, self.workspace), t
        centre = self._pass.point(speed * (t - self._pass_t))
        return self._line(centre, self._pass.across, quads)

    def probable_region(self, mean_xy: np.ndarray, cov_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre and half-sizes (x, y) of the probable region (see :meth:`goals`), m."""
        half = self.settings.coverage_sigmas * np.sqrt(np.maximum(np.diag(cov_xy), 0.0))
        low = np.minimum(mean_xy, self.last_seen) - half
        high = np.maximum(mean_xy, self.last_seen) + half
        low = np.maximum(low, [self.workspace.x_min, self.workspace.y_min])
        high = np.minimum(high, [self.workspace.x_max, self.workspace.y_max])
        return (low + high) / 2.0, np.maximum(high - low, 0.0) / 2.0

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

    def __getattr__(self, name: str):
        # Anything else is the wrapped planner's (e.g. the level-based topology_history).
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def reset(self) -> None:
        self.inner.reset()
        self.state = TrackingState.TRACKING
        self._inner_active = True
        self._last_confident: np.ndarray | None = None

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
            if math.sqrt(trace / 2.0) < self.settings.found_std:
                self._last_confident = mean[p].copy()
            return self.inner.plan(mean, cov, t)
        if previous is TrackingState.TRACKING:
            self.search.start(mean, cov, t, self._last_confident)
            self._inner_active = False
            controls, status = self.search.controls(mean, cov, t), PlanStatus.LOST
        elif self.search.observe(mean, cov, t) or t - self.search.sighted_t <= self.settings.hold_s:
            if not self._inner_active:
                self.inner.reset()
                self._inner_active = True
            inner = self.inner.plan(mean, cov, t)
            return Plan(inner.controls, replace(inner.stats, status=PlanStatus.RECOVERING))
        else:
            self._inner_active = False
            controls, status = self.search.controls(mean, cov, t), PlanStatus.RECOVERING
        return Plan(controls, PlanStats(status, solve_ms=(time.perf_counter() - started) * 1e3))
