"""``relloc topic list | echo | hz`` as processes, against sim_node and estimator_node over DDS.

One sim_node (odometry at ODOM_RATE_HZ) and one estimator_node run for the whole module, on a
domain of its own, with this file's client; each test starts its ``relloc topic`` commands at
once (each learns the graph itself, up to Fast DDS's 3 s announcement period) and compares what
they print with what the client receives, or with text written out as ros2 topic prints it.
"""
from __future__ import annotations

from collections.abc import Iterator
import dataclasses
import json
from pathlib import Path
import re
import signal
import sys
from typing import Any

from geometry_msgs.msg import PoseWithCovarianceStamped
import pytest
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from relloc_ros.dataio.topictext import EchoFormat, TopicError
from relloc_ros.ros.topic import _message_class
from ros_processes import RosProcess
import yaml

ROOT = Path(__file__).resolve().parents[2]
#: sim_node's odometry rate (Hz): what hz must measure.
ODOM_RATE_HZ = 20.0
#: Relative tolerance of the measured rate (receive times on a loaded 2-core machine).
RATE_TOLERANCE = 0.05
#: Longest wall time of one batch of relloc topic commands (s).
COMMAND_TIMEOUT_S = 30.0


@dataclasses.dataclass
class Graph:
    """The module's nodes, its client, and the relloc processes started so far."""

    domain_id: int
    log_dir: Path
    client: Any
    processes: list[RosProcess]

    def start(self, *args: str) -> RosProcess:
        """Start ``relloc topic ARGS`` on the module's domain."""
        proc = RosProcess('relloc', self.domain_id, self.log_dir,
                          name=f'relloc-topic-{len(self.processes)}',
                          command=[sys.executable, '-m', 'relloc_ros.cli', 'topic', *args],
                          cwd=ROOT)
        self.processes.append(proc)
        return proc

    def start_script(self, script: str) -> RosProcess:
        """Start ``python -c SCRIPT`` on the module's domain."""
        proc = RosProcess('relloc', self.domain_id, self.log_dir,
                          name=f'relloc-topic-{len(self.processes)}',
                          command=[sys.executable, '-c', script], cwd=ROOT)
        self.processes.append(proc)
        return proc

    def run(self, *commands: list[str]) -> list[RosProcess]:
        """Run commands at once, spinning the client, until all have exited."""
        procs = [self.start(*c) for c in commands]
        self.client.spin_until(lambda: all(p.returncode is not None for p in procs),
                               COMMAND_TIMEOUT_S, 'relloc topic commands to exit')
        return procs


def stdout(proc: RosProcess) -> str:
    return proc.stdout_path.read_text()


def stderr(proc: RosProcess) -> str:
    return proc.stderr_path.read_text()


@pytest.fixture(scope='module')
def module_graph(ros_module_domain: int, ros_module_client: Any,
                 tmp_path_factory: pytest.TempPathFactory) -> Iterator[Graph]:
    """Start sim_node and estimator_node; give them once the client has an estimate."""
    log_dir = tmp_path_factory.mktemp('ros_topic')
    nodes = [
        RosProcess('sim_node', ros_module_domain, log_dir,
                   ['-p', 'duration:=300.0', '-p', 'on_end:=hold',
                    '-p', f'odom_rate:={ODOM_RATE_HZ}', '-p', 'sighting_rate:=10.0']),
        RosProcess('estimator_node', ros_module_domain, log_dir),
    ]
    client = ros_module_client
    g = Graph(ros_module_domain, log_dir, client, list(nodes))
    try:
        poses = client.collect(PoseWithCovarianceStamped, '/relative_pose')
        client.spin_until(lambda: poses, 30.0, 'a first estimate on /relative_pose')
        yield g
    finally:
        for proc in g.processes:
            proc.stop()


@pytest.fixture
def graph(request: pytest.FixtureRequest, module_graph: Graph) -> Graph:
    """Give the module's graph; a failed test's report shows the output of its processes."""
    request.node.ros_processes = module_graph.processes
    return module_graph


def _expected_types() -> dict[str, str]:
    return {'/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
            '/relative_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped',
            '/local/odom': 'nav_msgs/msg/Odometry',
            '/ground_truth/relative_pose': 'geometry_msgs/msg/PoseStamped',
            '/rosout': 'rcl_interfaces/msg/Log'}


