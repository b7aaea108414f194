"""Who is alive in a decentralised team, and the plans its agents exchange, over Zenoh.

* :class:`AgentRoster`: the liveliness tokens ``<prefix>/<team>/alive/agent/<i>`` (a liveliness
  subscriber with history), as a set of live agent indices. Used by every agent and by the
  simulator's client.
* :class:`ZenohPlanLinks`: :class:`solvers.agent.PlanLinks` over ``<prefix>/<team>/agent/<i>/plan``:
  publishes this agent's plans, keeps the newest plan of every teammate, and waits for a round's
  plans of the live teammates until a deadline (``round_timeout_s``), so a dead or slow teammate
  never stalls a step for longer. A teammate whose token goes away is forgotten (assumed to hover,
  as its quadrotor then does); a bad plan message is one log line and is dropped.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from server.agent_schema import AgentPlan, decode_agent_plan
from server.errors import SchemaError
from server.keys import AgentLeaf, agent_alive_key, agent_key, agent_of
from server.schema import ENCODING, check_encoding
from solvers.plan_exchange import Announcement

log = logging.getLogger("occtrack.agent")


class AgentRoster:
    """The live agents of ``team`` (indices), from their liveliness tokens; ``changed`` (a
    :class:`threading.Condition`) is notified at every change."""

    def __init__(
        self,
        session,
        prefix: str,
        team: str,
        changed: threading.Condition,
        keep: Callable,
        on_gone: Callable[[int], None] | None = None,
    ) -> None:
        import zenoh

        self._alive: set[int] = set()
        self._on_gone = on_gone
        self.changed = changed
        self._put = zenoh.SampleKind.PUT
        #: ``(monotonic time, agent, "alive" | "gone")`` of every change seen.
        self.events: list[tuple[float, int, str]] = []
        keep(session.liveliness().declare_subscriber(agent_alive_key(prefix, team, "*"), self._on_token, history=True))

    def _on_token(self, sample) -> None:
        try:
            agent = agent_of(str(sample.key_expr))
            alive = sample.kind == self._put
            with self.changed:
                if alive == (agent in self._alive):
                    return
                (self._alive.add if alive else self._alive.discard)(agent)
                if not alive and self._on_gone is not None:
                    self._on_gone(agent)
                self.events.append((time.monotonic(), agent, "alive" if alive else "gone"))
                self.changed.notify_all()
            log.info("agent %d %s", agent, "alive" if alive else "gone")
        except SchemaError as exc:
            log.warning("liveliness token ignored: %s", exc)
        except Exception:
            log.exception("liveliness callback failed")

    def alive(self) -> set[int]:
        with self.changed:
            return set(self._alive)

    def is_alive(self, agent: int) -> bool:
        """Call with ``changed`` held, or accept a momentary answer."""
        return agent in self._alive


class ZenohPlanLinks:
    """Agent ``agent``'s plan links (see the module doc); entities go to ``keep`` for undeclaring."""

    def __init__(
        self,
        session,
        prefix: str,
        team: str,
        agent: int,
        round_timeout_s: float,
        stopping: threading.Event,
        keep: Callable,
        max_payload_bytes: int | None = None,
    ) -> None:
        import zenoh

        self.agent, self.round_timeout_s, self._stopping = agent, round_timeout_s, stopping
        self.max_payload_bytes = max_payload_bytes
        #: Seconds per MPC step, to turn a plan's ``t`` into a step (set with the scenario).
        self.dt = 0.1
        self._cond = threading.Condition()
        self._latest: dict[int, Announcement] = {}
        self.plans_heard = self.bad_plans = self.round_timeouts = 0
        self._publisher = keep(
            session.declare_publisher(
                agent_key(prefix, team, agent, AgentLeaf.PLAN),
                encoding=ENCODING,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True,
            )
        )
        keep(session.declare_subscriber(agent_key(prefix, team, "*", AgentLeaf.PLAN), self._on_plan))
        self.roster = AgentRoster(session, prefix, team, self._cond, keep, self._forget)

    def _forget(self, agent: int) -> None:
        """``agent``'s token went away: drop its plan (it hovers; a restarted one starts afresh)."""
        with self._cond:
            self._latest.pop(agent, None)

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def _step(self, t: float) -> int:
        return int(round(t / self.dt))

    def _on_plan(self, sample) -> None:
        try:
            sender = agent_of(str(sample.key_expr))
            if sender == self.agent:
                return  # our own announcement, delivered locally
            check_encoding(sample.encoding)
            plan = decode_agent_plan(sample.payload.to_bytes(), self.max_payload_bytes)
            if plan.agent != sender:
                raise SchemaError("wrong_dimension", f"agent: is {plan.agent} on the key of agent {sender}")
            message = Announcement(sender, self._step(plan.t), plan.round, np.array(plan.controls))
            with self._cond:
                known = self._latest.get(sender)
                if known is None or message.order >= known.order:
                    self._latest[sender] = message
                self.plans_heard += 1
                self._cond.notify_all()
        except SchemaError as exc:
            self.bad_plans += 1
            log.warning("bad plan on %s dropped: %s: %s", str(sample.key_expr)[:120], exc.code, exc)
        except Exception:
            log.exception("plan callback failed")

    # ------------------------------------------------------------------ solvers.agent.PlanLinks

    def announce(self, step: int, round_: int, controls: np.ndarray, positions: np.ndarray) -> None:
        message = AgentPlan(step * self.dt, self.agent, round_, controls, positions)
        if self._stopping.is_set():
            return
        try:
            self._publisher.put(message.encode())
        except Exception:  # a closing session: the step's plan is simply not heard
            log.info("plan of step %d round %d not sent (closing)", step, round_)

    def _missing(self, step: int, round_: int) -> list[int]:
        out = []
        for j in self.roster.alive():
            known = self._latest.get(j)
            if j != self.agent and (known is None or known.order < (step, round_)):
                out.append(j)
        return out

    def wait_round(self, step: int, round_: int) -> None:
        deadline = time.monotonic() + self.round_timeout_s
        with self._cond:
            while (missing := self._missing(step, round_)) and not self._stopping.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    self.round_timeouts += 1
                    log.info("step %d round %d: no plan from agent(s) %s in time", step, round_, missing)
                    return
                self._cond.wait(min(left, 0.1))

    def heard(self) -> dict[int, Announcement]:
        with self._cond:
            alive = self.roster.alive()
            return {j: message for j, message in self._latest.items() if j in alive}
