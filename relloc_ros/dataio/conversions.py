"""Message <-> numpy conversions: the only module that reads or writes message fields.

It imports no ROS package, so the ROS nodes (rclpy's message classes) and the bag tools
(rosbags' message classes, same field names) share it. Readers take any message with the
standard fields; writers take a :class:`MessageTypes` naming the classes to build with
(:func:`rclpy_types` by default, or :func:`typestore_types` for bags) and pass every field
explicitly, as rosbags' classes require.

Frames and conventions (REP-103): x forward, y left, z up; angles CCW; yaw quaternions
``(0, 0, sin(theta/2), cos(theta/2))``. Stamps convert to int nanoseconds.

Published covariance (PoseWithCovarianceStamped, 6x6 row-major, order x, y, z, roll, pitch,
yaw): the x, y, z and yaw rows and columns hold the filter's local-frame covariance of
``[p - p_hat, wrap(theta - theta_hat)]``. Roll and pitch are not estimated: the 2.5D model
holds them at zero by construction (non-roll, non-pitch frames). Their variances are set to
:data:`UNESTIMATED_VARIANCE` (tiny and positive, so the matrix stays positive definite for
consumers that invert it) with zero cross terms.
"""
from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import functools
import math
import struct
from typing import Any, Union

import numpy as np
import numpy.typing as npt
from relloc_ros.dataio import cdr
from relloc_ros.dataio.cdr import CdrError  # noqa: F401 (raised by the *_cdr readers)
from relloc_ros.estimator.timeline import Estimate

FloatArray = npt.NDArray[np.float64]
#: Numbers as an array or a list (the bulk writers take rows as lists: faster to pack).
Floats = Union[FloatArray, Sequence[float]]

#: Variance written for roll and pitch, which the 2.5D model holds at zero.
UNESTIMATED_VARIANCE = 1e-9
#: Rows/columns of the 6x6 pose covariance that hold x, y, z, yaw.
_POSE_INDEX = np.array([0, 1, 2, 5])
#: Rows/columns of the 6x6 twist covariance that hold vx, vy, vz, wz.
_TWIST_INDEX = np.array([0, 1, 2, 5])
_TWIST_ROWS = (0, 1, 2, 5)
_NS = 1_000_000_000
_U32 = struct.Struct('<I')

#: ROS type names of the classes in MessageTypes.
TYPE_NAMES = {
    'Time': 'builtin_interfaces/msg/Time', 'Header': 'std_msgs/msg/Header',
    'Point': 'geometry_msgs/msg/Point', 'Quaternion': 'geometry_msgs/msg/Quaternion',
    'Vector3': 'geometry_msgs/msg/Vector3', 'Pose': 'geometry_msgs/msg/Pose',
    'Twist': 'geometry_msgs/msg/Twist',
    'PoseWithCovariance': 'geometry_msgs/msg/PoseWithCovariance',
    'TwistWithCovariance': 'geometry_msgs/msg/TwistWithCovariance',
    'Odometry': 'nav_msgs/msg/Odometry', 'Vector3Stamped': 'geometry_msgs/msg/Vector3Stamped',
    'PointStamped': 'geometry_msgs/msg/PointStamped',
    'PoseStamped': 'geometry_msgs/msg/PoseStamped',
    'PoseWithCovarianceStamped': 'geometry_msgs/msg/PoseWithCovarianceStamped',
    'Clock': 'rosgraph_msgs/msg/Clock',
}


@dataclasses.dataclass(frozen=True)
class MessageTypes:
    """The message classes a writer builds with (rclpy's or a rosbags typestore's)."""

    Time: Any
    Header: Any
    Point: Any
    Quaternion: Any
    Vector3: Any
    Pose: Any
    Twist: Any
    PoseWithCovariance: Any
    TwistWithCovariance: Any
    Odometry: Any
    Vector3Stamped: Any
    PointStamped: Any
    PoseStamped: Any
    PoseWithCovarianceStamped: Any
    Clock: Any


@functools.cache
def rclpy_types() -> MessageTypes:
    """Return the rclpy message classes (imports the ROS message packages)."""
    import importlib
    classes = {}
    for name, full in TYPE_NAMES.items():
        package, _, cls = full.split('/')
        classes[name] = getattr(importlib.import_module(f'{package}.msg'), cls)
    return MessageTypes(**classes)


