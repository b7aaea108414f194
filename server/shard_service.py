"""The planning service's part in sharding (:mod:`server.sharding`, ``docs/protocol.md``).

A mixin of :class:`server.planner_service.PlannerService`. Before it serves, an instance
declares its token ``<prefix>/@planner/<zid>``, follows the other instances' tokens (a
liveliness subscriber with history, and one liveliness get so that it knows them before its
first answer) and a queryable ``<prefix>/@planner/<zid>/status`` (its view: instances and
served teams, process id). Its callbacks then drop what it does not own: a query is finalised without a
reply (a default ``get`` completes with the owner's one reply), a belief, measurement or
release message is ignored. When the set of instances changes, the worker releases the teams
it no longer owns (their ``alive/planner`` tokens go), counted in ``teams_handed_over``.
"""

from __future__ import annotations

import json
import logging
import os

from server.sharding import Membership, every_instance_key, instance_key

log = logging.getLogger("occtrack.server.planner")


class ShardMember:
    """Membership, ownership and handover for :class:`~server.planner_service.PlannerService`."""

    _membership: Membership | None = None
    _seen_version = 0

    def _declare_membership(self, join_wait_s: float = 1.0) -> None:
        import zenoh

        prefix, session = self.settings.prefix, self._session
        me = str(session.zid())
        membership = Membership(prefix, me)

        def on_token(sample) -> None:
            try:
                if membership.update(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT):
                    log.info("planner instances on %s: %s", prefix, ", ".join(membership.instances()))
            except Exception:
                log.exception("instance token callback failed")

        self._keep(session.liveliness().declare_token(instance_key(prefix, me)))
        self._keep(session.liveliness().declare_subscriber(every_instance_key(prefix), on_token, history=True))
        for reply in session.liveliness().get(every_instance_key(prefix), timeout=join_wait_s):
            if reply.ok is not None:
                membership.update(str(reply.ok.key_expr), True)
        self._seen_version = membership.version
        self._membership = membership
        self._keep(session.declare_queryable(f"{instance_key(prefix, me)}/status", self._on_status))

    @property
    def instance_id(self) -> str:
        return self._membership.me

    def instances(self) -> list[str]:
        """The live instances as this one sees them (itself included)."""
        return self._membership.instances()

    def owns(self, team: str) -> bool:
        return self._membership is None or self._membership.owns(team)

    def _on_status(self, query) -> None:
        try:
            status = {
                "version": 1,
                "instance": self._membership.me,
                "instances": self._membership.instances(),
                "teams": self._teams.names(),
                "pid": os.getpid(),
            }
            query.reply(query.key_expr, json.dumps(status).encode(), encoding="application/json")
        except Exception:
            log.exception("status query failed")
        finally:
            try:
                query.drop()
            except Exception:
                pass

    def _hand_over(self) -> None:
        """Release the served teams this instance no longer owns (worker thread)."""
        membership = self._membership
        if membership is None or membership.version == self._seen_version:
            return
        self._seen_version = membership.version
        if self._state is not None:  # the new owners resume from what is stored now
            self._state.flush(force=True)
        for name in self._teams.names():
            if not membership.owns(name):
                team = self._teams.get(name)
                if team is not None:
                    log.info("team %s moves to instance %s", name, membership.owner(name))
                    self._teams.release(team)
                    self.stats.teams_handed_over += 1
