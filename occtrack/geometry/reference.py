"""Exact polygon form of the occlusion-clipped field of view, with shapely (paper Sec. III-D).

The paper clips the field of view with GPC polygons; here shapely does it. Curved shadow
boundaries are approximated by polygons inscribed in the circles, with ``quad_segs``
segments per quarter circle: a polygon vertex lies on the circle and a chord's midpoint at
most ``r (1 - cos(pi / (4 quad_segs)))`` inside it (:func:`polygon_error_bound`). Everything
else (the rectangle, polygonal occluders) is exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import shapely
from shapely.geometry import Point, box

from occtrack.geometry.view import ViewGeometry, footprint_half_widths

DEFAULT_QUAD_SEGS = 64


def polygon_error_bound(radius: float, quad_segs: int = DEFAULT_QUAD_SEGS) -> float:
    """Largest gap (m) between a circle of ``radius`` and shapely's inscribed polygon of it."""
    return radius * (1.0 - math.cos(math.pi / (4 * quad_segs)))


def visible_region(
    camera: Sequence[float],
    body_z: float,
    occluders: Sequence[Sequence[float]],
    view: ViewGeometry,
    occluder_radius: float,
    quad_segs: int = DEFAULT_QUAD_SEGS,
) -> shapely.Geometry:
    """The field of view in the plane ``z = body_z`` minus the occluders' shadows, in world x, y."""
    cx, cy, cz = camera
    half_x, half_y = footprint_half_widths(view, cz - body_z)
    region = box(cx - half_x, cy - half_y, cx + half_x, cy + half_y)
    shadows = []
    for ox, oy, oz in occluders:
        if not body_z < oz < cz:
            continue
        scale = (cz - body_z) / (cz - oz)
        centre = Point(cx + (ox - cx) * scale, cy + (oy - cy) * scale)
        shadows.append(centre.buffer(occluder_radius * scale, quad_segs=quad_segs))
    if shadows:
        region = region.difference(shapely.union_all(shadows))
    return region


def signed_distance_in_plane_exact(
    camera: Sequence[float],
    body: Sequence[float],
    occluders: Sequence[Sequence[float]],
    view: ViewGeometry,
    occluder_radius: float,
    quad_segs: int = DEFAULT_QUAD_SEGS,
) -> float:
    """Signed distance (m) of the body to :func:`visible_region`: minus the distance to its
    boundary inside, the distance to it outside, ``inf`` when nothing is visible."""
    region = visible_region(camera, body[2], occluders, view, occluder_radius, quad_segs)
    point = Point(body[0], body[1])
    if region.is_empty:
        return math.inf
    if region.covers(point):
        return -region.boundary.distance(point)
    return region.distance(point)
