"""Taking the messages waiting in a subscription's queue, for the estimator's inputs."""
from __future__ import annotations

from collections.abc import Iterator

from rclpy.exceptions import InvalidHandle
from rclpy.subscription import Subscription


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
