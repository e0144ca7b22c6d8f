"""relloc topic's text is ros2 topic's: echo's YAML dump, hz's lines, list's lines, echo's QoS.

The expected texts are written out by hand, as ROS 2 Jazzy's ``ros2 topic echo`` (through
rosidl_runtime_py's ``message_to_yaml``), ``hz`` and ``list`` print them; no DDS here.
"""
from __future__ import annotations

import json
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from relloc_ros.dataio.topictext import (arrival_ns, choose_qos, EchoFormat, list_lines,
                                         parse_field, QosChoice, RateWindow, TopicError)
from rosidl_parser.definition import BasicType, BoundedSequence, UnboundedString
from sensor_msgs.msg import JointState
import yaml


def pose_message() -> PoseWithCovarianceStamped:
    msg = PoseWithCovarianceStamped()
    msg.header.stamp.sec = 1700000000
    msg.header.stamp.nanosec = 250000000
    msg.header.frame_id = 'base_link'
    msg.pose.pose.position.x = 1.5
    msg.pose.pose.position.y = -0.25
    msg.pose.pose.orientation.z = 0.6
    msg.pose.pose.orientation.w = 0.8
    cov = np.zeros(36)
    cov[0], cov[7], cov[14], cov[21], cov[28], cov[35] = 0.01, 0.02, 0.5, 1e-9, 1e-9, 0.03
    cov[5] = cov[30] = -0.001
    msg.pose.covariance = cov
    return msg


COVARIANCE = [0.01, 0.0, 0.0, 0.0, 0.0, -0.001,
              0.0, 0.02, 0.0, 0.0, 0.0, 0.0,
              0.0, 0.0, 0.5, 0.0, 0.0, 0.0,
              0.0, 0.0, 0.0, 1e-9, 0.0, 0.0,
              0.0, 0.0, 0.0, 0.0, 1e-9, 0.0,
              -0.001, 0.0, 0.0, 0.0, 0.0, 0.03]
#: ``ros2 topic echo /relative_pose`` of :func:`pose_message`.
POSE_TEXT = """\
header:
  stamp:
    sec: 1700000000
    nanosec: 250000000
  frame_id: base_link
pose:
  pose:
    position:
      x: 1.5
      y: -0.25
      z: 0.0
    orientation:
      x: 0.0
      y: 0.0
      z: 0.6
      w: 0.8
  covariance:
""" + ''.join(f'  - {"1.0e-09" if v == 1e-9 else v}\n' for v in COVARIANCE) + '---\n'


def test_echo_lays_out_a_pose_as_ros2_topic_echo() -> None:
    text = EchoFormat().text(pose_message())
    assert text == POSE_TEXT
    assert text.count('  - ') == 36


def test_echo_text_parses_back_to_the_message() -> None:
    parsed = yaml.safe_load(EchoFormat().text(pose_message()).removesuffix('---\n'))
    assert parsed['header'] == {'stamp': {'sec': 1700000000, 'nanosec': 250000000},
                                'frame_id': 'base_link'}
    assert parsed['pose']['pose']['orientation'] == {'x': 0.0, 'y': 0.0, 'z': 0.6, 'w': 0.8}
    assert parsed['pose']['covariance'] == COVARIANCE


def test_flow_style_puts_sequences_on_one_line_and_keeps_mappings_in_blocks() -> None:
    text = EchoFormat(flow_style=True).text(pose_message())
    line = '  covariance: [' + ', '.join(
        '1.0e-09' if v == 1e-9 else str(v) for v in COVARIANCE) + ']\n'
    assert text == POSE_TEXT.split('  covariance:\n')[0] + line + '---\n'


def test_no_arr_and_no_str_replace_fields_by_notes() -> None:
    text = EchoFormat(no_arr=True, no_str=True).text(pose_message())
    assert "  frame_id: '<string length: <9>>'\n" in text
    assert text.endswith("  covariance: '<array type: double[36]>'\n---\n")
    joints = JointState(name=['a', 'b', 'c'], position=[1.0, 2.0, 3.0])
    assert EchoFormat(no_arr=True).text(joints) == """\
header:
  stamp:
    sec: 0
    nanosec: 0
  frame_id: ''
name: '<sequence type: string, length: 3>'
position: '<sequence type: double, length: 3>'
velocity: '<sequence type: double, length: 0>'
effort: '<sequence type: double, length: 0>'
---
"""


