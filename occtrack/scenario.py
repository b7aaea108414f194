"""Scenario settings of the tracking simulation (Hausman et al. 2016, Sec. IV) and their TOML files.

A scenario file (``scenarios/*.toml``) has the top-level keys ``name``, ``steps`` and ``dt``
and the tables ``[camera]``, ``[global_camera]``, ``[quadrotors]``, ``[target]``,
``[trajectory]``, ``[tracking]`` and ``[planner]``. Every key, its unit and its default is listed by
``occtrack scenario-keys`` and in ``docs/scenarios.md``. Unknown keys and out-of-range
values are rejected with an :class:`~occtrack.errors.InputError` that names the key.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from occtrack.config import describe, from_mapping, setting, to_mapping
from occtrack.errors import InputError
from occtrack.trajectory_settings import (  # noqa: F401  (re-exported: part of a scenario's vocabulary)
    TRAJECTORY_KINDS,
    Figure8Trajectory,
    RandomWalkTrajectory,
    SpiralTrajectory,
    Trajectory,
    Vec2,
    Vec3,
    Vec4,
    WaypointsTrajectory,
    trajectory_outside,
)


@dataclass(frozen=True)
class CameraSettings:
    """A down-looking camera that sees a truncated pyramid (paper Sec. III-D, Fig. 3).

    The default half-angle is a narrow 0.35 rad (the paper says "very narrow" without a number);
    the noise growth ``k`` = 1 m^-2 makes the standard deviation double near 1.2 m and reach
    0.18 m at the 3 m far plane, so distance matters across the working range. Hausman's
    earlier tracker used k = 5 with sigma = 0.03 m, which leaves almost no information at 2 m.
    """

    half_angle_x: float = setting(
        0.35,
        unit="rad",
        doc="half field-of-view angle about the camera's y axis (spans x)",
        min=0.0,
        max=1.5,
        exclusive_min=True,
    )
    half_angle_y: float = setting(
        0.35,
        unit="rad",
        doc="half field-of-view angle about the camera's x axis (spans y)",
        min=0.0,
        max=1.5,
        exclusive_min=True,
    )
    near: float = setting(0.05, unit="m", doc="nearest visible depth below the camera", min=0.0)
    far: float = setting(
        3.0,
        unit="m",
        doc="farthest visible depth below the camera (the pyramid is 3 m deep in the paper)",
        min=0.0,
        exclusive_min=True,
    )
    noise_std: float = setting(
        0.02,
        unit="m",
        doc="measurement standard deviation at zero distance (sigma of R = sigma^2 (1 + k^2 d^4) I)",
        min=0.0,
        exclusive_min=True,
    )
    noise_growth: float = setting(
        1.0,
        unit="1/m^2",
        doc="k of R = sigma^2 (1 + k^2 d^4) I: quartic growth of the covariance with distance",
        min=0.0,
    )

    def __post_init__(self) -> None:
        if self.near >= self.far:
            raise ValueError(f"near: must be smaller than far ({self.far} m), got {self.near} m")


@dataclass(frozen=True)
class GlobalCameraSettings:
    """The fixed global down-looking camera (paper Sec. IV: 4 m above the origin)."""

    position: Vec3 = setting((0.0, 0.0, 4.0), unit="m", doc="camera position in the world frame")


@dataclass(frozen=True)
class QuadrotorSettings:
    """The team of quadrotors: single integrators with velocity controls (paper Sec. III-B.3)."""

    count: int = setting(3, doc="number of quadrotors", min=1, max=64)
    initial_positions: tuple[Vec3, ...] = setting(
        (),
        unit="m",
        doc="start positions, one [x, y, z] per quadrotor (as many as count); empty: a ring of 0.4 m radius "
        "with altitudes from 2.6 m down to 1.4 m",
    )
    body_radius: float = setting(
        0.15, unit="m", doc="radius of the horizontal disc a quadrotor occupies; it occludes cameras above it", min=0.0
    )
    motion_noise_std: float = setting(
        0.1,
        unit="m/s",
        doc="velocity noise of the true motion (paper Sec. IV), also the filter's process noise",
        min=0.0,
    )
    max_speed: float = setting(
        1.0, unit="m/s", doc="control bound per axis, |u| <= max_speed (paper Sec. IV)", min=0.0, exclusive_min=True
    )
    initial_std: float = setting(
        0.02, unit="m", doc="standard deviation of the initial position estimate, per axis", min=0.0, exclusive_min=True
    )

    def __post_init__(self) -> None:
        if self.initial_positions and len(self.initial_positions) != self.count:
            raise ValueError(f"initial_positions: has {len(self.initial_positions)} entries but count is {self.count}")

    def start_positions(self) -> tuple[Vec3, ...]:
        """The configured start positions, or the default ring layout."""
        if self.initial_positions:
            return self.initial_positions
        positions = []
        for i in range(self.count):
            angle = 2.0 * math.pi * i / self.count
            altitude = 2.6 - 1.2 * i / max(self.count - 1, 1)
            positions.append((0.4 * math.cos(angle), 0.4 * math.sin(angle), altitude))
        return tuple(positions)


@dataclass(frozen=True)
class TargetSettings:
    """The ground target and the constant-velocity model the filter keeps of it (paper Sec. IV)."""

    accel_std: float = setting(
        0.5,
        unit="m/s^2",
        doc="white-acceleration noise of the filter's constant-velocity model",
        min=0.0,
        exclusive_min=True,
    )
    initial_std: float = setting(
        0.05, unit="m", doc="standard deviation of the initial position estimate, per axis", min=0.0, exclusive_min=True
    )
    initial_velocity_std: float = setting(
        0.2,
        unit="m/s",
        doc="standard deviation of the initial velocity estimate, per axis",
        min=0.0,
        exclusive_min=True,
    )


@dataclass(frozen=True)
class TrackingSettings:
    """When the target counts as lost, where it can be, and whether planners search for it
    (:mod:`occtrack.tracking`). The paper assumes tracking never fails (Sec. III-A)."""

    workspace: Vec4 = setting(
        (-5.0, 5.0, -5.0, 5.0),
        unit="m",
        doc="[x_min, x_max, y_min, y_max] the target moves in; its estimate is kept inside",
    )
    lost_std: float = setting(
        0.15,
        unit="m",
        doc="target position std sqrt(tr(Sigma_target) / 2) above which the target counts as lost",
        min=0.0,
        exclusive_min=True,
    )
    found_std: float = setting(
        0.1,
        unit="m",
        doc="std below which a lost target counts as found again (hysteresis; below lost_std)",
        min=0.0,
        exclusive_min=True,
    )
    recovery: bool = setting(
        True,
        doc="optimising planners search for a lost target (climb, spread the cameras over its probable region, "
        "sweep) and hand back once it is found",
    )
    search_altitude: float = setting(
        0.0,
        unit="m",
        doc="altitude of the highest quadrotor in a search; 0: 0.3 m below the camera's far plane (the widest "
        "view that motion noise does not push out of range)",
        min=0.0,
    )

    def __post_init__(self) -> None:
        x_min, x_max, y_min, y_max = self.workspace
        if not (x_min < x_max and y_min < y_max):
            raise ValueError(f"workspace: expected x_min < x_max and y_min < y_max, got {list(self.workspace)}")
        if self.found_std >= self.lost_std:
            raise ValueError(f"found_std: must be below lost_std ({self.lost_std} m), got {self.found_std} m")


@dataclass(frozen=True)
class PlannerSettings:
    """Cost weights and horizon of the belief-space MPC (paper Eq. 6, Sec. IV)."""

    method: str = setting(
        "ours", doc="planner used when simulate gets no --method (ours, no-occlusion, random, lattice, chain, hover)"
    )
    horizon: int = setting(2, unit="steps", doc="planning horizon h", min=1, max=100)
    alpha: float = setting(1e6, unit="1/m^2", doc="weight of tr(Sigma_target)", min=0.0)
    beta: float = setting(1e2, unit="1/m^2", doc="weight of the collision cost", min=0.0)
    gamma: float = setting(1.0, unit="s^2/m^2", doc="weight of |u|^2", min=0.0)
    collision_distance_sq: float = setting(
        0.5, unit="m^2", doc="d_max of c_collision = sum max(d_max - |x_j - x_i|^2, 0)", min=0.0
    )
    availability_slope: float = setting(
        5.0,
        unit="1/m",
        doc="slope a of delta = sigmoid(-a * signed distance) (paper Eq. 7)",
        min=0.0,
        exclusive_min=True,
    )
    deadline_ms: float = setting(0.0, unit="ms", doc="time budget of one plan, 0 for none", min=0.0)
    visibility_margin_time: float = setting(
        0.3,
        unit="s",
        doc="the target counts as visible (Eq. 7) only as far inside a view as it moves in this time at its "
        "estimated speed; 0: the paper's availability",
        min=0.0,
    )
    continuation: tuple[float, ...] = setting(
        (),
        unit="1/m",
        doc="availability slopes solved in turn, each warm-started from the last (Patil's continuation); "
        "empty: availability_slope alone",
        min=0.0,
        exclusive_min=True,
    )
    samples: int = setting(
        200,
        doc="candidates K of the random and lattice planners (about the SQP's time for 3 quadrotors)",
        min=1,
        max=1_000_000,
    )


@dataclass(frozen=True)
class Scenario:
    """Everything a simulation run needs apart from its seed."""

    name: str = setting("figure8", doc="scenario name, used in outputs")
    steps: int = setting(300, unit="steps", doc="number of simulated time steps", min=1)
    dt: float = setting(0.1, unit="s", doc="time step (paper: 0.1 s)", min=0.0, exclusive_min=True)
    camera: CameraSettings = dataclasses.field(default_factory=CameraSettings)
    global_camera: GlobalCameraSettings = dataclasses.field(default_factory=GlobalCameraSettings)
    quadrotors: QuadrotorSettings = dataclasses.field(default_factory=QuadrotorSettings)
    target: TargetSettings = dataclasses.field(default_factory=TargetSettings)
    trajectory: Trajectory = dataclasses.field(default_factory=Figure8Trajectory)
    tracking: TrackingSettings = dataclasses.field(default_factory=TrackingSettings)
    planner: PlannerSettings = dataclasses.field(default_factory=PlannerSettings)

    @property
    def n_quads(self) -> int:
        return self.quadrotors.count

    @property
    def search_altitude(self) -> float:
        """Altitude of a search for a lost target (m): the setting, or 0.3 m below the far plane."""
        return self.tracking.search_altitude or max(self.camera.far - 0.3, self.camera.near + 0.1)

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)


def _trajectory_from_mapping(mapping: Any) -> Trajectory:
    if not isinstance(mapping, Mapping):
        raise InputError("trajectory: expected a table")
    kind = mapping.get("kind")
    if kind not in TRAJECTORY_KINDS:
        raise InputError(f"trajectory.kind: must be one of {', '.join(TRAJECTORY_KINDS)}; got {kind!r}")
    return from_mapping(TRAJECTORY_KINDS[kind], mapping, "trajectory")


def scenario_from_mapping(mapping: Mapping[str, Any]) -> Scenario:
    """Validate a parsed scenario file (see the module doc) and build a :class:`Scenario`."""
    data = dict(mapping)
    trajectory = _trajectory_from_mapping(data.pop("trajectory")) if "trajectory" in data else Figure8Trajectory()
    scenario = from_mapping(Scenario, data)
    return check_scenario(dataclasses.replace(scenario, trajectory=trajectory))


def check_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` if its tables agree with each other; an :class:`InputError` naming the key otherwise."""
    outside = trajectory_outside(scenario.trajectory, scenario.tracking.workspace)
    if outside:
        raise InputError(f"trajectory: {outside} lies outside tracking.workspace {list(scenario.tracking.workspace)}")
    if scenario.tracking.search_altitude > scenario.camera.far:
        raise InputError(
            f"tracking.search_altitude: {scenario.tracking.search_altitude} m is above camera.far "
            f"({scenario.camera.far} m); the ground would be out of view"
        )
    return scenario


