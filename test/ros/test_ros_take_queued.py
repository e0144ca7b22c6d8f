"""estimator_node.take_queued: the messages waiting in a raw subscription, in order, bounded.

Over real DDS in this process (the test client's context): a reliable publisher sends a burst
to a raw subscription that is never spun, then take_queued reads the queue directly, as the
node's input callbacks and ticks do.
"""
from __future__ import annotations

import time
from typing import Any

from nav_msgs.msg import Odometry
import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from relloc_ros.dataio import conversions
from relloc_ros.ros.estimator_node import take_queued

QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def test_take_queued_reads_the_queue_in_order_up_to_the_limit(ros_client: Any) -> None:
    node = ros_client.node
    sub = node.create_subscription(Odometry, 'burst', lambda _: None, QOS, raw=True)
    pub = node.create_publisher(Odometry, 'burst', QOS)
    end = time.monotonic() + 15.0
    while pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0:
        assert time.monotonic() < end, 'publisher and subscription never matched'
        time.sleep(0.05)
    sent = [conversions.odometry(1_000 + k, np.array([k, 0.0, 0.0, 0.0]), np.zeros(4),
                                 'odom', 'base_link') for k in range(30)]
    for msg in sent:
        pub.publish(msg)
    time.sleep(0.5)  # the burst is in the queue (reliable, same host)
    taken: list[bytes] = []
    calls: list[int] = []
    end = time.monotonic() + 15.0
    while len(taken) < 30 and time.monotonic() < end:
        more = list(take_queued(sub, 7))
        calls.append(len(more))
        taken += more
    assert max(calls) == 7  # the limit holds with more waiting
    assert [bytes(t) for t in taken] == [serialize_message(m) for m in sent]
    assert list(take_queued(sub, 100)) == []  # an empty queue ends it
    node.destroy_subscription(sub)
    assert list(take_queued(sub, 100)) == []  # so does a destroyed subscription
