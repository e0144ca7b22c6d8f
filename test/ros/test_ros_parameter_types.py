"""An integer for a double parameter is taken as that double, by both nodes, however given.

Each node is started with integers where doubles are declared (a scalar, an array of integers,
an array mixing integers and doubles, which rcl alone refuses) on the command line (``-p``) or
in a params file; its parameters are then read back over DDS: typed double, converted, with the
descriptor's range and read_only kept. The refusals that stay are in test_ros_bad_parameters.py.
"""
from __future__ import annotations

import textwrap

from parameter_client import describe_parameters, get_parameters
import pytest
from rcl_interfaces.msg import ParameterType

ESTIMATOR_EXPECTED = {
    'frequency': ('double', 40.0),
    'process_noise': ('double array', [1.0, 1.0, 1.0, 1.0]),
    'initial_state': ('double array', [1.0, 0.5, 0.0, 0.0]),
    'gate_threshold': ('double', 16.0),
    'queue_limit': ('integer', 500),
}
SIM_EXPECTED = {
    'duration': ('double', 5.0),
    'odom_rate': ('double', 50.0),
    'initial_state': ('double array', [2.0, 0.0, 1.0, 0.0]),
    'seed': ('integer', 3),
}


def check_estimator(ros_client, proc):
    assert get_parameters(ros_client, '/estimator_node', list(ESTIMATOR_EXPECTED)) == \
        ESTIMATOR_EXPECTED, proc.report()
    # The typed declaration, its range and read_only are those of a double given as a double.
    (frequency,) = describe_parameters(ros_client, '/estimator_node', ['frequency']).values()
    assert frequency.type == ParameterType.PARAMETER_DOUBLE
    assert frequency.read_only
    assert [(r.from_value, r.to_value) for r in frequency.floating_point_range] == [(0.1, 1000.0)]


def check_sim(ros_client, proc):
    assert get_parameters(ros_client, '/sim_node', list(SIM_EXPECTED)) == SIM_EXPECTED, \
        proc.report()
    assert 'simulating permanent for 5 s (seed 3)' in proc.output()


@pytest.mark.ros
def test_integers_for_doubles_on_the_command_line(ros_client, ros_process):
    estimator = ros_process('estimator_node', '-p', 'frequency:=40',
                            '-p', 'process_noise:=[1, 1, 1, 1]',
                            '-p', 'initial_state:=[1, 0.5, 0, 0]',
                            '-p', 'gate_threshold:=16', '-p', 'queue_limit:=500')
    sim = ros_process('sim_node', '-p', 'duration:=5', '-p', 'odom_rate:=50',
                      '-p', 'initial_state:=[2, 0, 1, 0]', '-p', 'seed:=3',
                      '-p', 'on_end:=hold')
    check_estimator(ros_client, estimator)
    check_sim(ros_client, sim)


@pytest.mark.ros
def test_integers_for_doubles_in_a_params_file(ros_client, ros_process, tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text(textwrap.dedent("""\
        estimator_node:
          ros__parameters:
            frequency: 40
            process_noise: [1, 1, 1, 1]
            initial_state:
              - 1
              - 0.5
              - 0
              - 0
            gate_threshold: 16
            queue_limit: 500
        sim_node:
          ros__parameters:
            duration: 5
            odom_rate: 50
            initial_state: [2, 0, 1.0, 0]
            seed: 3
            on_end: hold
        """))
    estimator = ros_process('estimator_node', '--params-file', str(params))
    sim = ros_process('sim_node', '--params-file', str(params))
    check_estimator(ros_client, estimator)
    check_sim(ros_client, sim)
