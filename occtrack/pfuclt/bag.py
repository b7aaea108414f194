"""A ROS 2 bag to a PF-UCLT dataset folder (``occtrack convert-bag``: :func:`read_bag_rows`, then
:func:`write_converted`), read with ``rosbags``
(no ROS installation; ``pip install 'occtrack[ros]'``).

The bag's topics are matched against templates in which ``{robot}`` and ``{landmark}`` stand
for integer ids (:class:`BagTopics`):

- odometry, ``nav_msgs/msg/Odometry`` (or any message with a pose): each robot's pose in its
  odometry frame; consecutive poses become ``odometry.csv`` increments in the body frame at the
  earlier pose (the dataset's convention, docs/pfuclt.md "Dataset format");
- landmark and object observations, ``geometry_msgs/msg/PoseWithCovarianceStamped`` (or
  ``PointStamped`` / ``PoseStamped``, whose variances are ``obs_variance``): the position in the
  observer's frame, x forward, y left, z up; variances from the covariance's diagonal
  (``cov_xy`` its entry (0, 1));
- optional truth: each robot's pose and the object's position in the world frame.

Times are the messages' ``header.stamp`` (the bag's receive time for messages without one), in s
from the earliest converted message, rounded to multiples of ``time_step`` when given so that
observations of one step share one ``t``. ``landmarks.csv`` and ``meta.json`` are not in a bag:
they come from files the user writes (docs/your-robots.md).
"""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from occtrack.errors import InputError
from occtrack.pfuclt.dataset import SCHEMAS, Table, read_dataset, write_table
from occtrack.pfuclt.motion import wrap_angle


@dataclass(frozen=True)
class BagTopics:
    """Topic templates; ``{robot}`` and ``{landmark}`` match integer ids."""

    odometry: str = "/robot{robot}/odom"
    landmark: str = "/robot{robot}/landmark{landmark}"
    target: str = "/robot{robot}/target"
    truth: str = "/robot{robot}/ground_truth"
    target_truth: str = "/target/ground_truth"


@dataclass(frozen=True)
class ConvertSettings:
    """How a bag becomes a dataset (SI units)."""

    topics: BagTopics = BagTopics()
    time_step: float = 0.0
    """Round every time to a multiple of this, s (0: keep the stamps as they are)."""
    obs_variance: float = 0.0064
    """Variance on each axis of an observation without a covariance, m^2 (0.0064: 8 cm std)."""


def _pattern(template: str) -> re.Pattern:
    text = re.escape(template).replace(r"\{robot\}", r"(?P<robot>\d+)").replace(r"\{landmark\}", r"(?P<landmark>\d+)")
    return re.compile(f"^{text}$")


def _stamp(msg, bag_ns: int) -> float:
    header = getattr(msg, "header", None)
    if header is not None and (header.stamp.sec or header.stamp.nanosec):
        return header.stamp.sec + header.stamp.nanosec * 1e-9
    return bag_ns * 1e-9


def _pose(msg) -> tuple[np.ndarray, float, np.ndarray | None]:
    """Position (3,), yaw (rad) and 6x6 covariance (or ``None``) of a pose-like message."""
    cov = None
    if hasattr(msg, "point"):
        p = msg.point
        return np.array([p.x, p.y, p.z]), 0.0, None
    pose = msg.pose
    if hasattr(pose, "covariance"):
        cov = np.asarray(pose.covariance, dtype=float).reshape(6, 6)
    if hasattr(pose, "pose"):
        pose = pose.pose
    q = pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return np.array([pose.position.x, pose.position.y, pose.position.z]), yaw, cov


def _variances(cov: np.ndarray | None, default: float) -> tuple[float, float, float, float]:
    """var_x, var_y, var_z, cov_xy; a missing or all-zero covariance gives ``default`` variances."""
    if cov is None or not np.any(cov[:3, :3]):
        return default, default, default, 0.0
    return float(cov[0, 0]), float(cov[1, 1]), float(cov[2, 2]), float(cov[0, 1])


