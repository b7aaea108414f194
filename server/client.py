"""Python client of the planning service (protocol in ``docs/protocol.md``).

    from server.client import PlannerClient
    from server.schema import PlanRequest

    with PlannerClient("team1", config="tcp/127.0.0.1:7447") as client:
        reply = client.plan(PlanRequest.from_belief(mean, cov, t, method="chain"), timeout=2.0)
        u = reply.u                      # (n, 3) m/s, execute now

        with client.stream() as stream:  # pub/sub mode, latest wins
            stream.put(PlanRequest.from_belief(mean, cov, t))
            reply = stream.get(timeout=1.0)

Service loss and recovery: the client watches whether a planning service matches its
``plan`` key (Zenoh matching status; the session reconnects to its endpoint by itself). When
the service goes away it logs a warning and records ``("lost", ...)`` in ``client.events``;
when a service is back it logs and records ``("recovered", ...)`` with the outage length, and
calls ``on_status(event, message)`` if given. ``plan`` waits for a service up to its timeout,
so a caller that retries on :class:`ServiceTimeout` resumes by itself after a restart.

The client's session is always closed when the ``with`` block ends (an open session with
callbacks would keep the interpreter from exiting). Every wait is bounded by a timeout.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from typing import Any, Literal

from occtrack.errors import RemotePlanningError
from server.config import DEFAULT_ENDPOINT, ZenohSettings, client_settings, open_session, undeclare_all
from server.keys import DEFAULT_PREFIX, TeamLeaf, is_prefix, is_team_name, team_key
from server.schema import ENCODING, PlanReply, PlanRequest, SchemaError, decode_error_reply, decode_plan_reply

log = logging.getLogger("occtrack.server.client")

#: What :attr:`PlannerClient.events` records about the planning service.
ServiceEvent = Literal["available", "lost", "recovered"]
#: The key a :class:`BeliefStream` puts on: beliefs, or measurement messages.
StreamLeaf = Literal[TeamLeaf.BELIEF, TeamLeaf.MEASUREMENTS]


class ServiceError(RemotePlanningError):
    """The service answered with an error reply: ``code`` (see ``docs/protocol.md``) and message."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


class ServiceTimeout(TimeoutError, RemotePlanningError):
    """No planner service answered in time (none running, unreachable, or too slow)."""


def pop_within(cond: threading.Condition, queue: collections.deque, timeout: float):
    """The oldest item of ``queue`` (guarded by ``cond``), waiting up to ``timeout`` s; ``None`` if none."""
    deadline = time.monotonic() + timeout
    with cond:
        while not queue:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            cond.wait(remaining)
        return queue.popleft()


def _wait_until(predicate, timeout_s: float, poll_s: float = 0.002) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


