"""Target paths of the tracking simulation (Hausman et al. 2016, Sec. IV): the ``[trajectory]``
table of a scenario file, one settings class per ``kind``.

The paths themselves are computed in :mod:`occtrack.sim.trajectories`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Literal

from occtrack.config import setting

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class Figure8Trajectory:
    """Lissajous figure eight centred on ``center``: x = ax sin(w t), y = ay sin(2 w t)."""

    kind: Literal["figure8"] = setting("figure8", doc="trajectory kind")
    amplitude_x: float = setting(2.0, unit="m", doc="half width of the eight along x", min=0.0)
    amplitude_y: float = setting(1.0, unit="m", doc="half height of the eight along y", min=0.0)
    period: float = setting(
        12.0,
        unit="s",
        doc="time for one full eight (12 s: an evading target peaking at 1.05 m/s per axis, the quadrotors' "
        "per-axis bound, and 1.48 m/s in the plane)",
        min=0.0,
        exclusive_min=True,
    )
    center: Vec2 = setting((0.0, 0.0), unit="m", doc="centre of the eight")


@dataclass(frozen=True)
class SpiralTrajectory:
    """Archimedean spiral out of ``center``; radius grows to ``max_radius`` then circles."""

    kind: Literal["spiral"] = setting("spiral", doc="trajectory kind")
    max_radius: float = setting(
        0.8, unit="m", doc="final radius (0.8 m gives the paper's about 1.6 m x 1.6 m)", min=0.0
    )
    period: float = setting(
        6.0, unit="s", doc="time for one turn (6 s: 0.84 m/s on the outer circle)", min=0.0, exclusive_min=True
    )
    growth_time: float = setting(25.0, unit="s", doc="time to reach max_radius", min=0.0, exclusive_min=True)
    center: Vec2 = setting((0.0, 0.0), unit="m", doc="centre of the spiral")


@dataclass(frozen=True)
class RandomWalkTrajectory:
    """Random walk of fixed step length (seeded), reflected at the workspace's walls.

    With ``persistence`` 0 (the paper's walk) every step takes a uniformly random direction, so
    the target diffuses slowly (about 0.5 m in 300 steps of 0.03 m). With ``persistence`` p in
    (0, 1] the heading turns each step by an angle drawn uniformly in ``[-(1 - p) pi, (1 - p) pi]``:
    p = 0.9 turns at most 18 degrees per step and the target wanders across the workspace at
    ``step_length / dt``; p = 1 walks a straight line (until a wall reflects it)."""

    kind: Literal["random_walk"] = setting("random_walk", doc="trajectory kind")
    step_length: float = setting(0.03, unit="m", doc="distance moved per time step (paper: 0.03 m)", min=0.0)
    start: Vec2 = setting((0.0, 0.0), unit="m", doc="start position")
    persistence: float = setting(
        0.0,
        doc="heading persistence p: each step turns by at most (1 - p) pi; 0 is the paper's uniform direction, "
        "1 a straight line",
        min=0.0,
        max=1.0,
    )


@dataclass(frozen=True)
class WaypointsTrajectory:
    """A user's target path: ``[t, x, y]`` waypoints joined by straight lines (held at the last
    point, or repeated with ``repeat``). In a scenario file the points come inline or from a CSV
    file with header ``t,x,y`` (``file``, relative to the scenario file)."""

    kind: Literal["waypoints"] = setting("waypoints", doc="trajectory kind")
    points: tuple[Vec3, ...] = setting(
        ((0.0, 0.0, 0.0),), unit="s, m, m", doc="waypoints [t, x, y], times strictly increasing from t >= 0"
    )
    repeat: bool = setting(False, doc="start the path over after its last waypoint (period = last t)")

    def __post_init__(self) -> None:
        times = [p[0] for p in self.points]
        if not times:
            raise ValueError("points: at least one waypoint is needed")
        if times[0] < 0 or any(b <= a for a, b in itertools.pairwise(times)):
            raise ValueError("points: times must start at t >= 0 s and increase strictly")
        if self.repeat and times[-1] <= 0:
            raise ValueError("repeat: needs a last waypoint time > 0 s")


Trajectory = Figure8Trajectory | SpiralTrajectory | RandomWalkTrajectory | WaypointsTrajectory
TRAJECTORY_KINDS: dict[str, type] = {
    "figure8": Figure8Trajectory,
    "spiral": SpiralTrajectory,
    "random_walk": RandomWalkTrajectory,
    "waypoints": WaypointsTrajectory,
}


def trajectory_outside(trajectory: Trajectory, workspace: Vec4) -> str:
    """A description of the trajectory's part outside ``workspace``, or '' when it is inside."""
    x_min, x_max, y_min, y_max = workspace
    if isinstance(trajectory, Figure8Trajectory):
        cx, cy = trajectory.center
        box, what = (
            (
                cx - trajectory.amplitude_x,
                cx + trajectory.amplitude_x,
                cy - trajectory.amplitude_y,
                cy + trajectory.amplitude_y,
            ),
            "the figure eight",
        )
    elif isinstance(trajectory, SpiralTrajectory):
        (cx, cy), r = trajectory.center, trajectory.max_radius
        box, what = (cx - r, cx + r, cy - r, cy + r), "the spiral"
    elif isinstance(trajectory, RandomWalkTrajectory):
        box, what = (*(trajectory.start[0],) * 2, *(trajectory.start[1],) * 2), "the random walk's start"
    else:
        xs, ys = [p[1] for p in trajectory.points], [p[2] for p in trajectory.points]
        box, what = (min(xs), max(xs), min(ys), max(ys)), "a waypoint"
    inside = x_min <= box[0] and box[1] <= x_max and y_min <= box[2] and box[3] <= y_max
    return "" if inside else f"{what} (x {box[0]:g} to {box[1]:g} m, y {box[2]:g} to {box[3]:g} m)"
