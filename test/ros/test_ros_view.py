"""``relloc view`` over DDS and WebSocket: what Foxglove gets is what the estimator publishes.

sim_node and estimator_node run in a namespace, ``relloc view --namespace`` serves them on a
free port, and this test is both a Foxglove client (test/ros/foxglove_client.py, the protocol
as the app speaks it) and an rclpy client of the same topics. The estimates streamed must be
the published ones (same stamps, same poses, none missing in between), the ellipses the
2-sigma curves of their covariances, the errors those of the truth interpolated at their
stamps. Bad input (a port in use, a bad namespace) ends the command with a message.
"""
from __future__ import annotations

from pathlib import Path
import re
import socket
import sys
import threading
import time

from foxglove_client import FoxgloveClient
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics, view
from ros_processes import RosProcess
from websockets.exceptions import InvalidStatus

ROOT = Path(__file__).resolve().parents[2]
NAMESPACE = '/robot1'
#: Simulated run (s): long enough for the filter to converge, short for CI.
DURATION_S = 6.0
#: Wall seconds allowed for start-up (imports, discovery) and for a process to end.
START_TIMEOUT_S = 30.0
SLACK_S = 30.0


def free_port() -> int:
    """Return a TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def relloc(args: list[str], domain_id: int, log_dir: Path, name: str) -> RosProcess:
    """Start ``python -m relloc_ros.cli ARGS`` on the test's domain (localhost discovery)."""
    return RosProcess(name, domain_id, log_dir, name=name,
                      command=[sys.executable, '-m', 'relloc_ros.cli', *args], cwd=ROOT)


def wait_output(proc: RosProcess, pattern: str, timeout: float) -> re.Match[str]:
    """Wait until the process's output matches the pattern; return the match."""
    end = time.monotonic() + timeout
    while True:
        found = re.search(pattern, proc.output())
        if found:
            return found
        assert proc.returncode is None, f'exited with {proc.returncode}:\n{proc.output()}'
        assert time.monotonic() < end, f'no {pattern!r} within {timeout:g} s:\n{proc.output()}'
        time.sleep(0.05)


def stamp_ns(stamp: dict) -> int:
    """Return the ns of a protobuf Timestamp (seconds, nanos) or a JSON one (sec, nsec)."""
    return int(stamp.get('seconds', stamp.get('sec', 0))) * 10**9 + \
        int(stamp.get('nanos', stamp.get('nsec', 0)))


def xyz(v: dict) -> np.ndarray:
    """Return x, y, z of a decoded Vector3 or Point3 (protobuf leaves zeros out)."""
    return np.array([v.get('x', 0.0), v.get('y', 0.0), v.get('z', 0.0)])


