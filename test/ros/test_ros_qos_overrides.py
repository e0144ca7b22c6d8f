"""QoS overrides by parameter (rclpy's ``qos_overrides.<topic>...``) on both nodes, over DDS.

The estimator runs in /robot1 with one input remapped; its overrides name the resolved topics.
Reliability and durability are seen from the client in the discovery data
(get_*_info_by_topic); the history depth is not announced over DDS, so it is read from the
node's override parameter, which rclpy applied to the subscription.
"""
from __future__ import annotations

import textwrap

from parameter_client import get_parameters
import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy


def endpoint_qos(client, topic, kind):
    """Wait for the endpoints of one kind on a topic; return their QoS profiles."""
    info = (client.node.get_subscriptions_info_by_topic if kind == 'subscription'
            else client.node.get_publishers_info_by_topic)
    found = client.spin_until(lambda: info(topic), 15.0, f'a {kind} on {topic}')
    return [e.qos_profile for e in found]


@pytest.mark.ros
def test_estimator_overrides_by_params_file_and_command_line(ros_client, ros_process, tmp_path):
    params = tmp_path / 'qos.yaml'
    params.write_text(textwrap.dedent("""\
        /**:
          ros__parameters:
            qos_overrides:
              /robot1/local/odom:
                subscription:
                  reliability: reliable
                  depth: 500
        """))
    proc = ros_process('estimator_node', '-r', '__ns:=/robot1',
                       '-r', 'target/odom:=target_twist', '--params-file', str(params),
                       '-p', 'qos_overrides./robot1/target_twist.subscription.reliability:='
                       'reliable',
                       '-p', 'qos_overrides./robot1/relative_pose.publisher.durability:='
                       'transient_local')
    for topic in ('/robot1/local/odom', '/robot1/target_twist'):
        (qos,) = endpoint_qos(ros_client, topic, 'subscription')
        assert qos.reliability == ReliabilityPolicy.RELIABLE, (topic, proc.report())
    (qos,) = endpoint_qos(ros_client, '/robot1/range_bearing', 'subscription')
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT  # the default stays
    (qos,) = endpoint_qos(ros_client, '/robot1/relative_pose', 'publisher')
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    (qos,) = endpoint_qos(ros_client, '/diagnostics', 'publisher')
    assert qos.durability == DurabilityPolicy.VOLATILE
    prefix = 'qos_overrides./robot1/'
    assert get_parameters(ros_client, '/robot1/estimator_node', [
        f'{prefix}local/odom.subscription.depth', f'{prefix}target_twist.subscription.depth',
        f'{prefix}local/odom.subscription.history']) == {
        f'{prefix}local/odom.subscription.depth': ('integer', 500),
        f'{prefix}target_twist.subscription.depth': ('integer', 100),  # INPUT_QOS
        f'{prefix}local/odom.subscription.history': ('string', 'keep_last')}


@pytest.mark.ros
def test_sim_publisher_override(ros_client, ros_process):
    proc = ros_process('sim_node', '-p', 'on_end:=hold', '-p', 'duration:=1.0',
                       '-p', 'qos_overrides./local/odom.publisher.reliability:=best_effort')
    (qos,) = endpoint_qos(ros_client, '/local/odom', 'publisher')
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT, proc.report()
    (qos,) = endpoint_qos(ros_client, '/target/odom', 'publisher')
    assert qos.reliability == ReliabilityPolicy.RELIABLE
