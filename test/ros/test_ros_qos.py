"""Reliable and best-effort publishers both feed the estimator (its subscriptions are best effort).

The target drives straight ahead at 0.5 m/s (target odometry) and is sighted where it is; the
local robot stands still. The estimate follows the sightings between them only if both the
odometry and the sightings arrive: without the twist it would lag the moving target.
"""
from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from rclpy.qos import ReliabilityPolicy
from relloc_ros.dataio import conversions
import yaml

FED = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['fed']
START = np.array([1.0, 0.5, 0.2])
SPEED = 0.5
#: Sightings to publish before the estimate is judged.
MIN_SIGHTINGS = 40

RELIABLE, BEST_EFFORT = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT


@pytest.mark.ros
@pytest.mark.parametrize(('odom_reliability', 'sighting_reliability'),
                         [(RELIABLE, BEST_EFFORT), (BEST_EFFORT, RELIABLE)],
                         ids=['reliable_odom-best_effort_sightings',
                              'best_effort_odom-reliable_sightings'])
def test_mixed_reliability_inputs(odom_reliability, sighting_reliability, ros_client,
                                  ros_process, estimator_inputs):
    ros_process('estimator_node', '-p', 'measurement_model:=position')
    feed = estimator_inputs(odom_reliability=odom_reliability,
                            sighting_reliability=sighting_reliability)
    output = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    feed.wait_matched()
    ros_client.wait_publisher(output)

    t0 = ros_client.now_ns()
    sent = []

    def where(stamp_ns):
        return START + np.array([SPEED * (stamp_ns - t0) * 1e-9, 0.0, 0.0])

    def tick():
        stamp = ros_client.now_ns()
        feed.publish(stamp, where(stamp), target_twist=(SPEED, 0.0, 0.0, 0.0))
        sent.append(stamp)

    def following():
        if len(sent) < MIN_SIGHTINGS or not output:
            return False
        stamp, x = conversions.pose_from_msg(output[-1])
        return np.linalg.norm(x[:3] - where(stamp)) < FED['position_tolerance']

    timer = ros_client.node.create_timer(1.0 / FED['rate'], tick)
    ros_client.spin_until(following, FED['timeout'], 'the estimate to follow the sightings')
    ros_client.node.destroy_timer(timer)
    (first_ns, first), (last_ns, last) = (conversions.pose_from_msg(output[k]) for k in (0, -1))
    assert first_ns >= t0
    # The estimate moved with the target, as the sightings did.
    assert last[0] - first[0] > 0.5 * SPEED * (last_ns - first_ns) * 1e-9
