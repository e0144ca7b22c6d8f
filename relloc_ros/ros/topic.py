"""``relloc topic list | echo | hz``: ros2 topic's inspection verbs, for installs without ros2.

Each command makes one hidden rclpy node (``_relloc_topic_<pid>``, no parameter services) and
learns the graph itself, as ``ros2 topic --no-daemon`` does; the text is laid out by
:mod:`relloc_ros.dataio.topictext`.

Discovery: a new participant learns of a running one from that one's periodic announcement
(Fast DDS: every 3 s), so ``list`` spins ``spin_time`` seconds (default 3.5 s, not ros2's 0.5 s,
which assumes its daemon already knows the graph), and ``echo``/``hz`` poll the graph until the
topic appears, for at most ``timeout`` seconds. The type is read from the graph and its class
imported (``pkg.msg.Type``), so any installed message type works. ``echo`` subscribes with the
QoS that :func:`relloc_ros.dataio.topictext.choose_qos` picks from the publishers' offers;
``hz`` with the sensor-data profile (best effort: every publisher connects), raw (receive times
only, no deserialization), each message timed when the middleware received it (the rmw
message info's receive time, system clock: :func:`relloc_ros.dataio.topictext.arrival_ns`),
not when the Python callback got to it. Ctrl-C (SIGINT) or SIGTERM ends
``echo``/``hz`` with exit code 0, ``list`` with 130.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import json
import os
import sys
import time
from typing import Any

from relloc_ros.core.errors import BagError
from relloc_ros.dataio.topictext import (arrival_ns, choose_qos, DEFAULT_SPIN_TIME_S,
                                         DEFAULT_TIMEOUT_S, EchoFormat, list_lines, RateWindow,
                                         TopicError)
from relloc_ros.ros.bagtools import interrupt_flag, message_class, publisher_offers, qos_profile

#: Exit code of ``list`` interrupted before it printed (``echo`` and ``hz`` exit 0).
INTERRUPTED = 130
#: Longest single wait of the spin loops (s): how soon a signal or a deadline is seen.
_TICK_S = 0.05


@contextlib.contextmanager
def _session() -> Iterator[tuple[Any, Callable[[], bool]]]:
    """Give a hidden rclpy node and a function telling whether SIGINT or SIGTERM came.

    The signals only set that flag, from before rclpy starts (rclpy installs no handlers of its
    own) until it is shut down, so an interrupt at any point ends the command cleanly.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    with interrupt_flag() as stopped:
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = rclpy.create_node(f'_relloc_topic_{os.getpid()}',
                                     start_parameter_services=False)
            try:
                yield node, stopped
            finally:
                node.destroy_node()
        finally:
            rclpy.try_shutdown()


def _full_name(node: Any, topic: str) -> str:
    """Expand a topic name as the node would (relative names into its namespace)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        name: str = expand_topic_name(topic, node.get_name(), node.get_namespace())
        validate_full_topic_name(name)
    except (ValueError, InvalidTopicNameException) as err:
        raise TopicError(f"invalid topic name '{topic}': {err}") from err
    return name


def _wait_for_type(node: Any, name: str, timeout: float, stopped: Callable[[], bool],
                   command: str) -> str | None:
    """Spin until the topic is in the graph; return its one type (None if stopped first).

    Raises:
        TopicError: not in the graph within timeout, or with several types.
    """
    import rclpy
    start = time.monotonic()
    told = False
    while not stopped():
        for topic, types in node.get_topic_names_and_types():
            if topic == name:
                if len(types) != 1:
                    raise TopicError(f'topic {name} has more than one type: '
                                     f'{", ".join(types)}')
                return str(types[0])
        waited = time.monotonic() - start
        if waited > timeout:
            raise TopicError(f'topic {name} not found: not in the ROS graph after '
                             f'{timeout:g} s (ROS_DOMAIN_ID '
                             f'{os.environ.get("ROS_DOMAIN_ID", "0")}; relloc topic list '
                             'shows what is there)')
        if waited > 2.0 and not told:
            print(f'relloc topic {command}: waiting up to {timeout:g} s for {name} to appear',
                  file=sys.stderr, flush=True)
            told = True
        rclpy.spin_once(node, timeout_sec=_TICK_S)
    return None


def _message_class(msgtype: str, topic: str) -> Any:
    try:
        return message_class(msgtype)
    except BagError as err:
        raise TopicError(f'topic {topic}: message type {msgtype} is not installed here '
                         f'(no Python module {msgtype.rsplit("/", 1)[0].replace("/", ".")} '
                         f'with {msgtype.rsplit("/", 1)[-1]})') from err


def topic_list(show_types: bool = False, include_hidden: bool = False,
               spin_time: float = DEFAULT_SPIN_TIME_S, as_json: bool = False) -> int:
    """Print the graph's topics as ``ros2 topic list`` does (or a JSON array); exit code."""
    import rclpy
    with _session() as (node, stopped):
        end = time.monotonic() + spin_time
        while time.monotonic() < end and not stopped():
            rclpy.spin_once(node, timeout_sec=min(_TICK_S, max(0.0, end - time.monotonic())))
        if stopped():
            return INTERRUPTED
        graph = node.get_topic_names_and_types()
    if as_json:
        shown = set(list_lines(graph, include_hidden=include_hidden))
        print(json.dumps([{'name': n, 'types': list(t)} for n, t in graph if n in shown],
                         indent=2))
    else:
        for line in list_lines(graph, show_types, include_hidden):
            print(line)
    return 0


