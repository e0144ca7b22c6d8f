"""The node's self-check in /diagnostics: NIS against its band, the scale of P, the heading.

One simulated run, a target that does not move (its heading cannot be observed), three
estimators on it: one told the sensor noise as the simulator draws it, one told a noise four
times smaller, one started with 12 heading hypotheses. The first stays consistent (OK), the
second reports WARN overconfident; both say the heading is not observable. The third keeps its
hypotheses open (no heading can be picked), says so in /diagnostics, and publishes a heading
variance that covers them; the single filters report nothing of the kind. Another run, of a
moving target with the simulator's process noise, 60 s of sim time at four times the wall
clock: one estimator told that process noise, one told ten times more. The NIS of both stays
inside its band; the second's P-scale Z falls below its bound, and it reports WARN
underconfident.
"""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
import pytest
import sim_replica
from std_srvs.srv import Trigger

DURATION_S = 8.0
#: The local robot drives and turns; the target stands still (rows of the sim's schedule).
SCHEDULE = '[0.0, 0.4, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0]'
UNDER_STATED = '[0.0025, 0.000625, 0.000625]'  # the sim's (0.01, 0.0025, 0.0025) / 4
#: The sim's process noise (the paper's Q, (0.005, 1e-5, 1e-5, 0.02)) times ten.
OVER_STATED = '[0.05, 0.0001, 0.0001, 0.2]'
#: The run of the process-noise test: the permanent scenario, 300 sightings (5 Hz). Its
#: replica (sim_replica, offline, from the first sighting): the right estimator's P-scale Z
#: within +-0.6 at every check, the other's -3.9 at the end, the NIS of both consistent.
PSCALE_RUN = sim_replica.sim_parameters(duration=60.0, sighting_rate=5.0, odom_rate=50.0,
                                        seed=2, clock_speed=4.0, wait_for_subscribers=2)


def _statuses(arrays: list, node: str) -> list[DiagnosticStatus]:
    return [s for a in arrays for s in a.status if s.name.startswith(f'{node}:')]


def _last(arrays: list, node: str) -> DiagnosticStatus:
    statuses = _statuses(arrays, node)
    assert statuses, f'no /diagnostics status of {node}'
    return statuses[-1]


@pytest.mark.ros
def test_diagnostics_flag_overconfidence_an_unobservable_heading_and_an_open_bank(
        ros_client, ros_process):
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    poses = ros_client.collect(PoseWithCovarianceStamped, '/bank/relative_pose')
    right = ros_process('estimator_node', '-r', '__node:=right', '-r',
                        'relative_pose:=right/relative_pose', name='right')
    wrong = ros_process('estimator_node', '-r', '__node:=wrong', '-r',
                        'relative_pose:=wrong/relative_pose', '-p',
                        f'measurement_noise:={UNDER_STATED}', name='wrong')
    bank = ros_process('estimator_node', '-r', '__node:=bank', '-r',
                       'relative_pose:=bank/relative_pose', '-p', 'heading_hypotheses:=12',
                       name='bank')
    sim = ros_process('sim_node', '-p', f'duration:={DURATION_S}', '-p', 'scenario:=custom',
                      '-p', f'schedule:={SCHEDULE}', '-p', 'process_noise:=[0.0, 0.0, 0.0, 0.0]',
                      '-p', 'wait_for_subscribers:=2')
    ros_client.spin_until(lambda: sim.returncode is not None, DURATION_S + 30.0,
                          'the end of the simulated run')
    during = list(diagnostics)  # (afterwards the odometry stops: ERROR)
    assert sim.returncode == 0
    for proc in (right, wrong, bank):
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
    # the scale of P says the same, and the verdict of both
    assert good_kv['P-scale self-check'] == good_kv['self-check'] == 'consistent', good_kv
    assert bad_kv['P-scale self-check'] == bad_kv['self-check'] == 'overconfident', bad_kv
    for kv in (good_kv, bad_kv):
        assert kv['heading observable'].startswith('no '), kv['heading observable']
    # the heading bank stays open, says so, and publishes a variance that covers it
    opened = {v.key: v.value for v in _last(during, 'bank').values}['heading hypotheses']
    assert opened.endswith(tuple(f'weighs {w / 100:.2f}' for w in range(1, 100))), opened
    assert int(opened.split()[0]) >= 2, opened  # not closed: no heading has been picked
    assert 'heading hypotheses' not in good_kv and 'heading hypotheses' not in bad_kv
    assert poses, 'no estimate from the bank'
    assert math.sqrt(poses[-1].pose.covariance[35]) > math.radians(60)