def typestore_types(typestore: Any) -> MessageTypes:
    """Return a rosbags typestore's classes for the same messages."""
    return MessageTypes(**{name: typestore.types[full] for name, full in TYPE_NAMES.items()})


def stamp_to_ns(stamp: Any) -> int:
    """Convert a builtin_interfaces/Time to int nanoseconds."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def ns_to_stamp(t_ns: int, types: MessageTypes | None = None) -> Any:
    """Convert int nanoseconds (>= 0) to builtin_interfaces/Time."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return (types or rclpy_types()).Time(sec=sec, nanosec=nanosec)


def restamp(msg: Any, t_ns: int) -> Any:
    """Set a stamped message's header stamp to t_ns (>= 0) in place; return the message.

    For publishers that send the same message again and again (the load generator).
    """
    sec, nanosec = divmod(int(t_ns), _NS)
    stamp = msg.header.stamp
    stamp.sec = sec
    stamp.nanosec = nanosec
    return msg


def yaw_to_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Return (x, y, z, w) of the rotation by theta (rad) about z."""
    return 0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Return the yaw (rad) of a quaternion (the heading of its x axis projected on xy)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# --- readers (any message class with the standard fields) ---

def odometry_twist(msg: Any) -> tuple[int, FloatArray, FloatArray | None]:
    """Read an Odometry message's body twist.

    Returns:
        (stamp_ns, twist (4,) [vx, vy, vz, wz] in child_frame_id, variance (4,) from the twist
        covariance diagonal, or None when the covariance is all zeros, i.e. unknown).
    """
    t = msg.twist.twist
    twist = np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.z], dtype=np.float64)
    cov = np.asarray(msg.twist.covariance, dtype=np.float64).reshape(6, 6)
    var = cov[_TWIST_INDEX, _TWIST_INDEX]
    return stamp_to_ns(msg.header.stamp), twist, (var if np.any(var != 0.0) else None)


def range_bearing(msg: Any) -> tuple[int, FloatArray, str]:
    """Read a range-bearing sighting: (stamp_ns, [range, azimuth, elevation], frame_id)."""
    v = msg.vector
    return (stamp_to_ns(msg.header.stamp), np.array([v.x, v.y, v.z], dtype=np.float64),
            msg.header.frame_id)


def relative_position(msg: Any) -> tuple[int, FloatArray, str]:
    """Read a relative position sighting: (stamp_ns, [x, y, z], frame_id)."""
    p = msg.point
    return (stamp_to_ns(msg.header.stamp), np.array([p.x, p.y, p.z], dtype=np.float64),
            msg.header.frame_id)


# --- the same readers on serialized messages (the node's raw subscriptions) ---
# Little-endian CDR only, the layout of relloc_ros.dataio.cdr (checked there against full
# deserialization); other bytes raise CdrError and the caller deserializes them instead.
# Building the rclpy message objects costs about 45 us per Odometry, these reads a few us.

def odometry_twist_cdr(data: bytes) -> tuple[int, FloatArray, FloatArray | None]:
    """:func:`odometry_twist` of a serialized nav_msgs/Odometry.

    Raises:
        CdrError: not a little-endian CDR Odometry.
    """
    try:
        stamp, twist, var = cdr.odometry(data)
    except struct.error as err:
        raise cdr.CdrError(f'truncated Odometry: {err}') from err
    v = np.array(var, dtype=np.float64)
    return stamp, np.array(twist, dtype=np.float64), (v if np.any(v != 0.0) else None)


def vector3_cdr(data: bytes) -> tuple[int, FloatArray, str]:
    """:func:`range_bearing` or :func:`relative_position` of a serialized message.

    A geometry_msgs/Vector3Stamped or PointStamped (same layout): (stamp_ns, the three values,
    frame_id).

    Raises:
        CdrError: not a little-endian CDR message of that layout.
    """
    try:
        stamp, xyz = cdr.vector3_stamped(data)
        (size,) = _U32.unpack_from(data, 12)  # header.frame_id: uint32 length with the NUL
    except struct.error as err:
        raise cdr.CdrError(f'truncated message: {err}') from err
    frame_id = bytes(data[16:16 + max(int(size) - 1, 0)]).decode('utf-8', errors='replace')
    return stamp, np.array(xyz, dtype=np.float64), frame_id


def pose_from_msg(msg: Any) -> tuple[int, FloatArray]:
    """Read (stamp_ns, [x, y, z, theta]) from a PoseStamped or PoseWithCovarianceStamped."""
    pose = msg.pose.pose if hasattr(msg.pose, 'covariance') else msg.pose
    q = pose.orientation
    return stamp_to_ns(msg.header.stamp), np.array(
        [pose.position.x, pose.position.y, pose.position.z,
         quaternion_to_yaw(q.x, q.y, q.z, q.w)], dtype=np.float64)


def covariance_from_msg(msg: Any) -> FloatArray:
    """Read the (4, 4) x, y, z, yaw covariance back from a PoseWithCovarianceStamped."""
    cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
    return np.array(cov[np.ix_(_POSE_INDEX, _POSE_INDEX)])


def clock_ns(msg: Any) -> int:
    """Read a rosgraph_msgs/Clock message's time (ns)."""
    return stamp_to_ns(msg.clock)


