"""Bounds of the signed distance of :mod:`occtrack.geometry.view` over boxes of positions.

Used to decide, before a plan, which camera-body pairs and which occluders can matter
anywhere in the horizon's reach (paper Sec. V: "only check these pairs of the quadrotors that
are likely to observe each other"). Every function takes axis-aligned boxes ``[lo, hi]`` of
camera, body and occluder positions (numpy arrays broadcasting over leading axes, last axis
x, y, z) and returns a bound valid for *every* choice of points inside the boxes.

* :func:`frustum_distance_lower_bound`: a lower bound of the frustum-only signed distance
  ``max(sd_rectangle, near - D, D - far)``. Shadows only shrink the visible region, so the
  occlusion-aware signed distance is at least the frustum one and the bound holds for it too.
* :func:`shadow_term_upper_bound`: an upper bound of one occluder's shadow term
  ``r s - |p - c_shadow|`` while the occluder is between camera and body; with
  :func:`occluder_never_between` a caller can tell when the term never beats the frustum's
  and so never changes the signed distance.
"""

from __future__ import annotations

import numpy as np

from occtrack.geometry.view import MIN_OCCLUDER_DROP, NORM_EPS, ViewGeometry


def _abs_lower(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Smallest ``|v|`` for ``v`` in ``[lo, hi]``."""
    return np.maximum(np.maximum(lo, -hi), 0.0)


def _rectangle_distance(qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
    """A lower bound of ``sd_rectangle`` from ``q = |p| - half`` (nondecreasing in both, as in
    view.py, whose regularised norm is at least the plain one minus ``NORM_EPS``)."""
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) - NORM_EPS
    return outside + np.minimum(np.maximum(qx, qy), 0.0)


def frustum_distance_lower_bound(
    camera_lo: np.ndarray, camera_hi: np.ndarray, body_lo: np.ndarray, body_hi: np.ndarray, view: ViewGeometry
) -> np.ndarray:
    """Lower bound (m) of the frustum-only signed distance of a body in ``[body_lo, body_hi]``
    to a camera in ``[camera_lo, camera_hi]``.

    The rectangle's distance is nondecreasing in ``|p_x|``, ``|p_y|`` and nonincreasing in the
    half-widths, so its minimum over the boxes is taken at the smallest ``|p|`` and the widest
    footprint (depth and offset are bounded separately, which only loosens the bound); the
    depth terms are monotone in the depth ``D = c_z - b_z``.
    """
    depth_lo = camera_lo[..., 2] - body_hi[..., 2]
    depth_hi = camera_hi[..., 2] - body_lo[..., 2]
    depth_term = np.maximum(view.near - depth_hi, depth_lo - view.far)
    offset_lo, offset_hi = body_lo - camera_hi, body_hi - camera_lo
    reach = np.maximum(depth_hi, 0.0)
    qx = _abs_lower(offset_lo[..., 0], offset_hi[..., 0]) - reach * view.tan_half_x
    qy = _abs_lower(offset_lo[..., 1], offset_hi[..., 1]) - reach * view.tan_half_y
    return np.maximum(_rectangle_distance(qx, qy), depth_term)


def occluder_never_between(
    camera_lo: np.ndarray, camera_hi: np.ndarray, body_lo: np.ndarray, body_hi: np.ndarray, occluder_lo, occluder_hi
) -> np.ndarray:
    """True where the occluder can never lie strictly between the camera's and the body's
    heights (its shadow term is then inactive at every point of the boxes)."""
    return (occluder_lo[..., 2] >= camera_hi[..., 2]) | (occluder_hi[..., 2] <= body_lo[..., 2])


def shadow_term_upper_bound(
    camera_lo: np.ndarray,
    camera_hi: np.ndarray,
    body_lo: np.ndarray,
    body_hi: np.ndarray,
    occluder_lo: np.ndarray,
    occluder_hi: np.ndarray,
    radius: float,
) -> np.ndarray:
    """Upper bound (m) of the shadow term ``r s - |(b - c) - (o - c) s|`` (view.py) over the
    boxes, at the points where the occluder is between camera and body; ``+inf`` where the
    occluder can come within :data:`~occtrack.geometry.view.MIN_OCCLUDER_DROP` of the camera's
    height (the shadow's scale is then unbounded).

    ``s = (c_z - b_z) / (c_z - o_z)`` lies in ``[s_lo, s_hi]``; the shadow centre offset
    ``(o - c) s`` lies in the interval product of ``[o - c]`` and ``[s]``; the distance from
    ``p = b - c`` to it is at least the distance from the box ``[p] - [(o - c) s]`` to zero.
    """
    drop_lo = camera_lo[..., 2] - occluder_hi[..., 2]
    drop_hi = camera_hi[..., 2] - occluder_lo[..., 2]
    rise_lo = np.maximum(camera_lo[..., 2] - body_hi[..., 2], 0.0)
    rise_hi = np.maximum(camera_hi[..., 2] - body_lo[..., 2], 0.0)
    bounded = drop_lo > MIN_OCCLUDER_DROP
    safe_lo = np.where(bounded, drop_lo, 1.0)
    s_lo = rise_lo / np.maximum(drop_hi, MIN_OCCLUDER_DROP)
    s_hi = rise_hi / safe_lo
    rel_lo, rel_hi = occluder_lo - camera_hi, occluder_hi - camera_lo
    products = np.stack(
        [rel_lo * s_lo[..., None], rel_lo * s_hi[..., None], rel_hi * s_lo[..., None], rel_hi * s_hi[..., None]]
    )
    centre_lo, centre_hi = products.min(axis=0), products.max(axis=0)
    offset_lo, offset_hi = body_lo - camera_hi, body_hi - camera_lo
    gap_x = _abs_lower(offset_lo[..., 0] - centre_hi[..., 0], offset_hi[..., 0] - centre_lo[..., 0])
    gap_y = _abs_lower(offset_lo[..., 1] - centre_hi[..., 1], offset_hi[..., 1] - centre_lo[..., 1])
    return np.where(bounded, radius * s_hi - np.hypot(gap_x, gap_y) + NORM_EPS, np.inf)