def scenario_to_mapping(scenario: Scenario) -> dict[str, Any]:
    return to_mapping(scenario)


#: Where scenario names are looked up, after the current directory's ``scenarios/``: the
#: source tree's, then the copies a (non-editable) install places under ``share/occtrack``.
SCENARIO_DIRS = (
    Path(__file__).resolve().parent.parent / "scenarios",
    Path(sys.prefix) / "share" / "occtrack" / "scenarios",
)


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file by path, or by name in ``./scenarios/`` or :data:`SCENARIO_DIRS`."""
    candidate = Path(name_or_path)
    searched = [candidate]
    if candidate.suffix != ".toml":
        searched += [directory / f"{candidate}.toml" for directory in (Path.cwd() / "scenarios", *SCENARIO_DIRS)]
    for path in searched:
        if path.is_file():
            return path
    raise InputError(f"scenario {str(name_or_path)!r}: no such file (looked at {', '.join(str(p) for p in searched)})")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; errors name the file and the key."""
    path = resolve_scenario_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    try:
        trajectory = data.get("trajectory")
        if isinstance(trajectory, dict) and "file" in trajectory:
            data = {**data, "trajectory": _with_waypoints_file(trajectory, path.parent)}
        return scenario_from_mapping(data)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def _with_waypoints_file(trajectory: dict, base: Path) -> dict:
    """``trajectory`` with ``file`` (a ``t,x,y`` CSV) read into ``points``."""
    import csv

    if trajectory.get("kind") != "waypoints":
        raise InputError('trajectory.file: only for kind = "waypoints"')
    if "points" in trajectory:
        raise InputError("trajectory.file: give either points or file, not both")
    name = trajectory["file"]
    if not isinstance(name, str):
        raise InputError(f"trajectory.file: expected a path string, got {name!r}")
    csv_path = (base / name) if not Path(name).is_absolute() else Path(name)
    try:
        with open(csv_path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except OSError as exc:
        raise InputError(f"trajectory.file: cannot read {csv_path}: {exc.strerror}") from None
    if not rows or [c.strip() for c in rows[0]] != ["t", "x", "y"]:
        raise InputError(f"{csv_path}: line 1: expected the header t,x,y")
    points = []
    for number, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != 3:
            raise InputError(f"{csv_path}: line {number}: expected 3 values (t,x,y), got {len(row)}")
        try:
            points.append([float(v) for v in row])
        except ValueError:
            raise InputError(f"{csv_path}: line {number}: not a number in {row!r}") from None
    rest = {k: v for k, v in trajectory.items() if k != "file"}
    return {**rest, "points": points}


def scenario_keys() -> list[tuple[str, str, str, str]]:
    """Documentation rows (key, default, unit, description) of every scenario key."""
    rows = [row for row in describe(Scenario) if not row[0].startswith("trajectory")]
    for kind, cls in TRAJECTORY_KINDS.items():
        rows.extend((f"{key} ({kind})", *rest) for key, *rest in describe(cls, "trajectory"))
    rows.append(
        (
            "trajectory.file (waypoints)",
            "(none)",
            "",
            "CSV file with header t,x,y read into points (path relative to the scenario file)",
        )
    )
    return rows
