"""The node's self-check in /diagnostics: NIS against its band, and the heading's observability.

One simulated run, a target that does not move (its heading cannot be observed), two
estimators on it: one told the sensor noise as the simulator draws it, one told a noise four
times smaller. The first stays consistent (OK), the second reports WARN overconfident; both
say the heading is not observable.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest

DURATION_S = 8.0
#: The local robot drives and turns; the target stands still (rows of the sim's schedule).
SCHEDULE = '[0.0, 0.4, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]'
UNDER_STATED = '[0.0025, 0.000625, 0.000625]'  # the sim's (0.01, 0.0025, 0.0025) / 4


def _last(arrays: list, node: str) -> DiagnosticStatus:
    statuses = [s for a in arrays for s in a.status if s.name.startswith(f'{node}:')]
    assert statuses, f'no /diagnostics status of {node}'
    return statuses[-1]


@pytest.mark.ros
def test_diagnostics_flag_overconfidence_and_an_unobservable_heading(ros_client, ros_process):
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    right = ros_process('estimator_node', '-r', '__node:=right', '-r',
                        'relative_pose:=right/relative_pose', name='right')
    wrong = ros_process('estimator_node', '-r', '__node:=wrong', '-r',
                        'relative_pose:=wrong/relative_pose', '-p',
                        f'measurement_noise:={UNDER_STATED}', name='wrong')
    sim = ros_process('sim_node', '-p', f'duration:={DURATION_S}', '-p', 'scenario:=custom',
                      '-p', f'schedule:={SCHEDULE}', '-p', 'process_noise:=[0.0, 0.0, 0.0, 0.0]',
                      '-p', 'wait_for_subscribers:=2')
    ros_client.spin_until(lambda: sim.returncode is not None, DURATION_S + 30.0,
                          'the end of the simulated run')
    during = list(diagnostics)  # (afterwards the odometry stops: ERROR)
    assert sim.returncode == 0
    for proc in (right, wrong):
        assert proc.stop() == 0
        assert 'Traceback' not in proc.output()
    good, bad = _last(during, 'right'), _last(during, 'wrong')
    good_kv = {kv.key: kv.value for kv in good.values}
    bad_kv = {kv.key: kv.value for kv in bad.values}
    # about 160 sightings: 8 windows of 20
    assert good_kv['NIS self-check'] == 'consistent', good_kv
    assert bad_kv['NIS self-check'] == 'overconfident', bad_kv
    assert float(bad_kv['NIS window mean']) > float(bad_kv['NIS band'].split('..')[1].split()[0])
    assert bad.level == DiagnosticStatus.WARN and 'overconfident' in bad.message, bad.message
    assert good.level == DiagnosticStatus.OK, good.message
    for kv in (good_kv, bad_kv):
        assert kv['heading observable'].startswith('no '), kv['heading observable']
