"""Geometry of the quadrotor team's scene, from :mod:`occtrack.geometry.view` (pure numpy).

What a camera sees of the ground, where the target lives (z = 0): its field of view is the
truncated pyramid of :class:`~occtrack.geometry.view.ViewGeometry` (drawn by
:func:`frustum_edges` between the near and the far plane), its footprint on the ground the
rectangle of :func:`~occtrack.geometry.view.footprint_half_widths` (when the ground lies
between near and far), and every quadrotor strictly between the camera and the ground
casts the shadow disc of :func:`~occtrack.geometry.view.shadow_disc`. These are the exact
pieces of the simulator's visibility test for the target (:mod:`occtrack.visibility`: the
occluders of camera ``i`` are all quadrotors but ``i``), so the footprint minus the shadows
equals :func:`occtrack.geometry.reference.visible_region` at ``body_z = 0``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from occtrack.geometry.view import ViewGeometry, footprint_half_widths, shadow_disc
from occtrack.models import GLOBAL_CAMERA

#: Covariance ellipses are drawn at this many standard deviations (as the figures' ``ELLIPSE_SIGMA``).
ELLIPSE_SIGMA = 2.0
#: Height of the ground plane the target moves on (m).
GROUND_Z = 0.0


def _rectangle(centre_xy: Sequence[float], half_x: float, half_y: float, z: float) -> np.ndarray:
    cx, cy = centre_xy
    return np.array(
        [
            [cx - half_x, cy - half_y, z],
            [cx + half_x, cy - half_y, z],
            [cx + half_x, cy + half_y, z],
            [cx - half_x, cy + half_y, z],
        ]
    )


def frustum_edges(camera: Sequence[float], view: ViewGeometry) -> np.ndarray:
    """(24, 3): the 12 edges of the down-looking truncated pyramid between depths near and far, as
    segment end points (the near and far rectangles and the four side edges)."""
    return frustum_template(view) + np.asarray(camera, dtype=float)


@functools.lru_cache(maxsize=16)
def frustum_template(view: ViewGeometry) -> np.ndarray:
    """:func:`frustum_edges` of a camera at the origin (the shape depends on the view only)."""
    near = _rectangle((0.0, 0.0), *footprint_half_widths(view, view.near), -view.near)
    far = _rectangle((0.0, 0.0), *footprint_half_widths(view, view.far), -view.far)
    edges = []
    for ring in (near, far):
        for a in range(4):
            edges += [ring[a], ring[(a + 1) % 4]]
    for a in range(4):
        edges += [near[a], far[a]]
    edges = np.array(edges)
    edges.setflags(write=False)
    return edges


def footprint(camera: Sequence[float], view: ViewGeometry, plane_z: float = GROUND_Z) -> np.ndarray | None:
    """(4, 3) corners of the camera's visible rectangle in the plane ``z = plane_z``, or ``None``
    when that plane is nearer than ``near`` or farther than ``far``."""
    depth = float(camera[2]) - plane_z
    if not view.near <= depth <= view.far:
        return None
    return _rectangle((float(camera[0]), float(camera[1])), *footprint_half_widths(view, depth), plane_z)


def ground_shadows(
    camera: Sequence[float], occluders: np.ndarray, radius: float, plane_z: float = GROUND_Z
) -> list[tuple[float, float, float]]:
    """World ``(x, y, radius)`` of the shadow each occluder (rows of ``occluders``) strictly between
    the camera and the plane casts on it (paper Fig. 3); occluders outside that band cast none."""
    occluders = np.asarray(occluders, dtype=float).reshape(-1, 3)
    cx, cy, cz = (float(c) for c in camera)
    # shadow_disc broadcasts over numpy arrays: one call for every occluder of this camera.
    sx, sy, sr, active = shadow_disc((cx, cy, cz), occluders.T, plane_z, radius)
    keep = np.broadcast_to(np.asarray(active, dtype=bool), sx.shape)
    return [
        (cx + x, cy + y, r) for x, y, r in zip(sx[keep].tolist(), sy[keep].tolist(), sr[keep].tolist(), strict=True)
    ]


def camera_occluders(quads: np.ndarray, camera: int) -> np.ndarray:
    """Positions of the quadrotors that may hide the target from ``camera`` (a quadrotor index or
    :data:`~occtrack.models.GLOBAL_CAMERA`): all but the camera's own (:func:`occtrack.visibility.occluder_indices`)."""
    if camera == GLOBAL_CAMERA:
        return quads
    return np.concatenate([quads[:camera], quads[camera + 1 :]])


