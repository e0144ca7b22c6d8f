"""Namespaces and remapping: each estimator reads and writes only its own, relative, topics.

Two estimators run at once in /robot1 and /robot2; this client feeds each a target sighted at
a very different position. Each /robotN/relative_pose must hold only its own target.
"""
from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
from relloc_ros.dataio import conversions
import yaml

FED = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['fed']
TARGETS = {'/robot1': (3.0, 1.0, 0.5), '/robot2': (-2.0, -4.0, 1.5)}


def _position(msg):
    return conversions.pose_from_msg(msg)[1][:3]


def _near(messages, target):
    return bool(messages) and np.linalg.norm(_position(messages[-1]) - target) < \
        FED['position_tolerance']


@pytest.mark.ros
def test_two_namespaced_estimators_do_not_cross_talk(ros_client, ros_process, estimator_inputs):
    feeds, outputs = {}, {}
    for ns in TARGETS:
        ros_process('estimator_node', '-r', f'__ns:={ns}', '-p', 'measurement_model:=position',
                    name=f'estimator{ns.replace("/", "_")}')
        feeds[ns] = estimator_inputs(namespace=ns)
        outputs[ns] = ros_client.collect(PoseWithCovarianceStamped, f'{ns}/relative_pose')
    for ns in TARGETS:
        feeds[ns].wait_matched()
        ros_client.wait_publisher(outputs[ns])

    def tick():
        stamp = ros_client.now_ns()
        for ns, target in TARGETS.items():
            feeds[ns].publish(stamp, target)

    timer = ros_client.node.create_timer(1.0 / FED['rate'], tick)
    ros_client.spin_until(lambda: all(_near(outputs[ns], np.array(TARGETS[ns]))
                                      for ns in TARGETS), FED['timeout'],
                          'both estimates at their own targets')
    ros_client.node.destroy_timer(timer)

    for ns, target in TARGETS.items():
        errors = [np.linalg.norm(_position(m) - target) for m in outputs[ns]]
        # The first estimate already sits at the first sighting: none wanders to the other.
        assert max(errors) < 10 * FED['position_tolerance'], (ns, max(errors))
    # Node names come from each node's own announcements, which may trail its topics.
    ros_client.spin_until(
        lambda: {('estimator_node', '/robot1'), ('estimator_node', '/robot2')}
        <= set(ros_client.node.get_node_names_and_namespaces()), 10.0,
        'nodes /robot1/estimator_node and /robot2/estimator_node')
    topics = {name for name, _ in ros_client.node.get_topic_names_and_types()}
    assert {'/robot1/relative_pose', '/robot2/relative_pose', '/robot1/local/odom',
            '/robot2/relative_position'} <= topics
    assert not {'/relative_pose', '/local/odom', '/relative_position'} & topics


@pytest.mark.ros
def test_topic_remap(ros_client, ros_process, estimator_inputs):
    ros_process('estimator_node', '-r', 'relative_pose:=my_pose',
                '-p', 'measurement_model:=position')
    feed = estimator_inputs()
    output = ros_client.collect(PoseWithCovarianceStamped, 'my_pose')
    feed.wait_matched()
    ros_client.wait_publisher(output)
    target = np.array([1.5, -0.5, 0.2])
    timer = ros_client.node.create_timer(1.0 / FED['rate'],
                                         lambda: feed.publish(ros_client.now_ns(), target))
    ros_client.spin_until(lambda: _near(output, target), FED['timeout'], 'an estimate on /my_pose')
    ros_client.node.destroy_timer(timer)
    publishes = ros_client.spin_until(lambda: _publications(ros_client, 'estimator_node'), 10.0,
                                      "estimator_node's publications")
    assert '/my_pose' in publishes and '/relative_pose' not in publishes


def _publications(client, node_name):
    """Topics the node publishes, once its announcement lists /my_pose (else None)."""
    try:
        topics = dict(client.node.get_publisher_names_and_types_by_node(node_name, '/'))
    except NodeNameNonExistentError:  # the node's announcement may trail its topics
        return None
    return topics if '/my_pose' in topics else None
