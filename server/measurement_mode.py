"""Measurement mode of the planning service: each team's messages fused by its joint EKF
(:mod:`server.measurements`), the belief published on ``estimate``, a plan on ``cmd``.

A mixin of :class:`server.planner_service.PlannerService`, run by its worker thread.
"""

from __future__ import annotations

import logging

from server.errors import SchemaError
from server.jobs import Job
from server.keys import TeamLeaf
from server.schema import ENCODING, PlanRequest, check_encoding

log = logging.getLogger("occtrack.server.planner")


class MeasurementMode:
    """What :class:`~server.planner_service.PlannerService` does with measurement messages."""

    def _handle_measurements(self, jobs: list[Job]) -> None:
        """Fuse every message of one team in order, publish the belief after each, then plan
        once on the final belief with the last good message's options and publish ``cmd``."""
        from server.measurements import TeamEstimator, decode_measurements
        from solvers import PLANNERS

        name = jobs[0].team
        last = None
        for job in jobs:
            try:
                check_encoding(job.encoding)
                message = decode_measurements(job.payload, self.settings.max_payload_bytes, methods=PLANNERS)
                team = self._teams.team(name)
                if team.estimator is None:
                    team.estimator = TeamEstimator()
                    message = self._resumed(name, message, team.estimator)
                belief = team.estimator.fuse(message)
                self.stats.measurements_fused += 1
                if self._state is not None:
                    options = {
                        "method": message.method,
                        "horizon": message.horizon,
                        "scenario": message.scenario,
                        # The factor the filter learnt on the target's acceleration noise (occtrack.maneuver).
                        "accel_log_scale": team.estimator.adaptation.log_scale,
                    }
                    self._state.note(name, belief=belief, options=options)
                if team.estimate is None:
                    team.estimate = self._session.declare_publisher(
                        self._key(name, TeamLeaf.ESTIMATE), encoding=ENCODING
                    )
                team.estimate.put(belief.encode())
                self.stats.estimates += 1
                if self.recording is not None:
                    self.recording.measurements(name, job.payload)
                    self.recording.estimated(name, belief, message.scenario)
                last = (message, belief, job.received)
            except Exception as exc:
                self._measurement_error(name, exc)
        if last is None:
            return
        message, belief, received = last
        try:
            request = PlanRequest(
                belief.t,
                belief.quads,
                belief.target,
                belief.cov,
                message.horizon,
                message.deadline_ms,
                message.method,
                message.scenario,
            )
            reply = self.plan_request(name, request, received)
            self._put_cmd(name, reply, request)
        except Exception as exc:
            self._measurement_error(name, exc)

    def _resumed(self, name: str, message, estimator):
        """``message`` for a team this instance has just opened: with the stored belief as its
        ``init`` when ``--state`` has one and the message brings none (:mod:`server.state`);
        ``estimator`` resumes the stored factor on the target's acceleration noise."""
        import dataclasses

        from server.schema import decode_plan_request

        stored = self._state.load(name) if self._state is not None and message.init is None else None
        if stored is None or stored["belief"] is None:
            return message
        belief = decode_plan_request(stored["belief"], None)
        if message.t <= belief.t:
            raise SchemaError(
                "out_of_order", f"t: {float(message.t)!r} is not after the stored belief's t = {float(belief.t)!r}"
            )
        estimator.resume_log_scale = float(stored["options"].get("accel_log_scale", 0.0) or 0.0)
        self.stats.teams_resumed += 1
        log.info("team %s resumes from its stored belief at t = %g", name, belief.t)
        return dataclasses.replace(message, init=belief)

    def _measurement_error(self, team: str, exc: Exception) -> None:
        if not isinstance(exc, SchemaError):
            log.exception("measurement mode failed", exc_info=exc)
            exc = SchemaError("internal", f"{type(exc).__name__}: {exc}")
        self._publish_error(self._key(team, TeamLeaf.ERROR), exc)