def ellipse(cov2: np.ndarray, sigma: float = ELLIPSE_SIGMA) -> tuple[float, float, float]:
    """``(radius_a, radius_b, yaw)`` of the ``sigma`` ellipse of a 2x2 covariance: semi-axes (m)
    along the eigenvectors, the first at angle ``yaw`` (rad) from x."""
    values, vectors = np.linalg.eigh(np.asarray(cov2, dtype=float))
    values = np.clip(values, 0.0, None)
    yaw = float(np.arctan2(vectors[1, 1], vectors[0, 1]))
    return sigma * float(np.sqrt(values[1])), sigma * float(np.sqrt(values[0])), yaw


def planned_path(start: Sequence[float], controls: np.ndarray, dt: float) -> np.ndarray:
    """(h + 1, 3) positions of a single-integrator quadrotor from ``start`` under ``controls``
    (h, 3) in m/s over steps of ``dt`` s (the planner's model, :attr:`TeamModel.control_matrix`)."""
    steps = np.asarray(controls, dtype=float).reshape(-1, 3) * dt
    return np.vstack([np.asarray(start, dtype=float), np.asarray(start, dtype=float) + np.cumsum(steps, axis=0)])


def team_ground_shadows(cameras: np.ndarray, quads: np.ndarray, radius: float, plane_z: float = GROUND_Z) -> list:
    """:func:`ground_shadows` of every camera at once: ``cameras`` (C, 3) (row 0 the global camera,
    row ``1 + i`` quadrotor ``i``'s), each shadowed by the quadrotors but its own
    (:func:`camera_occluders`); one list of ``(x, y, radius)`` per camera."""
    cams = np.asarray(cameras, dtype=float)[:, None, :]  # (C, 1, 3) against (1, n, 3): one broadcast call
    occ = np.asarray(quads, dtype=float)[None, :, :]
    sx, sy, sr, active = shadow_disc(
        (cams[..., 0], cams[..., 1], cams[..., 2]), (occ[..., 0], occ[..., 1], occ[..., 2]), plane_z, radius
    )
    n = occ.shape[1]
    own = np.zeros((len(cams), n), dtype=bool)
    own[1:, :] = np.eye(len(cams) - 1, n, dtype=bool)  # a quadrotor's camera is not shadowed by its own body
    keep = np.broadcast_to(np.asarray(active, dtype=bool), own.shape) & ~own
    x, y, r = np.broadcast_to(cams[..., 0] + sx, own.shape), np.broadcast_to(cams[..., 1] + sy, own.shape), sr
    r = np.broadcast_to(r, own.shape)
    return [list(zip(x[c][keep[c]].tolist(), y[c][keep[c]].tolist(), r[c][keep[c]].tolist(), strict=True))
            for c in range(len(cams))]  # fmt: skip


def planned_paths(starts: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
    """:func:`planned_path` of every quadrotor: ``starts`` (n, 3), ``controls`` (h, n, 3) -> (n, h + 1, 3)."""
    steps = np.cumsum(np.asarray(controls, dtype=float) * dt, axis=0)  # (h, n, 3)
    starts = np.asarray(starts, dtype=float)
    return np.concatenate([starts[None], starts[None] + steps], axis=0).transpose(1, 0, 2)
