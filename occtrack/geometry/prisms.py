"""Static occluders: vertical prisms (a ground polygon extruded to a height) and their shadows.

A body at ``b`` is hidden from a camera at ``c`` when the segment ``c -> b`` passes through a
prism ``P x [0, H]``. The point of the segment at height ``z`` lies above
``c + (b - c) (cz - z) / (cz - bz)``, so, in the body's plane and relative to the camera,
the shadow of a convex piece ``P`` is the union of its homothets ``s (P - c)`` over the scales
``s = (cz - bz) / (cz - z)`` for the heights ``z`` the segment spends inside ``[0, H]``:
``s`` in ``[a, b]`` with ``a = (cz - bz) / (cz - max(bz, 0))`` and
``b = (cz - bz) / (cz - min(H, cz))``. That union is convex, the hull of ``a P'`` and ``b P'``
(``P' = P - c``; a point ``l a p1 + (1 - l) b p2`` is ``s`` times a point of ``P'`` with
``s = l a + (1 - l) b``), and its boundary consists of edges of ``a P'``, edges of ``b P'``
and radial segments ``[a v, b v]`` through vertices ``v`` of ``P'``.

Signed distance to a shadow, for any convex region ``K`` and point ``p``:

* inside, ``max_n (n . p - h_K(n))`` over unit normals ``n`` is minus the distance to the
  boundary, attained at an edge normal, so the maximum over a candidate set holding every edge
  normal is exact. ``h_K(n) = max`` over the ``2 m`` vertices ``a v_i, b v_i``; candidates: the
  ``m`` edge normals of ``P`` and both normals of every radial direction ``v_i``.
* outside, the distance is the smallest distance to one of the segments that cover the
  boundary (they all lie in ``K``), exact: the ``m`` radial ones and each edge once, in the far
  copy if its outward normal faces away from the camera and in the near one otherwise (the
  other copy of an edge is inside ``K``).

:func:`prism_shadow_term` returns minus that signed distance, the term that enters
:func:`occtrack.geometry.view.signed_distance_in_plane` beside the discs of other
quadrotors: so inside the visible region the signed distance stays exactly minus the distance
to its boundary, and its sign is exact everywhere. Non-convex polygons are split into convex
pieces (shapely's constrained Delaunay triangulation); the union of the pieces' shadows is the
polygon's. Every function works on floats, numpy arrays and CasADi expressions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from occtrack.backend import ops_for

#: Smallest camera height above a prism's top used in the far scale (m): a camera at or
#: below the top of a wall sees nothing behind it, and its shadow is then very large.
MIN_TOP_DROP = 1.0e-3
#: Regularisation of the lengths that divide (m).
LENGTH_EPS = 1.0e-12


@dataclass(frozen=True)
class Prism:
    """A convex polygon ``vertices`` (x, y, counter-clockwise, m) extruded from the ground to ``height`` (m)."""

    vertices: tuple[tuple[float, float], ...]
    height: float

    @property
    def normals(self) -> tuple[tuple[float, float, float], ...]:
        """Outward unit normal ``(nx, ny)`` of each edge ``v_i -> v_{i+1}`` and its offset ``n . v_i``."""
        result = []
        m = len(self.vertices)
        for i in range(m):
            (x0, y0), (x1, y1) = self.vertices[i], self.vertices[(i + 1) % m]
            length = math.hypot(x1 - x0, y1 - y0)
            nx, ny = (y1 - y0) / length, -(x1 - x0) / length
            result.append((nx, ny, nx * x0 + ny * y0))
        return tuple(result)


def convex_pieces(polygon: Sequence[Sequence[float]], height: float) -> tuple[Prism, ...]:
    """``polygon`` (a simple polygon's vertices, m) as convex prisms: itself if convex, else the
    triangles of shapely's constrained Delaunay triangulation."""
    import shapely
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient

    shape = orient(Polygon(polygon), 1.0)
    if shape.convex_hull.area - shape.area <= 1e-12 * max(shape.area, 1.0):
        parts = [shapely.simplify(shape, 0.0)]  # drop collinear vertices
    else:
        parts = [orient(t, 1.0) for t in shapely.get_parts(shapely.constrained_delaunay_triangles(shape))]
    pieces = []
    for part in parts:
        coords = list(part.exterior.coords)[:-1]
        pieces.append(Prism(tuple((float(x), float(y)) for x, y in coords), float(height)))
    return tuple(pieces)


def _length(dx: Any, dy: Any, ops: Any) -> Any:
    return ops.sqrt(dx * dx + dy * dy + LENGTH_EPS * LENGTH_EPS)


def _segment_distance(px: Any, py: Any, ax: Any, ay: Any, bx: Any, by: Any, ops: Any) -> Any:
    ex, ey = bx - ax, by - ay
    t = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey + LENGTH_EPS * LENGTH_EPS)
    t = ops.minimum(ops.maximum(t, 0.0), 1.0)
    return _length(px - ax - t * ex, py - ay - t * ey, ops)


