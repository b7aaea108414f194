"""Joint state, dynamics and camera measurements of the quadrotor team and the target (paper Sec. III-B).

Joint state (Eq. 1): ``x = [x_1, ..., x_n, x_targ]`` with quadrotor positions ``x_i`` in R^3
and the ground target ``x_targ = [x, y, vx, vy]`` (Sec. IV), so ``dim = 3 n + 4``.

Dynamics (Eq. 3, Sec. III-B.3): quadrotors are single integrators ``x_i+ = x_i + u_i dt + q_i``;
the filter models the target with constant velocity and white acceleration noise.

Measurements (Sec. III-B.4), all linear ``z = H x + r``:

* the global camera measures the absolute position of quadrotor ``j``;
* quadrotor ``i`` measures ``x_j - x_i`` of quadrotor ``j`` and ``[x, y, 0] - x_i`` of the
  target (the target lies on the ground plane z = 0);
* ``R = sigma^2 (1 + k^2 d^4) I`` with ``d`` the camera-to-body distance (Sec. IV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from occtrack.geometry.prisms import Prism, convex_pieces
from occtrack.geometry.view import ViewGeometry

#: ``Measurement.camera`` of the global camera.
GLOBAL_CAMERA = -1
#: ``Measurement.body`` of the target.
TARGET = -1


@dataclass(frozen=True)
class StateLayout:
    """Index layout of the joint state of ``n_quads`` quadrotors and the target (Eq. 1)."""

    n_quads: int

    @property
    def dim(self) -> int:
        return 3 * self.n_quads + 4

    def quad(self, i: int) -> slice:
        return slice(3 * i, 3 * i + 3)

    @property
    def target(self) -> slice:
        return slice(3 * self.n_quads, 3 * self.n_quads + 4)

    @property
    def target_position(self) -> slice:
        return slice(3 * self.n_quads, 3 * self.n_quads + 2)

    @property
    def quads(self) -> slice:
        return slice(0, 3 * self.n_quads)


@dataclass(frozen=True, eq=False)
class Measurement:
    """One camera-to-body measurement ``z = H x + r`` (3-D).

    ``camera`` is a quadrotor index or :data:`GLOBAL_CAMERA`; ``body`` is a quadrotor index
    or :data:`TARGET`.
    """

    camera: int
    body: int
    H: np.ndarray

    @cached_property
    def information_pattern(self) -> np.ndarray:
        """``H^T H``: with ``R = r I`` the measurement adds ``H^T H / r`` to the information matrix."""
        return self.H.T @ self.H

    @property
    def label(self) -> str:
        camera = "global" if self.camera == GLOBAL_CAMERA else f"q{self.camera}"
        body = "target" if self.body == TARGET else f"q{self.body}"
        return f"{camera}->{body}"


def measurement_matrix(layout: StateLayout, camera: int, body: int) -> np.ndarray:
    """``H`` of one measurement: ``+`` the body's position, ``-`` the observing quadrotor's."""
    H = np.zeros((3, layout.dim))
    if body == TARGET:
        H[0:2, layout.target_position] = np.eye(2)
    else:
        H[:, layout.quad(body)] = np.eye(3)
    if camera != GLOBAL_CAMERA:
        H[:, layout.quad(camera)] -= np.eye(3)
    return H


def all_measurements(
    layout: StateLayout, include_global_target: bool = True, global_camera: bool = True
) -> tuple[Measurement, ...]:
    """Every camera-body pair, in the fusion order used everywhere: the global camera to each
    quadrotor, each quadrotor to each other quadrotor, each quadrotor to the target, and the
    global camera to the target (out of its 3 m range in the paper's set-up, but kept so that
    other set-ups work). ``global_camera=False``: a team without one."""
    n = layout.n_quads
    pairs = [(GLOBAL_CAMERA, j) for j in range(n)] if global_camera else []
    pairs += [(i, j) for i in range(n) for j in range(n) if i != j]
    pairs += [(i, TARGET) for i in range(n)]
    if include_global_target and global_camera:
        pairs.append((GLOBAL_CAMERA, TARGET))
    return tuple(Measurement(c, b, measurement_matrix(layout, c, b)) for c, b in pairs)


@dataclass(frozen=True)
class CameraModel:
    """One camera's field of view and noise ``R = sigma^2 (1 + k^2 d^4) I`` (Sec. IV; SI units)."""

    view: ViewGeometry
    noise_std: float
    noise_growth: float

    @classmethod
    def from_camera(cls, camera) -> CameraModel:
        """From a :class:`~occtrack.scenario.CameraSettings`."""
        return cls(ViewGeometry.from_camera(camera), camera.noise_std, camera.noise_growth)

    def noise_variance(self, distance_sq):
        """Per-axis variance ``sigma^2 (1 + k^2 d^4)`` of a measurement at squared distance ``d^2``."""
        return self.noise_std**2 * (1.0 + self.noise_growth**2 * distance_sq * distance_sq)


