"""One simulation step of the quadrotor team as Foxglove messages (issue 14's topics).

:class:`TeamRecorder` is the simulator's observer (:func:`occtrack.sim.run.simulate`
``observer=``): called with the run's log filled up to step ``k`` and the plan made at ``k``
(``None`` after the last step), it logs on its :class:`~occtrack.recording.sink.Sink`:

* ``/scene`` (entities ``camera/global``, ``camera/quad<i>``, ``quad<i>``, ``target``,
  ``target/estimate``, ``plan``, ``workspace``): each quadrotor's body disc at its true
  position with its estimate, each camera's frustum (near to far) with its footprint on the
  ground and the shadows the other quadrotors cast on the ground in its view, the true and estimated target with its
  :data:`~occtrack.recording.scene.ELLIPSE_SIGMA`-sigma covariance ellipse, and each
  quadrotor's planned path over the horizon (from its estimate, under the plan's controls);
* ``/tf``: ``world`` to ``quad<i>``, ``target`` and ``global_camera`` (true positions);
* ``/target/estimate`` and ``/quad<i>/estimate`` (``PoseWithCovarianceStamped``, the EKF's
  mean and covariance blocks) and ``/quad<i>/cmd`` (``TwistStamped``, the control applied
  from ``k`` to ``k + 1``);
* ``/metrics``: :data:`~occtrack.recording.topics.TEAM_METRICS_SCHEMA`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from foxglove.messages import FrameTransform, Quaternion, Vector3

from occtrack.geometry.view import ViewGeometry
from occtrack.models import GLOBAL_CAMERA
from occtrack.recording import entities as fx
from occtrack.recording import ros2, scene, topics
from occtrack.recording.sink import Sink

_GREY = (0.4, 0.4, 0.4)
_TARGET = (0.1, 0.1, 0.1)
_ESTIMATE = (0.84, 0.15, 0.16)
_SHADOW = (0.05, 0.05, 0.05)


class TeamRecorder:
    """Observer of :func:`occtrack.sim.run.simulate` writing every step to ``sink``.

    ``origin_ns`` is added to every time stamp (0: simulation time from the run's start);
    ``frame_prefix`` goes before every body's frame id (``<team>/quad0`` when several teams share a file)."""

    def __init__(self, scenario, sink: Sink, origin_ns: int = 0, frame_prefix: str = "") -> None:
        self.sink = sink
        self.origin_ns = int(origin_ns)
        self.frame_prefix = frame_prefix
        self.view = ViewGeometry.from_camera(scenario.camera)
        # Each camera's own field of view ([[quadrotors.cameras]], [global_camera]).
        self.views = {GLOBAL_CAMERA: ViewGeometry.from_camera(scenario.global_camera_optics)}
        self.views |= {i: ViewGeometry.from_camera(scenario.quad_camera(i)) for i in range(scenario.n_quads)}
        self.has_global_camera = scenario.has_global_camera
        self.global_camera = np.asarray(scenario.global_camera.position, dtype=float)
        self.radius = float(scenario.quadrotors.body_radius)
        self.dt = float(scenario.dt)
        workspace = scenario.tracking.workspace
        n = scenario.n_quads
        self.border = None
        if np.all(np.isfinite(workspace)):
            self.border = fx.line_strip(_workspace_corners(workspace), fx.color(_GREY, 0.6), 0.01, loop=True)
        # Colours and entity names made once: the recorder runs inside every simulation step.
        cameras = {GLOBAL_CAMERA: fx.color(_GREY, 0.8)} | {i: fx.palette(i, 0.8) for i in range(n)}
        self.colors = {
            "camera": cameras,
            "quad": [fx.palette(i) for i in range(n)],
            "quad_estimate": [fx.palette(i, 0.5) for i in range(n)],
            "shadow": fx.color(_SHADOW, 0.35),
            "target": fx.color(_TARGET),
            "estimate": fx.color(_ESTIMATE),
            "ellipse": fx.color(_ESTIMATE, 0.4),
        }
        # scene.frustum_edges about each camera
        self.frustums = {index: fx.points(scene.frustum_template(view)) for index, view in self.views.items()}
        self.names = {
            "camera": {GLOBAL_CAMERA: "camera/global"} | {i: f"camera/quad{i}" for i in range(n)},
            "quad": [f"quad{i}" for i in range(n)],
        }

    def stamp(self, k: int) -> int:
        return self.origin_ns + round(k * self.dt * 1e9)

    def __call__(self, log, k: int, plan) -> None:
        self.state(self.stamp(k), state_of_run(log, k, plan))

    def state(self, ns: int, state: TeamState) -> None:
        """Log one :class:`TeamState` at ``ns`` on every topic."""
        quads = state.quads
        quads_est = state.quads if state.quads_est is None else state.quads_est
        target_est = np.array([*state.target_est[:2], scene.GROUND_Z])
        target = None if state.target is None else np.array([*state.target[:2], scene.GROUND_Z])
        entities = self._entities(ns, quads, quads_est, target, target_est, state.target_cov, state.plan)
        self.sink.scene(fx.update(fx.timestamp(ns), entities), ns)
        self._transforms(ns, quads, target)
        cov_target = ros2.covariance6(state.target_cov)
        payload = ros2.pose_with_covariance(ns, topics.WORLD, target_est, cov_target)
        self.sink.ros(topics.TARGET_ESTIMATE, ros2.POSE_WITH_COVARIANCE, payload, ns)
        for i in range(len(quads)):
            cov = np.zeros((6, 6)) if state.quads_cov is None else ros2.covariance6(state.quads_cov[i])
            payload = ros2.pose_with_covariance(ns, topics.WORLD, quads_est[i], cov)
            self.sink.ros(topics.quad_estimate(i), ros2.POSE_WITH_COVARIANCE, payload, ns)
            if state.command is not None:
                self.sink.ros(topics.quad_cmd(i), ros2.TWIST, ros2.twist(ns, topics.WORLD, state.command[i]), ns)
        self.sink.metrics(state.metrics, ns)

    def _entities(self, ns, quads, quads_est, target, target_est, target_cov, plan) -> list:
        c = self.colors
        stamp = fx.timestamp(ns)
        out = [] if self.border is None else [fx.entity(stamp, "workspace", lines=[self.border])]
        cameras = [(GLOBAL_CAMERA, self.global_camera)] + list(enumerate(quads))
        shadows = scene.team_ground_shadows(np.vstack([self.global_camera, quads]), quads, self.radius)
        for (index, position), cast in zip(cameras, shadows, strict=True):
            if index == GLOBAL_CAMERA and not self.has_global_camera:
                continue
            rgba = c["camera"][index]
            lines = [fx.line_list(self.frustums[index], rgba, 0.008, origin=position)]
            ground = scene.footprint(position, self.views[index])
            if ground is not None:
                lines.append(fx.line_strip(ground, rgba, 0.015, loop=True))
            discs = [fx.disc((x, y, scene.GROUND_Z), r, c["shadow"]) for x, y, r in cast]
            out.append(fx.entity(stamp, self.names["camera"][index], lines=lines, cylinders=discs))
        for i, (q, e) in enumerate(zip(quads, quads_est, strict=True)):
            out.append(
                fx.entity(
                    stamp,
                    self.names["quad"][i],
                    cylinders=[fx.disc(q, self.radius, c["quad"][i])],
                    spheres=[fx.sphere(e, 0.05, c["quad_estimate"][i])],
                    texts=[fx.text(q + [0.0, 0.0, 0.1], f"q{i}", c["quad"][i])],
                )
            )
        if target is not None:
            out.append(
                fx.entity(
                    stamp,
                    "target",
                    spheres=[fx.sphere(target, 0.1, c["target"])],
                    texts=[fx.text(target + [0.0, 0.0, 0.15], "target", c["target"])],
                )
            )
        a, b, yaw = scene.ellipse(target_cov)
        out.append(
            fx.entity(
                stamp,
                "target/estimate",
                spheres=[fx.sphere(target_est, 0.06, c["estimate"])],
                cylinders=[fx.disc(target_est, max(a, 1e-4), c["ellipse"], max(b, 1e-4), yaw)],
            )
        )
        if plan is not None:
            paths = scene.planned_paths(quads_est, plan, self.dt)
            strips = [fx.line_strip(path, c["quad"][i], 0.02) for i, path in enumerate(paths)]
            out.append(fx.entity(stamp, "plan", lines=strips))
        return out

    def _transforms(self, ns: int, quads: np.ndarray, target: np.ndarray | None) -> None:
        bodies = [(topics.quad_frame(i), q) for i, q in enumerate(quads)]
        bodies += [] if target is None else [("target", target)]
        bodies += [("global_camera", self.global_camera)]
        for child, position in bodies:
            self.sink.transform(_transform(ns, self.frame_prefix + child, position), ns)


@dataclass(frozen=True)
class TeamState:
    """What one scene shows (world frame, m, m^2, m/s): ``quads`` (n, 3) where the bodies and cameras
    are drawn (the truth in a simulation, the estimate in a live view of a service);
    ``quads_est`` (n, 3) and ``quads_cov`` (n, 3, 3) the estimates (``None``: ``quads``, no
    covariance); ``target`` the true target (``None``: unknown) and ``target_est`` its estimate
    (x, y); ``target_cov`` (2, 2); ``command`` (n, 3) the velocity command sent now; ``plan``
    (h, n, 3) the planned controls over the horizon; ``metrics`` the ``/metrics`` message."""

    quads: np.ndarray
    target_est: np.ndarray
    target_cov: np.ndarray
    metrics: dict
    quads_est: np.ndarray | None = None
    quads_cov: np.ndarray | None = None
    target: np.ndarray | None = None
    command: np.ndarray | None = None
    plan: np.ndarray | None = None


def state_of_run(log, k: int, plan) -> TeamState:
    """State ``k`` of a simulation's log with the plan made at ``k`` (``None`` after the last step)."""
    return TeamState(
        quads=log.quads_true[k],
        quads_est=log.quads_est[k],
        quads_cov=None if log.quads_cov is None else log.quads_cov[k],
        target=log.target_true[k, :2],
        target_est=log.target_est[k, :2],
        target_cov=log.target_pos_cov[k],
        command=log.controls[k] if k < log.steps else None,
        plan=None if plan is None else plan.controls,
        metrics=_run_metrics(log, k, plan),
    )


def _run_metrics(log, k: int, plan) -> dict:
    error = float(np.linalg.norm(log.target_est[k, :2] - log.target_true[k, :2]))
    seen = None
    if k > 0:
        target_columns = [j for j, label in enumerate(log.measurement_labels) if label.endswith("->target")]
        seen = bool(log.visible[k - 1, target_columns].any())
    stats = plan.stats if plan is not None else None
    return {
        "t": k * log.dt,
        "step": k,
        "error_m": error,
        "target_cov_trace": float(np.trace(log.target_pos_cov[k])),
        "target_visible": seen,
        "status": None if stats is None else str(stats.status),
        "iterations": None if stats is None else int(stats.iterations),
        "solve_ms": None if stats is None else float(log.solve_ms[k]),
    }


def _workspace_corners(bounds) -> np.ndarray:
    x0, x1, y0, y1 = bounds
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def _transform(ns: int, child: str, position) -> FrameTransform:
    x, y, z = (float(c) for c in position)
    if not all(math.isfinite(c) for c in (x, y, z)):
        x = y = z = 0.0
    return FrameTransform(
        timestamp=fx.timestamp(ns),
        parent_frame_id=topics.WORLD,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
    )
