"""The estimation service: ``occtrack serve estimator`` (protocol in ``docs/protocol.md``).

One PF-UCLT instance per robot (the paper's computationally decentralised design): the
instance of robot K subscribes to ``<prefix>/<team>/robot/*/{odom,landmarks,target}`` of every
team member, runs :class:`occtrack.pfuclt.filter.PFUCLT` (public API only) and publishes
``<prefix>/<team>/robot/<K>/estimate`` after every iteration.

Iterations. As in the dataset runner (``occtrack/pfuclt/runner.py``) every distinct ``t`` is
one iteration with whatever arrived for it. Over the network the instance cannot know when
everything of time ``t`` has arrived, so it closes iteration ``t`` when every team member has
either sent something newer than ``t`` (each robot publishes in time order and Zenoh keeps
its ``seq`` counter, since Zenoh orders messages per key only; a ``sync`` message says
"nothing more up to t") or has been silent for ``latency_s`` seconds of wall time (a lost
teammate is simply missing messages). Rows of one iteration are put together in the order
of ``meta.robots`` as in the files, so a dataset streamed in time order gives exactly the
in-process ``occtrack estimate`` result. A message for a time already processed is *late*:
it is fused into the next iteration (odometry increments must not be lost) and counted.
An instance that joins a running stream starts from another instance's estimate and catches
up by merging iterations (:mod:`server.stream_order`, ``docs/protocol.md``).

Threads: Zenoh callbacks only decode and buffer (they never raise); one worker thread steps
the filter and publishes. :meth:`EstimatorService.close` undeclares everything and closes
the session (:class:`server.service_base.ZenohService`).
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from server.config import ZenohSettings
from server.estimator_schema import LEAVES, SYNC, EstimateMessage, decode_estimate, decode_robot_message
from server.estimator_settings import EstimatorMethod, EstimatorSettings, EstimatorStats, load_team
from server.estimator_state import EstimatorStateStore
from server.keys import RobotLeaf, robot_base, robot_key
from server.schema import ENCODING, SchemaError, check_encoding
from server.service_base import ZenohService
from server.stream_order import StreamOrder, merge_rows

log = logging.getLogger("occtrack.server.estimator")

# The settings moved to server.estimator_settings; re-exported for the importers of this module.
__all__ = ["EstimatorMethod", "EstimatorService", "EstimatorSettings", "EstimatorStats", "load_team", "serve"]


class EstimatorService(ZenohService):
    """Robot ``settings.robot``'s PF-UCLT instance behind Zenoh. Use as a context manager."""

    worker_name = "occtrack-estimator-worker"
    worker_log = log

    def __init__(
        self,
        zenoh_settings: ZenohSettings,
        settings: EstimatorSettings,
        meta,
        landmarks: dict[int, tuple[float, float]],
    ) -> None:
        from occtrack.errors import InputError

        if settings.robot not in meta.robots:
            raise InputError(f"--robot: {settings.robot} is not in the team {list(meta.robots)} of meta.json")
        super().__init__(zenoh_settings, EstimatorStats())
        self.settings = settings
        self.meta, self.landmarks = meta, landmarks
        self.robot_ids = tuple(meta.robots)
        self._index = {r: i for i, r in enumerate(self.robot_ids)}
        self.filter = self._make_filter()
        self._store = self._resume = None
        if settings.state_path is not None:  # a restart: start from the stored particle set
            self._store = EstimatorStateStore(settings.state_path, settings.prefix, settings.team, settings.robot)
            self._resume = self._store.load(self.robot_ids, settings.particles)
        if self._resume is not None:
            self.filter = self._make_filter(t0=self._resume["t"])
            self.filter.robots = self._resume["robots"].copy()
            self.filter.object_particles = self._resume["object"].copy()
            self.stats.resumed_at = self._resume["t"]
        self._lock = threading.Condition()
        self._pending: dict[float, list] = {}  # t -> [(index, kind, message)]
        self._pending_count = 0  # messages in _pending
        self._arrived: dict[float, float] = {}  # t -> wall time its first message arrived
        # How far each robot's stream is complete; a gap in seq is given up after latency_s.
        self._order = {r: StreamOrder(settings.latency_s) for r in self.robot_ids}
        self._heard: dict[int, float] = {}  # wall time of each robot's newest message
        self._first_arrival: float | None = None
        self._last_t = -np.inf  # newest processed iteration
        self._teammate: EstimateMessage | None = None  # newest estimate of another instance of the team
        self._join: EstimateMessage | None = None  # the one a late-joining instance started from
        self._publisher = None
        self.recording = None  # server.recording_topics.EstimatorRecording with settings.record

    def start(self) -> EstimatorService:
        s = self.settings
        if s.record is not None:  # before serving: a refused file stops the start
            from server.recording import RecordSettings
            from server.recording_topics import EstimatorRecording

            record = RecordSettings(s.record, s.overwrite_record)
            self.recording = EstimatorRecording(record, s.prefix, s.team, s.robot, self.meta, self.landmarks)
        return super().start()

    def _make_filter(self, teammate: EstimateMessage | None = None, t0: float | None = None):
        """The filter from the priors of meta.json or, for an instance joining a running stream,
        from ``teammate``'s estimate at its time (the priors' spread around its poses and target)."""
        import dataclasses

        from occtrack.pfuclt.filter import PFUCLT
        from occtrack.pfuclt.runner import make_settings

        s = self.settings
        meta, t0 = self.meta, s.t0 if t0 is None else t0
        if teammate is not None:
            poses = {r: tuple(float(v) for v in p) for r, p in zip(teammate.robot_ids, teammate.poses, strict=True)}
            target = tuple(float(v) for v in teammate.target)
            meta, t0 = dataclasses.replace(meta, initial_poses=poses, initial_object=target), teammate.t
        return PFUCLT(
            meta,
            self.landmarks,
            make_settings(s.method, s.particles, **s.filter_options),
            np.random.default_rng(s.seed),
            t0=t0,
        )

    @property
    def base(self) -> str:
        """``<prefix>/<team>/robot``."""
        return robot_base(self.settings.prefix, self.settings.team)

    def _key(self, robot: int | str, leaf: RobotLeaf) -> str:
        return robot_key(self.settings.prefix, self.settings.team, robot, leaf)

    def _declare(self) -> None:
        for leaf in (*LEAVES, SYNC):
            self._keep(self._session.declare_subscriber(self._key("*", leaf), self._callback(leaf)))
        self._publisher = self._keep(
            self._session.declare_publisher(self._key(self.settings.robot, RobotLeaf.ESTIMATE), encoding=ENCODING)
        )
        self._keep(self._session.liveliness().declare_token(self._key(self.settings.robot, RobotLeaf.ALIVE)))
        self._keep(self._session.declare_subscriber(self._key("*", RobotLeaf.ESTIMATE), self._on_teammate))

    def _on_teammate(self, sample) -> None:
        """Keep the newest estimate of another instance of the team (a late joiner starts from it)."""
        try:
            estimate = decode_estimate(sample.payload.to_bytes())
        except Exception:  # not ours to answer: a teammate's problem
            return
        if estimate.robot != self.settings.robot and tuple(estimate.robot_ids) == self.robot_ids:
            with self._lock:
                self._teammate = estimate

    def _drain(self) -> None:
        try:
            if self._store is not None:
                if self.stats.iterations:
                    filt = self.filter
                    objects = np.asarray(filt.object_particles)
                    self._store.save(self.filter.t, self.robot_ids, filt.robots, objects, True)
                self._store.close()
        finally:
            if self.recording is not None:  # after the worker; callbacks are undeclared
                self.recording.close()

    def _wake(self) -> None:
        with self._lock:
            self._lock.notify_all()

    # ------------------------------------------------------------------ callbacks

    def _callback(self, leaf: RobotLeaf):
        def on_sample(sample) -> None:
            try:
                self._on_sample(leaf, sample)
            except SchemaError as exc:
                self._publish_error(self._key(self.settings.robot, RobotLeaf.ERROR), exc)
            except Exception:
                log.exception("estimator callback failed")

        return on_sample

    def _on_sample(self, leaf: RobotLeaf, sample) -> None:
        key = str(sample.key_expr)
        check_encoding(sample.encoding)
        payload = sample.payload.to_bytes()
        message = decode_robot_message(leaf, payload, self.settings.max_payload_bytes)
        if key != self._key(message.robot, leaf):
            raise SchemaError("bad_key", f"robot: {message.robot} does not match the key {key[:120]!r}")
        if message.robot not in self._index:
            raise SchemaError("out_of_range", f"robot: {message.robot} is not in the team {list(self.robot_ids)}")
        if leaf == RobotLeaf.LANDMARKS:
            unknown = [int(i) for i in message.landmark_ids if int(i) not in self.landmarks]
            if unknown:
                raise SchemaError("out_of_range", f"observations: landmark {unknown[0]} is not in the map")
        now = time.monotonic()
        with self._lock:
            if self._pending_count >= 2 * self.settings.max_pending:
                self.stats.refused += 1
                raise SchemaError(
                    "busy", f"estimator: {self._pending_count} messages wait to be fused; this one is refused"
                )
            self.stats.messages += 1
            if self._first_arrival is None:
                self._first_arrival = now
            self._order[message.robot].add(message.seq, message.t, now)
            self._heard[message.robot] = now
            if self.recording is not None:
                self.recording.received(str(leaf), message.robot, payload)
            if leaf == SYNC:
                self._lock.notify()
                return
            t = message.t
            if t <= self._last_t:  # its iteration already ran: fuse it into the next one
                self.stats.late += 1
                self.stats.last_late = (leaf, message.robot, message.t, self._last_t)
                t = min(self._pending) if self._pending else np.nextafter(self._last_t, np.inf)
            if t not in self._pending:
                self._pending[t], self._arrived[t] = [], now
            self._pending[t].append((self._index[message.robot], leaf, message))
            self._pending_count += 1
            self._lock.notify()

    # ------------------------------------------------------------------ worker

    def _ready(self, t: float, now: float) -> bool:
        for robot in self.robot_ids:
            order = self._order[robot]
            order.expire(now)
            if order.watermark > t:
                continue
            last = self._heard.get(robot, self._first_arrival)
            if now - last < self.settings.latency_s:
                return False
        return True

    def _awaiting_teammate(self, t: float, now: float) -> bool:
        """Whether a first iteration that joins a running stream still waits (at most
        ``join_wait_s`` from the first message) for an estimate of another instance to start from."""
        s = self.settings
        if self._join is not None or self._resume is not None or self.stats.iterations or t - s.t0 <= s.join_after_s:
            return False
        behind = self._teammate is None or self._teammate.t < t  # it would leave a gap in odometry
        return behind and now - self._first_arrival < s.join_wait_s

    def _start_joining(self, times: list[float]) -> list[float]:
        """A joining instance starts from its stored state or else the newest teammate estimate:
        what it already holds for earlier times is dropped (counted in ``joined_skipped``);
        returns the time stamps still pending."""
        if self._resume is not None:
            since, self._resume["applied"] = self._resume["t"], True
        else:
            self._join = self._teammate
            self.stats.joined_from = self._join.robot
            since = self._join.t
        done = [u for u in times if u <= since]
        for u in done:
            self._pending_count -= len(self._pending.pop(u))
            del self._arrived[u]
        self.stats.joined_skipped += len(done)
        return times[len(done) :]

    def _next_step(self, timeout_s: float):
        with self._lock:
            if not self._pending:
                self._lock.wait(timeout_s)
            if self._stopping.is_set() or not self._pending:
                return None
            now = time.monotonic()
            times = sorted(self._pending)
            t = times[0]
            if self._pending_count >= self.settings.max_pending:  # bounded: run the oldest now
                self.stats.forced += 1
            elif not self._ready(t, now) or self._awaiting_teammate(t, now):
                self._lock.wait(min(timeout_s, 0.02))
                return None
            resuming = self._resume is not None and "applied" not in self._resume
            if resuming and t <= self._resume["t"]:  # the stored state is ahead of this stream: another run
                self._resume, resuming, self.stats.resumed_at = None, False, None
                self.filter = self._make_filter()
            if resuming or self._join is None and not self.stats.iterations and self._teammate is not None:
                if resuming or t - self.settings.t0 > self.settings.join_after_s:
                    times = self._start_joining(times)
                    if not times:
                        return None
                    t = times[0]
            take = [t]
            catch_up = self.settings.catch_up_s
            if catch_up is not None and now - self._arrived[t] > catch_up:  # behind: merge what is ready
                for later in times[1:]:
                    if later - t > self.settings.merge_s or not self._ready(later, now):
                        break
                    take.append(later)
            rows = merge_rows([self._pending.pop(u) for u in take])
            for u in take:
                del self._arrived[u]
            self._pending_count -= sum(len(r) for r in rows[1])
            self.stats.merged += len(take) - 1
            self._last_t = take[-1]
            marks = (self._order[r].watermark for r in self.robot_ids)
            heard = tuple(float(m) if np.isfinite(m) else None for m in marks)
            return take[-1], rows[0], heard, self.stats.late

    def _work(self, timeout_s: float) -> None:
        step = self._next_step(timeout_s)
        if step is not None:
            self._iterate(*step)

    def _iterate(self, t: float, rows: list, heard: tuple, late: int) -> None:
        from occtrack.pfuclt.filter import StepInput

        if self._join is not None and not self.stats.iterations:  # joining: start where the team is (no resume)
            self.filter = self._make_filter(self._join)
        rows = sorted(rows, key=lambda row: row[0])  # team order, arrival order within a robot
        odometry = [(n, m.values) for n, kind, m in rows if kind == RobotLeaf.ODOM]
        lm = [(n, m) for n, kind, m in rows if kind == RobotLeaf.LANDMARKS and len(m.landmark_ids)]
        tg = [(n, m) for n, kind, m in rows if kind == RobotLeaf.TARGET]
        inp = StepInput(
            t=float(t),
            odometry=odometry,
            landmark_observer=np.concatenate([np.full(len(m.landmark_ids), n, dtype=np.int64) for n, m in lm])
            if lm
            else np.zeros(0, dtype=np.int64),
            landmark_id=np.concatenate([m.landmark_ids for _, m in lm]) if lm else np.zeros(0, dtype=np.int64),
            landmark_z=np.concatenate([m.values[:, :2] for _, m in lm]) if lm else np.zeros((0, 2)),
            landmark_cov=np.concatenate([m.values[:, 2:] for _, m in lm]) if lm else np.zeros((0, 3)),
            object_observer=np.array([n for n, _ in tg], dtype=np.int64),
            object_z=np.array([m.values[:3] for _, m in tg]).reshape(-1, 3),
            object_var=np.array([m.values[3:] for _, m in tg]).reshape(-1, 3),
        )
        started = time.perf_counter()
        result = self.filter.step(inp)
        seconds = time.perf_counter() - started
        obj = np.asarray(self.filter.object_particles, dtype=float)
        cov = np.cov(obj.T) if len(obj) > 1 else np.zeros((3, 3))
        estimate = EstimateMessage(
            float(t),
            self.settings.robot,
            self.robot_ids,
            np.asarray(result.robots, dtype=float),
            np.asarray(result.object_position, dtype=float),
            0.5 * (cov + cov.T),
            bool(result.updated),
            late,
            heard,
        )
        self.stats.iterations += 1
        if self._store is not None:
            self._store.save(float(t), self.robot_ids, self.filter.robots, np.asarray(self.filter.object_particles))
        try:
            self._publisher.put(estimate.encode())
        except Exception:
            if not self._stopping.is_set():  # closing undeclares the publisher under the worker
                raise
        if self.recording is not None:
            particles = (self.filter.robots, self.filter.object_particles)
            self.recording.iteration(float(t), estimate.poses, estimate.target, estimate.updated, seconds, particles)


def serve(
    zenoh_settings: ZenohSettings, settings: EstimatorSettings, meta, landmarks, stop: threading.Event, on_ready=None
) -> EstimatorStats:
    with EstimatorService(zenoh_settings, settings, meta, landmarks) as service:
        if on_ready is not None:
            on_ready(service)
        while not stop.wait(0.2):
            pass
    return service.stats
