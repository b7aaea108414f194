"""Foxglove scene primitives from plain numbers (``foxglove.messages``; the ``viz`` extra).

Every entity is in the ``world`` frame with explicit positions, so a scene reads the same
without its transforms; sizes in m, colours RGBA in [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from occtrack.recording.topics import WORLD

#: Thickness of discs drawn on the ground or as bodies (m).
DISC_HEIGHT = 0.02
#: Quadrotor / robot colours by index (tab10).
PALETTE = (
    (0.12, 0.47, 0.71),
    (1.00, 0.50, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.50, 0.50, 0.50),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
)


def color(rgb: Sequence[float], alpha: float = 1.0) -> Color:
    return Color(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(alpha))


def palette(i: int, alpha: float = 1.0) -> Color:
    return color(PALETTE[i % len(PALETTE)], alpha)


def timestamp(ns: int) -> Timestamp:
    return Timestamp(sec=int(ns // 1_000_000_000), nsec=int(ns % 1_000_000_000))


def pose(position: Sequence[float], yaw: float = 0.0) -> Pose:
    return Pose(
        position=Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)),
    )


def points(xyz: Iterable[Sequence[float]]) -> list[Point3]:
    return [Point3(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, dtype=float).tolist()]


def disc(centre: Sequence[float], radius_x: float, rgba: Color, radius_y: float | None = None, yaw: float = 0.0):
    """A horizontal disc (or ellipse with ``radius_y``) of :data:`DISC_HEIGHT` centred on ``centre``."""
    ry = radius_x if radius_y is None else radius_y
    size = Vector3(x=2.0 * float(radius_x), y=2.0 * float(ry), z=DISC_HEIGHT)
    return CylinderPrimitive(pose=pose(centre, yaw), size=size, color=rgba)


def sphere(centre: Sequence[float], diameter: float, rgba: Color) -> SpherePrimitive:
    d = float(diameter)
    return SpherePrimitive(pose=pose(centre), size=Vector3(x=d, y=d, z=d), color=rgba)


def line_list(vertices, rgba: Color, thickness: float = 0.01, origin: Sequence[float] | None = None) -> LinePrimitive:
    """Segments between vertices 0-1, 2-3, ... (``vertices`` (2S, 3), or a list of ``Point3``),
    relative to ``origin`` when given (a shape made once and moved)."""
    return LinePrimitive(
        type=LinePrimitiveLineType.LineList,
        pose=None if origin is None else pose(origin),
        points=vertices if isinstance(vertices, list) else points(vertices),
        color=rgba,
        thickness=float(thickness),
    )


def line_strip(vertices: np.ndarray, rgba: Color, thickness: float = 0.01, loop: bool = False) -> LinePrimitive:
    kind = LinePrimitiveLineType.LineLoop if loop else LinePrimitiveLineType.LineStrip
    return LinePrimitive(type=kind, points=points(vertices), color=rgba, thickness=float(thickness))


def text(position: Sequence[float], label: str, rgba: Color, size: float = 14.0) -> TextPrimitive:
    return TextPrimitive(
        pose=pose(position), billboard=True, font_size=size, scale_invariant=True, color=rgba, text=label
    )


def entity(stamp: Timestamp, name: str, **primitives) -> SceneEntity:
    """A world-frame entity ``name`` holding ``primitives`` (``cylinders=[...]``, ``lines=[...]``, ...)."""
    return SceneEntity(timestamp=stamp, frame_id=WORLD, id=name, **primitives)


def update(stamp: Timestamp, entities: list[SceneEntity]) -> SceneUpdate:
    """A scene that first deletes every earlier entity: shadows and plans that vanish do not linger."""
    deletion = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)
    return SceneUpdate(deletions=[deletion], entities=entities)
