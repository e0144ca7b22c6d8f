"""``relloc play`` and ``relloc record``: bags to and from live DDS topics, with rclpy.

play
    Publishes each message of a bag, as stored (serialized CDR, no decoding), at its log time
    scaled by ``rate``, and publishes ``/clock`` (rosgraph_msgs/Clock) with the bag's time, so
    nodes with ``use_sim_time`` follow the bag: the same role as ``ros2 bag play --clock``.
    With ``loop`` the bag restarts when it ends, and the clock jumps back.
record
    Subscribes to the given topics with raw (serialized) subscriptions and writes what
    arrives into a new mcap bag with the receive time as log time (the system clock, or
    /clock with ``use_sim_time``). The bag is written atomically: interrupted by Ctrl-C it is
    finished properly; on an error nothing is left.
Both take topic types from the bag or from the ROS graph.
"""
from __future__ import annotations

from collections.abc import Sequence
import importlib
import signal
import sys
import time
from typing import Any

from relloc_ros.core.errors import BagError
from relloc_ros.dataio.bags import BagReader, BagWriter

#: Rate (Hz) of /clock messages while playback waits between messages.
CLOCK_RATE_HZ = 100.0
#: How long --wait-for waits for a subscriber (s).
WAIT_FOR_TIMEOUT_S = 30.0


def message_class(msgtype: str) -> Any:
    """Import the rclpy message class of a type name such as 'nav_msgs/msg/Odometry'."""
    package, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as err:
        raise BagError(f'message type {msgtype} is not available here') from err


class _Progress:
    def __init__(self, enabled: bool, total_s: float) -> None:
        self._enabled = enabled
        self._total = max(total_s, 1e-9)
        self._last = -1.0
        self._tty = sys.stderr.isatty()

    def show(self, done_s: float, label: str) -> None:
        if not self._enabled:
            return
        frac = min(1.0, done_s / self._total)
        step = 0.002 if self._tty else 0.1
        if frac - self._last < step and frac < 1.0:
            return
        self._last = frac
        line = f'{label} {done_s:8.2f} / {self._total:.2f} s ({100 * frac:5.1f}%)'
        sys.stderr.write(('\r' + line) if self._tty else line + '\n')
        if frac >= 1.0 and self._tty:
            sys.stderr.write('\n')
        sys.stderr.flush()