@pytest.mark.ros
def test_view_streams_the_published_estimates(ros_client, ros_process, ros_domain, tmp_path):
    port = free_port()
    viewer = relloc(['view', '--port', str(port), '--namespace', NAMESPACE], ros_domain,
                    tmp_path, 'relloc_view')
    estimator = ros_process('estimator_node', '-r', f'__ns:={NAMESPACE}')
    estimates = ros_client.collect(PoseWithCovarianceStamped, f'{NAMESPACE}/relative_pose')
    truth = ros_client.collect(PoseStamped, f'{NAMESPACE}/ground_truth/relative_pose')
    # the sim starts once local/odom has two subscribers: the estimator and this client
    ros_client.collect(Odometry, f'{NAMESPACE}/local/odom', qos_profile_sensor_data)
    url = wait_output(viewer, r'serving (ws://127\.0\.0\.1:\d+)', START_TIMEOUT_S)[1]
    assert url == f'ws://127.0.0.1:{port}'
    assert f'{NAMESPACE}/relative_pose and {NAMESPACE}/ground_truth/relative_pose' in \
        viewer.output()

    with FoxgloveClient(url) as fox:
        assert fox.subprotocol == 'foxglove.sdk.v1'
        fox.wait_channels(set(view.CHANNELS), 10.0)
        kinds = {t: (c['encoding'], c['schemaName']) for t, c in fox.channels.items()}
        assert kinds[view.ESTIMATE_CHANNEL] == ('protobuf', 'foxglove.PoseInFrame')
        assert kinds[view.TRUTH_CHANNEL] == ('protobuf', 'foxglove.PoseInFrame')
        assert kinds[view.ELLIPSE_CHANNEL] == ('protobuf', 'foxglove.SceneUpdate')
        assert kinds[view.TF_CHANNEL] == ('protobuf', 'foxglove.FrameTransform')
        assert kinds[view.ERRORS_CHANNEL][0] == kinds[view.SIGMAS_CHANNEL][0] == 'json'
        fox.subscribe(list(view.CHANNELS))
        # the view's subscriptions are matched (as this client sees the graph) before the run
        ros_client.spin_until(
            lambda: ros_client.node.count_subscribers(f'{NAMESPACE}/relative_pose') >= 2
            and ros_client.node.count_subscribers(
                f'{NAMESPACE}/ground_truth/relative_pose') >= 2,
            START_TIMEOUT_S, "the view's subscriptions")
        received: list = []
        stop = threading.Event()
        reader = threading.Thread(
            target=lambda: fox.receive(DURATION_S + 2 * SLACK_S, stop, received))
        reader.start()
        try:
            sim = ros_process('sim_node', '-r', f'__ns:={NAMESPACE}',
                              '-p', f'duration:={DURATION_S}', '-p', 'wait_for_subscribers:=2')
            ros_client.spin_until(lambda: sim.returncode is not None, DURATION_S + SLACK_S,
                                  'the end of the simulated run')
            assert sim.returncode == 0
            # no estimate after this one: the last reaches both clients, on every channel
            assert estimator.stop() == 0
            ros_client.spin_for(0.2)
            last = conversions.pose_from_msg(estimates[-1])[0]
            ros_client.spin_until(
                lambda: {(r.topic, r.log_time) for r in received[-20:]} >= {
                    (view.ESTIMATE_CHANNEL, last), (view.ELLIPSE_CHANNEL, last),
                    (view.SIGMAS_CHANNEL, last)},
                10.0, 'the last estimate on the WebSocket')
        finally:
            stop.set()
            reader.join(timeout=10.0)
        # a client offering only the protocol's old name is refused by this SDK's server
        with pytest.raises(InvalidStatus):
            FoxgloveClient(url, subprotocols=('foxglove.websocket.v1',))

    assert viewer.stop() == 0, 'relloc view did not end cleanly on SIGINT'
    out = viewer.output()
    assert 'Traceback' not in out
    assert re.search(rf'{re.escape(view.ESTIMATE_CHANNEL)}\s+\d+ messages', out), out

    published = {conversions.pose_from_msg(m)[0]: m for m in estimates}
    by_topic: dict[str, list] = {t: [] for t in view.CHANNELS}
    for r in received:  # (up to the last estimate this client has: the estimator was stopped)
        if r.log_time <= max(published):
            by_topic[r.topic].append(r)
    streamed = by_topic[view.ESTIMATE_CHANNEL]
    assert len(streamed) >= 0.5 * DURATION_S * 50, len(streamed)  # 50 Hz by default

    # (1) the estimates: same stamps and poses; every published one between the first and
    # the last streamed is streamed
    stamps = [r.log_time for r in streamed]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    for r in streamed:
        assert stamp_ns(r.message['timestamp']) == r.log_time
        assert r.message['frame_id'] == 'base_link'
        msg = published[r.log_time]
        _, x = conversions.pose_from_msg(msg)
        pose = r.message['pose']
        np.testing.assert_allclose(xyz(pose['position']), x[:3], rtol=0, atol=1e-12)
        q = pose['orientation']
        yaw = conversions.quaternion_to_yaw(q.get('x', 0.0), q.get('y', 0.0), q.get('z', 0.0),
                                            q.get('w', 0.0))
        assert abs(wrap_angle(yaw - x[3])) < 1e-9
    inside = [t for t in published if stamps[0] <= t <= stamps[-1]]
    assert sorted(inside) == stamps, 'published estimates missing from the stream'

    # (2) the ellipses: 2-sigma curves of the estimate's x-y covariance, at its height
    ellipses = by_topic[view.ELLIPSE_CHANNEL]
    assert len(ellipses) == len(streamed)
    for r in ellipses[::25]:
        entity = r.message['entities'][0]
        msg = published[stamp_ns(entity['timestamp'])]
        _, x = conversions.pose_from_msg(msg)
        cov = conversions.covariance_from_msg(msg)
        points = np.array([xyz(p) for p in entity['lines'][0]['points']])
        d = points[:, :2] - x[:2]
        mahalanobis = np.einsum('ni,ij,nj->n', d, np.linalg.inv(cov[:2, :2]), d)
        np.testing.assert_allclose(mahalanobis, view.SIGMA_SCALE ** 2, rtol=1e-6)
        np.testing.assert_allclose(points[:, 2], x[2], atol=1e-12)

    # (3) the sigmas: the heading's from the covariance
    for r in by_topic[view.SIGMAS_CHANNEL][::25]:
        cov = conversions.covariance_from_msg(published[r.log_time])
        assert r.message['heading_rad'] == pytest.approx(np.sqrt(cov[3, 3]), rel=1e-12)

    # (4) the errors: against the truth this client received, interpolated at the stamps
    # every streamed estimate inside the time span of the truth the view had, and no other,
    # has its error (sim_node waits for this client's and the estimator's subscriptions, not
    # for the view's: the view may match it a little later and miss the first samples)
    errors = by_topic[view.ERRORS_CHANNEL]
    truth_ns = np.array([conversions.pose_from_msg(m)[0] for m in truth], dtype=np.int64)
    truth_x = np.array([conversions.pose_from_msg(m)[1] for m in truth])
    seen = [r.log_time for r in by_topic[view.TRUTH_CHANNEL]]
    assert seen == [t for t in truth_ns.tolist() if t >= seen[0]], 'truth samples missing'
    assert seen[-1] == truth_ns[-1]
    err_ns = np.array([r.log_time for r in errors], dtype=np.int64)
    assert err_ns.tolist() == [t for t in stamps if seen[0] <= t <= seen[-1]]
    assert len(err_ns) >= 0.5 * len(stamps)
    ref = metrics.interpolate_truth(err_ns, truth_ns, truth_x)
    est = np.array([conversions.pose_from_msg(published[t])[1] for t in err_ns])
    expected = metrics.state_errors(ref, est)
    got = np.array([[r.message['x_m'], r.message['y_m'], r.message['z_m'],
                     r.message['heading_rad']] for r in errors])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    position = np.array([r.message['position_m'] for r in errors])
    np.testing.assert_allclose(position, np.linalg.norm(expected[:, :3], axis=1), atol=1e-9)
    # plausible: converged over the second half (end_to_end's tolerance, tolerances.yaml)
    late = err_ns >= err_ns[0] + (err_ns[-1] - err_ns[0]) // 2
    assert np.sqrt(np.mean(position[late] ** 2)) < 0.14
    assert len(by_topic[view.TF_CHANNEL]) == len(streamed) + len(seen)


@pytest.mark.ros
def test_view_reports_a_port_in_use(ros_domain, tmp_path):
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = relloc(['view', '--port', str(port)], ros_domain, tmp_path, 'view_port')
        assert proc.wait(timeout=START_TIMEOUT_S) == 2
    out = proc.output()
    assert f'relloc view: error: cannot serve on 127.0.0.1:{port}' in out
    assert 'Address already in use' in out and 'Traceback' not in out


@pytest.mark.ros
def test_view_reports_a_bad_namespace(ros_domain, tmp_path):
    proc = relloc(['view', '--port', '0', '--namespace', '/bad name'], ros_domain, tmp_path,
                  'view_namespace')
    assert proc.wait(timeout=START_TIMEOUT_S) == 2
    out = proc.output()
    assert "relloc view: error: invalid namespace '/bad name'" in out
    assert 'Traceback' not in out
