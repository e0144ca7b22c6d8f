"""A bad parameter stops estimator_node at once: exit code 1, a message naming it, no traceback.

An integer for a double is not bad (test_ros_parameter_types.py); a string or a bool for a
double, a double for an integer, and a value out of range still are.
"""
from __future__ import annotations

import pytest

#: Seconds the node gets to start, reject the parameter and exit.
EXIT_TIMEOUT_S = 20.0

BAD = [
    # (parameter override, fragments the message must contain)
    ('filter:=ukf', ['filter', "'ukf'", "'iekf', 'ekf'"]),
    ('measurement_model:=lidar', ['measurement_model', "'range_bearing', 'position'"]),
    ('process_noise:=[1.0,2.0]', ['process_noise', 'expected 4 values']),
    ('frequency:=-5.0', ['frequency', '0.1', '1000']),
    ('frequency:=5000', ['frequency', '0.1', '1000']),
    ('frequency:=fast', ["parameter 'frequency'", 'expected a double']),
    ('frequency:=true', ["parameter 'frequency'", 'expected a double']),
    ('sighting_delay:=2.5', ["parameter 'sighting_delay'", '-2 to 2']),
    ('sighting_delay:=late', ["parameter 'sighting_delay'", 'expected a double']),
    ('initial_state:=[1, true, 0, 0]', ['cannot read the ROS arguments', 'same type']),
    ('initial_state:=[a, b, c, d]', ["parameter 'initial_state'", 'expected a double array']),
    ('queue_limit:=5.0', ["parameter 'queue_limit'", 'expected a integer']),
    ('qos_overrides./local/odom.subscription.reliability:=sometimes',
     ["qos_overrides of '/local/odom'", 'sometimes']),
    ('qos_overrides./local/odom.subscription.depth:=-1', ["qos_overrides of '/local/odom'",
                                                          'negative']),
    ('initial_covariance:=[1.0,1.0,1.0,0.0]', ['initial_covariance', '> 0']),
]


@pytest.mark.ros
@pytest.mark.parametrize(('override', 'fragments'), BAD, ids=[b[0] for b in BAD])
def test_bad_parameter_exits_with_a_message(override, fragments, ros_process):
    proc = ros_process('estimator_node', '-p', override)
    assert proc.wait(timeout=EXIT_TIMEOUT_S) == 1
    output = proc.output()
    assert 'Traceback' not in output
    message = [line for line in output.splitlines() if line.startswith('estimator_node: ')]
    assert len(message) == 1, output
    for fragment in fragments:
        assert fragment in message[0], f'{fragment!r} missing from {message[0]!r}'


BAD_SIM = [
    # (parameter overrides, fragments the message must contain)
    (['on_end:=loop'], ["sim_node: parameter 'on_end'", "'stop', 'hold'"]),
    (['duration:=long'], ["sim_node: parameter 'duration'", 'expected a double']),
    (['seed:=1.0'], ["sim_node: parameter 'seed'", 'expected a integer']),
    (['clock_speed:=5.0', 'use_sim_time:=true'],
     ["sim_node: parameter 'clock_speed'", 'use_sim_time must then be false']),
    # team mode (the first override names the case)
    (['mode:=swarm'], ["sim_node: parameter 'mode'", "'pair', 'team'"]),
    (['team_size:=1', 'mode:=team'], ["sim_node: parameter 'team_size'", 'Min: 2, Max: 64']),
    (['team_size:=3.0', 'mode:=team'], ["sim_node: parameter 'team_size'",
                                        'expected a integer']),
    (['miss_probability:=1.0', 'mode:=team'], ["sim_node: parameter 'miss_probability'",
                                               'in [0, 1)']),
    (['sighting_rate:=7.0', 'mode:=team'],
     ["sim_node: parameter 'sighting_rate' (7) must divide 'odom_rate' (100)"]),
    (['field_of_view:=7.0', 'mode:=team'], ["sim_node: parameter 'field_of_view'",
                                            'at most 2 pi']),
    (['max_range:=0.0', 'mode:=team'], ["sim_node: parameter 'max_range'", 'positive']),
    (["team_prefix:='a b'", 'mode:=team'], ["sim_node: parameter 'team_prefix'",
                                            'not a topic namespace']),
    (['publish_robots:=[robot2, robot9]', 'mode:=team', 'team_size:=3'],
     ["sim_node: parameter 'publish_robots'", "names ['robot9'], not in the team"]),
    (['publish_robots:=[robot2, robot2]', 'mode:=team'],
     ["sim_node: parameter 'publish_robots'", 'names a robot twice']),
    (['publish_robots:=[robot1]'], ["sim_node: parameter 'publish_robots'", 'team mode only']),
    (['publish_robots:=3', 'mode:=team'], ["sim_node: parameter 'publish_robots'",
                                           'expected a string array']),
    (['start_time:=100.0', 'clock_speed:=2.0'], ["sim_node: parameter 'start_time'",
                                                 'needs clock_speed 0']),
]


@pytest.mark.ros
@pytest.mark.parametrize(('overrides', 'fragments'), BAD_SIM, ids=[b[0][0] for b in BAD_SIM])
def test_bad_sim_parameter_exits_with_a_message(overrides, fragments, ros_process):
    proc = ros_process('sim_node', *[a for o in overrides for a in ('-p', o)])
    assert proc.wait(timeout=EXIT_TIMEOUT_S) == 1
    output = proc.output()
    assert 'Traceback' not in output
    for fragment in fragments:
        assert fragment in output, f'{fragment!r} missing from {output!r}'
