"""``relloc play`` and ``relloc record``: bags to and from live DDS topics, with rclpy.

play
    Publishes each message of a bag, as stored (serialized CDR, no decoding), at its log time
    scaled by ``rate``, and publishes ``/clock`` (rosgraph_msgs/Clock) with the bag's time, so
    nodes with ``use_sim_time`` follow the bag: the same role as ``ros2 bag play --clock``.
    With ``loop`` the bag restarts when it ends, and the clock jumps back.
record
    Subscribes to the given topics with raw (serialized) subscriptions and writes what
    arrives into a new mcap bag with the receive time as log time (the system clock, or
    /clock with ``use_sim_time``). As rosbag2 does, each topic's subscription matches its
    publishers (:func:`adapt_qos`: reliable when every publisher offers reliable, transient
    local when every one offers it, keep last RECORD_DEPTH); a topic is subscribed once its
    first publisher is on the graph, and a later publisher that the QoS does not match makes
    the recorder take over with a new subscription (:class:`_Recorder`). It prints on stderr
    each topic's matched publishers as they change, so that a caller can wait for them before
    it publishes. The bag is written atomically: interrupted by Ctrl-C it is finished properly
    (with what waits in the subscriptions' queues); on an error nothing is left.
Both take topic types from the bag or from the ROS graph.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import dataclasses
import gc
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
#: History depth (keep last) of the recorder's subscriptions: 5 s of the fastest stream it is
#: meant to keep up with, 1 kHz odometry (10x the default rate, test_ros_record.py), so
#: that a stall of the recorder of up to 5 s (the writer, the garbage collector, a loaded
#: machine) loses nothing; a queue holds only what waits, at most this many messages.
RECORD_DEPTH = 5000
#: Seconds between looks at each topic's publishers on the graph (rosbag2 polls every 0.1 s).
RECHECK_PERIOD_S = 0.1
#: Most messages a recorder callback takes from its queue after its own.
TAKE_PER_CALLBACK = 100
#: Seconds a taken-over subscription lives on after the new one has matched every publisher.
#: A reliable writer whose first sends did not reach it (a loaded machine) sends them again at
#: its next heartbeat, Fast DDS's every 3 s by default: destroyed sooner, the old subscription
#: lost everything it had not yet received (a CI run recorded none of the 16 messages sent to
#: it before a take-over).
TAKEOVER_GRACE_S = 5.0
#: Longest wait (s) of one pass of the recorder's executor.
SPIN_TIMEOUT_S = 0.05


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
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    rclpy.init()
    node = rclpy.create_node('relloc_record', parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, use_sim_time)])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        with interrupt_flag() as stopped:
            types = _discover(node, topics, discovery_timeout)
            with BagWriter(out) as writer:
                recorder = _Recorder(node, writer, types, use_sim_time)
                # What lives from here on lives as long as the recording: out of the garbage
                # collector's reach, so that no full collection over the imports stalls the
                # callbacks (as in run.run_node).
                gc.collect()
                gc.freeze()
                t0 = time.monotonic()
                next_check = t0
                bar = _Progress(progress and duration is not None, duration or 0.0)
                while not stopped() and (duration is None or time.monotonic() - t0 < duration):
                    if time.monotonic() >= next_check:
                        recorder.check_publishers()
                        next_check = time.monotonic() + RECHECK_PERIOD_S
                    executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
                    bar.show(time.monotonic() - t0, 'record')
                recorder.finish()
            counts = ', '.join(f'{t} {n}' for t, n in sorted(recorder.counts.items()))
            print(f'recorded {writer.count} messages into {out} ({counts})', file=sys.stderr)
    finally:
        executor.shutdown()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


@contextlib.contextmanager
def interrupt_flag() -> Iterator[Callable[[], bool]]:
    """Turn SIGINT and SIGTERM into a flag while the block runs; give the function reading it.

    The previous handlers are put back when the block ends, however it ends.
    """
    stop = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stop
        stop = True
    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    try:
        yield lambda: stop
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])


def qos_profile(reliable: bool, transient_local: bool, depth: int) -> Any:
    """Return the rclpy QoSProfile: keep last depth, reliable or best effort, durability."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                    else DurabilityPolicy.VOLATILE))