@dataclass(frozen=True)
class TeamModel:
    """Numbers of the joint model, derived once from a scenario (SI units)."""

    layout: StateLayout
    dt: float
    global_camera: tuple[float, float, float]
    quad_motion_std: float
    target_accel_std: float
    noise_std: float
    noise_growth: float
    max_speed: float
    view: ViewGeometry
    body_radius: float
    #: Ground clearance and ceiling of the quadrotors (m), :attr:`Scenario.altitude_bounds`.
    min_altitude: float = 0.0
    max_altitude: float = math.inf
    #: Each quadrotor's camera; empty: every one is ``view``, ``noise_std``, ``noise_growth``.
    quad_cameras: tuple[CameraModel, ...] = ()
    #: The global camera's; ``None``: as the quadrotors' default above.
    global_camera_model: CameraModel | None = None
    #: False: no global camera, and no measurements from it.
    has_global_camera: bool = True
    #: Static occluders as convex prisms (:func:`occtrack.geometry.prisms.convex_pieces`).
    prisms: tuple[Prism, ...] = ()

    @classmethod
    def from_scenario(cls, scenario) -> TeamModel:
        floor, ceiling = scenario.altitude_bounds
        return cls(
            layout=StateLayout(scenario.n_quads),
            dt=scenario.dt,
            global_camera=tuple(scenario.global_camera.position),
            quad_motion_std=scenario.quadrotors.motion_noise_std,
            target_accel_std=scenario.target.accel_std,
            noise_std=scenario.camera.noise_std,
            noise_growth=scenario.camera.noise_growth,
            max_speed=scenario.quadrotors.max_speed,
            view=ViewGeometry.from_camera(scenario.camera),
            body_radius=scenario.quadrotors.body_radius,
            min_altitude=floor,
            max_altitude=ceiling,
            quad_cameras=tuple(CameraModel.from_camera(scenario.quad_camera(i)) for i in range(scenario.n_quads)),
            global_camera_model=CameraModel.from_camera(scenario.global_camera_optics),
            has_global_camera=scenario.has_global_camera,
            prisms=tuple(piece for o in scenario.occluders for piece in convex_pieces(o.polygon, o.height)),
        )

    @cached_property
    def default_camera(self) -> CameraModel:
        return CameraModel(self.view, self.noise_std, self.noise_growth)

    def camera_model(self, camera: int) -> CameraModel:
        """The camera of quadrotor ``camera`` or of :data:`GLOBAL_CAMERA`."""
        if camera == GLOBAL_CAMERA:
            return self.global_camera_model or self.default_camera
        return self.quad_cameras[camera] if self.quad_cameras else self.default_camera

    @cached_property
    def quad_views(self) -> tuple[ViewGeometry, ...]:
        """Field of view of every quadrotor's camera."""
        return tuple(self.camera_model(i).view for i in range(self.layout.n_quads))

    @cached_property
    def measurement_views(self) -> ViewGeometry:
        """The view of every measurement's camera as one :class:`ViewGeometry` of arrays
        ``(n_measurements,)``, for the vectorised signed distances and bounds."""
        views = [self.camera_model(m.camera).view for m in self.measurements]
        return ViewGeometry(*(np.array([getattr(v, f) for v in views], float) for f in ViewGeometry.FIELDS))

    @cached_property
    def measurements(self) -> tuple[Measurement, ...]:
        return all_measurements(self.layout, global_camera=self.has_global_camera)

    @cached_property
    def information_patterns(self) -> np.ndarray:
        """``vec(H_m^T H_m)`` (column-major) of every measurement as columns, ``(dim^2, n_measurements)``."""
        return np.stack([m.information_pattern.ravel(order="F") for m in self.measurements], axis=1)

    @cached_property
    def transition(self) -> np.ndarray:
        """``A`` of Eq. 5e: identity for quadrotors, constant velocity for the target."""
        A = np.eye(self.layout.dim)
        t = self.layout.target.start
        A[t, t + 2] = A[t + 1, t + 3] = self.dt
        return A

    @cached_property
    def control_matrix(self) -> np.ndarray:
        """``B`` with ``f(x, u, 0) = A x + B u``; ``u`` stacks the quadrotors' velocities (Eq. 2)."""
        B = np.zeros((self.layout.dim, 3 * self.layout.n_quads))
        B[self.layout.quads, :] = self.dt * np.eye(3 * self.layout.n_quads)
        return B

    @cached_property
    def process_noise(self) -> np.ndarray:
        """``V Q V^T`` of Eq. 5d: velocity noise on quadrotors, white acceleration on the target."""
        Q = np.zeros((self.layout.dim, self.layout.dim))
        Q[self.layout.quads, self.layout.quads] = (self.quad_motion_std * self.dt) ** 2 * np.eye(
            3 * self.layout.n_quads
        )
        dt, var = self.dt, self.target_accel_std**2
        t = self.layout.target.start
        for axis in range(2):
            p, v = t + axis, t + 2 + axis
            Q[p, p] = var * dt**4 / 4.0
            Q[p, v] = Q[v, p] = var * dt**3 / 2.0
            Q[v, v] = var * dt**2
        return Q

    def noise_variance(self, distance_sq, camera: int | None = None):
        """Per-axis variance ``sigma^2 (1 + k^2 d^4)`` of a measurement at squared distance ``d^2``
        by ``camera`` (a quadrotor index or :data:`GLOBAL_CAMERA`; ``None``: the default camera)."""
        return (self.default_camera if camera is None else self.camera_model(camera)).noise_variance(distance_sq)

    def measurement_variance(self, x, measurement: Measurement):
        """:meth:`noise_variance` of ``measurement`` at joint state ``x``, by its own camera."""
        return self.noise_variance(self.distance_sq(x, measurement), measurement.camera)

    def camera_position(self, x, camera: int):
        """Camera position (3 items) given the joint state ``x`` (numeric or symbolic)."""
        if camera == GLOBAL_CAMERA:
            return list(self.global_camera)
        base = 3 * camera
        return [x[base], x[base + 1], x[base + 2]]

    def body_position(self, x, body: int):
        """Position (3 items) of a quadrotor or of the target (on the ground, z = 0)."""
        if body == TARGET:
            t = self.layout.target.start
            return [x[t], x[t + 1], 0.0]
        base = 3 * body
        return [x[base], x[base + 1], x[base + 2]]

    def distance_sq(self, x, measurement: Measurement):
        camera = self.camera_position(x, measurement.camera)
        body = self.body_position(x, measurement.body)
        return sum((b - c) * (b - c) for b, c in zip(body, camera, strict=True))

    def hold_altitude(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Controls ``u`` ``(n, 3)`` with their vertical part limited so that the altitudes ``z``
        ``(n,)`` move no farther than the altitude bounds in one step (and back towards them
        from outside), within ``|u| <= max_speed``: the quadrotors' altitude hold."""
        u = np.array(u, dtype=float).reshape(-1, 3)
        z = np.asarray(z, dtype=float).ravel()
        low = np.clip((self.min_altitude - z) / self.dt, -self.max_speed, self.max_speed)
        high = np.clip((self.max_altitude - z) / self.dt, -self.max_speed, self.max_speed)
        u[:, 2] = np.clip(u[:, 2], low, np.maximum(high, low))
        return u

    def clip_controls(self, u: np.ndarray) -> np.ndarray:
        """Controls inside the box ``|u| <= max_speed`` (paper Sec. IV), NaN replaced by 0."""
        u = np.nan_to_num(np.asarray(u, dtype=float), nan=0.0)
        return np.clip(u, -self.max_speed, self.max_speed)
