"""sim_node in team mode over DDS, heard by a client in another process.

Three robots: every team topic is on the graph with its type; each robot's odometry arrives
sample by sample at the configured rate (every stamp of the run, one period apart); every
sighting the simulator made arrives on its pair's topic, its range within a few sigma of the
true range at its stamp, from the ground truth the node publishes for the same pair, and none
beyond max_range or outside the field of view. With team_prefix every topic is under it, and
no other.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
from relloc_ros.dataio import conversions
from relloc_ros.sim.team_plan import odometry_variance, team_topics, TeamKind
import sim_replica

ROBOTS = 3
PARAMS = sim_replica.sim_parameters(
    mode='team', team_size=ROBOTS, duration=3.0, odom_rate=50.0, sighting_rate=10.0,
    field_of_view=math.pi, max_range=5.0, miss_probability=0.2, seed=4,
    wait_for_subscribers=1)
TYPES = {TeamKind.ODOM: (Odometry, 'nav_msgs/msg/Odometry'),
         TeamKind.SIGHTING: (Vector3Stamped, 'geometry_msgs/msg/Vector3Stamped'),
         TeamKind.TRUTH: (PoseStamped, 'geometry_msgs/msg/PoseStamped')}
#: Sigmas of noise a sighting may stray from the truth.
SIGMAS = 5.0
#: Seconds for the whole run to arrive: start-up, discovery, 3 s of run.
RUN_TIMEOUT_S = 25.0


def _stamp(msg) -> int:
    return conversions.stamp_to_ns(msg.header.stamp)


@pytest.mark.ros
def test_team_topics_rates_and_sightings_against_the_truth(ros_client, ros_process):
    team = sim_replica.team_replica(PARAMS)
    topics = team_topics(ROBOTS)
    # truth first: its subscriptions are announced (and matched) before the gated inputs'
    order = sorted(range(len(topics)), key=lambda k: topics[k].kind != TeamKind.TRUTH)
    received = {k: ros_client.collect(TYPES[topics[k].kind][0], topics[k].name) for k in order}
    sim = ros_process('sim_node', *sim_replica.ros_args(PARAMS))
    # every topic on the graph, from sim_node, with its type
    expected = {t.name: [TYPES[t.kind][1]] for t in topics}

    def published():
        try:
            found = dict(ros_client.node.get_publisher_names_and_types_by_node('sim_node', '/'))
        except NodeNameNonExistentError:  # until discovery catches up
            return False
        return all(found.get(name) == types for name, types in expected.items())
    ros_client.spin_until(published, RUN_TIMEOUT_S, 'the team topics of sim_node')

    steps = team.stamps_ns.size
    assert steps == int(PARAMS['duration'] * PARAMS['odom_rate']) + 1
    odom = [k for k, t in enumerate(topics) if t.kind == TeamKind.ODOM]
    sightings_of = {k: int(np.sum((team.observer == t.robot) & (team.target == t.other)))
                    for k, t in enumerate(topics) if t.kind == TeamKind.SIGHTING}
    assert sum(sightings_of.values()) == team.z.shape[0] > 10  # the run has sightings

    def arrived():
        return (all(len(received[k]) >= steps for k in odom)
                and all(len(received[k]) >= n for k, n in sightings_of.items()))
    ros_client.spin_until(arrived, RUN_TIMEOUT_S, 'every odometry sample and sighting')
    assert sim.wait(timeout=RUN_TIMEOUT_S) == 0, sim.report()
    ros_client.spin_for(0.2)  # anything left in the queues (there must be nothing more)

    # odometry: every sample of the run once, one period apart, framed by the contract
    period_ns = round(1e9 / PARAMS['odom_rate'])
    variance = odometry_variance(team.config)
    for k in odom:
        msgs, name = received[k], topics[k].frame_id.split('/')[0]
        assert len(msgs) == steps, topics[k].name
        stamps = np.array([_stamp(m) for m in msgs])
        assert np.all(np.abs(np.diff(stamps) - period_ns) <= 1), topics[k].name
        assert {(m.header.frame_id, m.child_frame_id) for m in msgs} == \
            {(f'{name}/odom', f'{name}/base_link')}
        _, twist, var = conversions.odometry_twist(msgs[0])
        np.testing.assert_allclose(twist, team.odometry[topics[k].robot, 0])
        np.testing.assert_allclose(var, variance)

    # sightings: all of them, each against the truth of its pair at its stamp
    truth_of = {(t.robot, t.other): {_stamp(m): m for m in received[k]}
                for k, t in enumerate(topics) if t.kind == TeamKind.TRUTH}
    sd_range, sd_azimuth, _ = np.sqrt(team.config.range_bearing_noise)
    half_fov = 0.5 * PARAMS['field_of_view']
    checked = 0
    for k, n in sightings_of.items():
        topic = topics[k]
        assert len(received[k]) == n, topic.name
        for msg in received[k]:
            assert msg.header.frame_id == topic.frame_id
            _, z, _ = conversions.range_bearing(msg)
            truth = truth_of[(topic.robot, topic.other)][_stamp(msg)]
            assert truth.header.frame_id == topic.frame_id
            p = truth.pose.position
            true_range = math.sqrt(p.x ** 2 + p.y ** 2 + p.z ** 2)
            true_azimuth = math.atan2(p.y, p.x)
            assert abs(z[0] - true_range) <= SIGMAS * sd_range, (topic.name, z, true_range)
            # the sim saw it: in range and in view, truly and as measured (up to the noise)
            assert true_range <= PARAMS['max_range'] and abs(true_azimuth) <= half_fov
            assert z[0] <= PARAMS['max_range'] + SIGMAS * sd_range
            assert abs(z[1]) <= half_fov + SIGMAS * sd_azimuth
            checked += 1
    assert checked == team.z.shape[0]
    # truth: on the odometry grid, each stamp at most once
    grid = {_stamp(m) for m in received[odom[0]]}
    for k, t in enumerate(topics):
        if t.kind == TeamKind.TRUTH:
            stamps = [_stamp(m) for m in received[k]]
            assert set(stamps) <= grid and len(set(stamps)) == len(stamps), t.name


@pytest.mark.ros
def test_a_prefix_puts_every_team_topic_under_it(ros_client, ros_process):
    params = sim_replica.sim_parameters(mode='team', team_size=2, team_prefix='fleet/a',
                                        duration=1.0, on_end='hold', wait_for_subscribers=1)
    topics = team_topics(2, 'fleet/a')
    # the run starts once every odometry and sighting topic has a subscriber: these
    inputs = {t.name: ros_client.collect(TYPES[t.kind][0], t.name) for t in topics
              if t.kind != TeamKind.TRUTH}
    sim = ros_process('sim_node', *sim_replica.ros_args(params))
    expected = {t.name: [TYPES[t.kind][1]] for t in topics}
    assert sorted(expected) == [
        '/fleet/a/ground_truth/robot1/robot2', '/fleet/a/ground_truth/robot2/robot1',
        '/fleet/a/robot1/odom', '/fleet/a/robot1/sightings/robot2', '/fleet/a/robot2/odom',
        '/fleet/a/robot2/sightings/robot1']
    expected.update({'/rosout': ['rcl_interfaces/msg/Log'],
                     '/parameter_events': ['rcl_interfaces/msg/ParameterEvent']})
    seen: dict[str, list[str]] = {}

    def published():
        nonlocal seen
        try:
            seen = dict(ros_client.node.get_publisher_names_and_types_by_node('sim_node', '/'))
        except NodeNameNonExistentError:  # until discovery catches up
            return False
        return seen == expected
    try:
        ros_client.spin_until(published, RUN_TIMEOUT_S, 'the prefixed topics of sim_node')
    except AssertionError:
        pass  # the assert below shows the difference
    assert seen == expected, sim.report()
    odom = inputs['/fleet/a/robot2/odom']
    ros_client.spin_until(lambda: len(odom) >= 101, RUN_TIMEOUT_S, 'the run of robot2/odom')
    assert {(m.header.frame_id, m.child_frame_id) for m in odom} == \
        {('robot2/odom', 'robot2/base_link')}
