"""The ROS graph of the nodes is the contract's: topics, types, parameters.

The contract is docs/design.md, section 5. What ``ros2 topic list -t`` would show is read
from the graph by this client (``get_topic_names_and_types``), the direction of each topic from
the per-node queries, and the estimator's parameters through its rcl_interfaces parameter
services.
"""
from __future__ import annotations

import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, ListParameters
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
from relloc_ros.core.config import FIELD_DOCS
from relloc_ros.ros.params import TEAM_DOCS

#: Topics every rclpy node has.
STANDARD = {'/rosout': 'rcl_interfaces/msg/Log',
            '/parameter_events': 'rcl_interfaces/msg/ParameterEvent'}
ODOMETRY = 'nav_msgs/msg/Odometry'
INPUTS = {
    'range_bearing': {'/local/odom': ODOMETRY, '/target/odom': ODOMETRY,
                      '/range_bearing': 'geometry_msgs/msg/Vector3Stamped'},
    'position': {'/local/odom': ODOMETRY, '/target/odom': ODOMETRY,
                 '/relative_position': 'geometry_msgs/msg/PointStamped'},
}
ESTIMATE = {'/relative_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped',
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
#: The estimator's command topic (a pose reset, see relloc_ros.ros.estimator_node).
SET_POSE = {'/estimator_node/set_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped'}
SIM_OUTPUTS = {'/local/odom': ODOMETRY, '/target/odom': ODOMETRY,
               '/range_bearing': 'geometry_msgs/msg/Vector3Stamped',
               '/relative_position': 'geometry_msgs/msg/PointStamped',
               '/ground_truth/relative_pose': 'geometry_msgs/msg/PoseStamped'}


def _as_dict(names_and_types):
    """Map topic -> its single type (a topic with several types fails the test)."""
    out = {}
    for name, types in names_and_types:
        assert len(types) == 1, f'{name} has several types: {types}'
        out[name] = types[0]
    return out


def _graph(client, expected, timeout=15.0):
    """Spin until the graph holds every expected topic; return the whole topic -> type map."""
    def topics():
        found = _as_dict(client.node.get_topic_names_and_types())
        return found if expected.items() <= found.items() else None
    return client.spin_until(topics, timeout, f'topics {sorted(expected)}')


def _by_node(client, query, node_name, expected, timeout=15.0):
    """Poll a per-node graph query until it gives the expected map; return what it gave last.

    The per-node view comes from each node's announcements, which may arrive after the topics
    themselves and in steps.
    """
    seen = {}

    def ask():
        nonlocal seen
        try:
            seen = _as_dict(query(node_name, '/'))
        except NodeNameNonExistentError:  # until discovery catches up
            return False
        return seen == expected
    try:
        client.spin_until(ask, timeout, f'graph entries of {node_name}')
    except AssertionError:
        pass  # the caller's assert shows the difference
    return seen


@pytest.mark.ros
@pytest.mark.parametrize('model', ['range_bearing', 'position'])
def test_estimator_topics_and_types(model, ros_client, ros_process):
    ros_process('estimator_node', '-p', f'measurement_model:={model}')
    expected = {**INPUTS[model], **ESTIMATE, **SET_POSE}
    assert _graph(ros_client, expected) == {**expected, **STANDARD}

    node = ros_client.node
    publishes = {**ESTIMATE, **STANDARD}
    assert _by_node(ros_client, node.get_publisher_names_and_types_by_node, 'estimator_node',
                    publishes) == publishes
    subscribes = {**INPUTS[model], **SET_POSE}
    assert _by_node(ros_client, node.get_subscriber_names_and_types_by_node, 'estimator_node',
                    subscribes) == subscribes


@pytest.mark.ros
def test_sim_topics_and_types(ros_client, ros_process):
    ros_process('sim_node', '-p', 'duration:=60.0')
    assert _graph(ros_client, SIM_OUTPUTS) == {**SIM_OUTPUTS, **STANDARD}
    node = ros_client.node
    publishes = {**SIM_OUTPUTS, **STANDARD}
    assert _by_node(ros_client, node.get_publisher_names_and_types_by_node, 'sim_node',
                    publishes) == publishes
    assert _as_dict(node.get_subscriber_names_and_types_by_node('sim_node', '/')) == {}


@pytest.mark.ros
def test_estimator_parameters_are_declared_with_descriptions(ros_client, ros_process):
    ros_process('estimator_node')
    node = ros_client.node
    listing = ros_client.call(
        node.create_client(ListParameters, '/estimator_node/list_parameters'),
        ListParameters.Request())
    declared = set(listing.result.names)
    assert set(FIELD_DOCS) <= declared, f'not declared: {sorted(set(FIELD_DOCS) - declared)}'
    # (and the read-only QoS override parameters of each topic: test_ros_qos_overrides.py)
    extra = {n for n in declared - set(FIELD_DOCS) if not n.startswith('qos_overrides./')}
    # (and team mode's: robot_name, team, team_prefix)
    assert extra <= {'use_sim_time', 'start_type_description_service', *TEAM_DOCS}, \
        f'extra: {extra}'

    names = sorted(FIELD_DOCS)
    described = ros_client.call(
        node.create_client(DescribeParameters, '/estimator_node/describe_parameters'),
        DescribeParameters.Request(names=names))
    descriptors = {d.name: d for d in described.descriptors}
    assert sorted(descriptors) == names
    for name in names:
        d = descriptors[name]
        assert d.description, f'{name} has no description'
        assert d.description == FIELD_DOCS[name].description, name
        assert d.read_only, f'{name} should be read-only (read once at start)'
    frequency = descriptors['frequency']
    assert frequency.type == ParameterType.PARAMETER_DOUBLE
    assert len(frequency.floating_point_range) == 1
    low, high = FIELD_DOCS['frequency'].bounds
    assert frequency.floating_point_range[0].from_value == pytest.approx(low)
    assert frequency.floating_point_range[0].to_value == pytest.approx(high)
    assert descriptors['filter'].type == ParameterType.PARAMETER_STRING
    assert "'iekf'" in descriptors['filter'].additional_constraints
    assert descriptors['process_noise'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert descriptors['queue_limit'].type == ParameterType.PARAMETER_INTEGER
    assert descriptors['queue_limit'].integer_range[0].from_value == 1
