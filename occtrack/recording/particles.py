"""One PF-UCLT (or baseline) iteration as Foxglove messages (``occtrack estimate --record``).

:class:`EstimateRecorder` logs on its :class:`~occtrack.recording.sink.Sink`, per iteration:

* ``/scene`` (entities ``field``, ``landmarks``, ``robot<id>``, ``robot<id>/truth``,
  ``object/estimate``, ``object/truth``): the field's border, the landmarks with their ids,
  each robot as its body disc at the estimated pose with a heading line (and its true pose as a
  ring when the dataset has ``truth_robots.csv``), the object's estimate and truth;
* ``/particles`` (``foxglove.PointCloud``, float32 fields ``x, y, z, owner``): every robot's
  sub-particles (``owner`` = robot id, z = 0) and the object's (``owner`` = -1), for the
  particle filters (``pfuclt``, ``naive``); other methods have no particles;
* ``/tf``: ``world`` to ``robot<id>`` (estimated pose) and ``object``;
* ``/robot<id>/estimate`` and ``/object/estimate`` (``PoseWithCovarianceStamped``; the
  covariance is the particles' for the particle filters, zero otherwise);
* ``/metrics``: :data:`~occtrack.recording.topics.ESTIMATE_METRICS_SCHEMA`.

It uses no part of the planner's science (the PF-UCLT import contract of ``pyproject.toml``).
"""

from __future__ import annotations

import numpy as np
from foxglove.messages import (
    FrameTransform,
    PackedElementField,
    PackedElementFieldNumericType,
    PointCloud,
    Quaternion,
    Vector3,
)

from occtrack.recording import entities as fx
from occtrack.recording import ros2, topics
from occtrack.recording.sink import Sink

#: Robot radius when meta.json's ``generator`` does not give one (the generator's default, m).
DEFAULT_ROBOT_RADIUS = 0.5
#: Field order of ``/particles`` points: four float32 (16 bytes a point).
CLOUD_FIELDS = ("x", "y", "z", "owner")
#: ``owner`` of the object's sub-particles.
OBJECT_OWNER = -1.0


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _interpolator(t: np.ndarray, columns: list[np.ndarray]):
    order = np.argsort(t, kind="stable")
    t = t[order]
    columns = [c[order] for c in columns]
    return lambda at: np.array([np.interp(at, t, c) for c in columns])