class _Bounded:
    """A message with a bounded sequence, as rosidl generates its type information."""

    SLOT_TYPES = (BoundedSequence(BasicType('int32'), 4), UnboundedString())

    def __init__(self) -> None:
        self.values = [1, 2]
        self.label = 'x'

    @classmethod
    def get_fields_and_field_types(cls) -> dict[str, str]:
        return {'values': 'sequence<int32, 4>', 'label': 'string'}


def test_no_arr_notes_the_bound_of_a_bounded_sequence() -> None:
    assert EchoFormat(no_arr=True).text(_Bounded()) == (
        "values: '<sequence type: int32[4], length: 2>'\nlabel: x\n---\n")


def test_diagnostics_bytes_quotes_and_nested_sequences() -> None:
    msg = DiagnosticArray(status=[
        DiagnosticStatus(level=DiagnosticStatus.WARN, name='estimator_node: relative',
                         message='', hardware_id='base_link',
                         values=[KeyValue(key='rate (Hz)', value='20.00'),
                                 KeyValue(key='mode', value='yes')]),
        DiagnosticStatus(level=DiagnosticStatus.OK, name='b')])
    assert EchoFormat().text(msg) == """\
header:
  stamp:
    sec: 0
    nanosec: 0
  frame_id: ''
status:
- level: "\\x01"
  name: 'estimator_node: relative'
  message: ''
  hardware_id: base_link
  values:
  - key: rate (Hz)
    value: '20.00'
  - key: mode
    value: 'yes'
- level: "\\0"
  name: b
  message: ''
  hardware_id: ''
  values: []
---
"""


def test_truncation_cuts_sequences_and_strings() -> None:
    joints = JointState(name=['shoulder', 'elbow', 'wrist'], position=[1.0, 2.0, 3.0])
    text = EchoFormat(truncate_length=2).text(joints)
    assert ("frame_id: ''\nname:\n- sh...\n- el...\n- '...'\nposition:\n- 1.0\n- 2.0\n"
            "- '...'\nvelocity: []\n") in text
    assert EchoFormat(truncate_length=None).text(joints).count('\n- ') == 6


def test_field_selects_a_message_or_prints_a_value_as_python_does() -> None:
    msg = pose_message()
    assert EchoFormat(field=parse_field('pose.pose.position')).text(msg) == (
        'x: 1.5\ny: -0.25\nz: 0.0\n---\n')
    assert EchoFormat(field=('header', 'frame_id')).text(msg) == 'base_link\n---\n'
    assert EchoFormat(field=('pose', 'pose', 'position', 'y')).text(msg) == '-0.25\n---\n'
    status = DiagnosticArray(status=[DiagnosticStatus(name='a')])
    assert EchoFormat(field=('status',)).text(status) == (
        "[diagnostic_msgs.msg.DiagnosticStatus(level=b'\\x00', name='a', message='', "
        "hardware_id='', values=[])]\n---\n")


def test_bad_fields_are_refused_with_what_exists() -> None:
    with pytest.raises(TopicError, match=r"pose.pose has no field 'positio' \(its fields: "
                       r'position, orientation\)'):
        EchoFormat(field=parse_field('pose.pose.positio')).text(pose_message())
    with pytest.raises(TopicError, match="header.frame_id has no field 'x'"):
        EchoFormat(field=('header', 'frame_id', 'x')).text(pose_message())
    with pytest.raises(TopicError, match='invalid field'):
        parse_field('..')
    assert parse_field('.pose..pose.') == ('pose', 'pose')


def test_json_value_is_the_whole_message_with_null_for_non_finite() -> None:
    msg = pose_message()
    msg.pose.pose.position.z = math.nan
    value = json.loads(json.dumps(EchoFormat().json_value(msg)))
    assert value['pose']['pose']['position'] == {'x': 1.5, 'y': -0.25, 'z': None}
    assert value['pose']['covariance'] == COVARIANCE
    assert EchoFormat(field=('header', 'stamp', 'sec')).json_value(msg) == 1700000000


def test_list_lines_as_ros2_topic_list() -> None:
    graph = [('/diagnostics', ['diagnostic_msgs/msg/DiagnosticArray']),
             ('/_hidden/x', ['std_msgs/msg/String']),
             ('/robot1/_x', ['std_msgs/msg/String']),
             ('/two', ['std_msgs/msg/String', 'std_msgs/msg/Header'])]
    assert list_lines(graph) == ['/diagnostics', '/two']
    assert list_lines(graph, show_types=True, include_hidden=True) == [
        '/diagnostics [diagnostic_msgs/msg/DiagnosticArray]', '/_hidden/x [std_msgs/msg/String]',
        '/robot1/_x [std_msgs/msg/String]', '/two [std_msgs/msg/String, std_msgs/msg/Header]']