# --- writers ---

def _header(t: MessageTypes, t_ns: int, frame_id: str) -> Any:
    return t.Header(stamp=ns_to_stamp(t_ns, t), frame_id=frame_id)


def _pose(t: MessageTypes, x: FloatArray) -> Any:
    qx, qy, qz, qw = yaw_to_quaternion(float(x[3]))
    return t.Pose(position=t.Point(x=float(x[0]), y=float(x[1]), z=float(x[2])),
                  orientation=t.Quaternion(x=qx, y=qy, z=qz, w=qw))


def pose_with_covariance(estimate: Estimate, frame_id: str,
                         types: MessageTypes | None = None) -> Any:
    """Build the published estimate (see the module docstring for the covariance layout)."""
    t = types or rclpy_types()
    return t.PoseWithCovarianceStamped(
        header=_header(t, estimate.stamp_ns, frame_id),
        pose=t.PoseWithCovariance(pose=_pose(t, estimate.state),
                                  covariance=_pose_covariance(estimate)))


def _pose_covariance(estimate: Estimate) -> FloatArray:
    """Return the published 6x6 covariance, row-major (36,) (module docstring)."""
    cov = np.zeros((6, 6))
    cov[3, 3] = cov[4, 4] = UNESTIMATED_VARIANCE
    cov[np.ix_(_POSE_INDEX, _POSE_INDEX)] = estimate.covariance
    return cov.reshape(36)


#: PoseWithCovarianceStamped after its header: the pose (7 doubles), the covariance (36).
_POSE_COVARIANCE = struct.Struct('<43d')
_CDR_LE = b'\x00\x01\x00\x00'


def pose_with_covariance_cdr(estimate: Estimate, frame_id: str) -> bytes:
    """:func:`pose_with_covariance` serialized (little-endian CDR), for a raw publish.

    Building the rclpy message and having rclpy convert it took about 0.8 ms, packing it
    a few microseconds; ``test/ros/test_ros_raw_inputs.py`` holds the bytes equal to rclpy's
    serialization of :func:`pose_with_covariance`. Layout as in relloc_ros.dataio.cdr: the
    encapsulation, stamp (int32 sec, uint32 nanosec), frame_id (uint32 length with the NUL, the
    bytes), zeros up to the 8-byte alignment of the doubles, then position, orientation and the
    row-major covariance.
    """
    sec, nanosec = divmod(int(estimate.stamp_ns), _NS)
    name = frame_id.encode('utf-8') + b'\x00'
    head = _CDR_LE + struct.pack('<iII', sec, nanosec, len(name)) + name
    head += b'\x00' * (cdr.align(len(head), 8) - len(head))
    x = estimate.state
    qx, qy, qz, qw = yaw_to_quaternion(float(x[3]))
    return head + _POSE_COVARIANCE.pack(float(x[0]), float(x[1]), float(x[2]), qx, qy, qz, qw,
                                        *_pose_covariance(estimate).tolist())


def pose_stamped(t_ns: int, x: FloatArray, frame_id: str,
                 types: MessageTypes | None = None) -> Any:
    """Build a PoseStamped of the relative pose x = [x, y, z, theta] (the sim's ground truth)."""
    t = types or rclpy_types()
    return t.PoseStamped(header=_header(t, t_ns, frame_id), pose=_pose(t, x))


