"""estimator_node's raw inputs: the CDR readers of conversions agree with rclpy's messages.

The node takes its inputs serialized (raw subscriptions) and reads them with
``conversions.odometry_twist_cdr`` and ``conversions.vector3_cdr``; here the bytes come from
rclpy's own serialization, as the node receives them, and every reading must equal the reading
of the deserialized message. No DDS: serialization only.
"""
from __future__ import annotations

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from relloc_ros.dataio import conversions
from relloc_ros.estimator.timeline import Estimate

FRAMES = ['base_link', '', 'a', 'robot_1/base_link_with_a_long_name', 'caméra']


@pytest.mark.parametrize('seed', range(5))
def test_odometry_reader_matches_the_message(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for k in range(50):
        twist = rng.normal(size=4) * 10.0 ** rng.integers(-3, 3)
        var = np.abs(rng.normal(size=4)) if k % 3 else np.zeros(4)
        stamp = int(rng.integers(0, 2 ** 40))
        frame, child = FRAMES[k % len(FRAMES)], FRAMES[(k + 1) % len(FRAMES)]
        data = serialize_message(conversions.odometry(stamp, twist, var, frame, child))
        got = conversions.odometry_twist_cdr(data)
        want = conversions.odometry_twist(deserialize_message(data, Odometry))
        assert got[0] == want[0] == stamp
        np.testing.assert_array_equal(got[1], want[1])
        if want[2] is None:
            assert got[2] is None
        else:
            np.testing.assert_array_equal(got[2], want[2])


@pytest.mark.parametrize('msg_type', [Vector3Stamped, PointStamped])
def test_sighting_reader_matches_the_message(msg_type: type) -> None:
    rng = np.random.default_rng(7)
    build = (conversions.range_bearing_msg if msg_type is Vector3Stamped
             else conversions.relative_position_msg)
    read = conversions.range_bearing if msg_type is Vector3Stamped else \
        conversions.relative_position
    for k in range(60):
        values = rng.normal(size=3) * 100.0
        if k % 7 == 0:
            values[k % 3] = [np.nan, np.inf, -np.inf][k % 3]
        stamp = int(rng.integers(0, 2 ** 40))
        data = serialize_message(build(stamp, values, FRAMES[k % len(FRAMES)]))
        got = conversions.vector3_cdr(data)
        want = read(deserialize_message(data, msg_type))
        assert got[0] == want[0] == stamp
        np.testing.assert_array_equal(got[1], want[1])
        assert got[2] == want[2]


def test_bytes_of_another_layout_are_refused() -> None:
    data = serialize_message(conversions.odometry(5, np.ones(4), np.ones(4), 'odom', 'b'))
    big_endian = b'\x00\x00' + data[2:]
    for bad in (big_endian, data[:20], b''):
        with pytest.raises(conversions.CdrError):
            conversions.odometry_twist_cdr(bad)
        with pytest.raises(conversions.CdrError):
            conversions.vector3_cdr(bad)


def test_estimate_bytes_equal_rclpy_serialization() -> None:
    """conversions.pose_with_covariance_cdr (the node's raw publish) reads back as the message.

    Same length as rclpy's serialization, every field equal after rclpy deserializes it (the
    alignment padding is not compared: rclpy leaves whatever its buffer held there).
    """
    rng = np.random.default_rng(11)
    for k in range(60):
        a = rng.normal(size=(4, 4))
        estimate = Estimate(int(rng.integers(0, 2 ** 60)), rng.normal(size=4) * 10.0,
                            a @ a.T)
        frame = FRAMES[k % len(FRAMES)]
        msg = conversions.pose_with_covariance(estimate, frame)
        ours = conversions.pose_with_covariance_cdr(estimate, frame)
        assert len(ours) == len(serialize_message(msg))
        back = deserialize_message(ours, PoseWithCovarianceStamped)
        assert back.header == msg.header
        assert back.pose.pose == msg.pose.pose
        np.testing.assert_array_equal(back.pose.covariance, msg.pose.covariance)
