"""The heading bank over DDS: the node reports its hypotheses and publishes their spread.

A target that stands still while the local robot drives: its heading cannot be observed, so
an estimator started with 12 heading hypotheses keeps them open, says so in /diagnostics and
publishes a heading variance that covers them; one started as a single filter reports nothing
of the kind.
"""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
import pytest

DURATION_S = 6.0
#: The local robot drives and turns; the target stands still (rows of the sim's schedule).
SCHEDULE = '[0.0, 0.4, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]'


def _last(arrays: list, node: str) -> DiagnosticStatus:
    statuses = [s for a in arrays for s in a.status if s.name.startswith(f'{node}:')]
    assert statuses, f'no /diagnostics status of {node}'
    return statuses[-1]


@pytest.mark.ros
def test_bank_stays_open_on_a_still_target_and_says_so(ros_client, ros_process):
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    poses = ros_client.collect(PoseWithCovarianceStamped, '/bank/relative_pose')
    bank = ros_process('estimator_node', '-r', '__node:=bank', '-r',
                       'relative_pose:=bank/relative_pose', '-p', 'heading_hypotheses:=12',
                       name='bank')
    single = ros_process('estimator_node', '-r', '__node:=single', '-r',
                         'relative_pose:=single/relative_pose', name='single')
    sim = ros_process('sim_node', '-p', f'duration:={DURATION_S}', '-p', 'scenario:=custom',
                      '-p', f'schedule:={SCHEDULE}', '-p', 'process_noise:=[0.0, 0.0, 0.0, 0.0]',
                      '-p', 'wait_for_subscribers:=2')
    ros_client.spin_until(lambda: sim.returncode is not None, DURATION_S + 30.0,
                          'the end of the simulated run')
    during = list(diagnostics)
    assert sim.returncode == 0
    for proc in (bank, single):
        assert proc.stop() == 0
        assert 'Traceback' not in proc.output()
    kv = {v.key: v.value for v in _last(during, 'bank').values}
    opened = kv['heading hypotheses']
    assert opened.endswith(tuple(f'weighs {w / 100:.2f}' for w in range(1, 100))), opened
    assert int(opened.split()[0]) >= 2, opened  # not closed: no heading has been picked
    assert 'heading hypotheses' not in {v.key for v in _last(during, 'single').values}
    assert poses, 'no estimate from the bank'
    heading_variance = poses[-1].pose.covariance[35]
    assert math.sqrt(heading_variance) > math.radians(60), heading_variance
