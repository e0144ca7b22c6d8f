"""What ``relloc topic`` prints, laid out as ROS 2 Jazzy's ``ros2 topic`` lays it out.

Pure: no ROS import. Messages are duck-typed: any rosidl-generated Python message (a class with
``get_fields_and_field_types()`` and ``SLOT_TYPES``, whose entries are rosidl_parser type
objects, read here by class name).

list
    One topic name a line; with types ``/name [pkg/msg/Type]`` (several types joined by
    ``', '``). Hidden topics (a name token starting with ``_``) are left out unless asked for.
echo
    A message as the YAML document of rosidl_runtime_py's ``message_to_yaml``: fields in
    declaration order, nested messages indented two spaces, sequences in block style (``- x``
    at the indentation of their key), then a ``---`` line. Byte fields print as characters,
    numpy scalars as Python numbers; strings and sequences longer than ``truncate_length``
    are cut and end in ``'...'``; ``no_arr``/``no_str`` replace a sequence or string field by
    a note of its type and length; ``flow_style`` writes sequences in flow style
    (``[1.0, 2.0]``) and leaves mappings in block style. A ``--field`` that selects a value
    that is not a message prints as Python's ``str`` of it, as ros2 topic echo does.
hz
    :class:`RateWindow` keeps the intervals between receive times (ns) of the last ``window``
    messages and yields a report at most once per second of receive time: ``average rate:
    %.3f`` then a line of ``min: %.3fs max: %.3fs std dev: %.5fs window: %d`` indented by a tab
    (population standard deviation of the intervals).
QoS
    :func:`choose_qos` picks the subscription QoS from what the publishers offer, as ros2 topic
    echo does: reliable only if every publisher is, transient local likewise; an explicit
    reliability or depth instead overrides the sensor-data profile and nothing adapts.
"""
from __future__ import annotations

import array
from collections.abc import Iterable, Mapping, Sequence
import dataclasses
import math
import sys
from typing import Any

import numpy as np
from relloc_ros.core.errors import RellocError

#: Arrays, bytes and strings longer than this are cut (ros2 topic echo's --truncate-length).
DEFAULT_TRUNCATE_LENGTH = 128
#: Messages whose intervals ros2 topic hz averages by default (its --window).
DEFAULT_WINDOW = 10000
#: Seconds ``relloc topic list`` spins for discovery: more than the 3 s period at which running
#: Fast DDS participants announce themselves (ros2's 0.5 s assumes its daemon knows the graph).
DEFAULT_SPIN_TIME_S = 3.5
#: Seconds ``relloc topic echo`` and ``hz`` wait for a topic to appear in the graph.
DEFAULT_TIMEOUT_S = 5.0
#: Depth of the sensor-data profile that ros2 topic echo starts from.
SENSOR_DATA_DEPTH = 5


class TopicError(RellocError):
    """A topic, its type or a field cannot be used as asked; the message says why."""


def is_hidden(name: str) -> bool:
    """Return whether a topic name is hidden: one of its tokens starts with an underscore."""
    return any(token.startswith('_') for token in name.split('/'))


def list_lines(names_and_types: Iterable[tuple[str, Sequence[str]]], show_types: bool = False,
               include_hidden: bool = False) -> list[str]:
    """Return the lines of ``ros2 topic list`` for a graph's topics, in the graph's order.

    Args:
        names_and_types: (name, types) pairs, as ``Node.get_topic_names_and_types`` gives them.
        show_types: append `` [type, ...]`` to each name (``-t``).
        include_hidden: keep hidden topics (``--include-hidden-topics``).

    Returns:
        One string a topic, without line ends.
    """
    lines = []
    for name, types in names_and_types:
        if is_hidden(name) and not include_hidden:
            continue
        lines.append(f'{name} [{", ".join(types)}]' if show_types else name)
    return lines


def _kinds(type_object: Any) -> set[str]:
    """Return the class names of a rosidl_parser type object and of its bases."""
    return {cls.__name__ for cls in type(type_object).__mro__}