def _flowing(arrays: list, node: str) -> bool:
    """Whether the node's last status shows every input stream at its rate (5 s of its clock)."""
    statuses = _statuses(arrays, node)
    if not statuses:
        return False
    kv = {k.key: float(k.value) for k in statuses[-1].values if k.key.endswith('rate (Hz)')}
    return (kv.get('local/odom rate (Hz)', 0.0) > 40.0
            and kv.get('target/odom rate (Hz)', 0.0) > 40.0
            and kv.get('sightings rate (Hz)', 0.0) > 4.0)


@pytest.mark.ros
def test_diagnostics_flag_a_process_noise_over_stated(ros_client, ros_process):
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    common = ['-p', 'use_sim_time:=true']
    right = ros_process('estimator_node', '-r', '__node:=right', '-r',
                        'relative_pose:=right/relative_pose', *common, name='right')
    over = ros_process('estimator_node', '-r', '__node:=over', '-r',
                       'relative_pose:=over/relative_pose', *common, '-p',
                       f'process_noise:={OVER_STATED}', name='over')
    sim = ros_process('sim_node', *sim_replica.ros_args(PSCALE_RUN), name='sim_node')
    # The start over DDS can miss a robot's first odometry (its subscription matched after
    # the run began): a filter that sighted the target before it knew its twist is
    # overconfident for a while, and the P-scale Z, over every sighting since, says so. Both
    # filters start again once every stream reaches them (~/reset, some seconds into the run).
    ros_client.spin_until(lambda: all(_flowing(list(diagnostics), n) for n in ('right', 'over')),
                          30.0, 'every input stream at both estimators')
    for name in ('right', 'over'):
        reset = ros_client.node.create_client(Trigger, f'/{name}/reset')
        assert ros_client.call(reset, Trigger.Request()).success
    restarted = len(diagnostics)
    wall_s = PSCALE_RUN['duration'] / PSCALE_RUN['clock_speed']
    ros_client.spin_until(lambda: sim.returncode is not None, wall_s + 45.0,
                          'the end of the simulated run')
    during = list(diagnostics)[restarted:]
    assert sim.returncode == 0
    for proc in (right, over):
        assert proc.stop() == 0
        assert 'Traceback' not in proc.output()
    good, bad = _last(during, 'right'), _last(during, 'over')
    good_kv = {kv.key: kv.value for kv in good.values}
    bad_kv = {kv.key: kv.value for kv in bad.values}
    # the run's 300 sightings arrived, some 250 of them since the reset: 12 windows of 20,
    # each a P-scale check over all of them so far
    assert int(bad_kv['accepted sightings']) > 290, bad_kv
    assert bad_kv['NIS self-check'] == 'consistent', bad_kv  # the NIS alone does not see it
    assert bad_kv['P-scale self-check'] == bad_kv['self-check'] == 'underconfident', bad_kv
    assert float(bad_kv['P-scale Z']) < -float(bad_kv['P-scale bound'].split('..')[1].split()[0])
    assert bad.level == DiagnosticStatus.WARN and 'underconfident' in bad.message, bad.message
    assert 'P-scale Z' in bad.message, bad.message
    assert good_kv['self-check'] == 'consistent', good_kv
    assert abs(float(good_kv['P-scale Z'])) < 2.0, good_kv
    assert good.level == DiagnosticStatus.OK, good.message