def shadow_scales(camera_z: Any, body_z: Any, height: float) -> tuple[Any, Any, Any]:
    """``(a, b, active)``: the scales of the shadow (module doc) and whether the segment from the
    camera to the body spends any height inside ``[0, height]`` below the camera."""
    ops = ops_for(camera_z, body_z)
    low = ops.maximum(body_z, 0.0)
    high = ops.minimum(height, camera_z - MIN_TOP_DROP)
    rise = camera_z - body_z
    near_scale = rise / ops.maximum(camera_z - low, MIN_TOP_DROP)
    far_scale = rise / ops.maximum(camera_z - high, MIN_TOP_DROP)
    return near_scale, far_scale, (high > low) * (camera_z > body_z)


def prism_shadow_term(camera: Sequence[Any], body: Sequence[Any], prism: Prism) -> tuple[Any, Any]:
    """``(term, active)``: minus the signed distance (m) of the body, in its plane, to the shadow
    the prism casts from the camera (positive in the shadow), and whether there is a shadow."""
    cx, cy, cz = camera
    bx, by, bz = body
    ops = ops_for(cx, cy, cz, bx, by, bz)
    a, b, active = shadow_scales(cz, bz, prism.height)
    px, py = bx - cx, by - cy
    rel = [(vx - cx, vy - cy) for vx, vy in prism.vertices]
    near = [(a * x, a * y) for x, y in rel]
    far = [(b * x, b * y) for x, y in rel]
    # Inside: the largest n . p - h(n) over the candidate normals, h(n) = max_k n . point_k.
    # For an edge normal, max_i n . v_i is the edge's own offset g (P is convex), so
    # h(n) = max(a g, b g). A radial normal is perpendicular to one v_i; both orientations.
    inside = None
    edge_scales = []
    for nx, ny, offset in prism.normals:
        g = offset - nx * cx - ny * cy
        gap = nx * px + ny * py - ops.maximum(a * g, b * g)
        inside = gap if inside is None else ops.maximum(inside, gap)
        # The copy of this edge on the boundary: the far one if it faces away from the camera.
        edge_scales.append(ops.where(g > 0.0, b, a))
    for i, (x, y) in enumerate(rel):
        length = _length(x, y, ops)
        ux, uy = -y / length, x / length
        across = [ux * qx + uy * qy for j, (qx, qy) in enumerate(rel) if j != i]  # n . v_j, one orientation
        for sign in (1.0, -1.0):
            support = 0.0  # n . v_i = 0
            for value in across:
                support = ops.maximum(support, ops.maximum(a * sign * value, b * sign * value))
            gap = sign * (ux * px + uy * py) - support
            inside = ops.maximum(inside, gap)
    # Outside: the distance to the nearest boundary segment: each edge at the scale whose copy
    # lies on the boundary, and the radial segments.
    m = len(rel)
    segments = []
    for i, scale in enumerate(edge_scales):
        (x0, y0), (x1, y1) = rel[i], rel[(i + 1) % m]
        segments.append(((scale * x0, scale * y0), (scale * x1, scale * y1)))
    segments += [(near[i], far[i]) for i in range(m)]
    outside = None
    for (ax, ay), (qx, qy) in segments:
        d = _segment_distance(px, py, ax, ay, qx, qy, ops)
        outside = d if outside is None else ops.minimum(outside, d)
    signed = ops.where(inside <= 0.0, inside, outside)
    return -signed, active
