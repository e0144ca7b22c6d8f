"""sim_node -> estimator_node -> test client, over DDS: the estimate converges to the truth.

For each filter (iekf, ekf) and measurement model (range_bearing, position) a simulated run is
published by sim_node, estimated by estimator_node, and compared by this client with the
simulator's ground truth, stamp by stamp (:func:`relloc_ros.eval.metrics.interpolate_truth`).
Tolerances and the run length are in tolerances.yaml beside this file.
"""
from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics
import yaml

TOLERANCES = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())
RUN = TOLERANCES['end_to_end']
#: Wall seconds allowed beyond the run's duration for start-up and shut-down.
SLACK_S = 30.0


def stack(messages: list) -> tuple[np.ndarray, np.ndarray]:
    """Return (stamps ns (N,), states (N, 4)) of pose messages."""
    pairs = [conversions.pose_from_msg(m) for m in messages]
    stamps = np.array([t for t, _ in pairs], dtype=np.int64)
    states = np.array([x for _, x in pairs], dtype=np.float64).reshape(-1, 4)
    return stamps, states


def check_estimates(estimates: list) -> None:
    """Every estimate: frame base_link, finite, covariance SPD; stamps strictly increasing."""
    stamps, states = stack(estimates)
    assert all(m.header.frame_id == 'base_link' for m in estimates)
    assert np.all(np.isfinite(states))
    assert np.all(np.diff(stamps) > 0), 'estimate stamps are not strictly increasing'
    for m in estimates:
        cov = conversions.covariance_from_msg(m)
        assert np.all(np.isfinite(cov))
        np.testing.assert_allclose(cov, cov.T, rtol=1e-9, atol=1e-15)
        assert np.linalg.eigvalsh(cov).min() > 0.0, f'covariance not positive definite: {cov}'


def run_case(case: str, ros_client, ros_process, label: str = '') -> tuple[float, float, int]:
    """Run one case: sim_node -> estimator_node -> this client, checked and compared to the truth.

    Args:
        case: '<filter>-<measurement model>', a key of the cases in tolerances.yaml.
        ros_client: the test's client (two of its subscriptions are counted by the sim: it must
            not subscribe to local/odom already).
        ros_process: the process factory.
        label: suffix of the processes' log names (for a test that runs several cases).

    Returns:
        (position RMSE m, heading RMSE rad, estimates) over the second half of the run.
    """
    filter_name, model = case.split('-')
    duration = float(RUN['duration'])
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    truth = ros_client.collect(PoseStamped, 'ground_truth/relative_pose')

    # The sim starts its clock once local/odom has two subscribers: the estimator and this
    # client, whose other subscriptions (the truth) the sim discovers at the same time.
    ros_client.collect(Odometry, 'local/odom', qos_profile_sensor_data)
    estimator = ros_process('estimator_node', '-p', f'filter:={filter_name}',
                            '-p', f'measurement_model:={model}', name=f'estimator_node{label}')
    sim = ros_process('sim_node', '-p', f'duration:={duration}', '-p', 'wait_for_subscribers:=2',
                      name=f'sim_node{label}')
    ros_client.spin_until(lambda: sim.returncode is not None, duration + SLACK_S,
                          'the end of the simulated run')
    assert sim.returncode == 0
    ros_client.spin_for(0.2)
    assert estimator.stop() == 0, 'estimator_node did not exit cleanly on SIGINT'
    assert 'Traceback' not in estimator.output() + sim.output()

    assert estimates, 'no estimate received'
    assert truth, 'no ground truth received'
    check_estimates(estimates)
    truth_ns, truth_x = stack(truth)
    assert truth_ns.size > 0 and (truth_ns[-1] - truth_ns[0]) * 1e-9 >= 0.9 * duration, \
        'the ground truth does not cover the run'
    est_ns, est_x = stack(estimates)
    expected = metrics.interpolate_truth(est_ns, truth_ns, truth_x)
    middle = truth_ns[0] + (truth_ns[-1] - truth_ns[0]) // 2
    second_half = np.isfinite(expected[:, 0]) & (est_ns >= middle)
    assert second_half.sum() >= RUN['min_estimates']
    errors = metrics.state_errors(expected[second_half], est_x[second_half])
    return (metrics.position_rmse(errors), metrics.heading_rmse(errors),
            int(second_half.sum()))


@pytest.mark.ros
@pytest.mark.parametrize('case', list(RUN['cases']))
def test_estimate_converges_to_ground_truth(case, ros_client, ros_process):
    tolerance = RUN['cases'][case]
    position, heading, count = run_case(case, ros_client, ros_process)
    print(f'{case}: position RMSE {position:.4f} m, heading RMSE {heading:.4f} rad over '
          f'{count} estimates')
    assert position < tolerance['position_rmse']
    assert heading < tolerance['heading_rmse']