def read_bag_rows(bag: Path, settings: ConvertSettings) -> dict[str, list[tuple]]:
    """The rows of each CSV file found in ``bag`` (times still absolute), by file name."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError("convert-bag needs rosbags: pip install 'occtrack[ros]'") from None
    topics = settings.topics
    patterns = {name: _pattern(getattr(topics, name)) for name in ("odometry", "landmark", "target", "truth")}
    patterns["target_truth"] = re.compile(f"^{re.escape(topics.target_truth)}$")
    rows: dict[str, list[tuple]] = {name: [] for name in SCHEMAS if name != "landmarks.csv"}
    odom: dict[int, list[tuple[float, np.ndarray, float]]] = {}
    try:
        reader = AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    except Exception as exc:  # rosbags raises its own error types for a file that is not a bag
        raise InputError(f"{bag}: not a readable ROS 2 bag ({exc})") from None
    with reader:
        matched = {
            c.topic: (kind, m) for c in reader.connections for kind, p in patterns.items() if (m := p.match(c.topic))
        }
        if not matched:
            wanted = ", ".join(getattr(topics, k) for k in patterns)
            raise InputError(f"{bag}: no topic matches {wanted} (see the --*-topic options)")
        connections = [c for c in reader.connections if c.topic in matched]
        for connection, bag_ns, raw in reader.messages(connections=connections):
            kind, m = matched[connection.topic]
            msg = reader.deserialize(raw, connection.msgtype)
            t = _stamp(msg, bag_ns)
            xyz, yaw, cov = _pose(msg)
            robot = int(m.group("robot")) if "robot" in m.groupdict() else None
            if kind == "odometry":
                odom.setdefault(robot, []).append((t, xyz, yaw))
            elif kind == "landmark":
                vx, vy, _, cxy = _variances(cov, settings.obs_variance)
                rows["landmark_obs.csv"].append((t, robot, int(m.group("landmark")), xyz[0], xyz[1], vx, vy, cxy))
            elif kind == "target":
                vx, vy, vz, _ = _variances(cov, settings.obs_variance)
                rows["target_obs.csv"].append((t, robot, *xyz, vx, vy, vz))
            elif kind == "truth":
                rows["truth_robots.csv"].append((t, robot, xyz[0], xyz[1], yaw))
            else:
                rows["truth_target.csv"].append((t, *xyz))
    for robot, poses in odom.items():
        rows["odometry.csv"].extend(odometry_increments(robot, sorted(poses, key=lambda p: p[0])))
    return rows


def odometry_increments(robot: int, poses: list[tuple[float, np.ndarray, float]]) -> list[tuple]:
    """``odometry.csv`` rows from one robot's poses (t, position, yaw) in its odometry frame: the
    motion from each pose to the next, in the body frame at the earlier pose."""
    out = []
    for (_, p0, yaw0), (t1, p1, yaw1) in zip(poses, poses[1:], strict=False):
        c, s = math.cos(yaw0), math.sin(yaw0)
        d = p1[:2] - p0[:2]
        out.append((t1, robot, c * d[0] + s * d[1], -s * d[0] + c * d[1], float(wrap_angle(yaw1 - yaw0))))
    return out


def write_converted(rows: dict[str, list[tuple]], meta: Path, landmarks: Path, out: Path, settings: ConvertSettings):
    """Write the dataset folder ``out`` from the rows of :func:`read_bag_rows` and the user's
    ``meta`` and ``landmarks`` files, then read it back (every check of :func:`read_dataset`);
    returns the rows per file written."""
    stamps = [r[0] for table in rows.values() for r in table]
    if not stamps:
        raise InputError("the bag's matching topics hold no messages")
    t0 = min(stamps)
    counts = {}
    for name, table in rows.items():
        if not table and name in ("target_obs.csv", "truth_robots.csv", "truth_target.csv"):
            continue  # optional files: absent rather than empty
        columns = list(zip(*table, strict=True)) if table else [[] for _ in SCHEMAS[name]]
        data = dict(zip((c for c, _ in SCHEMAS[name]), columns, strict=True))
        data["t"] = np.asarray(data["t"], dtype=float) - t0
        if settings.time_step > 0:
            data["t"] = np.round(data["t"] / settings.time_step) * settings.time_step
        t = Table.from_columns(name, **data)
        write_table(out / name, t.select(np.argsort(t["t"], kind="stable")))
        counts[name] = len(t)
    shutil.copyfile(landmarks, out / "landmarks.csv")
    shutil.copyfile(meta, out / "meta.json")
    read_dataset(out)  # the same checks as any dataset: names the file, line and column
    return counts
