"""``occtrack view``: a running team's scene, served live to Foxglove (docs/visualisation.md).

:class:`TeamView` turns what a team's keys carry into the recording's topics
(:mod:`occtrack.recording`): beliefs streamed to the planning service (``<team>/belief``) and
the beliefs it estimates in measurement mode (``<team>/estimate``) become the scene and the
estimates, its plan replies (``<team>/cmd``) the planned paths, the commands and the solver
statistics, and every PF-UCLT instance's estimate (``<team>/robot/<id>/estimate``) the robots
and the object. A service knows no truth: bodies and cameras are drawn at the estimates.
Samples arrive on Zenoh's threads and are queued; one thread (:func:`view`'s) logs them.
"""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.config import ZenohSettings, open_session, undeclare_all
from server.errors import SchemaError
from server.estimator_schema import EstimateMessage, decode_estimate
from server.keys import RobotLeaf, TeamLeaf, robot_base, team_key
from server.schema import PlanReply, PlanRequest, build_scenario, decode_plan_reply, decode_plan_request

#: Beliefs kept to pair with the plan replies that answer them (by time stamp).
KEPT_BELIEFS = 64


@dataclass(frozen=True)
class ViewStats:
    beliefs: int = 0
    replies: int = 0
    estimates: int = 0
    refused: int = 0


class TeamView:
    """Logs a team's traffic on ``sink`` (a :class:`~occtrack.recording.sink.Sink`, or a
    :class:`~occtrack.recording.sink.Namespaced` one with ``frame_prefix`` ``<team>/``)."""

    def __init__(self, sink, clock: Callable[[], int] = time.time_ns, frame_prefix: str = "") -> None:
        self.sink, self.clock, self.frame_prefix = sink, clock, frame_prefix
        self._recorders: dict[str, Any] = {}  # scenario JSON -> TeamRecorder
        self._beliefs: dict[float, tuple[PlanRequest, Any]] = {}
        self.stats = ViewStats()

    def _recorder(self, request: PlanRequest):
        from occtrack.recording.team import TeamRecorder

        key = json.dumps(request.scenario or {}, sort_keys=True) + f"/{request.n_quads}"
        if key not in self._recorders:
            scenario = build_scenario(request.scenario, request.n_quads)
            self._recorders[key] = TeamRecorder(scenario, self.sink, frame_prefix=self.frame_prefix)
        return self._recorders[key]

    def belief(
        self, request: PlanRequest, reply: PlanReply | None = None, ns: int | None = None, step: int | None = None
    ) -> None:
        """A belief of the team (the plan's ``reply`` when known), drawn at its means, stamped ``ns``
        (default: the clock now); ``step`` in ``/metrics`` (default: the beliefs seen so far)."""
        from occtrack.recording.team import TeamState

        recorder = self._recorder(request)
        n = request.n_quads
        cov = request.cov
        step = self.stats.beliefs if step is None else step
        metrics = {"t": request.t, "step": step, "error_m": None, "target_visible": None}
        metrics["target_cov_trace"] = float(cov[3 * n, 3 * n] + cov[3 * n + 1, 3 * n + 1])
        metrics |= {"status": None, "iterations": None, "solve_ms": None}
        if reply is not None:
            metrics |= {"status": reply.status, "iterations": reply.iterations, "solve_ms": reply.solve_ms}
        state = TeamState(
            quads=request.quads,
            quads_cov=np.array([cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(n)]),
            target_est=request.target[:2],
            target_cov=cov[3 * n : 3 * n + 2, 3 * n : 3 * n + 2],
            command=None if reply is None else reply.u,
            plan=None if reply is None else reply.plan,
            metrics=metrics,
        )
        recorder.state(self.clock() if ns is None else ns, state)

    def on_belief(self, payload: bytes) -> None:
        request = decode_plan_request(payload)
        self._beliefs[request.t] = (request, None)
        while len(self._beliefs) > KEPT_BELIEFS:
            self._beliefs.pop(next(iter(self._beliefs)))
        self.stats = _bump(self.stats, "beliefs")
        self.belief(request)

    def on_reply(self, payload: bytes) -> None:
        reply = decode_plan_reply(payload)
        self.stats = _bump(self.stats, "replies")
        known = self._beliefs.get(reply.t)
        if known is not None and known[0].n_quads == len(reply.u):
            self.belief(known[0], reply)

    def on_estimate(self, payload: bytes) -> None:
        estimate: EstimateMessage = decode_estimate(payload)
        self.stats = _bump(self.stats, "estimates")
        robot_estimate(self.sink, self.clock(), estimate)


