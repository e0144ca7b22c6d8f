"""The estimators' inputs on a node: raw subscriptions, their queues, the messages' decoding.

Shared by the single-pair node (estimator_node.LiveEstimator) and team mode
(team_estimator.TeamLive): both subscribe to their inputs serialized (raw), read them straight
from the bytes (relloc_ros.dataio.conversions' CDR readers, falling back to rclpy's
deserialization for anything but little-endian CDR), let each callback take what else waits in
its subscription (:func:`take_queued`), and drain every queue at each tick
(:meth:`RawInputs.drain`).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator

from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from relloc_ros.dataio import conversions
from relloc_ros.ros.params import with_qos_overrides


def take_queued(sub: Subscription, limit: int) -> Iterator[bytes]:
    """Take up to ``limit`` more messages waiting in a raw subscription's queue, oldest first.

    The executor takes one message per subscription per pass and each pass rebuilds its wait
    set (about as costly as reading a message), so at kHz rates the node spent most of its time
    there; an input callback drains its queue instead, as the executor itself takes a message
    (Executor._take_subscription: ``handle.take_message``). Stops at an empty queue or a
    destroyed subscription.
    """
    for _ in range(limit):
        try:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:
            return
        if taken is None:
            return
        yield taken[0]


class RawInputs:
    """The raw input subscriptions of one estimator on a node.

    Args:
        node: the node (its subscriptions, QoS override parameters).
        qos: the inputs' QoS (before overrides).
        queued: most messages a callback takes after its own.
        queue_limit: most messages a tick takes from a KEEP_ALL queue (a KEEP_LAST one: its
            depth, as overridden).
    """

    def __init__(self, node: Node, qos: QoSProfile, queued: int, queue_limit: int) -> None:
        """Start with no subscription."""
        self._node, self._qos, self._queued, self._queue_limit = node, qos, queued, queue_limit
        self._inputs: list[tuple[Subscription, Callable[[bytes], None], int]] = []

    def add(self, msg_type: type, topic: str, handle: Callable[[bytes], None]) -> None:
        """Subscribe to an input (raw); its callback handles the message and the queued ones.

        Raises:
            ParameterError: a bad QoS override of the topic.
        """
        sub: Subscription | None = None

        def callback(data: bytes) -> None:
            handle(data)
            if sub is not None:
                for more in take_queued(sub, self._queued):
                    handle(more)
        sub = with_qos_overrides(self._node, self._node.create_subscription, msg_type, topic,
                                 callback, self._qos, raw=True)
        # A tick takes at most what the queue can hold (its depth, as overridden): a deeper
        # history is drained as far.
        qos = sub.qos_profile
        limit = self._queue_limit if qos.history is HistoryPolicy.KEEP_ALL \
            else max(int(qos.depth), 1)
        self._inputs.append((sub, handle, limit))

    def drain(self) -> None:
        """Handle what waits in every input's queue (at a tick), each queue up to its limit."""
        for sub, handle, limit in self._inputs:
            for data in take_queued(sub, limit):
                handle(data)

    def destroy(self) -> None:
        """Destroy every subscription."""
        for sub, _, _ in self._inputs:
            self._node.destroy_subscription(sub)
        self._inputs = []


def odometry(data: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """Return (stamp ns, body twist [vx, vy, vz, wz], its variances) of a serialized Odometry."""
    try:
        return conversions.odometry_twist_cdr(data)
    except conversions.CdrError:  # not little-endian CDR: deserialize it
        return conversions.odometry_twist(deserialize_message(data, Odometry))


def vector3(data: bytes, msg_type: type) -> tuple[int, np.ndarray, str]:
    """Return (stamp, values, frame_id) of a serialized Vector3Stamped or PointStamped."""
    try:
        return conversions.vector3_cdr(data)
    except conversions.CdrError:  # not little-endian CDR: deserialize it
        msg = deserialize_message(data, msg_type)
        return (conversions.range_bearing(msg) if msg_type is Vector3Stamped
                else conversions.relative_position(msg))
