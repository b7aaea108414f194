"""What the services record (``--record``, :mod:`server.recording`), as the topics of
``docs/visualisation.md``: the services' side (:class:`PlannerRecording`,
:class:`EstimatorRecording`, called on the services' threads, which only queue) and the
recording process's side (:func:`converter`, which turns each item into messages).

* Planning service: each team on its own topics ``/<team>/...``
  (:class:`~occtrack.recording.sink.Namespaced`, frames ``<team>/quad<i>``) through the live
  view's converter :class:`server.view.TeamView`: a scene, the estimates, the commands and the
  solver statistics per plan sent; a scene and the estimates per belief estimated in
  measurement mode; each accepted measurement message as received.
* Estimation service: the instance's team on the PF-UCLT topics of ``occtrack estimate
  --record`` (:class:`occtrack.recording.particles.EstimateRecorder`: the landmarks, every
  robot, the object and the particles after each iteration) and each accepted robot message
  as received on ``/robot<id>/<kind>``.
"""

from __future__ import annotations

import collections
import dataclasses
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
STAMPS = "wall clock, ns"


class PlannerRecording:
    """The planning service's ``--record``: per team, what it received and sent."""

    def __init__(self, settings: RecordSettings, prefix: str) -> None:
        self.recording = ServiceRecording(settings, "planner", {"prefix": prefix})

    def planned(self, team: str, request, reply) -> None:
        """A plan sent to ``team`` (query reply or ``cmd``) for ``request``."""
        self.recording.submit("plan", team, request, reply)

    def estimated(self, team: str, belief, scenario) -> None:
        """A belief estimated in measurement mode and sent on ``estimate``."""
        self.recording.submit("plan", team, dataclasses.replace(belief, scenario=scenario), None)

    def measurements(self, team: str, payload: bytes) -> None:
        """An accepted measurement message, as received."""
        self.recording.submit("received", f"/{team}/measurements", payload)

    def close(self) -> None:
        self.recording.close()


class EstimatorRecording:
    """The estimation service's ``--record``: robot ``robot``'s instance of ``team``."""

    def __init__(self, settings: RecordSettings, prefix: str, team: str, robot: int, meta, landmarks) -> None:
        options = {"prefix": prefix, "team": team, "robot": robot, "meta": meta, "landmarks": dict(landmarks)}
        self.recording = ServiceRecording(settings, "estimator", options)
        self._index = 0

    def received(self, kind: str, robot: int, payload: bytes) -> None:
        """An accepted robot message of ``kind`` (``odom``, ``landmarks``, ``target``, ``sync``), as received."""
        self.recording.submit("received", f"/robot{robot}/{kind}", payload)

    def iteration(self, t: float, robots, object_position, updated: bool, seconds: float, particles) -> None:
        """The estimate sent after the iteration at ``t`` (copies: the filter goes on with its arrays)."""
        copied = None if particles is None else tuple(np.array(p, dtype=float) for p in particles)
        robots, obj = np.array(robots, dtype=float), np.array(object_position, dtype=float)
        self.recording.submit("iteration", self._index, float(t), robots, obj, bool(updated), seconds, copied)
        self._index += 1

    def close(self) -> None:
        self.recording.close()


def converter(kind: str, options: dict):
    """``(convert(sink, ns, kind, args), /metrics schema, metadata)`` of the recording process."""
    from occtrack.recording import topics

    if kind == "planner":
        metadata = {"service": "planner", "prefix": options["prefix"], "topics": "/<team>/...", "stamps": STAMPS}
        return _PlannerTopics().convert, topics.TEAM_METRICS_SCHEMA, metadata
    metadata = {"service": "estimator", "prefix": options["prefix"], "team": options["team"],
                "robot": str(options["robot"]), "stamps": STAMPS}  # fmt: skip
    return _EstimatorTopics(options["meta"], options["landmarks"]).convert, topics.ESTIMATE_METRICS_SCHEMA, metadata


def _received(sink, ns: int, topic: str, payload: bytes) -> None:
    schema = MEASUREMENTS_SCHEMA if topic.endswith("/measurements") else ROBOT_MESSAGE_SCHEMA
    sink.json(topic, payload, ns, schema)


class _PlannerTopics:
    def __init__(self) -> None:
        self._views: collections.OrderedDict = collections.OrderedDict()
        self._steps: dict[str, int] = {}

    def convert(self, sink, ns: int, kind: str, args: tuple) -> None:
        if kind == "received":
            _received(sink, ns, *args)
            return
        team, request, reply = args
        step = self._steps.get(team, 0)
        self._steps[team] = step + 1
        self._view(sink, team).belief(request, reply, ns=ns, step=step)

    def _view(self, sink, team: str):
        from occtrack.recording.sink import Namespaced
        from server.view import TeamView

        view = self._views.pop(team, None) or TeamView(Namespaced(sink, team), frame_prefix=f"{team}/")
        self._views[team] = view
        while len(self._views) > KEPT_TEAMS:
            self._views.popitem(last=False)
        return view


class _EstimatorTopics:
    def __init__(self, meta, landmarks: dict) -> None:
        # What EstimateRecorder reads of a dataset; a service knows no truth.
        self._team = types.SimpleNamespace(meta=meta, landmark_xy=lambda: landmarks, truth_object=None,
                                           truth_robots=None)  # fmt: skip
        self._recorder = None

    def convert(self, sink, ns: int, kind: str, args: tuple) -> None:
        from occtrack.recording.particles import EstimateRecorder

        if kind == "received":
            _received(sink, ns, *args)
            return
        index, t, robots, obj, updated, seconds, particles = args
        if self._recorder is None:
            self._recorder = EstimateRecorder(self._team, sink)
        self._recorder.step(index, t, robots, obj, updated, seconds, particles, ns=ns)