class PlannerClient:
    """A session talking to the planning service about one team.

    ``config`` is a :class:`~server.config.ZenohSettings`, an endpoint string such as
    ``"tcp/127.0.0.1:7447"`` (a peer that connects there and listens nowhere), or ``None``
    for the default endpoint. Opening fails with :class:`ConnectionError` when no peer is
    reachable within ``connect_timeout`` seconds.
    """

    def __init__(
        self,
        team: str,
        config: ZenohSettings | str | list[str] | None = None,
        prefix: str = DEFAULT_PREFIX,
        connect_timeout: float = 5.0,
        on_status=None,
        release_on_close: bool = True,
    ) -> None:
        if not is_team_name(team):
            raise ValueError(f"team: {team!r} must be letters, digits, '_', '.', '-' (at most 64, no '/')")
        if not is_prefix(prefix):
            raise ValueError(f"prefix: {prefix!r} must be key chunks separated by '/'")
        if config is None:
            config = client_settings(DEFAULT_ENDPOINT, connect_timeout)
        elif isinstance(config, (str, list, tuple)):
            config = client_settings(list(config) if not isinstance(config, str) else config, connect_timeout)
        self.team = team
        self.prefix = prefix
        self.release_on_close = release_on_close
        self.plan_key = self.key(TeamLeaf.PLAN)
        self._session = open_session(config)
        self._streams: list[BeliefStream] = []
        #: ``(monotonic time, "available" | "lost" | "recovered", message)``, newest last.
        self.events: collections.deque[tuple[float, ServiceEvent, str]] = collections.deque(maxlen=1000)
        self.recoveries = 0
        self._on_status = on_status
        self._lost_at: float | None = None
        self._seen_service = False
        self._status_lock = threading.Lock()
        self._listener = None
        try:
            self._querier = self._session.declare_querier(self.plan_key)
            self._listener = self._querier.declare_matching_listener(self._on_matching)
            if self._querier.matching_status.matching:
                self._on_matching_change(True)
        except BaseException:
            self._session.close()
            raise

    @property
    def session(self):
        return self._session

    def key(self, leaf: TeamLeaf) -> str:
        """``<prefix>/<team>/<leaf>`` of this client's team."""
        return team_key(self.prefix, self.team, leaf)

    def _on_matching(self, status) -> None:
        try:
            self._on_matching_change(bool(status.matching))
        except Exception:  # callbacks must not raise (Zenoh only logs)
            log.exception("matching status callback failed")

    def _on_matching_change(self, matching: bool) -> None:
        with self._status_lock:
            now = time.monotonic()
            event: ServiceEvent
            if matching and not self._seen_service:
                self._seen_service = True
                event, message = "available", f"{self.plan_key}: planner service available"
            elif matching and self._lost_at is not None:
                event = "recovered"
                message = f"{self.plan_key}: planner service back after {now - self._lost_at:.2f} s"
                self._lost_at = None
                self.recoveries += 1
            elif not matching and self._seen_service and self._lost_at is None:
                self._lost_at = now
                event, message = "lost", f"{self.plan_key}: planner service lost; waiting for it to come back"
            else:
                return
            self.events.append((now, event, message))
        (log.info if event == "available" else log.warning)(message)
        if self._on_status is not None:
            try:
                self._on_status(event, message)
            except Exception:
                log.exception("on_status callback failed")

    @property
    def service_lost(self) -> bool:
        """Whether a service was seen and is gone now (not yet recovered)."""
        return self._lost_at is not None

    def release(self, timeout: float = 1.0) -> bool:
        """Ask the service to forget this team now (its planner, warm start, measurement-mode
        belief and token; the next message opens it afresh). Whether a service had it; raises
        :class:`ServiceTimeout` when no service answers within ``timeout`` s."""
        import json

        answers = []
        for reply in self._session.get(self.key(TeamLeaf.RELEASE), timeout=timeout):
            if reply.ok is None:
                error = decode_error_reply(reply.err.payload.to_bytes())
                raise ServiceError(error.error, error.message)
            answers.append(bool(json.loads(reply.ok.payload.to_bytes()).get("released")))
        if answers:
            return any(answers)  # with several instances, whichever had it
        raise ServiceTimeout(f"{self.key(TeamLeaf.RELEASE)}: no planner service answered within {timeout:g} s")

    def close(self) -> None:
        """Close the streams and the session; with ``release_on_close`` (the default) first
        release the team (a query waiting at most 1 s, skipped when no service is there)."""
        for stream in list(self._streams):
            stream.close()
        if self.release_on_close and not self._session.is_closed() and self._querier.matching_status.matching:
            try:
                self.release(timeout=1.0)
            except Exception as exc:  # closing goes on whatever the service says
                log.debug("release on close: %s", exc)
        if self._listener is not None:
            try:
                self._listener.undeclare()
            except Exception:
                pass
            self._listener = None
        if not self._session.is_closed():
            self._session.close()

    def __enter__(self) -> PlannerClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def wait_for_service(self, timeout: float = 5.0) -> bool:
        """Whether a planning service's queryable matches ``plan_key`` within ``timeout`` s."""
        return _wait_until(lambda: self._querier.matching_status.matching, timeout)

    def alive(self, timeout: float = 1.0) -> bool:
        """Whether the liveliness token ``<prefix>/<team>/alive/planner`` exists now."""
        replies = self._session.liveliness().get(self.key(TeamLeaf.ALIVE), timeout=timeout)
        return any(reply.ok is not None for reply in replies)

    def plan_raw(
        self, payload: bytes, timeout: float = 2.0, encoding: str | None = ENCODING, key: str | None = None
    ) -> tuple[bool, bytes]:
        """Send raw ``payload`` to ``key`` (default ``plan_key``); ``(True, reply)`` or ``(False, error)``."""
        started = time.monotonic()
        if not self.wait_for_service(timeout):
            raise ServiceTimeout(f"{self.plan_key}: no planner service within {timeout:g} s")
        remaining = max(0.001, timeout - (time.monotonic() - started))
        options: dict[str, Any] = {"payload": payload, "timeout": remaining}
        if encoding is not None:
            options["encoding"] = encoding
        for reply in self._session.get(key or self.plan_key, **options):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            return False, reply.err.payload.to_bytes()
        raise ServiceTimeout(f"{self.plan_key}: no reply within {timeout:g} s")

    def plan(self, belief: PlanRequest, timeout: float = 2.0) -> PlanReply:
        """Plan on ``belief``; raises :class:`ServiceError` on an error reply,
        :class:`ServiceTimeout` when nothing answers within ``timeout`` s."""
        ok, payload = self.plan_raw(belief.encode(), timeout)
        if not ok:
            error = decode_error_reply(payload)
            raise ServiceError(error.error, error.message)
        try:
            return decode_plan_reply(payload)
        except SchemaError as exc:
            raise ServiceError("internal", f"the service's reply breaks the protocol: {exc}") from None

    def stream(self, keep: int = 1) -> BeliefStream:
        """Pub/sub mode: put beliefs on ``<prefix>/<team>/belief``, receive ``cmd`` replies."""
        stream = BeliefStream(self, keep)
        self._streams.append(stream)
        return stream

    def measurement_stream(self, keep: int = 1000) -> BeliefStream:
        """Measurement mode: put :class:`~server.measurements.MeasurementMessage` objects on
        ``<prefix>/<team>/measurements`` (reliable, blocking: every one must arrive), receive
        ``cmd`` replies with :meth:`BeliefStream.get` and beliefs with
        :meth:`BeliefStream.get_estimate`."""
        stream = BeliefStream(self, keep, leaf=TeamLeaf.MEASUREMENTS)
        self._streams.append(stream)
        return stream