class EstimateRecorder:
    """Writes every iteration of a run over dataset ``ds`` to ``sink``; call :meth:`step`."""

    def __init__(self, ds, sink: Sink) -> None:
        self.sink = sink
        self.robot_ids = tuple(int(r) for r in ds.meta.robots)
        self.radius = float(ds.meta.extra.get("generator", {}).get("robot_radius", DEFAULT_ROBOT_RADIUS))
        x0, x1, y0, y1 = ds.meta.field
        self.border = fx.line_strip(
            np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]),
            fx.color((0.4, 0.4, 0.4)),
            0.02,
            True,
        )
        grey = fx.color((0.3, 0.3, 0.3))
        self.landmarks = [
            (fx.disc((x, y, 0.0), 0.1, grey), fx.text((x, y, 0.3), f"L{i}", grey))
            for i, (x, y) in ds.landmark_xy().items()
        ]
        self.colors = [fx.palette(n) for n in range(len(self.robot_ids))]
        self.truth_object = None
        if ds.truth_object is not None:
            table = ds.truth_object
            self.truth_object = _interpolator(table["t"], [table["x"], table["y"], table["z"]])
        self.truth_robots = {}
        if ds.truth_robots is not None:
            table = ds.truth_robots
            for robot in self.robot_ids:
                rows = table["robot"] == robot
                if rows.any():
                    self.truth_robots[robot] = _interpolator(table["t"][rows], [table["x"][rows], table["y"][rows]])

    def step(
        self, index: int, t: float, robots, object_position, updated: bool, seconds: float, particles=None, ns=None
    ):
        """Iteration ``index`` at ``t`` s: estimated poses ``robots`` (N, 3), ``object_position`` (3,);
        ``particles`` = (robot sub-particles (M, N, 3), object sub-particles (M, 3)) or ``None``;
        every message stamped ``ns`` (default: ``t``; a service uses the wall clock)."""
        ns = max(0, round(t * 1e9)) if ns is None else int(ns)
        stamp = fx.timestamp(ns)
        robots = np.asarray(robots, dtype=float)
        obj = np.asarray(object_position, dtype=float)
        self.sink.scene(fx.update(stamp, self._entities(stamp, t, robots, obj)), ns)
        robot_cov, object_cov = self._covariances(robots, particles)
        for n, robot in enumerate(self.robot_ids):
            x, y, theta = robots[n]
            payload = ros2.pose_with_covariance(ns, topics.WORLD, (x, y, 0.0), robot_cov[n], yaw=theta)
            self.sink.ros(topics.robot_estimate(robot), ros2.POSE_WITH_COVARIANCE, payload, ns)
            self.sink.transform(_transform(stamp, topics.robot_frame(robot), (x, y, 0.0), theta), ns)
        payload = ros2.pose_with_covariance(ns, topics.WORLD, obj, object_cov)
        self.sink.ros(topics.OBJECT_ESTIMATE, ros2.POSE_WITH_COVARIANCE, payload, ns)
        self.sink.transform(_transform(stamp, "object", obj, 0.0), ns)
        if particles is not None:
            self.sink.cloud(topics.PARTICLES, self._cloud(stamp, *particles), ns)
        trace = None if particles is None else float(np.trace(object_cov[:3, :3]))
        self.sink.metrics(self._metrics(index, t, robots, obj, updated, seconds, trace), ns)

    def _entities(self, stamp, t: float, robots: np.ndarray, obj: np.ndarray) -> list:
        out = [
            fx.entity(stamp, "field", lines=[self.border]),
            fx.entity(
                stamp, "landmarks", cylinders=[d for d, _ in self.landmarks], texts=[s for _, s in self.landmarks]
            ),
        ]
        for n, robot in enumerate(self.robot_ids):
            x, y, theta = robots[n]
            heading = np.array([[x, y, 0.05], [x + self.radius * np.cos(theta), y + self.radius * np.sin(theta), 0.05]])
            out.append(
                fx.entity(
                    stamp,
                    f"robot{robot}",
                    cylinders=[fx.disc((x, y, 0.0), self.radius, fx.palette(n, 0.5))],
                    lines=[fx.line_strip(heading, self.colors[n], 0.03)],
                    texts=[fx.text((x, y, 0.4), f"robot {robot}", self.colors[n])],
                )
            )
            if robot in self.truth_robots:
                tx, ty = self.truth_robots[robot](t)
                ring = np.array([[tx + self.radius * np.cos(a), ty + self.radius * np.sin(a), 0.0] for a in _ANGLES])
                out.append(
                    fx.entity(stamp, f"robot{robot}/truth", lines=[fx.line_strip(ring, self.colors[n], 0.01, True)])
                )
        out.append(fx.entity(stamp, "object/estimate", spheres=[fx.sphere(obj, 0.22, fx.color((0.84, 0.15, 0.16)))]))
        if self.truth_object is not None:
            truth = self.truth_object(t)
            out.append(
                fx.entity(stamp, "object/truth", spheres=[fx.sphere(truth, 0.22, fx.color((0.1, 0.1, 0.1), 0.5))])
            )
        return out

    def _covariances(self, robots: np.ndarray, particles):
        n = len(self.robot_ids)
        robot_cov, object_cov = np.zeros((n, 6, 6)), np.zeros((6, 6))
        if particles is None:
            return robot_cov, object_cov
        subs, objects = particles
        for i in range(n):
            d = np.asarray(subs[:, i, :], dtype=float) - robots[i]
            d[:, 2] = _wrap(d[:, 2])
            c = d.T @ d / max(len(d), 1)
            robot_cov[i] = ros2.covariance6(c[:2, :2], c[2, 2])
            robot_cov[i][0:2, 5] = robot_cov[i][5, 0:2] = c[:2, 2]
        object_cov[:3, :3] = np.cov(np.asarray(objects, dtype=float).T, bias=True) if len(objects) > 1 else 0.0
        return robot_cov, object_cov

    def _cloud(self, stamp, subs: np.ndarray, objects: np.ndarray) -> PointCloud:
        m, n, _ = subs.shape
        owners = np.repeat(np.asarray(self.robot_ids, dtype=np.float32)[None, :], m, axis=0)
        robot_points = np.column_stack([subs[..., 0].ravel(), subs[..., 1].ravel(), np.zeros(m * n), owners.ravel()])
        object_points = np.column_stack([objects, np.full(len(objects), OBJECT_OWNER)])
        data = np.vstack([robot_points, object_points]).astype("<f4").tobytes()
        fields = [
            PackedElementField(name=name, offset=4 * k, type=PackedElementFieldNumericType.Float32)
            for k, name in enumerate(CLOUD_FIELDS)
        ]
        return PointCloud(timestamp=stamp, frame_id=topics.WORLD, point_stride=16, fields=fields, data=data)

    def _metrics(self, index, t, robots, obj, updated, seconds, object_cov_trace) -> dict:
        values = {
            "t": float(t),
            "step": int(index),
            "updated": bool(updated),
            "iteration_ms": float(seconds) * 1e3,
            "object_error_m": None,
            "object_cov_trace": object_cov_trace,
            "robot_error_m": {},
        }
        if self.truth_object is not None:
            values["object_error_m"] = float(np.linalg.norm(obj - self.truth_object(t)))
        for n, robot in enumerate(self.robot_ids):
            if robot in self.truth_robots:
                values["robot_error_m"][str(robot)] = float(np.linalg.norm(robots[n, :2] - self.truth_robots[robot](t)))
        return values


_ANGLES = np.linspace(0.0, 2.0 * np.pi, 25)


def _transform(stamp, child: str, position, yaw: float) -> FrameTransform:
    qx, qy, qz, qw = ros2.yaw_quaternion(float(yaw))
    x, y, z = (float(c) for c in position)
    return FrameTransform(
        timestamp=stamp,
        parent_frame_id=topics.WORLD,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
    )
