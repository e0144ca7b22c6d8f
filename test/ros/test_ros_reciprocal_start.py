"""start_from_reciprocal over DDS: the target's sightings start the node before its own do.

estimator_node with a heading bank and ``start_from_reciprocal`` gets both robots' odometry
(standing still) and the target's range-bearing sightings of it (``target/range_bearing``),
none of its own: it publishes an estimate all the same, one that says it does not know the
heading (the target is somewhere on a ring around the local robot). Then its own position
sightings come: the next estimates hold the true heading, tightly.
"""
from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.dataio import conversions

#: The target 3 m away, heading 0.6 rad relative to the local robot.
TRUTH = np.array([2.5, 1.6, 0.0, 0.6])
PARAMETERS = {'measurement_model': 'position', 'use_reciprocal': True, 'heading_hypotheses': 12,
              'start_from_reciprocal': True, 'reinit_after_gated': 3, 'frequency': 10.0}


@pytest.mark.ros
def test_the_targets_sightings_start_the_node(ros_client: Any, ros_process: Any,
                                              estimator_inputs: Any) -> None:
    ros_process('estimator_node', *(a for k, v in PARAMETERS.items()
                                    for a in ('-p', f'{k}:={str(v).lower()}')))
    feed = estimator_inputs()
    reciprocal = ros_client.node.create_publisher(Vector3Stamped, 'target/range_bearing', 10)
    output = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    feed.wait_matched()
    ros_client.spin_until(lambda: reciprocal.get_subscription_count() > 0, 15.0,
                          'a subscriber of target/range_bearing')
    ros_client.wait_publisher(output)
    z = models.range_bearing(models.reciprocal_position(TRUTH))
    own: list[bool] = [False]

    def send() -> None:
        stamp = ros_client.now_ns()
        reciprocal.publish(conversions.range_bearing_msg(stamp, z, 'target_base_link'))
        feed.publish(stamp, TRUTH[:3] if own[0] else None)

    timer = ros_client.node.create_timer(0.1, send)
    try:
        # the target's sightings alone: an estimate comes, the heading unknown
        ros_client.spin_until(lambda: output, 15.0, 'an estimate from the reciprocal sightings')
        first = output[0]
        cov = conversions.covariance_from_msg(first)
        assert math.degrees(math.sqrt(cov[3, 3])) > 60.0
        _, x = conversions.pose_from_msg(first)
        # a point of the ring: it sees the local robot where the target's sighting does
        np.testing.assert_allclose(models.range_bearing(models.reciprocal_position(x)), z,
                                   atol=0.05)
        # then the local robot's own sightings: the heading picked, tightly
        own[0] = True
        output.clear()

        def settled() -> bool:
            for m in output:
                _, x = conversions.pose_from_msg(m)
                cov = conversions.covariance_from_msg(m)
                if abs(wrap_angle(float(x[3] - TRUTH[3]))) < math.radians(3.0) and \
                        math.sqrt(cov[3, 3]) < math.radians(10.0):
                    return True
            return False
        ros_client.spin_until(settled, 15.0, 'an estimate with the true heading')
    finally:
        ros_client.node.destroy_timer(timer)
    _, x = conversions.pose_from_msg(output[-1])
    np.testing.assert_allclose(x[:3], TRUTH[:3], atol=0.1)
