"""A client's ``release`` of its team (``<prefix>/<team>/release``, put or query; ``docs/protocol.md``).

A mixin of :class:`server.planner_service.PlannerService`: the callback queues the release
(:mod:`server.jobs`, taken before other work), the worker releases the team, deletes its stored
state (``--state``) and answers the queries ``{"version": 1, "team", "released"}``.
"""

from __future__ import annotations

import json
import logging
import time

from server.errors import SchemaError
from server.jobs import Job, JobKind
from server.keys import TeamLeaf, team_of
from server.schema import ENCODING
from server.service_base import quietly

log = logging.getLogger("occtrack.server.planner")


class TeamRelease:
    """Release handling of :class:`~server.planner_service.PlannerService`."""

    def _on_release(self, key_expr, query) -> None:
        """A ``release`` put (``query`` None) or query: the worker forgets the team."""
        try:
            team = team_of(self.settings.prefix, str(key_expr), TeamLeaf.RELEASE)
            if not self.owns(team):
                self.stats.not_owned += 1
                if query is not None:
                    quietly(query.drop)
                return
            self.stats.releases += 1
            self._jobs.put_release(Job(JobKind.RELEASE, team, b"", time.monotonic(), query=query))
        except SchemaError as exc:
            if query is not None:
                self._reply_error(query, exc)
            else:
                self.stats.count_error(exc.code)
        except Exception:
            log.exception("release callback failed")

    def _handle_release(self, jobs: list[Job]) -> None:
        """Release the team (if served) and answer the release queries."""
        name = jobs[0].team
        team = self._teams.get(name)
        if team is not None:
            self._teams.release(team)
        if self._state is not None:
            self._state.forget(name)
        answer = json.dumps({"version": 1, "team": name, "released": team is not None}).encode()
        for job in jobs:
            if job.query is not None:
                try:
                    job.query.reply(self._key(name, TeamLeaf.RELEASE), answer, encoding=ENCODING)
                except Exception:
                    log.warning("could not answer the release of team %s", name)
                finally:
                    quietly(job.query.drop)
