"""estimator_node with filter iekf_scheduled over DDS: on the table, accurate, strict on tables.

A table that does not match its parameters stops the node.
sim_node publishes the permanent scenario (position sightings at 20 Hz); the estimator starts
on the full IEKF, switches to the table written by relloc gains' builder, and /diagnostics says
so. Its error over the second half must meet the IEKF's end-to-end tolerance.
"""
from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics
from relloc_ros.filters import scheduled
import yaml

TOLERANCE = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())[
    'end_to_end']['cases']['iekf-position']
DURATION_S = 12.0
PARAMS = ['-p', 'filter:=iekf_scheduled', '-p', 'measurement_model:=position',
          '-p', 'process_noise_mode:=fixed']


@pytest.fixture(scope='module')
def table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp('gains') / 'gains.json'
    cfg = EstimatorConfig(filter='iekf_scheduled', measurement_model='position',
                          process_noise_mode='fixed')
    scheduled.build(cfg, {'vx': (0.25, 0.5, 0.75), 'vy': (-0.1, 0.0, 0.1),
                          'w': (0.25, 0.5, 0.75), 'period': (0.04, 0.05, 0.1)}).write(path)
    return path


def _stack(messages: list) -> tuple[np.ndarray, np.ndarray]:
    pairs = [conversions.pose_from_msg(m) for m in messages]
    return (np.array([t for t, _ in pairs], dtype=np.int64),
            np.array([x for _, x in pairs], dtype=np.float64).reshape(-1, 4))


@pytest.mark.ros
def test_the_node_switches_to_the_table_and_stays_accurate(table, ros_client, ros_process):
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    truth = ros_client.collect(PoseStamped, 'ground_truth/relative_pose')
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    ros_client.collect(Odometry, 'local/odom', qos_profile_sensor_data)
    estimator = ros_process('estimator_node', *PARAMS, '-p', f'gain_table:={table}')
    sim = ros_process('sim_node', '-p', f'duration:={DURATION_S}', '-p',
                      'wait_for_subscribers:=2')
    ros_client.spin_until(lambda: sim.returncode is not None, DURATION_S + 30.0,
                          'the end of the simulated run')
    ros_client.spin_for(1.2)  # one more diagnostics period
    assert sim.returncode == 0
    assert estimator.stop() == 0
    assert 'Traceback' not in estimator.output() + sim.output()
    observer = [kv.value for array in diagnostics for status in array.status
                if status.name.startswith('estimator_node') for kv in status.values
                if kv.key == 'observer']
    assert observer, 'no observer key in /diagnostics'
    assert observer[0].startswith(('not started', 'full IEKF')), observer
    assert observer[-1].startswith('scheduled gains'), observer
    periods = [kv.value for array in diagnostics for status in array.status
               for kv in status.values if kv.key == 'sighting period']
    assert periods[-1].startswith('0.05'), periods
    est_ns, est_x = _stack(estimates)
    truth_ns, truth_x = _stack(truth)
    expected = metrics.interpolate_truth(est_ns, truth_ns, truth_x)
    middle = truth_ns[0] + (truth_ns[-1] - truth_ns[0]) // 2
    half = np.isfinite(expected[:, 0]) & (est_ns >= middle)
    assert half.sum() > 100
    errors = metrics.state_errors(expected[half], est_x[half])
    assert metrics.position_rmse(errors) < TOLERANCE['position_rmse']
    assert metrics.heading_rmse(errors) < TOLERANCE['heading_rmse']


@pytest.mark.ros
def test_a_table_for_other_noise_stops_the_node_with_the_mismatch(table, ros_process):
    proc = ros_process('estimator_node', *PARAMS, '-p', f'gain_table:={table}',
                       '-p', 'process_noise:=[0.01,1.0e-5,1.0e-5,0.02]')
    assert proc.wait(timeout=20.0) == 1
    output = proc.output()
    assert 'Traceback' not in output
    message = [line for line in output.splitlines() if line.startswith('estimator_node: ')]
    assert len(message) == 1, output
    assert 'gain_table' in message[0] and 'process_noise' in message[0], message[0]
