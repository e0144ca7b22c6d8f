"""use_sim_time: the estimator's timer runs on /clock, published here at twice the wall rate.

Its estimates are stamped with the published clock, never ahead of it; when the clock stops,
so do the estimates; when it moves again, they resume. And sim_node as the clock
(``clock_speed``): /clock held at ``clock_start`` until the run starts, then one odometry period
per step, every message published stamped at a time the clock reaches.
"""
from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.dataio import conversions
from rosgraph_msgs.msg import Clock
import yaml

SIM = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['sim_time']
TARGET = (1.0, 2.0, 0.3)


class SimClock:
    """Publishes /clock (and the estimator's inputs at the clock's time) from a wall timer."""

    def __init__(self, client, feed):
        """Create the /clock publisher and the timer, clock held at the start time."""
        self.client = client
        self.feed = feed
        self.pub = client.node.create_publisher(
            Clock, '/clock', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.now_ns = int(SIM['start'] * 1e9)
        self.step_ns = int(SIM['clock_period'] * SIM['speed'] * 1e9)
        self.running = False
        self.ticks = 0
        self.timer = client.node.create_timer(SIM['clock_period'], self._tick)

    def _tick(self):
        if self.running:
            self.now_ns += self.step_ns
            self.ticks += 1
            if self.ticks % SIM['input_every'] == 0:
                self.feed.publish(self.now_ns, TARGET)
        self.pub.publish(Clock(clock=conversions.ns_to_stamp(self.now_ns)))


def connect(ros_client, feed, clock, on_estimate):
    """Subscribe to relative_pose and wait until inputs, /clock and the output are matched."""
    sub = ros_client.node.create_subscription(
        PoseWithCovarianceStamped, 'relative_pose', on_estimate,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    feed.wait_matched()
    ros_client.spin_until(lambda: clock.pub.get_subscription_count() > 0, 15.0,
                          "the estimator's /clock subscription")
    ros_client.spin_until(lambda: sub.get_publisher_count() > 0, 15.0, 'relative_pose')
    return sub


@pytest.mark.ros
def test_estimates_follow_the_published_clock(ros_client, ros_process, estimator_inputs):
    ros_process('estimator_node', '-p', 'use_sim_time:=true', '-p', 'measurement_model:=position')
    feed = estimator_inputs()
    clock = SimClock(ros_client, feed)
    arrivals = []  # (estimate stamp, latest published clock when it arrived), ns
    connect(ros_client, feed, clock, lambda m: arrivals.append(
        (conversions.stamp_to_ns(m.header.stamp), clock.now_ns)))

    # Running: estimates stamped with the clock, at most a timer period and delivery behind.
    # Measured once the first estimate is here: until the estimator's /clock subscription has
    # matched this publisher (the client sees only its own end), /clock reaches it late, all
    # at once, and its first ticks run on that old time (0.5 s behind, seen in CI and here).
    clock.running = True
    ros_client.spin_until(lambda: arrivals, 10.0, 'a first estimate')
    ros_client.spin_for(SIM['drain'])
    start_ns = int(SIM['start'] * 1e9)
    assert all(stamp > start_ns for stamp, _ in arrivals)
    arrivals.clear()
    ros_client.spin_for(SIM['run'])
    lags = np.array([(clk - stamp) * 1e-9 for stamp, clk in arrivals])
    print(f'{len(arrivals)} estimates while running, lag behind /clock: 90th percentile '
          f'{np.percentile(lags, 90):.3f} s, at most {lags.max():.3f} s (sim)')
    assert all((stamp - start_ns) % clock.step_ns == 0 for stamp, _ in arrivals), \
        'estimates stamped at times /clock never published'
    assert lags.min() >= 0.0, 'an estimate is stamped ahead of the published clock'
    assert np.percentile(lags, 90) <= SIM['typical_lag']
    assert lags.max() <= SIM['max_lag']
    # At 50 Hz of sim time the estimator ticks speed * 50 times per wall second.
    assert len(arrivals) > 0.5 * 50 * SIM['speed'] * SIM['run']

    # Paused: /clock keeps coming, at the same time; no tick, so no estimate.
    clock.running = False
    held_ns = clock.now_ns
    ros_client.spin_for(SIM['drain'])
    before = len(arrivals)
    ros_client.spin_for(SIM['pause'])
    assert len(arrivals) == before, f'{len(arrivals) - before} estimates with the clock held'
    assert all(stamp <= held_ns for stamp, _ in arrivals)

    # Resumed: estimates again, stamped after the pause.
    clock.running = True
    ros_client.spin_until(lambda: len(arrivals) > before + 10, 10.0, 'estimates after the pause')
    assert all(stamp > held_ns for stamp, _ in arrivals[before:])
    ros_client.node.destroy_timer(clock.timer)


@pytest.mark.ros
def test_a_forward_clock_jump_resets_and_the_estimate_returns(
        ros_client, ros_process, estimator_inputs):
    """Beyond max_time_jump the node restarts from the next sighting instead of extrapolating."""
    node = ros_process('estimator_node', '-p', 'use_sim_time:=true',
                       '-p', 'measurement_model:=position', '-p', 'max_time_jump:=2.0')
    feed = estimator_inputs()
    clock = SimClock(ros_client, feed)
    stamps = []
    connect(ros_client, feed, clock, lambda m: stamps.append(
        (conversions.stamp_to_ns(m.header.stamp), conversions.pose_from_msg(m)[1])))
    clock.running = True
    ros_client.spin_until(lambda: len(stamps) > 20, 20.0, 'estimates before the jump')
    jump_ns = 30_000_000_000
    clock.now_ns += jump_ns
    before = clock.now_ns
    ros_client.spin_until(lambda: any(s >= before for s, _ in stamps), 20.0,
                          'estimates after the jump')
    ros_client.spin_until(lambda: 'clock jumped forward' in node.output(), 10.0,
                          'the reset message')
    after = [x for s, x in stamps if s >= before]
    assert after, 'no estimate after the jump'
    np.testing.assert_allclose(after[-1][:3], TARGET, atol=0.1)


@pytest.mark.ros
def test_sim_node_as_the_clock(ros_client, ros_process):
    clock = ros_client.collect(Clock, '/clock')
    odometry = ros_client.collect(Odometry, 'local/odom')
    duration, rate = 2.0, 50.0
    start_ns, step_ns = 1000 * 10 ** 9, int(1e9 / rate)
    sim = ros_process('sim_node', '-p', f'duration:={duration}', '-p', f'odom_rate:={rate}',
                      '-p', 'clock_speed:=4.0', '-p', 'wait_for_subscribers:=1')
    ros_client.spin_until(lambda: sim.returncode is not None, 30.0, 'the end of the run')
    assert sim.returncode == 0 and 'Traceback' not in sim.output()
    ros_client.spin_for(0.2)
    times = np.array([conversions.stamp_to_ns(m.clock) for m in clock], dtype=np.int64)
    stamps = np.array([conversions.stamp_to_ns(m.header.stamp) for m in odometry])
    assert times[0] == start_ns, 'the clock does not start at clock_start'
    assert set(np.diff(times).tolist()) <= {0, step_ns}, 'the clock moves by other steps'
    assert times[-1] == start_ns + int(duration * 1e9)
    np.testing.assert_array_equal(stamps, start_ns + step_ns * np.arange(stamps.size))
    assert stamps.size == int(duration * rate) + 1, 'odometry lost or missing'
