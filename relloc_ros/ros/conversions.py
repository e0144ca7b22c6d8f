"""Message <-> numpy conversions: the only module that reads or writes message fields.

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

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import (PointStamped, PoseStamped, PoseWithCovarianceStamped,
                               Vector3Stamped)
from nav_msgs.msg import Odometry
import numpy as np
import numpy.typing as npt
from relloc_ros.core.estimator import Estimate

FloatArray = npt.NDArray[np.float64]

#: Variance written for roll and pitch, which the 2.5D model holds at zero.
UNESTIMATED_VARIANCE = 1e-9
#: Rows/columns of the 6x6 pose covariance that hold x, y, z, yaw.
_POSE_INDEX = np.array([0, 1, 2, 5])
#: Rows/columns of the 6x6 twist covariance that hold vx, vy, vz, wz.
_TWIST_INDEX = np.array([0, 1, 2, 5])
_NS = 1_000_000_000


def stamp_to_ns(stamp: Time) -> int:
    """Convert a builtin_interfaces/Time to int nanoseconds."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def ns_to_stamp(t_ns: int) -> Time:
    """Convert int nanoseconds (>= 0) to builtin_interfaces/Time."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def yaw_to_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Return (x, y, z, w) of the rotation by theta (rad) about z."""
    return 0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Return the yaw (rad) of a quaternion (the heading of its x axis projected on xy)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def odometry_twist(msg: Odometry) -> tuple[int, FloatArray, FloatArray | None]:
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


def range_bearing(msg: Vector3Stamped) -> tuple[int, FloatArray, str]:
    """Read a range-bearing sighting: (stamp_ns, [range, azimuth, elevation], frame_id)."""
    v = msg.vector
    return (stamp_to_ns(msg.header.stamp), np.array([v.x, v.y, v.z], dtype=np.float64),
            msg.header.frame_id)


def relative_position(msg: PointStamped) -> tuple[int, FloatArray, str]:
    """Read a relative position sighting: (stamp_ns, [x, y, z], frame_id)."""
    p = msg.point
    return (stamp_to_ns(msg.header.stamp), np.array([p.x, p.y, p.z], dtype=np.float64),
            msg.header.frame_id)


def pose_with_covariance(estimate: Estimate, frame_id: str) -> PoseWithCovarianceStamped:
    """Build the published estimate (see the module docstring for the covariance layout)."""
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = ns_to_stamp(estimate.stamp_ns)
    msg.header.frame_id = frame_id
    x = estimate.state
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = float(x[0]), float(x[1]), float(x[2])
    qx, qy, qz, qw = yaw_to_quaternion(float(x[3]))
    pose.orientation.x, pose.orientation.y = qx, qy
    pose.orientation.z, pose.orientation.w = qz, qw
    cov = np.zeros((6, 6))
    cov[3, 3] = cov[4, 4] = UNESTIMATED_VARIANCE
    cov[np.ix_(_POSE_INDEX, _POSE_INDEX)] = estimate.covariance
    msg.pose.covariance = cov.reshape(36)
    return msg


def pose_from_msg(msg: PoseWithCovarianceStamped | PoseStamped) -> tuple[int, FloatArray]:
    """Read (stamp_ns, [x, y, z, theta]) from a pose message with or without covariance."""
    pose = msg.pose.pose if isinstance(msg, PoseWithCovarianceStamped) else msg.pose
    q = pose.orientation
    return stamp_to_ns(msg.header.stamp), np.array(
        [pose.position.x, pose.position.y, pose.position.z,
         quaternion_to_yaw(q.x, q.y, q.z, q.w)], dtype=np.float64)


def covariance_from_msg(msg: PoseWithCovarianceStamped) -> FloatArray:
    """Read the (4, 4) x, y, z, yaw covariance back from a published estimate."""
    cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
    return np.array(cov[np.ix_(_POSE_INDEX, _POSE_INDEX)])


def pose_stamped(t_ns: int, x: FloatArray, frame_id: str) -> PoseStamped:
    """Build a PoseStamped of the relative pose x = [x, y, z, theta] (the sim's ground truth)."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x[0]), float(x[1]),
                                                                     float(x[2]))
    qx, qy, qz, qw = yaw_to_quaternion(float(x[3]))
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return msg


def odometry(t_ns: int, twist: FloatArray, variance: FloatArray, frame_id: str,
             child_frame_id: str) -> Odometry:
    """Build an Odometry message carrying a body twist [vx, vy, vz, wz] and its variances.

    The pose is left at identity with zero covariance: the estimator reads only the twist.
    Angular x and y, not modelled, get UNESTIMATED_VARIANCE where the twist has a variance.
    """
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    t = msg.twist.twist
    t.linear.x, t.linear.y, t.linear.z = float(twist[0]), float(twist[1]), float(twist[2])
    t.angular.z = float(twist[3])
    cov = np.zeros((6, 6))
    if np.any(variance > 0.0):
        cov[3, 3] = cov[4, 4] = UNESTIMATED_VARIANCE
        cov[_TWIST_INDEX, _TWIST_INDEX] = variance
    msg.twist.covariance = cov.reshape(36)
    msg.pose.pose.orientation.w = 1.0
    return msg


def range_bearing_msg(t_ns: int, z: FloatArray, frame_id: str) -> Vector3Stamped:
    """Build a range-bearing sighting message: vector = (range, azimuth, elevation)."""
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = float(z[0]), float(z[1]), float(z[2])
    return msg


def relative_position_msg(t_ns: int, p: FloatArray, frame_id: str) -> PointStamped:
    """Build a relative position sighting message."""
    msg = PointStamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = float(p[0]), float(p[1]), float(p[2])
    return msg