def _element_name(type_object: Any) -> str:
    kinds = _kinds(type_object)
    if 'BasicType' in kinds:
        return str(type_object.typename)
    if 'AbstractString' in kinds:
        return 'string'
    if 'AbstractWString' in kinds:
        return 'wstring'
    if 'NamedType' in kinds:
        return str(type_object.name)
    if 'NamespacedType' in kinds:
        return '/'.join(type_object.namespaced_name())
    return 'unknown'


def _array_note(value: Any, slot_type: Any) -> str:
    """Describe a sequence field instead of printing it (``--no-arr``)."""
    kinds = _kinds(slot_type)
    element = _element_name(getattr(slot_type, 'value_type', None))
    if 'Array' in kinds:
        return f'<array type: {element}[{slot_type.size}]>'
    if 'BoundedSequence' in kinds:
        return f'<sequence type: {element}[{slot_type.maximum_size}], length: {len(value)}>'
    if 'UnboundedSequence' in kinds:
        return f'<sequence type: {element}, length: {len(value)}>'
    return 'unknown'


def is_message(value: Any) -> bool:
    """Return whether a value is a rosidl-generated message (not a field value)."""
    return hasattr(value, 'get_fields_and_field_types') and hasattr(value, 'SLOT_TYPES')


def message_tree(msg: Any, truncate_length: int | None = None, no_arr: bool = False,
                 no_str: bool = False) -> dict[str, Any]:
    """Return a message as nested dicts in field order, values as ros2 topic echo shows them.

    Args:
        msg: a rosidl-generated message.
        truncate_length: cut strings, bytes and sequences longer than this (None: never).
        no_arr: replace each sequence field by ``<sequence type: T, length: N>`` (or
            ``<array type: T[N]>``, ``<sequence type: T[M], length: N>`` when bounded).
        no_str: replace each string by ``<string length: <N>>``.

    Returns:
        field name -> bool, int, float, str, list or a nested dict.
    """
    names = list(msg.get_fields_and_field_types())
    return {name: field_value(getattr(msg, name, None), slot, truncate_length, no_arr, no_str)
            for name, slot in zip(names, msg.SLOT_TYPES)}


def field_value(value: Any, slot_type: Any = None, truncate_length: int | None = None,
                no_arr: bool = False, no_str: bool = False) -> Any:
    """Convert one field value as :func:`message_tree` does (``slot_type``: for ``no_arr``)."""
    cut = truncate_length
    if isinstance(value, bytes):
        text = ''.join(chr(b) for b in value[:cut])
        return text + '...' if cut is not None and len(value) > cut else text
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        return value[:cut] + '...' if cut is not None and len(value) > cut else value
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        if no_arr and slot_type is not None:
            return _array_note(value, slot_type)
        items = [field_value(v, None, cut, no_arr, no_str) for v in value[:cut]]
        return items + ['...'] if cut is not None and len(value) > cut else items
    if isinstance(value, np.number):
        return value.item()
    if isinstance(value, (bool, int, float)) or value is None:
        return value
    return message_tree(value, cut, no_arr, no_str)


def _yaml_dumper() -> Any:
    """Return a SafeDumper that writes dicts in insertion order, mappings in block style."""
    import yaml

    class Dumper(yaml.SafeDumper):  # type: ignore[misc]
        pass

    def mapping(dumper: Any, data: Mapping[Any, Any]) -> Any:
        items = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
        # flow_style None: a mapping stays in block style unless it is empty or inside a
        # flow sequence, whatever default_flow_style says (as in ros2 topic echo).
        return yaml.nodes.MappingNode('tag:yaml.org,2002:map', items)
    Dumper.add_representer(dict, mapping)
    return Dumper


def to_yaml(tree: Any, flow_style: bool = False) -> str:
    """Return the YAML text of a converted message (or value), ending with a newline."""
    import yaml
    text: str = yaml.dump(tree, Dumper=_yaml_dumper(), allow_unicode=True, width=sys.maxsize,
                          default_flow_style=flow_style)
    return text


