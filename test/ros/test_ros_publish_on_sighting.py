"""publish_on_sighting: an estimate follows each sighting at once, not at the next tick.

The timer runs at 0.5 Hz, so in the 1.5 s of sightings at 10 Hz it ticks at most once: the
estimates that come are the ones published on the sightings, each stamped at or after its
sighting and reflecting it (the covariance shrinks with every one).
"""
from __future__ import annotations

import time

from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from relloc_ros.ros import conversions

POSITION = np.array([1.5, -0.5, 0.0])


@pytest.mark.ros
def test_each_sighting_is_published_when_it_arrives(ros_client, ros_process, estimator_inputs):
    ros_process('estimator_node', '-p', 'measurement_model:=position', '-p', 'frequency:=0.5',
                '-p', 'publish_on_sighting:=true')
    feed = estimator_inputs()
    output = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    feed.wait_matched()
    ros_client.wait_publisher(output)
    sent: list[int] = []
    arrived: list[float] = []

    def tick() -> None:
        if len(sent) < 15:
            stamp = ros_client.now_ns()
            feed.publish(stamp, POSITION)
            sent.append(stamp)
            arrived.append(time.monotonic())

    timer = ros_client.node.create_timer(0.1, tick)
    ros_client.spin_until(lambda: len(sent) == 15, 10.0, 'the sightings to be sent')
    ros_client.node.destroy_timer(timer)
    ros_client.spin_for(0.3)
    stamps = [conversions.pose_from_msg(m)[0] for m in output]
    variances = [conversions.covariance_from_msg(m)[0, 0] for m in output]
    # at most one tick in 1.5 s: the others were published on sightings
    assert len(output) >= 14, (len(output), stamps)
    # each of the last sightings has an estimate stamped at or after it, before the next
    for j in range(1, 14):
        assert any(sent[j] <= s < sent[j + 1] for s in stamps), (j, sent, stamps)
    assert variances[-1] < 0.2 * variances[0]  # they reflect the sightings
