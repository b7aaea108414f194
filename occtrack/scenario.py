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
from occtrack.scenario_planner import PlannerSettings
from occtrack.scenario_tables import (  # noqa: F401  (re-exported: a scenario's vocabulary)
    CameraOverride,
    CameraSettings,
    GlobalCameraSettings,
    OccluderSettings,
    QuadrotorSettings,
    TargetSettings,
    TrackingSettings,
)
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
    occluders: tuple[OccluderSettings, ...] = setting(
        (),
        doc="static occluders, one table [[occluders]] each (polygon, height, name); they hide what is behind "
        "them from every camera, in the planner's signed distance and in the simulator's truth",
    )

    @property
    def n_quads(self) -> int:
        return self.quadrotors.count

    @property
    def search_altitude(self) -> float:
        """Altitude of a search for a lost target (m): the setting, or 0.3 m below the far plane."""
        return self.tracking.search_altitude or max(self.camera.far - 0.3, self.camera.near + 0.1)

    def quad_camera(self, index: int) -> CameraSettings:
        """The camera of quadrotor ``index``: ``[camera]`` with its ``quadrotors.cameras`` entry applied."""
        cameras = self.quadrotors.cameras
        return cameras[index].applied_to(self.camera) if cameras else self.camera

    @property
    def global_camera_optics(self) -> CameraSettings:
        """The global camera's optics and noise: ``[camera]`` with ``[global_camera]``'s keys applied."""
        return self.global_camera.applied_to(self.camera)

    @property
    def has_global_camera(self) -> bool:
        return self.global_camera.enabled

    @property
    def altitude_bounds(self) -> tuple[float, float]:
        """Ground clearance and ceiling of the quadrotors (m), the ceiling's default resolved: the
        global camera's height less its near depth, or without one the farthest quadrotor far plane."""
        if self.quadrotors.max_altitude:
            ceiling = self.quadrotors.max_altitude
        elif self.has_global_camera:
            ceiling = self.global_camera.position[2] - self.global_camera_optics.near
        else:
            ceiling = max(self.quad_camera(i).far for i in range(self.n_quads))
        return self.quadrotors.min_altitude, ceiling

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
    _check_cameras(scenario)
    camera_z = scenario.global_camera.position[2] if scenario.has_global_camera else math.inf
    floor, ceiling = scenario.altitude_bounds
    if scenario.quadrotors.max_altitude and ceiling >= camera_z:
        raise InputError(f"quadrotors.max_altitude: {ceiling:g} m is not below the global camera ({camera_z:g} m)")
    if floor >= ceiling:
        raise InputError(f"quadrotors.min_altitude: {floor:g} m is not below the ceiling ({ceiling:g} m)")
    for index, (x, y, z) in enumerate(scenario.quadrotors.start_positions()):
        if z <= 0.0:
            raise InputError(f"quadrotors.initial_positions[{index}]: z = {z:g} m is not above the ground (z > 0)")
        if z >= camera_z:
            raise InputError(
                f"quadrotors.initial_positions[{index}]: z = {z:g} m is not below the global camera ({camera_z:g} m)"
            )
        for k, occluder in enumerate(scenario.occluders):
            if z < occluder.height and _inside(occluder, x, y):
                raise InputError(f"quadrotors.initial_positions[{index}]: inside occluders[{k}] (below its height)")
        if not floor <= z <= ceiling:
            raise InputError(
                f"quadrotors.initial_positions[{index}]: z = {z:g} m is outside the altitude bounds "
                f"[{floor:g}, {ceiling:g}] m (quadrotors.min_altitude, quadrotors.max_altitude)"
            )
    if scenario.tracking.search_altitude > scenario.camera.far:
        raise InputError(
            f"tracking.search_altitude: {scenario.tracking.search_altitude} m is above camera.far "
            f"({scenario.camera.far} m); the ground would be out of view"
        )
    return scenario


def _inside(occluder: OccluderSettings, x: float, y: float) -> bool:
    from shapely.geometry import Point, Polygon

    return Polygon(occluder.polygon).covers(Point(x, y))


def _check_cameras(scenario: Scenario) -> None:
    """Each camera's settings, once merged with ``[camera]``, must agree (near below far)."""
    merged = [("global_camera", lambda: scenario.global_camera_optics)]
    merged += [
        (f"quadrotors.cameras[{i}]", lambda i=i: scenario.quad_camera(i))
        for i in range(len(scenario.quadrotors.cameras))
    ]
    for key, build in merged:
        try:
            build()
        except ValueError as exc:
            raise InputError(f"{key}.{exc}") from None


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
    if candidate.is_dir():
        raise InputError(f"scenario {str(name_or_path)!r}: is a folder; give a scenario TOML file or a scenario name")
    searched = [candidate]
    if candidate.suffix != ".toml":
        searched += [directory / f"{candidate}.toml" for directory in (Path.cwd() / "scenarios", *SCENARIO_DIRS)]
    searched = list(dict.fromkeys(searched))  # the same folder may be reached twice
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
        # A file without a name is named after itself, so that its results go to their own folder.
        return scenario_from_mapping({"name": path.stem, **data})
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
    index = next(i for i, row in enumerate(rows) if row[0] == "quadrotors.cameras") + 1
    rows[index:index] = describe(CameraOverride, "quadrotors.cameras[i]")
    rows += describe(OccluderSettings, "occluders[i]")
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