def parse_field(text: str) -> tuple[str, ...]:
    """Split a dotted field path such as ``pose.pose.position`` (empty parts are dropped).

    Raises:
        TopicError: the path names no field at all (e.g. ``'.'``).
    """
    parts = tuple(p for p in text.split('.') if p)
    if not parts:
        raise TopicError(f"invalid field '{text}': expected a dotted path such as "
                         "'pose.pose.position'")
    return parts


def select_field(msg: Any, path: Sequence[str]) -> Any:
    """Return the value at a field path of a message.

    Raises:
        TopicError: a step of the path is not a field of the value before it.
    """
    value = msg
    for k, name in enumerate(path):
        fields = list(value.get_fields_and_field_types()) if is_message(value) else []
        if name not in fields:
            where = '.'.join(path[:k]) or 'the message'
            has = f'its fields: {", ".join(fields)}' if fields else 'it has no fields'
            raise TopicError(f"invalid field '{'.'.join(path)}': {where} has no field "
                             f"'{name}' ({has})")
        value = getattr(value, name)
    return value


@dataclasses.dataclass(frozen=True)
class EchoFormat:
    """How ``relloc topic echo`` prints a message (the flags of ros2 topic echo).

    Attributes:
        field: the dotted path of the value to print (empty: the whole message).
        truncate_length: cut longer strings and sequences (None: ``--full-length``).
        no_arr: sequence fields as a note of type and length.
        no_str: string fields as a note of length.
        flow_style: sequences in flow style.
    """

    field: tuple[str, ...] = ()
    truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH
    no_arr: bool = False
    no_str: bool = False
    flow_style: bool = False

    def text(self, msg: Any) -> str:
        """Return what ros2 topic echo prints for one message, ``---`` line included."""
        value = select_field(msg, self.field)
        if not is_message(value):
            return f'{value}\n---\n'
        tree = message_tree(value, self.truncate_length, self.no_arr, self.no_str)
        return to_yaml(tree, self.flow_style) + '---\n'

    def json_value(self, msg: Any) -> Any:
        """Return the selected value for ``--json``: whole, non-finite floats as None."""
        return _finite(field_value(select_field(msg, self.field), None, None, self.no_arr,
                                   self.no_str))


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


@dataclasses.dataclass(frozen=True)
class RateStats:
    """Statistics of the intervals between messages over a window.

    Attributes:
        rate_hz: one over the mean interval (0 when the mean is 0).
        min_s: shortest interval (s).
        max_s: longest interval (s).
        std_dev_s: population standard deviation of the intervals (s).
        window: number of intervals.
    """

    rate_hz: float
    min_s: float
    max_s: float
    std_dev_s: float
    window: int

    def text(self) -> str:
        """Return the two lines ros2 topic hz prints, without the final newline."""
        return (f'average rate: {self.rate_hz:.3f}\n\tmin: {self.min_s:.3f}s max: '
                f'{self.max_s:.3f}s std dev: {self.std_dev_s:.5f}s window: {self.window}')

    def as_dict(self) -> dict[str, float | int]:
        """Return the statistics as a JSON-ready dict."""
        return dataclasses.asdict(self)


def arrival_ns(info: Mapping[str, Any] | None, now_ns: int) -> int:
    """Return when a message arrived (ns, system clock): the middleware's receive time.

    ``info`` is the rmw message info a subscription callback gets beside the message; its
    ``received_timestamp`` is when the middleware took the sample off the wire (or shared
    memory), before it waited for the Python callback: a process that stalls after subscribing
    (loading, a busy interpreter) then takes a queue of samples at once, and timing them by
    the callback would count those waits as a burst. ``now_ns`` (the callback's own clock
    reading) when the middleware gives no receive time (absent or 0).
    """
    received = info.get('received_timestamp') if info is not None else None
    if isinstance(received, int) and received > 0:
        return received
    return now_ns