def topic_echo(topic: str, fmt: EchoFormat, once: bool = False, timeout: float | None = None,
               reliability: str | None = None, depth: int | None = None,
               as_json: bool = False) -> int:
    """Print a topic's messages as ``ros2 topic echo`` does; return the exit code.

    Args:
        topic: the topic name (relative names are in the root namespace).
        fmt: what to print of each message.
        once: stop after the first message.
        timeout: None: wait up to DEFAULT_TIMEOUT_S for the topic, then echo until stopped;
            S: everything ends S seconds after the start (with ``once``: an error if no
            message came), as ``ros2 topic echo --timeout``.
        reliability: override the reliability ('reliable', 'best_effort').
        depth: override the history depth.
        as_json: each message (or field) as one JSON line instead.

    Raises:
        TopicError: no such topic, an uninstalled type, a bad field, no message in time.
    """
    import rclpy
    start = time.monotonic()
    with _session() as (node, stopped):
        name = _full_name(node, topic)
        msgtype = _wait_for_type(node, name, DEFAULT_TIMEOUT_S if timeout is None else timeout,
                                 stopped, 'echo')
        if msgtype is None:
            return 0
        cls = _message_class(msgtype, name)
        fmt.text(cls())  # a bad --field fails here, before any message
        choice = choose_qos([(o.reliable, o.transient_local)
                             for o in publisher_offers(node, name)], reliability, depth)
        for note in choice.notes:
            print(note, file=sys.stderr)
        qos = qos_profile(choice.reliable, choice.transient_local, choice.depth)
        received = 0

        def on_message(msg: Any) -> None:
            nonlocal received
            if once and received:
                return
            received += 1
            text = json.dumps(fmt.json_value(msg)) + '\n' if as_json else fmt.text(msg)
            sys.stdout.write(text)
            sys.stdout.flush()
        node.create_subscription(cls, name, on_message, qos)
        end = None if timeout is None else start + timeout
        while not stopped() and not (once and received):
            if end is not None and time.monotonic() >= end:
                break
            rclpy.spin_once(node, timeout_sec=_TICK_S)
        if once and not received and not stopped():
            raise TopicError(f'no message on {name} within {timeout:g} s')
    return 0


def topic_hz(topic: str, window: int, count: int | None = None, duration: float | None = None,
             timeout: float = DEFAULT_TIMEOUT_S, as_json: bool = False) -> int:
    """Print a topic's rate as ``ros2 topic hz`` does, about once a second; return the exit code.

    Args:
        topic: the topic name.
        window: how many of the latest intervals the statistics cover.
        count: stop after this many messages (None: not).
        duration: stop this many seconds after the first message (None: not): the time
            the subscription takes to match its publisher (seconds on a loaded machine) is
            not taken from the measurement.
        timeout: how long to wait for the topic to appear in the graph (s), and, with
            duration, for its first message after subscribing.
        as_json: each report as one JSON line instead.

    Stopped by ``count`` or ``duration``, it reports once more if messages came after the last
    report, so the last line covers every message.

    Raises:
        TopicError: no such topic, an uninstalled type, (with count or duration) fewer than
            two messages, or (with duration) no message within timeout of subscribing.
    """
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    rates = RateWindow(window)
    with _session() as (node, stopped):
        name = _full_name(node, topic)
        msgtype = _wait_for_type(node, name, timeout, stopped, 'hz')
        if msgtype is None:
            return 0

        def show(stats: Any) -> None:
            print(json.dumps({'topic': name, **stats.as_dict()}) if as_json else stats.text(),
                  flush=True)

        first_at: list[float] = []

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if not first_at:
                first_at.append(time.monotonic())
            rates.add(arrival_ns(info, time.time_ns()))
            stats = rates.report()
            if stats is not None:
                show(stats)
        node.create_subscription(_message_class(msgtype, name), name, on_message,
                                 qos_profile_sensor_data, raw=True)
        subscribed = time.monotonic()
        while not stopped():
            if count is not None and rates.messages >= count:
                break
            now = time.monotonic()
            if duration is not None and first_at and now >= first_at[0] + duration:
                break
            if duration is not None and not first_at and now >= subscribed + timeout:
                raise TopicError(f'no message on {name} within {timeout:g} s of subscribing')
            rclpy.spin_once(node, timeout_sec=_TICK_S)
        bounded = count is not None or duration is not None
        if bounded and not stopped():
            stats = rates.stats()
            if stats is None:
                raise TopicError(f'{rates.messages} message(s) on {name}: no rate (it takes '
                                 'two)')
            if rates.unreported():
                show(stats)
    return 0