def odometry(t_ns: int, twist: FloatArray, variance: FloatArray, frame_id: str,
             child_frame_id: str, types: MessageTypes | None = None) -> Any:
    """Build an Odometry message carrying a body twist [vx, vy, vz, wz] and its variances.

    The pose is left at identity with zero covariance: the estimator reads only the twist.
    Where the twist has a variance, angular x and y (not modelled) get UNESTIMATED_VARIANCE.
    """
    t = types or rclpy_types()
    cov = _twist_covariance(variance)
    identity = t.Pose(position=t.Point(x=0.0, y=0.0, z=0.0),
                      orientation=t.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    motion = t.Twist(linear=t.Vector3(x=float(twist[0]), y=float(twist[1]), z=float(twist[2])),
                     angular=t.Vector3(x=0.0, y=0.0, z=float(twist[3])))
    return t.Odometry(
        header=_header(t, t_ns, frame_id), child_frame_id=child_frame_id,
        pose=t.PoseWithCovariance(pose=identity, covariance=np.zeros(36)),
        twist=t.TwistWithCovariance(twist=motion, covariance=np.array(cov)))


def _twist_covariance(variance: Floats) -> list[float]:
    """Return an Odometry's twist covariance, row-major (36,), from [vx, vy, vz, wz] variances.

    All zeros when no variance is positive (unknown); else the variances on the diagonal and
    UNESTIMATED_VARIANCE for angular x and y. (Plain floats: the bulk writer packs them.)
    """
    var = [float(v) for v in variance]
    cov = [0.0] * 36
    if any(v > 0.0 for v in var):
        cov[3 * 7] = cov[4 * 7] = UNESTIMATED_VARIANCE
        for k, v in zip(_TWIST_ROWS, var):
            cov[7 * k] = v
    return cov


# --- the same writers serialized (little-endian CDR), for bags written in bulk ---
# Building a rosbags message and serializing it took about 105 us per Odometry and 36 us per
# PoseStamped; packing the bytes takes a few. test/dataio/test_dataio_cdr.py holds the bytes
# equal to rosbags' serialization of the writers above.

_STAMP = struct.Struct('<iI')
#: An Odometry's identity pose with its zero covariance; its twist; its twist's covariance.
_ODOMETRY_POSE = struct.pack('<43d', 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, *([0.0] * 36))
_TWIST = struct.Struct('<6d')
_COVARIANCE = struct.Struct('<36d')
_ZERO_COVARIANCE = _COVARIANCE.pack(*([0.0] * 36))
_POSE_BODY = struct.Struct('<7d')
_VECTOR3_BODY = struct.Struct('<3d')


def _string_cdr(head: bytes, text: str) -> bytes:
    """Append a CDR string (aligned to 4, uint32 length with the NUL, bytes) to head."""
    name = text.encode('utf-8') + b'\x00'
    head += b'\x00' * (cdr.align(len(head), 4) - len(head))
    return head + _U32.pack(len(name)) + name


@functools.lru_cache(maxsize=256)
def _head_after_stamp(frame_id: str, strings: tuple[str, ...]) -> bytes:
    """Return the header's frame_id and further strings, padded to the doubles' alignment."""
    head = _string_cdr(_CDR_LE + _STAMP.pack(0, 0), frame_id)
    for text in strings:
        head = _string_cdr(head, text)
    return head[12:] + b'\x00' * (cdr.align(len(head), 8) - len(head))


def _stamped_head(t_ns: int, frame_id: str, *strings: str) -> bytes:
    """Return the encapsulation, header and further strings, padded to the doubles' alignment."""
    if t_ns < 0:
        raise ValueError(f'a stamp must be >= 0 ns, got {t_ns}')
    sec, nanosec = divmod(int(t_ns), _NS)
    return _CDR_LE + _STAMP.pack(sec, nanosec) + _head_after_stamp(frame_id, strings)


def odometry_cdr(t_ns: int, twist: Floats, variance: Floats, frame_id: str,
                 child_frame_id: str) -> bytes:
    """:func:`odometry` serialized (little-endian CDR), byte for byte as rosbags writes it.

    Args:
        t_ns: header stamp (ns, >= 0).
        twist: (4,) body twist [vx, vy, vz, wz] (m/s, rad/s) in child_frame_id.
        variance: (4,) its variances (all zeros: unknown).
        frame_id: the header's frame.
        child_frame_id: the frame of the twist.

    Returns:
        The serialized nav_msgs/msg/Odometry.
    """
    tw = [float(v) for v in twist]
    var = [float(v) for v in variance]
    cov = (_COVARIANCE.pack(*_twist_covariance(var)) if any(v > 0.0 for v in var)
           else _ZERO_COVARIANCE)
    return (_stamped_head(t_ns, frame_id, child_frame_id) + _ODOMETRY_POSE
            + _TWIST.pack(tw[0], tw[1], tw[2], 0.0, 0.0, tw[3]) + cov)


def pose_stamped_cdr(t_ns: int, x: Floats, frame_id: str) -> bytes:
    """:func:`pose_stamped` serialized (little-endian CDR): the pose x = [x, y, z, theta].

    Args:
        t_ns: header stamp (ns, >= 0).
        x: (4,) position (m) and yaw (rad) in frame_id.
        frame_id: the header's frame.

    Returns:
        The serialized geometry_msgs/msg/PoseStamped.
    """
    return _stamped_head(t_ns, frame_id) + _POSE_BODY.pack(
        float(x[0]), float(x[1]), float(x[2]), *yaw_to_quaternion(float(x[3])))


def range_bearing_cdr(t_ns: int, z: Floats, frame_id: str) -> bytes:
    """:func:`range_bearing_msg` serialized (little-endian CDR).

    Args:
        t_ns: header stamp (ns, >= 0).
        z: (3,) range (m), azimuth, elevation (rad) in frame_id.
        frame_id: the header's frame.

    Returns:
        The serialized geometry_msgs/msg/Vector3Stamped.
    """
    return _stamped_head(t_ns, frame_id) + _VECTOR3_BODY.pack(
        float(z[0]), float(z[1]), float(z[2]))


def range_bearing_msg(t_ns: int, z: FloatArray, frame_id: str,
                      types: MessageTypes | None = None) -> Any:
    """Build a range-bearing sighting message: vector = (range, azimuth, elevation)."""
    t = types or rclpy_types()
    return t.Vector3Stamped(header=_header(t, t_ns, frame_id),
                            vector=t.Vector3(x=float(z[0]), y=float(z[1]), z=float(z[2])))


def relative_position_msg(t_ns: int, p: FloatArray, frame_id: str,
                          types: MessageTypes | None = None) -> Any:
    """Build a relative position sighting message."""
    t = types or rclpy_types()
    return t.PointStamped(header=_header(t, t_ns, frame_id),
                          point=t.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])))