def play(bag: str, rate: float = 1.0, loop: bool = False, start_offset: float = 0.0,
         topics: Sequence[str] | None = None, clock: bool = True, delay: float = 0.0,
         wait_for: str | None = None, progress: bool = True) -> int:
    """Publish a bag's messages with their timing (see the module docstring); exit code."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from relloc_ros.dataio import conversions

    with BagReader(bag) as reader:
        info = reader.info()
        wanted = set(topics) if topics else set(info.topics)
        missing = sorted(wanted - set(info.topics))
        if missing:
            raise BagError(f'{bag}: no topic(s) {", ".join(missing)}; topics: '
                           f'{", ".join(sorted(info.topics))}')
        wanted.discard('/clock')  # we publish our own
        start = info.start_ns + int(start_offset * 1e9)
        rclpy.init()
        node = rclpy.create_node('relloc_play')
        try:
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            pubs = {t: node.create_publisher(message_class(info.topics[t][0]), t, qos)
                    for t in sorted(wanted)}
            clock_pub = node.create_publisher(message_class('rosgraph_msgs/msg/Clock'),
                                              '/clock', qos) if clock else None
            if wait_for:
                if wait_for not in pubs:
                    raise BagError(f'--wait-for {wait_for}: not a topic being played')
                deadline = time.monotonic() + WAIT_FOR_TIMEOUT_S
                while pubs[wait_for].get_subscription_count() == 0:
                    if time.monotonic() > deadline:
                        raise BagError(f'no subscriber on {wait_for} after '
                                       f'{WAIT_FOR_TIMEOUT_S:g} s')
                    time.sleep(0.05)
            time.sleep(max(0.0, delay))
            bar = _Progress(progress, (info.end_ns - start) * 1e-9 / rate)
            count = 0
            while True:
                wall0 = time.monotonic()
                last_clock = -1
                for topic, _, t, data in reader.raw(wanted):
                    if t < start:
                        continue
                    due = wall0 + (t - start) * 1e-9 / rate
                    while True:
                        now = time.monotonic()
                        bag_now = start + int((now - wall0) * rate * 1e9)
                        if clock_pub is not None and bag_now - last_clock >= 1e9 / CLOCK_RATE_HZ:
                            last_clock = min(bag_now, t)
                            clock_pub.publish(conversions.clock_msg(last_clock))
                        if now >= due:
                            break
                        time.sleep(min(due - now, 1.0 / CLOCK_RATE_HZ))
                    if clock_pub is not None and t > last_clock:
                        last_clock = t
                        clock_pub.publish(conversions.clock_msg(t))
                    pubs[topic].publish(data)
                    count += 1
                    bar.show((t - start) * 1e-9 / rate, 'play')
                bar.show((info.end_ns - start) * 1e-9 / rate, 'play')
                if not loop:
                    break
                bar = _Progress(progress, (info.end_ns - start) * 1e-9 / rate)
            print(f'played {count} messages from {bag}', file=sys.stderr)
        finally:
            node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return 0


def record(out: str, topics: Sequence[str], duration: float | None = None,
           use_sim_time: bool = False, progress: bool = True,
           discovery_timeout: float = 10.0) -> int:
    """Record live topics into a new bag (see the module docstring); returns the exit code."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data

    rclpy.init()
    node = rclpy.create_node('relloc_record', parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, use_sim_time)])
    stop = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stop
        stop = True
    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    try:
        types = _discover(node, topics, discovery_timeout)
        # With use_sim_time the node clock reads 0 until the first /clock arrives; what comes
        # before it waits here and is logged at the first clock time, not at 0.
        early: list[tuple[str, str, bytes]] = []
        with BagWriter(out) as writer:
            def make_callback(topic: str, msgtype: str) -> Any:
                def callback(data: bytes) -> None:
                    now = node.get_clock().now().nanoseconds
                    if use_sim_time and now == 0:
                        early.append((topic, msgtype, data))
                        return
                    for item in early:
                        writer.write_raw(item[0], item[1], now, item[2])
                    early.clear()
                    writer.write_raw(topic, msgtype, now, data)
                return callback
            for topic, msgtype in types.items():
                # Best effort accepts reliable and best-effort publishers alike.
                node.create_subscription(message_class(msgtype), topic,
                                         make_callback(topic, msgtype),
                                         qos_profile_sensor_data, raw=True)
            t0 = time.monotonic()
            bar = _Progress(progress and duration is not None, duration or 0.0)
            while not stop and (duration is None or time.monotonic() - t0 < duration):
                rclpy.spin_once(node, timeout_sec=0.05)
                bar.show(time.monotonic() - t0, 'record')
            end = node.get_clock().now().nanoseconds
            if early and end == 0:
                print(f'no /clock received: {len(early)} messages logged at time 0',
                      file=sys.stderr)
            for topic, msgtype, data in early:
                writer.write_raw(topic, msgtype, end, data)
        print(f'recorded {writer.count} messages into {out}', file=sys.stderr)
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def _discover(node: Any, topics: Sequence[str], timeout: float) -> dict[str, str]:
    """Find each topic's type on the graph (known contract types need no publisher)."""
    import rclpy
    from relloc_ros.dataio.bags import TOPIC_TYPES
    types = {t: TOPIC_TYPES[t] for t in topics if t in TOPIC_TYPES}
    deadline = time.monotonic() + timeout
    while len(types) < len(topics):
        for name, kinds in node.get_topic_names_and_types():
            if name in topics and name not in types and kinds:
                types[name] = kinds[0]
        if len(types) == len(topics):
            break
        if time.monotonic() > deadline:
            unknown = sorted(set(topics) - set(types))
            raise BagError(f'cannot find the type of {", ".join(unknown)}: no publisher seen in '
                           f'{timeout:g} s and not a contract topic')
        rclpy.spin_once(node, timeout_sec=0.1)
    return types