@pytest.mark.ros
def test_list_shows_the_nodes_topics_one_a_line(graph):
    plain, typed, as_json = graph.run(['list'], ['list', '-t'], ['list', '--json'])
    for proc in (plain, typed, as_json):
        assert proc.returncode == 0, proc.report()
    lines = typed.stdout_path.read_text().splitlines()
    for name, msgtype in _expected_types().items():
        assert f'{name} [{msgtype}]' in lines
    assert all(re.fullmatch(r'/\S+ \[\w+/msg/\w+\]', line) for line in lines), lines
    names = stdout(plain).splitlines()
    assert set(_expected_types()) <= set(names)
    assert all(re.fullmatch(r'/\S+', n) for n in names), names
    listed = {t['name']: t['types'] for t in json.loads(stdout(as_json))}
    assert {n: [t] for n, t in _expected_types().items()}.items() <= listed.items()


@pytest.mark.ros
def test_echo_once_prints_a_pose_as_the_client_receives_it(graph):
    client = graph.client
    poses = client.collect(PoseWithCovarianceStamped, '/relative_pose')
    whole, position, as_json = graph.run(
        ['echo', '--once', 'relative_pose'],
        ['echo', '--once', '/relative_pose', '--field', 'pose.pose.position'],
        ['echo', '--once', '/relative_pose', '--json'])
    for proc in (whole, position, as_json):
        assert proc.returncode == 0, proc.report()
    text = stdout(whole)
    assert text.endswith('\n---\n') and text.count('---\n') == 1, text
    echoed = yaml.safe_load(text.removesuffix('---\n'))
    stamp = (echoed['header']['stamp']['sec'], echoed['header']['stamp']['nanosec'])

    def same_stamp():
        return next((m for m in poses if (m.header.stamp.sec, m.header.stamp.nanosec) == stamp),
                    None)
    received = client.spin_until(same_stamp, 5.0, f'the echoed estimate {stamp} at the client')
    assert text == EchoFormat().text(received)
    assert echoed['header']['frame_id'] == 'base_link'
    p = received.pose.pose.position
    assert echoed['pose']['pose']['position'] == {'x': p.x, 'y': p.y, 'z': p.z}
    assert echoed['pose']['covariance'] == list(received.pose.covariance)

    assert re.fullmatch(r'x: \S+\ny: \S+\nz: \S+\n---\n', stdout(position)), stdout(position)
    [line] = stdout(as_json).splitlines()
    value = json.loads(line)
    assert value['header']['frame_id'] == 'base_link'
    assert len(value['pose']['covariance']) == 36


@pytest.mark.ros
def test_echo_of_a_type_the_package_does_not_use_with_the_publishers_qos(graph):
    # Published once before echo starts: only a transient-local subscription gets it, which
    # echo chooses because the one publisher offers it.
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = graph.client.node.create_publisher(Log, '/test_topic/log', latched)
    msg = Log(level=Log.INFO, name='test_client', msg='hello: world', file='test_ros_topic.py',
              function='test_echo', line=7)
    msg.stamp.sec, msg.stamp.nanosec = 12, 34
    pub.publish(msg)
    [echo] = graph.run(['echo', '/test_topic/log', '--once', '--timeout', '20'])
    assert echo.returncode == 0, echo.report()
    assert stdout(echo) == """\
stamp:
  sec: 12
  nanosec: 34
level: 20
name: test_client
msg: 'hello: world'
file: test_ros_topic.py
function: test_echo
line: 7
---
"""
    graph.client.node.destroy_publisher(pub)


@pytest.mark.ros
def test_hz_measures_the_odometry_rate(graph):
    # The last report covers the last 40 intervals (2 s) of 4 s: the first samples after the
    # match can arrive late, at once (the interval sum of 3 s from the start came out 10% short
    # in a CI run: 22.05 Hz). The 4 s count from the first message: counted from subscribing,
    # a match that took 2.8 s on a loaded machine left 24 intervals.
    as_json, text = graph.run(['hz', '/local/odom', '--duration', '4', '--window', '40',
                               '--json'],
                              ['hz', '/target/odom', '--count', '50'])
    assert as_json.returncode == 0, as_json.report()
    reports = [json.loads(line) for line in stdout(as_json).splitlines()]
    assert len(reports) >= 2
    last = reports[-1]
    assert last['topic'] == '/local/odom'
    assert last['rate_hz'] == pytest.approx(ODOM_RATE_HZ, rel=RATE_TOLERANCE)
    assert last['min_s'] <= 1.0 / ODOM_RATE_HZ <= last['max_s']
    assert last['window'] >= 2.0 * ODOM_RATE_HZ
    assert text.returncode == 0, text.report()
    lines = stdout(text).splitlines()
    assert len(lines) >= 4 and len(lines) % 2 == 0, lines
    for rate, stats in zip(lines[::2], lines[1::2]):
        assert re.fullmatch(r'average rate: \d+\.\d{3}', rate), rate
        assert re.fullmatch(r'\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s '
                            r'window: \d+', stats), stats
    assert float(lines[-2].split()[-1]) == pytest.approx(ODOM_RATE_HZ, rel=RATE_TOLERANCE)
    assert lines[-1].endswith('window: 49')