def clock_msg(t_ns: int, types: MessageTypes | None = None) -> Any:
    """Build a rosgraph_msgs/Clock message."""
    t = types or rclpy_types()
    return t.Clock(clock=ns_to_stamp(t_ns, t))


# --- diagnostics (diagnostic_msgs, imported only here and only when used) ---

def diagnostic_array(t_ns: int, name: str, hardware_id: str, level: int, message: str,
                     values: Any) -> Any:
    """Build a diagnostic_msgs/DiagnosticArray holding one status.

    Args:
        t_ns: header stamp (ns).
        name: the status name, e.g. 'estimator_node: relative localization'.
        hardware_id: what the status is about (the local frame).
        level: 0 OK, 1 WARN, 2 ERROR (DiagnosticStatus numbering).
        message: one-line summary.
        values: (key, value) string pairs.
    """
    import importlib
    msg = importlib.import_module('diagnostic_msgs.msg')
    status = msg.DiagnosticStatus(level=bytes([int(level)]), name=name, message=message,
                                  hardware_id=hardware_id,
                                  values=[msg.KeyValue(key=k, value=v) for k, v in values])
    return msg.DiagnosticArray(header=_header(rclpy_types(), t_ns, ''), status=[status])


def diagnostic_statuses(t_ns: int, statuses: Any) -> Any:
    """Build a diagnostic_msgs/DiagnosticArray of several statuses.

    Args:
        t_ns: header stamp (ns).
        statuses: (name, hardware_id, level, message, values) of each, as
            :func:`diagnostic_array` takes one.
    """
    import importlib
    msg = importlib.import_module('diagnostic_msgs.msg')
    return msg.DiagnosticArray(header=_header(rclpy_types(), t_ns, ''), status=[
        msg.DiagnosticStatus(level=bytes([int(level)]), name=name, message=message,
                             hardware_id=hardware_id,
                             values=[msg.KeyValue(key=k, value=v) for k, v in values])
        for name, hardware_id, level, message, values in statuses])


def diagnostic_values(status: Any) -> dict[str, str]:
    """Read a DiagnosticStatus's key/value pairs as a dict."""
    return {kv.key: kv.value for kv in status.values}


def diagnostic_level(status: Any) -> int:
    """Read a DiagnosticStatus's level as an int (0 OK, 1 WARN, 2 ERROR, 3 STALE)."""
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)
