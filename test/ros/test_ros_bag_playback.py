"""Bags over DDS: ``relloc play`` into estimator_node, ``relloc record`` of what it publishes.

- A shipped bag played at 1x into the node (use_sim_time, /clock from the player), its output
  recorded and scored by ``relloc eval --estimate-topic``, scores as the offline evaluation of
  the same bag (which runs the node's per-tick code path without DDS).
- A looped bag: the clock jumps back at each loop, the node resets and the second pass is as
  good as the first.
- ``relloc record`` stopped by Ctrl-C leaves a complete bag; a failing one leaves nothing.

The ``relloc`` processes get the test's ROS_DOMAIN_ID and localhost discovery, like the nodes
of :func:`ros_process`, and are stopped the same way (SIGINT, then SIGTERM).
"""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.dataio import conversions
from relloc_ros.dataio.bags import BagReader
from relloc_ros.eval.bag_eval import score
from std_msgs.msg import String

ROOT = Path(__file__).resolve().parents[2]
PERMANENT = ROOT / 'bags' / 'permanent'
#: Wall seconds to wait for discovery (matched endpoints).
DISCOVERY_TIMEOUT_S = 20.0


def relloc_json(*args: str | Path) -> dict:
    """Run ``relloc ARGS --json`` (no DDS) and return its result."""
    proc = subprocess.run([sys.executable, '-m', 'relloc_ros.cli', *map(str, args), '--json'],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _stack(messages: list) -> tuple[np.ndarray, np.ndarray]:
    pairs = [conversions.pose_from_msg(m) for m in messages]
    return (np.array([t for t, _ in pairs], dtype=np.int64),
            np.array([x for _, x in pairs], dtype=np.float64).reshape(-1, 4))


def _passes(stamps: np.ndarray) -> tuple[int, int]:
    """Return where the second pass of a looped bag starts and ends (the first two jumps back).

    The end is the next jump back (a third pass) or the end of the stamps.
    """
    back = np.flatnonzero(np.diff(stamps) < 0)
    assert back.size >= 1, 'no jump back in the stamps: the bag did not loop'
    return int(back[0]) + 1, int(back[1]) + 1 if back.size > 1 else int(stamps.size)


@pytest.mark.ros
def test_played_bag_scores_as_offline(tmp_path, ros_client, ros_process, relloc_process):
    offline = relloc_json('eval', PERMANENT, '--filter', 'iekf')['iekf']
    estimator = ros_process('estimator_node', '-p', 'use_sim_time:=true', name='estimator_node')
    out = tmp_path / 'recorded'
    recorder = relloc_process('record', out, '--topics', '/relative_pose',
                              '/ground_truth/relative_pose', '--use-sim-time', '--quiet',
                              name='record')
    node = ros_client.node
    # The recorder subscribes to a topic once it has a publisher: /relative_pose now (the
    # estimator's), /ground_truth/relative_pose when the player starts.
    ros_client.spin_until(
        lambda: ('record: /relative_pose: 1 of 1 publisher(s) matched' in recorder.output()
                 and node.count_subscribers('/range_bearing') >= 1),
        DISCOVERY_TIMEOUT_S, "the recorder's and the estimator's endpoints")
    started = time.monotonic()
    player = relloc_process('play', PERMANENT, '--wait-for', '/local/odom', '--quiet',
                            name='play')
    assert player.wait(timeout=60.0) == 0, player.report()
    wall = time.monotonic() - started
    # Let the last estimates reach the recorder, then stop it as a user would.
    ros_client.spin_for(1.0)
    assert recorder.stop() == 0, recorder.report()
    assert 'recorded' in recorder.output()
    assert estimator.returncode is None, 'estimator_node died'
    assert 30.0 <= wall < 40.0, f'1x playback of a 30 s bag took {wall:.1f} s'

    with BagReader(out) as reader:
        info = reader.info()
    # Log times are /clock's, even for what arrived before the recorder's first /clock.
    with BagReader(PERMANENT) as reader:
        played = reader.info()
    assert played.start_ns <= info.start_ns and info.end_ns <= played.end_ns + 10**9, info

    live_result = relloc_json('eval', out, '--estimate-topic', '/relative_pose')
    live = live_result['/relative_pose']
    print(f'position RMSE: offline {offline["position_rmse_m"]:.4f} m, node '
          f'{live["position_rmse_m"]:.4f} m ({live["estimates"]} estimates, '
          f'{live["scored"]} scored); heading {offline["heading_rmse_deg"]:.2f} vs '
          f'{live["heading_rmse_deg"]:.2f} deg; NEES {offline["nees_mean"]:.2f} vs '
          f'{live["nees_mean"]:.2f}; playback {wall:.1f} s')
    assert live_result['has_ground_truth'] is True
    # 50 Hz ticks over 30 s of bag time; a few may be missed (ticks the node misses).
    assert live['estimates'] > 0.9 * offline['estimates'], live
    assert live['scored'] > 0.9 * offline['scored'], live
    assert live['position_rmse_m'] == pytest.approx(offline['position_rmse_m'], rel=0.10)


@pytest.mark.ros
def test_looped_bag_resets_the_estimator(ros_client, ros_process, relloc_process):
    offset, second_pass_s = 14.0, 12.0  # each pass plays bag time [1014, 1030] s
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    estimates = ros_client.collect(PoseWithCovarianceStamped, '/relative_pose', qos)
    truth = ros_client.collect(PoseStamped, '/ground_truth/relative_pose', qos)
    estimator = ros_process('estimator_node', '-p', 'use_sim_time:=true', name='estimator_node')
    ros_client.wait_publisher(estimates, DISCOVERY_TIMEOUT_S)
    ros_client.spin_until(lambda: ros_client.node.count_subscribers('/range_bearing') >= 1,
                          DISCOVERY_TIMEOUT_S, "the estimator's subscriptions")
    player = relloc_process('play', PERMANENT, '--loop', '--start-offset', str(offset),
                            '--wait-for', '/local/odom', '--quiet', name='play')
    ros_client.wait_publisher(truth, DISCOVERY_TIMEOUT_S)

    def second_pass_ran() -> bool:
        if len(estimates) < 2:
            return False
        stamps, _ = _stack(estimates)
        back = np.flatnonzero(np.diff(stamps) < 0)
        return back.size > 0 and (stamps[-1] - stamps[back[0] + 1]) * 1e-9 >= second_pass_s
    ros_client.spin_until(second_pass_ran, 3 * (30.0 - offset) + 30.0, 'a second pass')
    assert player.stop() == 130, player.report()  # as cli.main exits on Ctrl-C
    assert 'Traceback' not in player.output(), player.report()
    ros_client.spin_for(0.5)  # what was under way
    assert estimator.returncode is None, 'estimator_node died'
    assert 'clock jumped back' in estimator.output(), estimator.output()

    est_ns, est = _stack(estimates)
    cov = np.array([conversions.covariance_from_msg(m) for m in estimates])
    true_ns, true = _stack(truth)
    # The first two passes. (A client slowed down may see the second pass's 12 s only after
    # the player has looped once more: a third pass, cut off, is left out.)
    (e, e2), (t, t2) = _passes(est_ns), _passes(true_ns)
    begin = int(est_ns[e])  # where the second pass's estimates start
    end = int(est_ns[e2 - 1])
    first = (est_ns[:e] >= begin) & (est_ns[:e] <= end)
    one = score(est_ns[:e][first], est[:e][first], cov[:e][first], true_ns[:t], true[:t])
    two = score(est_ns[e:e2], est[e:e2], cov[e:e2], true_ns[t:t2], true[t:t2])
    print(f'position RMSE over [{begin * 1e-9:.2f}, {end * 1e-9:.2f}] s: first pass '
          f'{one["position_rmse_m"]:.4f} m ({one["scored"]} scored), second pass '
          f'{two["position_rmse_m"]:.4f} m ({two["scored"]} scored); heading '
          f'{one["heading_rmse_deg"]:.2f} vs {two["heading_rmse_deg"]:.2f} deg')
    # Both passes cover the same span of bag time, each from a fresh filter.
    assert begin * 1e-9 < 1000.0 + offset + 0.5
    # most of the 50 Hz ticks in each (this VM misses some when it wakes the node late)
    assert min(one['scored'], two['scored']) > 0.5 * 50 * second_pass_s
    assert two['position_rmse_m'] <= 1.3 * one['position_rmse_m'] + 0.01
    # Not the heading: over 12 s it is dominated by the first seconds' convergence from a
    # uniform heading, which depends on which sighting starts the filter (DDS timing).
    assert two['position_rmse_m'] < 0.2


@pytest.mark.ros
def test_record_stopped_by_ctrl_c_leaves_a_complete_bag(tmp_path, ros_client, relloc_process):
    out = tmp_path / 'strings'
    pub = ros_client.node.create_publisher(
        String, '/chatter', QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    # /chatter is no contract topic: the recorder finds its type on the graph.
    recorder = relloc_process('record', out, '--topics', '/chatter', '--quiet', name='record')
    ros_client.spin_until(lambda: pub.get_subscription_count() >= 1, DISCOVERY_TIMEOUT_S,
                          "the recorder's subscription")
    sent = 100
    for k in range(sent):
        pub.publish(String(data=f'message {k}'))
        ros_client.spin_for(0.01)
    ros_client.spin_for(1.0)
    assert not out.exists(), 'the bag is in place before it is finished'
    assert recorder.stop() == 0, recorder.report()
    assert f'recorded {sent} messages' in recorder.output(), recorder.output()
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith('.log')) == [
        'strings']
    with BagReader(out) as reader:
        info = reader.info()
        rows = [(topic, msg.data) for topic, _, msg in reader.messages()]
    assert info.topics == {'/chatter': ('std_msgs/msg/String', sent)}
    assert rows == [('/chatter', f'message {k}') for k in range(sent)]


@pytest.mark.ros
def test_failing_record_leaves_nothing(tmp_path, relloc_process):
    missing = relloc_process('record', tmp_path / 'no' / 'bag', '--topics', '/relative_pose',
                             '--quiet', name='record-missing-parent')
    assert missing.wait(timeout=30.0) != 0
    assert 'not a directory' in missing.output()
    assert 'Traceback' not in missing.output()

    existing = tmp_path / 'existing'
    existing.mkdir()
    (existing / 'mine.txt').write_text('keep me')
    refused = relloc_process('record', existing, '--topics', '/relative_pose', '--quiet',
                             name='record-existing')
    assert refused.wait(timeout=30.0) != 0
    assert 'exists already' in refused.output()
    assert 'Traceback' not in refused.output()
    assert sorted(p.name for p in existing.iterdir()) == ['mine.txt']

    unknown = relloc_process('record', tmp_path / 'bag', '--topics', '/nobody/publishes',
                             '--quiet', name='record-unknown-topic')
    assert unknown.wait(timeout=60.0) != 0
    assert 'cannot find the type of /nobody/publishes' in unknown.output()
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith('.log')) == [
        'existing']