#: How long the stalled hz below sleeps after subscribing (s): long enough for the sensor-data
#: queue (depth 5) to fill at ODOM_RATE_HZ.
STALL_S = 2.0
STALLED_HZ = f"""
import time
from rclpy.node import Node
from relloc_ros import cli
subscribe = Node.create_subscription


def stalled(self, *args, **kwargs):
    subscription = subscribe(self, *args, **kwargs)
    time.sleep({STALL_S})
    return subscription


Node.create_subscription = stalled
raise SystemExit(cli.main(['topic', 'hz', '/target/odom', '--count', '50']))
"""


@pytest.mark.ros
def test_hz_times_arrivals_not_when_the_callback_runs(graph):
    """A process that stalls after subscribing takes a full queue at once: still 20 Hz.

    Timed by the callback, the queued samples (the sensor-data depth, 5) came as a burst, and
    50 messages measured 49 / (45 x 0.05 s) = 21.8 Hz; timed by the middleware's receive time
    they keep their 50 ms.
    """
    proc = graph.start_script(STALLED_HZ)
    graph.client.spin_until(lambda: proc.returncode is not None, COMMAND_TIMEOUT_S,
                            'the stalled hz to exit')
    assert proc.returncode == 0, proc.report()
    lines = stdout(proc).splitlines()
    assert lines[-1].endswith('window: 49'), lines
    assert float(lines[-2].split()[-1]) == pytest.approx(ODOM_RATE_HZ, rel=RATE_TOLERANCE)


@pytest.mark.ros
def test_a_missing_topic_exits_1_with_a_message(graph):
    procs = graph.run(['echo', '/no_such_topic', '--timeout', '1'],
                      ['hz', 'no_such_topic', '--timeout', '1'],
                      ['echo', '/relative_pose', '--field', 'pose.nope', '--timeout', '10'],
                      # in the graph (the estimator subscribes to it), but nobody publishes
                      ['hz', '/estimator_node/set_pose', '--duration', '1', '--timeout', '10'])
    for proc in procs[:2]:
        assert proc.returncode == 1, proc.report()
        assert 'topic /no_such_topic not found: not in the ROS graph after 1 s' in stderr(proc)
        assert 'Traceback' not in stderr(proc) and stdout(proc) == ''
    bad_field = procs[2]
    assert bad_field.returncode == 1, bad_field.report()
    assert "invalid field 'pose.nope': pose has no field 'nope'" in stderr(bad_field)
    silent = procs[3]
    assert silent.returncode == 1, silent.report()
    assert 'no message on /estimator_node/set_pose within 10 s of subscribing' in stderr(silent)
    assert 'Traceback' not in stderr(silent) and stdout(silent) == ''


@pytest.mark.ros
def test_ctrl_c_ends_echo_and_hz_with_exit_code_0(graph):
    echo = graph.start('echo', '/local/odom')
    hz = graph.start('hz', '/local/odom')
    graph.client.spin_until(lambda: '---' in stdout(echo) and 'average rate' in stdout(hz),
                            COMMAND_TIMEOUT_S, 'output of echo and hz')
    for proc in (echo, hz):
        proc.popen.send_signal(signal.SIGINT)
    for proc in (echo, hz):
        assert proc.wait(timeout=10.0) == 0, proc.report()
        assert 'Traceback' not in stderr(proc)
    assert stdout(echo).endswith('---\n')


def test_an_uninstalled_message_type_is_a_clear_error():
    with pytest.raises(TopicError, match='message type no_such_msgs/msg/Thing is not installed'):
        _message_class('no_such_msgs/msg/Thing', '/thing')
