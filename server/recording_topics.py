"""What the services record (``--record``, :mod:`server.recording`), as the topics of
``docs/visualisation.md``. Every method here is called on the service's threads and only
queues; the conversion runs on the recording thread.

* :class:`PlannerRecording`: each team on its own topics ``/<team>/...``
  (:class:`~occtrack.recording.sink.Namespaced`, frames ``<team>/quad<i>``), through the view's
  converter :class:`server.view.TeamView`: a scene, the estimates, the commands and the
  solver statistics per plan sent, a scene and the estimates per belief estimated in
  measurement mode, and each accepted measurement message as received.
* :class:`EstimatorRecording`: the instance's team on the PF-UCLT topics of
  ``occtrack estimate --record`` (:class:`occtrack.recording.particles.EstimateRecorder`: the
  landmarks, every robot, the object and the particles after each iteration) and each accepted
  robot message as received on ``/robot<id>/<kind>``.
"""

from __future__ import annotations

import collections
import dataclasses
import time
import types

import numpy as np

from server.recording import RecordSettings, ServiceRecording

#: ``/<team>/measurements``: a measurement message of docs/protocol.md, as received.
MEASUREMENTS_SCHEMA = {
    "title": "occtrack.MeasurementMessage",
    "type": "object",
    "description": "a measurement-mode message of docs/protocol.md (t, u, measurements, ...), as received",
}
#: ``/robot<id>/{odom,landmarks,target,sync}``: a robot message of docs/protocol.md, as received.
ROBOT_MESSAGE_SCHEMA = {
    "title": "occtrack.RobotMessage",
    "type": "object",
    "description": "an odom, landmarks, target or sync message of docs/protocol.md, as the instance received it",
}
#: Teams whose converter is kept (least recently recorded dropped first; rebuilt when needed).
KEPT_TEAMS = 64


class PlannerRecording:
    """The planning service's ``--record``: per team, what it received and sent."""

    def __init__(self, settings: RecordSettings, prefix: str) -> None:
        from occtrack.recording import topics

        metadata = {"service": "planner", "prefix": prefix, "topics": "/<team>/...", "stamps": "wall clock, ns"}
        self.recording = ServiceRecording(settings, topics.TEAM_METRICS_SCHEMA, metadata)
        self._views: collections.OrderedDict = collections.OrderedDict()  # recording thread only
        self._steps: dict[str, int] = {}

    def planned(self, team: str, request, reply) -> None:
        """A plan sent to ``team`` (query reply or ``cmd``) for ``request``."""
        self.recording.submit(self._belief, time.time_ns(), team, request, reply)

    def estimated(self, team: str, belief, scenario) -> None:
        """A belief estimated in measurement mode and sent on ``estimate``."""
        self.recording.submit(self._belief, time.time_ns(), team, dataclasses.replace(belief, scenario=scenario), None)

    def measurements(self, team: str, payload: bytes) -> None:
        """An accepted measurement message, as received."""
        self.recording.submit(_received, time.time_ns(), team, "/measurements", payload, MEASUREMENTS_SCHEMA)

    def _view(self, sink, team: str):
        from occtrack.recording.sink import Namespaced
        from server.view import TeamView

        view = self._views.pop(team, None) or TeamView(Namespaced(sink, team), frame_prefix=f"{team}/")
        self._views[team] = view
        while len(self._views) > KEPT_TEAMS:
            self._views.popitem(last=False)
        return view

    def _belief(self, sink, ns: int, team: str, request, reply) -> None:
        step = self._steps.get(team, 0)
        self._steps[team] = step + 1
        self._view(sink, team).belief(request, reply, ns=ns, step=step)

    def close(self) -> None:
        self.recording.close()


def _received(sink, ns: int, namespace: str | None, topic: str, payload: bytes, schema: dict) -> None:
    sink.json(topic if namespace is None else f"/{namespace}{topic}", payload, ns, schema)


class EstimatorRecording:
    """The estimation service's ``--record``: robot ``robot``'s instance of ``team``."""

    def __init__(self, settings: RecordSettings, prefix: str, team: str, robot: int, meta, landmarks) -> None:
        from occtrack.recording import topics

        metadata = {"service": "estimator", "prefix": prefix, "team": team, "robot": str(robot),
                    "stamps": "wall clock, ns"}  # fmt: skip
        self.recording = ServiceRecording(settings, topics.ESTIMATE_METRICS_SCHEMA, metadata)
        # What EstimateRecorder reads of a dataset; a service knows no truth.
        self._team = types.SimpleNamespace(
            meta=meta, landmark_xy=lambda: dict(landmarks), truth_object=None, truth_robots=None
        )
        self._recorder = None  # recording thread only
        self._index = 0

    def received(self, kind: str, robot: int, payload: bytes) -> None:
        """An accepted robot message of ``kind`` (``odom``, ``landmarks``, ``target``, ``sync``), as received."""
        self.recording.submit(_received, time.time_ns(), None, f"/robot{robot}/{kind}", payload, ROBOT_MESSAGE_SCHEMA)

    def iteration(self, t: float, robots, object_position, updated: bool, seconds: float, particles) -> None:
        """The estimate sent after the iteration at ``t`` (copies: the filter goes on with its arrays)."""
        copied = None if particles is None else tuple(np.array(p, dtype=float) for p in particles)
        args = (t, np.array(robots, dtype=float), np.array(object_position, dtype=float), updated, seconds, copied)
        self.recording.submit(self._iteration, time.time_ns(), self._index, *args)
        self._index += 1

    def _iteration(self, sink, ns: int, index: int, t, robots, obj, updated, seconds, particles) -> None:
        from occtrack.recording.particles import EstimateRecorder

        if self._recorder is None:
            self._recorder = EstimateRecorder(self._team, sink)
        self._recorder.step(index, t, robots, obj, updated, seconds, particles, ns=ns)

    def close(self) -> None:
        self.recording.close()
