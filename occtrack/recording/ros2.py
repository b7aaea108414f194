"""ROS 2 messages of recordings, CDR-encoded with ``rosbags`` (byte-identical to ``rclpy``'s).

``geometry_msgs/msg/PoseWithCovarianceStamped`` carries every estimate (the target, each
quadrotor, each PF-UCLT robot and the object) and ``geometry_msgs/msg/TwistStamped`` every
velocity command. Schemas go into MCAP as ``ros2msg`` text, the concatenated definition that
rosbag2 writes, so that ``ros2 bag`` and ``mcap-ros2-support`` decode the messages.
"""

from __future__ import annotations

import functools
import math

import numpy as np

POSE_WITH_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
TWIST = "geometry_msgs/msg/TwistStamped"
#: Message encoding and schema encoding of ROS 2 channels in MCAP.
ENCODING, SCHEMA_ENCODING = "cdr", "ros2msg"


@functools.cache
def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


@functools.cache
def definition(typename: str) -> str:
    """The ``ros2msg`` definition of ``typename`` with its dependencies, as rosbag2 stores it."""
    text, _ = _store().generate_msgdef(typename, ros_version=2)
    return text


def _header(stamp_ns: int, frame: str):
    types = _store().types
    stamp = types["builtin_interfaces/msg/Time"](
        sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)
    )
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` (rad) about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def pose_with_covariance(stamp_ns: int, frame: str, position, covariance: np.ndarray, yaw: float = 0.0) -> bytes:
    """CDR bytes of a ``PoseWithCovarianceStamped``.

    ``covariance`` is 6x6 over (x, y, z, rotation about x, y, z), m^2 and rad^2, row-major as
    ROS requires; entries the estimator does not estimate are 0.
    """
    types = _store().types
    qx, qy, qz, qw = yaw_quaternion(yaw)
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )
    cov = np.ascontiguousarray(covariance, dtype=np.float64).reshape(36)
    message = types[POSE_WITH_COVARIANCE](
        header=_header(stamp_ns, frame), pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov)
    )
    return bytes(_store().serialize_cdr(message, POSE_WITH_COVARIANCE))


def twist(stamp_ns: int, frame: str, linear) -> bytes:
    """CDR bytes of a ``TwistStamped`` with linear velocity ``linear`` (m/s) and no rotation."""
    types = _store().types
    vector = types["geometry_msgs/msg/Vector3"]
    body = types["geometry_msgs/msg/Twist"](
        linear=vector(x=float(linear[0]), y=float(linear[1]), z=float(linear[2])), angular=vector(x=0.0, y=0.0, z=0.0)
    )
    message = types[TWIST](header=_header(stamp_ns, frame), twist=body)
    return bytes(_store().serialize_cdr(message, TWIST))


def covariance6(position_cov: np.ndarray, yaw_var: float = 0.0) -> np.ndarray:
    """A 6x6 pose covariance with ``position_cov`` (2x2 or 3x3, m^2) and the yaw variance (rad^2)."""
    full = np.zeros((6, 6))
    m = np.asarray(position_cov, dtype=float)
    full[: m.shape[0], : m.shape[1]] = m
    full[5, 5] = yaw_var
    return full


def warm_up() -> None:
    """Generate ``rosbags``' serialisers now (about 0.2 s, once per process), not inside the first step."""
    pose_with_covariance(0, "", (0.0, 0.0, 0.0), np.zeros((6, 6)))
    twist(0, "", (0.0, 0.0, 0.0))