class RateWindow:
    """Receive times of a topic's messages and their rate, on ros2 topic hz's cadence.

    Args:
        window: how many of the latest intervals to keep (>= 1).

    Raises:
        TopicError: window < 1.
    """

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        """Start with no message."""
        if window < 1:
            raise TopicError(f'window must be >= 1, got {window}')
        self._window = window
        self._intervals: list[int] = []
        self._last_ns = -1
        self._reported_ns = 0  # the report clock: last_ns at the last report (or its start)
        self._shown_ns = -1  # last_ns at the last report returned
        self.messages = 0

    def add(self, t_ns: int) -> None:
        """Take the receive time (ns) of a message; a time before the last restarts the window."""
        self.messages += 1
        if self._last_ns < 0 or t_ns < self._last_ns:
            self._intervals.clear()
        else:
            self._intervals.append(t_ns - self._last_ns)
            if len(self._intervals) > self._window:
                del self._intervals[0]
        self._last_ns = t_ns

    def stats(self) -> RateStats | None:
        """Return the statistics of the window now (None before the second message)."""
        n = len(self._intervals)
        if n == 0:
            return None
        mean = sum(self._intervals) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in self._intervals) / n)
        return RateStats(1e9 / mean if mean > 0.0 else 0.0, min(self._intervals) * 1e-9,
                         max(self._intervals) * 1e-9, std * 1e-9, n)

    def report(self) -> RateStats | None:
        """Return the statistics when a report is due, else None.

        The first message with an interval only starts the clock of the reports; after it a
        report is due when a message arrives a second (of receive time) or more after the one
        that the last report ended with.
        """
        if not self._intervals:
            return None
        if self._reported_ns == 0:
            self._reported_ns = self._last_ns
            return None
        if self._last_ns < self._reported_ns + 1_000_000_000:
            return None
        self._reported_ns = self._shown_ns = self._last_ns
        return self.stats()

    def unreported(self) -> bool:
        """Return whether the statistics differ from the last report returned (or none was)."""
        return bool(self._intervals) and self._last_ns != self._shown_ns


@dataclasses.dataclass(frozen=True)
class QosChoice:
    """The QoS ``relloc topic echo`` subscribes with, and why.

    Attributes:
        reliable: reliable (else best effort).
        transient_local: transient local durability (else volatile).
        depth: history depth (keep last).
        notes: what to tell the user (publishers that disagree).
    """

    reliable: bool
    transient_local: bool
    depth: int
    notes: tuple[str, ...] = ()


def choose_qos(publishers: Sequence[tuple[bool, bool]], reliability: str | None = None,
               depth: int | None = None) -> QosChoice:
    """Choose the QoS of an echo subscription from what the publishers offer.

    Args:
        publishers: (reliable, transient_local) of each publisher of the topic.
        reliability: 'reliable' or 'best_effort' to override (``--qos-reliability``).
        depth: history depth to override (``--qos-depth``; the sensor-data 5 otherwise).

    Returns:
        With an override, the sensor-data profile (best effort, volatile, depth 5) with it;
        otherwise reliable if every publisher is reliable, transient local if every one is
        (and at least one publisher), best effort and volatile otherwise.

    Raises:
        TopicError: an unknown reliability or a depth < 1.
    """
    if reliability not in (None, 'reliable', 'best_effort'):
        raise TopicError(f"reliability must be 'reliable' or 'best_effort', got {reliability!r}")
    if depth is not None and depth < 1:
        raise TopicError(f'depth must be >= 1, got {depth}')
    if reliability is not None or depth is not None:
        return QosChoice(reliability == 'reliable', False, depth or SENSOR_DATA_DEPTH)
    n = len(publishers)
    reliable = sum(1 for r, _ in publishers if r)
    durable = sum(1 for _, d in publishers if d)
    notes = []
    if 0 < reliable < n:
        notes.append('Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. '
                     'Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect to '
                     'all publishers')
    if 0 < durable < n:
        notes.append('Some, but not all, publishers are offering '
                     'QoSDurabilityPolicy.TRANSIENT_LOCAL. Falling back to '
                     'QoSDurabilityPolicy.VOLATILE as it will connect to all publishers')
    return QosChoice(n > 0 and reliable == n, n > 0 and durable == n, SENSOR_DATA_DEPTH,
                     tuple(notes))