def robot_estimate(sink, ns: int, estimate: EstimateMessage) -> None:
    """Robot ``estimate.robot``'s PF-UCLT estimate: its pose, the object, and the team as it sees it."""
    from occtrack.recording import entities as fx
    from occtrack.recording import ros2, topics

    x, y, theta = (float(v) for v in estimate.pose)
    payload = ros2.pose_with_covariance(ns, topics.WORLD, (x, y, 0.0), np.zeros((6, 6)), yaw=theta)
    sink.ros(topics.robot_estimate(estimate.robot), ros2.POSE_WITH_COVARIANCE, payload, ns)
    cov = ros2.covariance6(estimate.target_cov)
    sink.ros(topics.OBJECT_ESTIMATE, ros2.POSE_WITH_COVARIANCE, ros2.pose_with_covariance(ns, topics.WORLD,
             estimate.target, cov), ns)  # fmt: skip
    stamp = fx.timestamp(ns)
    entities = []
    for n, (robot, pose) in enumerate(zip(estimate.robot_ids, estimate.poses, strict=True)):
        entities.append(fx.entity(stamp, f"robot{robot}", cylinders=[fx.disc((pose[0], pose[1], 0.0), 0.5,
                        fx.palette(n, 0.5))], texts=[fx.text((pose[0], pose[1], 0.4), f"robot {robot}",
                        fx.palette(n))]))  # fmt: skip
    entities.append(fx.entity(stamp, "object/estimate", spheres=[fx.sphere(estimate.target, 0.22,
                    fx.color((0.84, 0.15, 0.16)))]))  # fmt: skip
    sink.scene(fx.update(stamp, entities), ns)
    sink.metrics({"t": estimate.t, "robot": estimate.robot, "updated": estimate.updated,
                  "object_cov_trace": float(np.trace(estimate.target_cov))}, ns)  # fmt: skip


def _bump(stats: ViewStats, field: str) -> ViewStats:
    from dataclasses import replace

    return replace(stats, **{field: getattr(stats, field) + 1})


def view(
    zenoh_settings: ZenohSettings, prefix: str, team: str, sink, stop, on_ready=None, poll_s: float = 0.1
) -> ViewStats:
    """Subscribe to ``team``'s keys and log everything on ``sink`` until ``stop.is_set()``."""
    samples: queue.Queue = queue.Queue(maxsize=1024)

    def enqueue(kind: str):
        def on_sample(sample) -> None:
            try:
                samples.put_nowait((kind, bytes(sample.payload)))
            except queue.Full:  # a viewer must never slow the team down: drop, the next sample replaces it
                pass

        return on_sample

    target = TeamView(sink)
    handlers = {"belief": target.on_belief, "estimate": target.on_belief, "cmd": target.on_reply,
                "robot": target.on_estimate}  # fmt: skip
    session = open_session(zenoh_settings)
    entities: list = []
    try:
        keys = [
            ("belief", team_key(prefix, team, TeamLeaf.BELIEF)),
            ("estimate", team_key(prefix, team, TeamLeaf.ESTIMATE)),
            ("cmd", team_key(prefix, team, TeamLeaf.CMD)),
            ("robot", f"{robot_base(prefix, team)}/*/{RobotLeaf.ESTIMATE}"),
        ]
        entities = [session.declare_subscriber(key, enqueue(kind)) for kind, key in keys]
        if on_ready is not None:
            on_ready(keys)
        while not stop.is_set():
            try:
                kind, payload = samples.get(timeout=poll_s)
            except queue.Empty:
                continue
            try:
                handlers[kind](payload)
            except SchemaError:
                target.stats = _bump(target.stats, "refused")
    finally:
        undeclare_all(entities)
        session.close()
    return target.stats