def publisher_offers(node: Any, topic: str) -> list[Offer]:
    """Return what each publisher of a topic offers, from the node's view of the graph."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    return [Offer(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                  i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
            for i in node.get_publishers_info_by_topic(topic)]


@dataclasses.dataclass(frozen=True)
class Offer:
    """What one publisher offers: reliable or best effort, transient local or volatile."""

    reliable: bool
    transient_local: bool


@dataclasses.dataclass(frozen=True)
class RecordQos:
    """The QoS the recorder asks of a topic: reliability, durability, keep-last depth."""

    reliable: bool
    transient_local: bool
    depth: int = RECORD_DEPTH

    def matches(self, offer: Offer) -> bool:
        """Whether a subscription with this QoS matches a publisher offering ``offer``."""
        return ((offer.reliable or not self.reliable)
                and (offer.transient_local or not self.transient_local))

    def describe(self) -> str:
        """Return the QoS in words, e.g. 'reliable, volatile, keep last 5000'."""
        return (f'{"reliable" if self.reliable else "best effort"}, '
                f'{"transient local" if self.transient_local else "volatile"}, '
                f'keep last {self.depth}')


def adapt_qos(offers: Sequence[Offer], depth: int = RECORD_DEPTH) -> RecordQos:
    """Return the QoS that matches every publisher and asks the most of them, as rosbag2 does.

    Reliable when every publisher offers reliable (best effort otherwise: a reliable
    subscription does not match a best-effort publisher), transient local when every publisher
    offers it (volatile otherwise), keep last ``depth``.

    Raises:
        BagError: no offers (with no publisher there is nothing to adapt to).
    """
    if not offers:
        raise BagError('no publisher to adapt the QoS to')
    return RecordQos(all(o.reliable for o in offers), all(o.transient_local for o in offers),
                     depth)


class _Topic:
    """One recorded topic: its type, subscriptions, QoS and counts."""

    def __init__(self, name: str, msgtype: str) -> None:
        self.name = name
        self.msgtype = msgtype
        self.msg_class = message_class(msgtype)
        self.qos: RecordQos | None = None
        #: The subscription recorded from, last; while it takes over from an earlier one (whose
        #: QoS no longer matched every publisher) both, the earlier first.
        self.subs: list[Any] = []
        #: Keys (source timestamp, sequence number) of the messages taken during a take-over,
        #: each taken by one subscription and not yet by the other.
        self.overlap: set[tuple[int, int]] | None = None
        self.matched = -1
        self.count = 0
        self.duplicates = 0
        #: When the new subscription of a take-over had matched every publisher (monotonic s).
        self.all_matched_at: float | None = None


class _Recorder:
    """Subscriptions matched to each topic's publishers, writing what arrives into a bag.

    A topic gets its subscription once it has a publisher, with the QoS adapted to the
    publishers then on the graph (:func:`adapt_qos`); :meth:`check_publishers`, called every
    RECHECK_PERIOD_S, subscribes topics whose first publisher appeared and takes over with a
    new subscription when a new publisher is not matched by the current QoS. Every change of
    a topic's matched publishers is printed on stderr (``record: TOPIC: M of N publisher(s)
    matched (QOS)``). Each callback writes the serialized bytes as they come, then takes what
    else waits in its queue (up to TAKE_PER_CALLBACK).
    """

    def __init__(self, node: Any, writer: BagWriter, types: dict[str, str],
                 use_sim_time: bool) -> None:
        self._node = node
        self._writer = writer
        self._clock = node.get_clock()
        self._use_sim_time = use_sim_time
        self._topics = {name: _Topic(name, msgtype) for name, msgtype in types.items()}
        # With use_sim_time the node clock reads 0 until the first /clock arrives; what comes
        # before it waits here and is logged at the first clock time, not at 0.
        self._early: list[tuple[_Topic, bytes]] = []

    @property
    def counts(self) -> dict[str, int]:
        """Return the messages written so far, by topic."""
        return {t.name: t.count for t in self._topics.values()}

    def check_publishers(self) -> None:
        """Subscribe, or subscribe again, where the publishers on the graph ask for it."""
        for topic in self._topics.values():
            offers = publisher_offers(self._node, topic.name)
            if not offers:
                if topic.matched < 0:
                    _say(f'{topic.name}: no publisher yet')
                    topic.matched = 0
            elif topic.qos is None:
                self._subscribe(topic, adapt_qos(offers))
            elif len(topic.subs) == 1 and not all(topic.qos.matches(o) for o in offers):
                qos = adapt_qos(offers)
                _say(f'{topic.name}: a new publisher does not offer {topic.qos.describe()}: '
                     f'taking over with {qos.describe()}')
                topic.overlap = set()
                self._subscribe(topic, qos)
            if len(topic.subs) == 2 and topic.subs[1].get_publisher_count() >= len(offers):
                # The new subscription matches every publisher: TAKEOVER_GRACE_S later the old
                # one goes, with what waits in its queue (taken while both are there, so that
                # the new one's copies of these are known as copies).
                now = time.monotonic()
                if topic.all_matched_at is None:
                    topic.all_matched_at = now
                if now - topic.all_matched_at >= TAKEOVER_GRACE_S:
                    self._take(topic, topic.subs[0], RECORD_DEPTH)
                    self._node.destroy_subscription(topic.subs.pop(0))
                    topic.all_matched_at = None
            if topic.subs:
                matched = topic.subs[-1].get_publisher_count()
                if matched != topic.matched:
                    topic.matched = matched
                    assert topic.qos is not None
                    _say(f'{topic.name}: {matched} of {len(offers)} publisher(s) matched '
                         f'({topic.qos.describe()})')

    def finish(self) -> None:
        """Write what waits in the subscriptions' queues, and what waited for the clock."""
        for topic in self._topics.values():
            for sub in topic.subs:
                self._take(topic, sub, RECORD_DEPTH)
        if self._early:
            end = self._clock.now().nanoseconds
            if end == 0:
                _say(f'no /clock received: {len(self._early)} messages logged at time 0')
            for topic, data in self._early:
                self._write(topic, end, data)
            self._early.clear()
        for topic in self._topics.values():
            if topic.duplicates:
                _say(f'{topic.name}: {topic.duplicates} message(s) received twice while '
                     'taking over, written once')

    def _subscribe(self, topic: _Topic, qos: RecordQos) -> None:
        profile = qos_profile(qos.reliable, qos.transient_local, qos.depth)
        holder: list[Any] = []

        def callback(data: bytes, info: dict[str, int]) -> None:
            self._store(topic, data, info)
            self._take(topic, holder[0], TAKE_PER_CALLBACK)
        holder.append(self._node.create_subscription(topic.msg_class, topic.name, callback,
                                                     profile, raw=True))
        topic.subs.append(holder[0])
        topic.qos = qos
        topic.matched = -1

    def _take(self, topic: _Topic, sub: Any, limit: int) -> None:
        """Write up to ``limit`` more messages waiting in a subscription's queue, oldest first.

        The executor takes one message per subscription per pass and rebuilds its wait set for
        each pass, so a callback takes what else waits (as estimator_node.take_queued, here
        with the message info).
        """
        from rclpy.exceptions import InvalidHandle
        for _ in range(limit):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
            except InvalidHandle:
                return
            if taken is None:
                return
            self._store(topic, taken[0], taken[1])

    def _store(self, topic: _Topic, data: bytes, info: dict[str, int]) -> None:
        if topic.overlap is not None:
            # Taking over: a message may come through both subscriptions; keep its first copy.
            key = (int(info.get('source_timestamp', 0)),
                   int(info.get('publication_sequence_number', 0)))
            if key[0]:
                if key in topic.overlap:
                    topic.overlap.discard(key)
                    topic.duplicates += 1
                    return
                if len(topic.subs) == 2:
                    topic.overlap.add(key)
        now = self._clock.now().nanoseconds
        if self._use_sim_time and now == 0:
            self._early.append((topic, data))
            return
        if self._early:
            for early_topic, early_data in self._early:
                self._write(early_topic, now, early_data)
            self._early.clear()
        self._write(topic, now, data)

    def _write(self, topic: _Topic, t_ns: int, data: bytes) -> None:
        self._writer.write_raw(topic.name, topic.msgtype, t_ns, data)
        topic.count += 1


def _say(line: str) -> None:
    print(f'record: {line}', file=sys.stderr, flush=True)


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
