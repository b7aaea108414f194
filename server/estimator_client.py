"""Clients of the estimation service: a robot-side publisher and an estimate subscriber.

    with RobotPublisher("team1", robot=2, config="tcp/127.0.0.1:7448") as pub:
        assert pub.wait_ready(5.0)
        pub.odom(t, dx, dy, dtheta)
        pub.landmarks(t, [(landmark_id, x, y, var_x, var_y, cov_xy), ...])
        pub.target(t, x, y, z, var_x, var_y, var_z)

    with EstimatorClient("team1", robot=1, config="tcp/127.0.0.1:7448") as client:
        estimate = client.get(timeout=1.0)   # EstimateMessage or None

Robot messages are reliable with congestion control ``block`` (every row matters to the
filter). Zenoh keeps the order per key but not across a robot's three keys, so every
message carries the robot's running ``seq``.
:func:`play_dataset` streams a dataset folder's rows, time stamp by time stamp, through one
publisher per robot (the test and a replay tool).
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

import numpy as np

from server.client import pop_within
from server.config import ZenohSettings, client_settings, open_session, undeclare_all
from server.estimator_schema import LEAVES, SYNC, EstimateMessage, RobotMessage, decode_estimate
from server.keys import DEFAULT_PREFIX, RobotLeaf, robot_key
from server.schema import ENCODING, SchemaError, decode_error_reply


def _settings(config: ZenohSettings | str | list[str], timeout: float) -> ZenohSettings:
    if isinstance(config, ZenohSettings):
        return config
    return client_settings(config if isinstance(config, str) else list(config), timeout)


class RobotPublisher:
    """Puts one robot's odometry and observations on ``<prefix>/<team>/robot/<id>/...``."""

    def __init__(
        self,
        team: str,
        robot: int,
        config: ZenohSettings | str | list[str],
        prefix: str = DEFAULT_PREFIX,
        connect_timeout: float = 5.0,
    ) -> None:
        import zenoh

        self.team, self.robot, self.prefix = team, int(robot), prefix
        self._session = open_session(_settings(config, connect_timeout))
        self._publishers: dict[RobotLeaf, Any] = {}
        try:
            for leaf in (*LEAVES, SYNC):
                self._publishers[leaf] = self._session.declare_publisher(
                    robot_key(prefix, team, self.robot, leaf),
                    encoding=ENCODING,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    priority=zenoh.Priority.DATA,
                )
        except BaseException:
            self.close()
            raise
        self.sent = 0

    def wait_ready(self, timeout: float = 5.0) -> bool:
        """Whether an estimator subscribes to all three keys within ``timeout`` s (slow joiner)."""
        deadline = time.monotonic() + timeout
        while not all(p.matching_status.matching for p in self._publishers.values()):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True

    def put(self, message: RobotMessage) -> None:
        """Put ``message`` with this robot's next ``seq`` (see ``server/estimator_schema.py``)."""
        import dataclasses

        message = dataclasses.replace(message, seq=self.sent)
        self._publishers[message.kind].put(message.encode())
        self.sent += 1

    def odom(self, t: float, dx: float, dy: float, dtheta: float) -> None:
        self.put(RobotMessage(RobotLeaf.ODOM, float(t), self.robot, np.array([dx, dy, dtheta], dtype=float)))

    def landmarks(self, t: float, rows) -> None:
        rows = np.asarray(rows, dtype=float).reshape(-1, 6)
        self.put(RobotMessage(RobotLeaf.LANDMARKS, float(t), self.robot, rows[:, 1:], rows[:, 0].astype(np.int64)))

    def target(self, t: float, x: float, y: float, z: float, var_x: float, var_y: float, var_z: float) -> None:
        self.put(
            RobotMessage(RobotLeaf.TARGET, float(t), self.robot, np.array([x, y, z, var_x, var_y, var_z], dtype=float))
        )

    def sync(self, t: float) -> None:
        """Tell the estimators that this robot has sent everything up to ``t``."""
        self.put(RobotMessage(SYNC, float(t), self.robot, np.zeros(0)))

    def close(self) -> None:
        for publisher in self._publishers.values():
            try:
                publisher.undeclare()
            except Exception:
                pass
        self._publishers.clear()
        if not self._session.is_closed():
            self._session.close()

    def __enter__(self) -> RobotPublisher:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class EstimatorClient:
    """Receives ``<prefix>/<team>/robot/<robot>/estimate`` (``robot=None``: every instance's)."""

    def __init__(
        self,
        team: str,
        robot: int | None,
        config: ZenohSettings | str | list[str],
        prefix: str = DEFAULT_PREFIX,
        connect_timeout: float = 5.0,
        keep: int = 100_000,
    ) -> None:
        self.team, self.robot, self.prefix = team, robot, prefix
        self._estimates: collections.deque[EstimateMessage] = collections.deque(maxlen=keep)
        self.errors: collections.deque[tuple[str, str]] = collections.deque(maxlen=100)
        self._cond = threading.Condition()
        self._session = open_session(_settings(config, connect_timeout))
        who = "*" if robot is None else str(int(robot))
        self._entities: list[Any] = []
        try:
            estimate, error = (robot_key(prefix, team, who, leaf) for leaf in (RobotLeaf.ESTIMATE, RobotLeaf.ERROR))
            self._entities.append(self._session.declare_subscriber(estimate, self._on_estimate))
            self._entities.append(self._session.declare_subscriber(error, self._on_error))
        except BaseException:
            self.close()
            raise

    def _on_estimate(self, sample) -> None:
        try:
            estimate = decode_estimate(sample.payload.to_bytes())
        except SchemaError as exc:
            self.errors.append(("internal", f"bad estimate: {exc}"))
            return
        except Exception as exc:
            self.errors.append(("internal", f"estimate callback: {exc}"))
            return
        with self._cond:
            self._estimates.append(estimate)
            self._cond.notify_all()

    def _on_error(self, sample) -> None:
        error = decode_error_reply(sample.payload.to_bytes())
        self.errors.append((error.error, error.message))

    def alive(self, robot: int, timeout: float = 1.0) -> bool:
        """Whether robot ``robot``'s estimator token exists."""
        token = robot_key(self.prefix, self.team, int(robot), RobotLeaf.ALIVE)
        replies = self._session.liveliness().get(token, timeout=timeout)
        return any(r.ok is not None for r in replies)

    def get(self, timeout: float = 1.0) -> EstimateMessage | None:
        return pop_within(self._cond, self._estimates, timeout)

    def close(self) -> None:
        undeclare_all(self._entities)
        if not self._session.is_closed():
            self._session.close()

    def __enter__(self) -> EstimatorClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def play_dataset(ds, publishers: dict[int, RobotPublisher], rate: float | None = None) -> int:
    """Put every row of ``ds`` (a :class:`occtrack.pfuclt.dataset.Dataset`) through the
    publisher of its robot, time stamp by time stamp, robots in team order; rows of robots
    without a publisher are skipped (a lost robot). Every publisher ends with a ``sync`` at the
    last time stamp, so the last iteration need not wait for silence. ``rate``: data seconds per wall second
    (``None``: as fast as possible). Returns the number of messages put."""
    from occtrack.pfuclt.runner import step_times

    od, lo, to = ds.odometry, ds.landmark_obs, ds.object_obs
    start, sent = time.monotonic(), 0
    for t in step_times(ds):
        if rate is not None:
            delay = start + t / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        for robot in ds.meta.robots:
            pub = publishers.get(robot)
            if pub is None:
                continue
            for i in np.flatnonzero((od["t"] == t) & (od["robot"] == robot)):
                pub.odom(t, od["dx"][i], od["dy"][i], od["dtheta"][i])
                sent += 1
            rows = np.flatnonzero((lo["t"] == t) & (lo["robot"] == robot))
            if len(rows):
                pub.landmarks(
                    t,
                    np.column_stack(
                        [
                            lo["landmark"][rows],
                            lo["x"][rows],
                            lo["y"][rows],
                            lo["var_x"][rows],
                            lo["var_y"][rows],
                            lo["cov_xy"][rows],
                        ]
                    ),
                )
                sent += 1
            for i in np.flatnonzero((to["t"] == t) & (to["robot"] == robot)):
                pub.target(t, to["x"][i], to["y"][i], to["z"][i], to["var_x"][i], to["var_y"][i], to["var_z"][i])
                sent += 1
    times = step_times(ds)
    if len(times):
        for pub in publishers.values():
            pub.sync(float(times[-1]) + 1e-9)
            sent += 1
    return sent
