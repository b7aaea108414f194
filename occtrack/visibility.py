"""Which camera sees which body: true visibility and soft availability (paper Sec. III-D).

For each measurement of :attr:`TeamModel.measurements` the occluders are all quadrotors other
than the observing one and the observed one; each blocks the cameras above it with the
shadow of its body disc (see :mod:`occtrack.geometry.view`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from occtrack.geometry.view import availability, signed_distance_to_view
from occtrack.models import GLOBAL_CAMERA, TARGET, Measurement, TeamModel


def occluder_indices(model: TeamModel, measurement: Measurement) -> list[int]:
    """Quadrotors that may hide ``measurement.body`` from its camera."""
    excluded = {measurement.camera, measurement.body} - {GLOBAL_CAMERA, TARGET}
    return [k for k in range(model.layout.n_quads) if k not in excluded]


def signed_distances(model: TeamModel, x: Any, occlusions: bool = True) -> list[Any]:
    """Signed distance (m) of every measurement's body to its camera's view, at joint state ``x``.

    ``occlusions=False`` ignores the shadows: the field of view is the frustum alone (the
    "3D opt. no occ." variant of paper Fig. 7).
    """
    distances = []
    for measurement in model.measurements:
        camera = model.camera_position(x, measurement.camera)
        body = model.body_position(x, measurement.body)
        occluders = [model.body_position(x, k) for k in occluder_indices(model, measurement)] if occlusions else []
        distances.append(signed_distance_to_view(camera, body, occluders, model.view, model.body_radius))
    return distances


@functools.lru_cache(maxsize=32)
def signed_distance_function(model: TeamModel, occlusions: bool = True):
    """:func:`signed_distances` compiled once per model as a CasADi function of the joint state
    (the same expression; about 50 times faster than evaluating it in Python for ten quadrotors)."""
    import casadi

    x = casadi.SX.sym("x", model.layout.dim)
    return casadi.Function("signed_distances", [x], [casadi.vertcat(*signed_distances(model, x, occlusions))])


def true_visibility(model: TeamModel, x_true: np.ndarray) -> np.ndarray:
    """Boolean per measurement: the body is inside the frustum and in no shadow (exact test)."""
    return np.asarray(signed_distance_function(model)(x_true)).ravel() < 0.0


def availabilities(
    model: TeamModel, x: Any, slope: float, occlusions: bool = True, target_margin: Any = 0.0
) -> list[Any]:
    """Soft availability ``delta`` (paper Eq. 7) of every measurement at state ``x``.

    ``target_margin`` (m) shifts the signed distance of every measurement of the target, so that
    the target counts as visible only when it is that far inside a view (0: the paper's Eq. 7).
    """
    return [
        availability(sd + target_margin if m.body == TARGET else sd, slope)
        for m, sd in zip(model.measurements, signed_distances(model, x, occlusions), strict=True)
    ]