def test_rate_window_reports_once_a_second_with_ros2_topic_hz_figures() -> None:
    rates = RateWindow()
    t = 1_000_000_000
    reports = []
    intervals = [100_000_000, 90_000_000, 110_000_000, 100_000_000] * 10  # 4 s at 10 Hz
    rates.add(t)
    assert rates.report() is None and rates.stats() is None
    for k, dt in enumerate(intervals):
        t += dt
        rates.add(t)
        stats = rates.report()
        if stats is not None:
            reports.append((k, stats))
    # the second message starts the clock of the reports; one a second after that
    assert [k for k, _ in reports] == [10, 20, 30]
    last = reports[-1][1]
    assert last.window == 31
    mean = sum(intervals[:31]) / 31
    assert last.rate_hz == pytest.approx(1e9 / mean)
    assert last.min_s == pytest.approx(0.09) and last.max_s == pytest.approx(0.11)
    std = math.sqrt(sum((x - mean) ** 2 for x in intervals[:31]) / 31) * 1e-9
    assert last.std_dev_s == pytest.approx(std)
    assert last.text() == (f'average rate: {1e9 / mean:.3f}\n\tmin: 0.090s max: 0.110s '
                           f'std dev: {std:.5f}s window: 31')
    assert rates.unreported() and rates.messages == 41


def test_rate_window_keeps_the_latest_intervals_and_restarts_when_time_goes_back() -> None:
    rates = RateWindow(window=3)
    for t in (0, 10, 30, 60, 100):
        rates.add(t)
    stats = rates.stats()
    assert stats is not None and stats.window == 3
    assert (stats.min_s, stats.max_s) == pytest.approx((20e-9, 40e-9))
    rates.add(50)
    assert rates.stats() is None and not rates.unreported()
    with pytest.raises(TopicError):
        RateWindow(window=0)


def test_arrival_is_the_middlewares_receive_time() -> None:
    info = {'source_timestamp': 90, 'received_timestamp': 100, 'publication_sequence_number': 1}
    assert arrival_ns(info, 500) == 100
    # no receive time from the middleware: the callback's clock
    assert arrival_ns({'source_timestamp': 90, 'received_timestamp': 0}, 500) == 500
    assert arrival_ns({}, 500) == 500 and arrival_ns(None, 500) == 500


def test_hz_text_layout() -> None:
    rates = RateWindow()
    for t in (0, 500_000_000, 1_000_000_000):
        rates.add(t)
    stats = rates.stats()
    assert stats is not None
    assert stats.text() == ('average rate: 2.000\n\tmin: 0.500s max: 0.500s std dev: 0.00000s '
                            'window: 2')
    assert stats.as_dict() == {'rate_hz': 2.0, 'min_s': 0.5, 'max_s': 0.5, 'std_dev_s': 0.0,
                               'window': 2}


@pytest.mark.parametrize('offers, reliable, durable, notes', [
    ([], False, False, 0),
    ([(True, False)], True, False, 0),
    ([(True, True), (True, True)], True, True, 0),
    ([(True, False), (False, False)], False, False, 1),
    ([(True, True), (True, False)], True, False, 1),
    ([(False, True), (True, False)], False, False, 2),
])
def test_echo_qos_is_compatible_with_every_publisher(offers, reliable, durable, notes) -> None:
    choice = choose_qos(offers)
    assert (choice.reliable, choice.transient_local, choice.depth) == (reliable, durable, 5)
    assert len(choice.notes) == notes


def test_explicit_qos_overrides_the_sensor_data_profile() -> None:
    offers = [(True, True)]
    assert choose_qos(offers, reliability='best_effort') == QosChoice(False, False, 5)
    assert choose_qos(offers, reliability='reliable', depth=50) == QosChoice(True, False, 50)
    assert choose_qos(offers, depth=1) == QosChoice(False, False, 1)
    with pytest.raises(TopicError):
        choose_qos(offers, reliability='sometimes')
    with pytest.raises(TopicError):
        choose_qos(offers, depth=0)
