"""Which camera sees which body: true visibility and soft availability (paper Sec. III-D).

For each measurement of :attr:`TeamModel.measurements` the occluders are all quadrotors other
than the observing one and the observed one; each blocks the cameras above it with the
shadow of its body disc (see :mod:`occtrack.geometry.view`); the scenario's static occluders
(:attr:`TeamModel.prisms`) block every camera (:mod:`occtrack.geometry.prisms`).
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


def guard_measurements(model: TeamModel) -> list[Measurement]:
    """The quadrotor cameras' measurements of the target (what :func:`occtrack.objective.guard_miss` counts)."""
    return [m for m in model.measurements if m.body == TARGET and m.camera != GLOBAL_CAMERA]


def signed_distances(
    model: TeamModel, x: Any, occlusions: bool = True, measurements: list[Measurement] | None = None
) -> list[Any]:
    """Signed distance (m) of every measurement's body to its camera's view, at joint state ``x``
    (of ``measurements`` only, if given).

    ``occlusions=False`` ignores the shadows, of quadrotors and of static occluders: the field of
    view is the frustum alone (the "3D opt. no occ." variant of paper Fig. 7).
    """
    distances = []
    for measurement in model.measurements if measurements is None else measurements:
        camera = model.camera_position(x, measurement.camera)
        body = model.body_position(x, measurement.body)
        occluders = [model.body_position(x, k) for k in occluder_indices(model, measurement)] if occlusions else []
        view = model.camera_model(measurement.camera).view
        prisms = model.prisms if occlusions else ()
        distances.append(signed_distance_to_view(camera, body, occluders, view, model.body_radius, prisms))
    return distances


@functools.lru_cache(maxsize=32)
def signed_distance_function(model: TeamModel, occlusions: bool = True):
    """:func:`signed_distances` compiled once per model as a CasADi function of the joint state
    (the same expression; about 50 times faster than evaluating it in Python for ten quadrotors)."""
    import casadi

    x = casadi.SX.sym("x", model.layout.dim)
    return casadi.Function("signed_distances", [x], [casadi.vertcat(*signed_distances(model, x, occlusions))])


@functools.lru_cache(maxsize=32)
def _measurement_table(model: TeamModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of every measurement's camera, body and occluders (padded) in the position table of
    :func:`signed_distances_numeric`: quadrotors ``0..n-1``, target ``n``, global camera
    ``n + 1``, and ``n + 2`` a point high above every camera (an inactive occluder)."""
    n = model.layout.n_quads
    cameras = np.array([n + 1 if m.camera == GLOBAL_CAMERA else m.camera for m in model.measurements])
    bodies = np.array([n if m.body == TARGET else m.body for m in model.measurements])
    lists = [occluder_indices(model, m) for m in model.measurements]
    occluders = np.full((len(lists), max((len(o) for o in lists), default=0)), n + 2)
    for row, indices in enumerate(lists):
        occluders[row, : len(indices)] = indices
    return cameras, bodies, occluders


def signed_distances_numeric(model: TeamModel, x: np.ndarray, occlusions: bool = True) -> np.ndarray:
    """:func:`signed_distances` at a numeric state, vectorised over the measurements (numpy):
    the same expression, without the CasADi function, whose symbolic construction takes tens of
    seconds for 25 quadrotors (n^2 measurements with n occluders each)."""
    x = np.asarray(x, float).ravel()
    n = model.layout.n_quads
    table = np.zeros((n + 3, 3))
    table[:n] = x[model.layout.quads].reshape(n, 3)
    table[n, :2] = x[model.layout.target_position]
    table[n + 1] = model.global_camera
    table[n + 2, 2] = 1.0e6
    cameras, bodies, occluders = _measurement_table(model)
    camera, body = table[cameras].T, table[bodies].T
    blockers = [table[occluders[:, k]].T for k in range(occluders.shape[1])] if occlusions else []
    view = model.measurement_views
    sd = signed_distance_to_view(camera, body, blockers, view, model.body_radius, model.prisms if occlusions else ())
    return np.asarray(sd, float)


def true_visibility(model: TeamModel, x_true: np.ndarray) -> np.ndarray:
    """Boolean per measurement: the body is inside the frustum and in no shadow (exact test)."""
    return signed_distances_numeric(model, x_true) < 0.0


def in_frustum(model: TeamModel, x_true: np.ndarray) -> np.ndarray:
    """Boolean per measurement: the body is inside its camera's frustum, occluded or not; with
    :func:`true_visibility`, ``in_frustum & ~visible`` is what an occluder hid."""
    return signed_distances_numeric(model, x_true, occlusions=False) < 0.0


def guard_availabilities(model: TeamModel, x: Any, slope: Any, margin: Any, occlusions: bool = True) -> list[Any]:
    """Availability (Eq. 7) of the target in every quadrotor camera's view with ``margin`` (m)."""
    return [
        availability(sd + margin, slope) for sd in signed_distances(model, x, occlusions, guard_measurements(model))
    ]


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
