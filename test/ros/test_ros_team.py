"""Team mode over DDS: sim_node with a team, one estimator_node per robot, namespaced.

Every process is separate, as on robots: sim_node publishes each robot's odometry, every
sighting between them and the truth of every ordered pair; the estimator of robot L (namespace
/L, config/team.yaml, robot_name L) publishes /L/relative_pose/T for each teammate T. This
client compares each (L, T) with /ground_truth/L/T over the second half of the run and
reads each estimator's /diagnostics: a status per teammate, tracked. Run and tolerances:
tolerances.yaml (team).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics
from team_runs import collect_team, estimator_args
from test_ros_end_to_end import stack
import yaml

RUN = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['team']
TEAM = tuple(f'robot{k + 1}' for k in range(RUN['robots']))
#: Wall seconds allowed beyond the run for start-up (four estimators compiling) and the end.
SLACK_S = 60.0


@pytest.mark.ros
@pytest.mark.exclusive
def test_every_robot_tracks_every_teammate(ros_client, ros_process):
    pairs, estimates, truth, diagnostics = collect_team(ros_client, TEAM)
    for robot in TEAM:
        ros_process('estimator_node', *estimator_args(robot, TEAM, RUN),
                    name=f'estimator_{robot}')
    duration = float(RUN['duration'])
    sim = ros_process('sim_node', '-p', 'mode:=team', '-p', f'team_size:={len(TEAM)}',
                      '-p', f'duration:={duration}', '-p', f"odom_rate:={RUN['odom_rate']}",
                      '-p', f"sighting_rate:={RUN['sighting_rate']}",
                      '-p', f"process_noise:={RUN['process_noise']}",
                      '-p', f'wait_for_subscribers:={len(TEAM)}', name='sim_node')
    ros_client.spin_until(lambda: sim.returncode is not None, duration + SLACK_S,
                          'the end of the simulated team run')
    assert sim.returncode == 0, sim.output()
    ros_client.spin_for(1.5)  # the last estimates and a diagnostics status after the run
    report = []
    for (local, target) in pairs:
        est, tru = estimates[(local, target)], truth[(local, target)]
        assert est, f'no estimate of {target} by {local}'
        assert all(m.header.frame_id == 'base_link' for m in est)
        truth_ns, truth_x = stack(tru)
        est_ns, est_x = stack(est)
        expected = metrics.interpolate_truth(est_ns, truth_ns, truth_x)
        middle = truth_ns[0] + (truth_ns[-1] - truth_ns[0]) // 2
        scored = np.isfinite(expected[:, 0]) & (est_ns >= middle)
        assert scored.sum() >= RUN['min_estimates'], (local, target, int(scored.sum()))
        errors = metrics.state_errors(expected[scored], est_x[scored])
        position, heading = metrics.position_rmse(errors), metrics.heading_rmse(errors)
        covs = np.array([conversions.covariance_from_msg(m) for m in est])
        assert np.all(np.linalg.eigvalsh(covs).min(axis=1) > 0.0)
        report.append(f'{local}->{target}: position RMSE {position:.3f} m, heading RMSE '
                      f'{np.degrees(heading):.1f} deg over {int(scored.sum())}')
    print('\n'.join(report))
    for line in report:
        position = float(line.split('position RMSE ')[1].split(' m')[0])
        heading = np.radians(float(line.split('heading RMSE ')[1].split(' deg')[0]))
        assert position < RUN['position_rmse'] and heading < RUN['heading_rmse'], '\n'.join(report)
    statuses = {s.name: s for msg in diagnostics for s in msg.status}
    for (local, target) in pairs:
        name = f'estimator_node: {target}'
        seen = [s for msg in diagnostics for s in msg.status
                if s.name == name and s.hardware_id == target]
        assert seen, f'no diagnostics status {name}'
    values = [conversions.diagnostic_values(s) for s in statuses.values()
              if s.name.endswith(': team')]
    assert values and all(v['sightings outside the team'] == '0' for v in values)
