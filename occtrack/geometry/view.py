"""Signed distance of a body to a camera's occlusion-clipped field of view (paper Sec. III-D, Figs. 2, 3).

Geometry. A camera looks straight down from ``camera = (cx, cy, cz)`` and sees a truncated
pyramid: depths ``near <= cz - z <= far`` and, in the horizontal plane at depth ``D``, the
rectangle ``|x - cx| <= D tan(half_angle_x)``, ``|y - cy| <= D tan(half_angle_y)``.
A quadrotor is a horizontal disc of radius ``rho`` centred on its position. Seen from the
camera, an occluder at height ``oz`` with ``z_body < oz < cz`` casts on the body's plane a
shadow that is exactly a disc (central projection of a disc parallel to the plane):
centre ``c + (o - c) s`` and radius ``rho s`` with ``s = (cz - z_body) / (cz - oz)``.

Signed distance, in the body's plane (what the paper computes with GPC polygons):
the visible region is ``rectangle minus the union of shadow discs``, and

    sd_plane = max(sd_rectangle, max_k (r_k - |p - c_k|))

is, for a body *inside* the region, exactly minus its distance to the region's boundary
(the nearest boundary crossing lies on the rectangle or on a circle, and each term is the
distance to that piece). For a body *outside* the region it is positive and a lower bound
of the distance to the region, equal to it when one piece is violated and its nearest
point satisfies the others. The sign is exact everywhere, so ``sd < 0`` is the simulator's
true visibility test. The depth limits enter as ``sd = max(sd_plane, near - D, D - far)``. Static occluders
(prisms, :mod:`occtrack.geometry.prisms`) cast convex polygonal shadows that enter
``sd_plane`` the same way, with their exact distances.

Every function works on floats, numpy arrays (broadcast elementwise) and CasADi
expressions, so the planner differentiates exactly what the simulator evaluates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from occtrack.backend import ops_for
from occtrack.geometry.prisms import Prism, prism_shadow_term

#: Value of a shadow term for an occluder that does not lie between camera and body (m).
INACTIVE = -1.0e3
#: Smallest camera-to-occluder height difference used in the shadow scale (m).
MIN_OCCLUDER_DROP = 1.0e-3
#: Regularisation of Euclidean norms so they stay differentiable at zero (m).
NORM_EPS = 1.0e-9


@dataclass(frozen=True)
class ViewGeometry:
    """The parts of a camera model that shape its field of view (SI units)."""

    tan_half_x: float
    tan_half_y: float
    near: float
    far: float

    FIELDS = ("tan_half_x", "tan_half_y", "near", "far")

    @classmethod
    def from_camera(cls, camera: Any) -> ViewGeometry:
        """From a :class:`~occtrack.scenario.CameraSettings` (angles in rad, depths in m)."""
        return cls(math.tan(camera.half_angle_x), math.tan(camera.half_angle_y), camera.near, camera.far)


def _norm2(dx: Any, dy: Any, ops: Any) -> Any:
    return ops.sqrt(dx * dx + dy * dy + NORM_EPS * NORM_EPS) - NORM_EPS


def signed_distance_to_rectangle(px: Any, py: Any, half_x: Any, half_y: Any) -> Any:
    """Exact signed distance of point ``(px, py)`` to the centred rectangle of half sides ``half_x, half_y``."""
    ops = ops_for(px, py, half_x, half_y)
    qx = ops.abs(px) - half_x
    qy = ops.abs(py) - half_y
    outside = _norm2(ops.maximum(qx, 0.0), ops.maximum(qy, 0.0), ops)
    inside = ops.minimum(ops.maximum(qx, qy), 0.0)
    return outside + inside


def shadow_disc(
    camera: Sequence[Any], occluder: Sequence[Any], body_z: Any, radius: float
) -> tuple[Any, Any, Any, Any]:
    """Shadow of a horizontal disc occluder on the plane ``z = body_z``, relative to the camera.

    Returns ``(centre_x, centre_y, shadow_radius, active)`` with the centre measured from the
    camera's (x, y); ``active`` is true when the occluder lies strictly between the camera
    and the plane (paper Fig. 3).
    """
    cx, cy, cz = camera
    ox, oy, oz = occluder
    ops = ops_for(cx, cy, cz, ox, oy, oz, body_z)
    drop = ops.maximum(cz - oz, MIN_OCCLUDER_DROP)
    scale = (cz - body_z) / drop
    active = (oz < cz) * (oz > body_z)
    return (ox - cx) * scale, (oy - cy) * scale, radius * scale, active


def signed_distance_in_plane(
    camera: Sequence[Any],
    body: Sequence[Any],
    occluders: Sequence[Sequence[Any]],
    view: ViewGeometry,
    occluder_radius: float,
    prisms: Sequence[Prism] = (),
) -> Any:
    """Signed distance, in the body's horizontal plane, to the field of view minus the shadows (m).

    Negative inside (minus the distance to the boundary), positive outside; see the module
    doc for exactness. ``occluders`` are the positions of the bodies that may block the
    view (not the camera's own quadrotor nor the observed body); ``prisms`` are static
    occluders (:mod:`occtrack.geometry.prisms`), whose shadows enter the same way.
    """
    cx, cy, cz = camera
    bx, by, bz = body
    ops = ops_for(cx, cy, cz, bx, by, bz, *[c for o in occluders for c in o])
    depth = cz - bz
    reach = ops.maximum(depth, 0.0)
    px, py = bx - cx, by - cy
    sd = signed_distance_to_rectangle(px, py, reach * view.tan_half_x, reach * view.tan_half_y)
    for occluder in occluders:
        sx, sy, sr, active = shadow_disc(camera, occluder, bz, occluder_radius)
        into_shadow = sr - _norm2(px - sx, py - sy, ops)
        sd = ops.maximum(sd, ops.where(active, into_shadow, INACTIVE))
    for prism in prisms:
        into_shadow, active = prism_shadow_term(camera, body, prism)
        sd = ops.maximum(sd, ops.where(active, into_shadow, INACTIVE))
    return sd


def signed_distance_to_view(
    camera: Sequence[Any],
    body: Sequence[Any],
    occluders: Sequence[Sequence[Any]],
    view: ViewGeometry,
    occluder_radius: float,
    prisms: Sequence[Prism] = (),
) -> Any:
    """Signed distance of a body to a camera's occlusion-clipped truncated pyramid (m).

    ``max(sd_plane, near - depth, depth - far)``: negative when the body is visible.
    """
    ops = ops_for(*camera, *body)
    depth = camera[2] - body[2]
    sd_depth = ops.maximum(view.near - depth, depth - view.far)
    return ops.maximum(signed_distance_in_plane(camera, body, occluders, view, occluder_radius, prisms), sd_depth)


def availability(signed_distance: Any, slope: float) -> Any:
    """Soft measurement availability ``delta = 1 / (1 + exp(slope * sd))`` (paper Eq. 7).

    ``delta`` tends to 1 deep inside the view (sd < 0), is 0.5 on its edge and tends to 0
    outside. The paper prints ``exp(-alpha sd)`` with sd negative inside, which would invert
    that; we follow its text ("negative if visible"). Written with tanh, which does not
    overflow for large ``|slope * sd|``.
    """
    ops = ops_for(signed_distance)
    return 0.5 * (1.0 + ops.tanh(-0.5 * slope * signed_distance))


def footprint_half_widths(view: ViewGeometry, depth: float) -> tuple[float, float]:
    """Half sides (m) of the camera's visible rectangle at ``depth`` below it."""
    reach = max(depth, 0.0)
    return reach * view.tan_half_x, reach * view.tan_half_y
