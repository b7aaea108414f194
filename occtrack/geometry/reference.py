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
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon, box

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
    polygons: Sequence[tuple[Sequence[Sequence[float]], float]] = (),
) -> shapely.Geometry:
    """The field of view in the plane ``z = body_z`` minus the occluders' shadows, in world x, y.

    ``polygons``: static occluders ``(vertices, height)``, prisms from the ground; each convex
    piece (shapely's triangulation of a non-convex one) casts the hull of its copies scaled
    about the camera by the scales of the heights the sight line spends inside it
    (:mod:`occtrack.geometry.prisms`)."""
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
    for vertices, height in polygons:
        shape = Polygon(vertices)
        pieces = [shape] if shape.convex_hull.area - shape.area < 1e-12 else list(
            shapely.get_parts(shapely.constrained_delaunay_triangles(shape)))  # fmt: skip
        low, high = max(body_z, 0.0), min(height, cz)
        if not (high > low and cz > body_z):
            continue
        near, far = (cz - body_z) / (cz - low), (cz - body_z) / max(cz - high, 1e-3)
        for piece in pieces:
            copies = [affinity.scale(piece, s, s, origin=(cx, cy)) for s in (near, far)]
            shadows.append(shapely.convex_hull(shapely.union_all(copies)))
    if shadows:
        region = region.difference(shapely.union_all(shadows))
    return region


def hidden_by_prism(camera: Sequence[float], body: Sequence[float], vertices, height: float) -> bool:
    """Whether the segment ``camera -> body`` meets the prism ``Polygon(vertices) x [0, height]``:
    the part of the segment at heights in ``[0, height]``, projected on the ground, meets the polygon."""
    c, b = [float(v) for v in camera], [float(v) for v in body]
    low, high = max(min(c[2], b[2]), 0.0), min(max(c[2], b[2]), height)
    if high < low:
        return False

    def at(z: float) -> tuple[float, float]:
        t = 0.0 if c[2] == b[2] else (z - c[2]) / (b[2] - c[2])
        return c[0] + t * (b[0] - c[0]), c[1] + t * (b[1] - c[1])

    piece = LineString([at(low), at(high)]) if high > low else Point(at(low))
    return bool(piece.intersects(Polygon(vertices)))


def signed_distance_in_plane_exact(
    camera: Sequence[float],
    body: Sequence[float],
    occluders: Sequence[Sequence[float]],
    view: ViewGeometry,
    occluder_radius: float,
    quad_segs: int = DEFAULT_QUAD_SEGS,
    polygons: Sequence[tuple[Sequence[Sequence[float]], float]] = (),
) -> float:
    """Signed distance (m) of the body to :func:`visible_region`: minus the distance to its
    boundary inside, the distance to it outside, ``inf`` when nothing is visible."""
    region = visible_region(camera, body[2], occluders, view, occluder_radius, quad_segs, polygons)
    point = Point(body[0], body[1])
    if region.is_empty:
        return math.inf
    if region.covers(point):
        return -region.boundary.distance(point)
    return region.distance(point)
