"""The tables of a scenario file (Hausman et al. 2016, Sec. IV): ``[camera]``,
``[global_camera]``, ``[quadrotors]``, ``[target]``, ``[tracking]`` and ``[[occluders]]``, one
frozen settings class each (units in the field docs; read and checked by
:mod:`occtrack.scenario`); ``[planner]`` is in :mod:`occtrack.scenario_planner`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from occtrack.config import setting
from occtrack.trajectory_settings import Vec2, Vec3, Vec4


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


_AS_CAMERA = "; unset: as [camera]"


@dataclass(frozen=True)
class CameraOverride:
    """One camera's departures from ``[camera]`` (every key optional; unset keys as ``[camera]``)."""

    half_angle_x: float | None = setting(
        None, unit="rad", doc="half field-of-view angle spanning x" + _AS_CAMERA, min=0.0, max=1.5, exclusive_min=True
    )
    half_angle_y: float | None = setting(
        None, unit="rad", doc="half field-of-view angle spanning y" + _AS_CAMERA, min=0.0, max=1.5, exclusive_min=True
    )
    near: float | None = setting(None, unit="m", doc="nearest visible depth" + _AS_CAMERA, min=0.0)
    far: float | None = setting(None, unit="m", doc="farthest visible depth" + _AS_CAMERA, min=0.0, exclusive_min=True)
    noise_std: float | None = setting(
        None, unit="m", doc="measurement std at zero distance" + _AS_CAMERA, min=0.0, exclusive_min=True
    )
    noise_growth: float | None = setting(None, unit="1/m^2", doc="k of R" + _AS_CAMERA, min=0.0)

    def applied_to(self, camera: CameraSettings) -> CameraSettings:
        """``camera`` with the keys set here replaced (``ValueError`` naming the key if near >= far)."""
        changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(CameraOverride)}
        return dataclasses.replace(camera, **{name: value for name, value in changes.items() if value is not None})


@dataclass(frozen=True)
class GlobalCameraSettings(CameraOverride):
    """The fixed global down-looking camera (paper Sec. IV: 4 m above the origin); its optics and
    noise are ``[camera]``'s unless set here."""

    position: Vec3 = setting((0.0, 0.0, 4.0), unit="m", doc="camera position in the world frame")
    enabled: bool = setting(
        True,
        doc="false: there is no global camera (no measurements of absolute positions; the team only "
        "measures itself and the target)",
    )


@dataclass(frozen=True)
class QuadrotorSettings:
    """The team of quadrotors: single integrators with velocity controls (paper Sec. III-B.3)."""

    count: int = setting(3, doc="number of quadrotors", min=1, max=64)
    initial_positions: tuple[Vec3, ...] = setting(
        (),
        unit="m",
        doc="start positions, one [x, y, z] per quadrotor (as many as count); empty: the layout below",
    )
    layout: str = setting(
        "ring",
        doc="start layout when initial_positions is empty: ring (a ring of 0.4 m radius, altitudes from 2.6 m "
        "down to 1.4 m) or grid (a square grid of grid_spacing about the origin, row by row, altitudes "
        "2.4 m and 1.6 m in a checkerboard; for large teams)",
        choices=("ring", "grid"),
    )
    grid_spacing: float = setting(
        1.0, unit="m", doc="distance between neighbours of the grid layout", min=0.0, exclusive_min=True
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
    cameras: tuple[CameraOverride, ...] = setting(
        (),
        doc="per-quadrotor cameras, one table [[quadrotors.cameras]] per quadrotor (as many as count) with any "
        "of [camera]'s keys; empty: every quadrotor has [camera]",
    )
    min_altitude: float = setting(
        0.05,
        unit="m",
        doc="ground clearance: the optimising planners are penalised below it (planner.altitude_weight) and the "
        "simulator holds every quadrotor at or above it (default: the cameras' near depth)",
        min=0.0,
    )
    max_altitude: float = setting(
        0.0,
        unit="m",
        doc="ceiling, held like min_altitude, below the global camera; 0: the global camera's height minus its "
        "near depth (3.95 m by default: the highest altitude it still sees), or without a global camera the "
        "largest far depth of the quadrotors' cameras",
        min=0.0,
    )

    def __post_init__(self) -> None:
        if self.initial_positions and len(self.initial_positions) != self.count:
            raise ValueError(f"initial_positions: has {len(self.initial_positions)} entries but count is {self.count}")
        if self.cameras and len(self.cameras) != self.count:
            raise ValueError(f"cameras: has {len(self.cameras)} entries but count is {self.count}")

    def start_positions(self) -> tuple[Vec3, ...]:
        """The configured start positions, or those of the layout."""
        if self.initial_positions:
            return self.initial_positions
        if self.layout == "grid":
            return grid_positions(self.count, self.grid_spacing)
        positions = []
        for i in range(self.count):
            angle = 2.0 * math.pi * i / self.count
            altitude = 2.6 - 1.2 * i / max(self.count - 1, 1)
            positions.append((0.4 * math.cos(angle), 0.4 * math.sin(angle), altitude))
        return tuple(positions)


#: Altitudes of the grid layout (m), alternating like a checkerboard: each quadrotor's four
#: neighbours fly at the other altitude, so the team spreads over two levels the cameras can
#: look across (0.8 m below, a 0.58 m wide footprint).
GRID_ALTITUDES = (2.4, 1.6)


def grid_positions(count: int, spacing: float) -> tuple[Vec3, ...]:
    """``count`` positions on a square grid (``ceil(sqrt(count))`` columns, filled row by row)
    centred on the origin, neighbours ``spacing`` apart, altitudes :data:`GRID_ALTITUDES`."""
    columns = math.ceil(math.sqrt(count))
    rows = math.ceil(count / columns)
    positions = []
    for index in range(count):
        row, column = divmod(index, columns)
        x = (column - (columns - 1) / 2.0) * spacing
        y = (row - (rows - 1) / 2.0) * spacing
        positions.append((x, y, GRID_ALTITUDES[(row + column) % 2]))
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
    adapt_accel: bool = setting(
        True,
        doc="the filter raises the acceleration noise while target innovations say the target manoeuvres harder "
        "than accel_std (normalised innovation squared above its mean; never below accel_std; occtrack.maneuver)",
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
class OccluderSettings:
    """A static occluder (``[[occluders]]``): a simple ground polygon extruded to ``height``; it hides
    from every camera what lies behind it (a body is hidden when the segment from the camera to
    it passes through the prism)."""

    polygon: tuple[Vec2, ...] = setting(unit="m", doc="vertices [x, y] of a simple polygon, at least 3, in order")
    height: float = setting(unit="m", doc="height of the prism above the ground", min=0.0, exclusive_min=True)
    name: str = setting("", doc="label in figures")

    def __post_init__(self) -> None:
        from shapely.geometry import Polygon

        if len(self.polygon) < 3:
            raise ValueError(f"polygon: needs at least 3 vertices, got {len(self.polygon)}")
        shape = Polygon(self.polygon)
        if not shape.is_valid or shape.area <= 1e-9:
            raise ValueError(
                "polygon: is not a simple polygon with an area (edges cross, or vertices repeat or line up)"
            )