class BeliefStream:
    """Beliefs (or measurements) out, commands in. Keeps the ``keep`` newest replies (1:
    latest wins); in measurement mode also the ``keep`` newest estimates."""

    def __init__(self, client: PlannerClient, keep: int = 1, leaf: StreamLeaf = TeamLeaf.BELIEF) -> None:
        import zenoh

        if keep < 1:
            raise ValueError(f"keep: must be >= 1, got {keep}")
        self._client = client
        session = client.session
        self._replies: collections.deque[PlanReply] = collections.deque(maxlen=keep)
        self._estimates: collections.deque[PlanRequest] = collections.deque(maxlen=keep)
        self.errors: collections.deque[tuple[str, str]] = collections.deque(maxlen=100)
        self.error_count = 0  # every error received, also those the bounded ``errors`` let go
        self.received = 0
        self._cond = threading.Condition()
        self._entities: list[Any] = []
        try:
            measurements = leaf == TeamLeaf.MEASUREMENTS
            self._publisher = session.declare_publisher(
                client.key(leaf),
                encoding=ENCODING,
                congestion_control=zenoh.CongestionControl.BLOCK if measurements else zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=not measurements,
            )
            self._entities.append(self._publisher)
            if measurements:
                self._entities.append(session.declare_subscriber(client.key(TeamLeaf.ESTIMATE), self._on_estimate))
            self._entities.append(session.declare_subscriber(client.key(TeamLeaf.CMD), self._on_cmd))
            self._entities.append(session.declare_subscriber(client.key(TeamLeaf.ERROR), self._on_error))
        except BaseException:
            self.close()
            raise

    def _on_cmd(self, sample) -> None:
        try:
            reply = decode_plan_reply(sample.payload.to_bytes())
        except SchemaError as exc:
            self.errors.append(("internal", f"bad cmd message: {exc}"))
            return
        with self._cond:
            self._replies.append(reply)
            self.received += 1
            self._cond.notify_all()

    def _on_estimate(self, sample) -> None:
        try:
            from server.schema import decode_plan_request

            belief = decode_plan_request(sample.payload.to_bytes(), None)
        except SchemaError as exc:
            self.errors.append(("internal", f"bad estimate message: {exc}"))
            return
        except Exception as exc:
            self.errors.append(("internal", f"estimate callback: {exc}"))
            return
        with self._cond:
            self._estimates.append(belief)
            self._cond.notify_all()

    def get_estimate(self, timeout: float = 1.0) -> PlanRequest | None:
        """The oldest kept estimate (measurement mode) not yet returned, or ``None`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._estimates:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            return self._estimates.popleft()

    def _on_error(self, sample) -> None:
        error = decode_error_reply(sample.payload.to_bytes())
        with self._cond:
            self.errors.append((error.error, error.message))
            self.error_count += 1
            self._cond.notify_all()

    def wait_ready(self, timeout: float = 5.0) -> bool:
        """Whether the service subscribes to this team's beliefs within ``timeout`` s."""
        return _wait_until(lambda: self._publisher.matching_status.matching, timeout)

    def put(self, belief: Any) -> None:
        self._publisher.put(belief if isinstance(belief, (bytes, bytearray)) else belief.encode())

    def get(self, timeout: float = 1.0) -> PlanReply | None:
        """The oldest kept reply not yet returned, waiting up to ``timeout`` s; ``None`` if none."""
        return pop_within(self._cond, self._replies, timeout)

    def close(self) -> None:
        undeclare_all(self._entities)
        if self in self._client._streams:
            self._client._streams.remove(self)

    def __enter__(self) -> BeliefStream:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
