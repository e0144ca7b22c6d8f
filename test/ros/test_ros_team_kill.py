"""Team mode over DDS, one robot's processes stopped mid-run and started again.

Each robot runs its own processes, as on robots: its estimator_node (namespace /R) and its part
of the simulated team (a sim_node with ``publish_robots: [R]``: its odometry, its sightings,
the truth with it as L). Every sim_node simulates the same run (same seed and parameters) from
the same ``start_time``, so together they publish one team run.

At KILL_S into the run the last robot's two processes are stopped (SIGINT); at BACK_S they are
started again, and its sim_node rejoins the run where it is. Meanwhile the others' own
sightings of it go on, its odometry and its sightings of them stop. Checked, per phase (run
time, s):
- before (the last PHASE_S before KILL_S): every pair within tolerance;
- down (from KILL_S + 2 to BACK_S): the two others still within tolerance of each other and
  estimating the lost robot, reported in /diagnostics with its odometry silent (dropout), its
  covariance grown beyond what it was before. Its heading, without its odometry, drifts away
  (it turns on its circle unseen by any gyro): its estimate is held to its covariance instead
  of the tolerance, the median position error within lost_error_over_sigma sigmas;
- after (the last PHASE_S of the run): every pair within tolerance again, the lost robot's
  estimate by the others shrunk back below its level while down.
Run and tolerances: tolerances.yaml (team_kill).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics
from team_runs import (collect_team, errors, estimator_args, in_phase, sigma_by_phase,
                       sim_args)
from test_ros_end_to_end import stack
import yaml

RUN = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['team_kill']
TEAM = tuple(f'robot{k + 1}' for k in range(RUN['robots']))
LOST = TEAM[-1]
KILL_S, BACK_S, DURATION_S, PHASE_S = (float(RUN[k]) for k in
                                       ('kill', 'back', 'duration', 'phase'))
#: Wall seconds for the estimators to come up (each compiles or loads its filter).
READY_S = 180.0
#: Seconds from the estimators' being up to the run's time zero (the sim_nodes' start-up).
LEAD_S = 6.0


@pytest.mark.ros
@pytest.mark.exclusive
def test_a_robot_stopped_and_started_again_is_lost_then_found(ros_client, ros_process):
    pairs, estimates, truth, diagnostics = collect_team(ros_client, TEAM)

    def estimator(robot: str, generation: int = 0) -> Any:
        return ros_process('estimator_node', *estimator_args(robot, TEAM, RUN),
                           name=f'estimator_{robot}_{generation}')

    def sim(robot: str, generation: int = 0) -> Any:
        return ros_process('sim_node', *sim_args(robot, TEAM, RUN, start_s),
                           name=f'sim_{robot}_{generation}')
    estimators = {robot: estimator(robot) for robot in TEAM}

    def reporting() -> set[str]:
        return {s.hardware_id for msg in diagnostics for s in msg.status
                if s.name.endswith(': team')}
    ros_client.spin_until(lambda: reporting() >= set(TEAM), READY_S, 'every estimator up')
    start_s = ros_client.now_ns() * 1e-9 + LEAD_S
    start_ns = int(round(start_s * 1e9))
    sims = {robot: sim(robot) for robot in TEAM}

    def until(run_s: float) -> None:
        ros_client.spin_until(lambda: ros_client.now_ns() >= start_ns + int(run_s * 1e9),
                              run_s + LEAD_S + 30.0, f'{run_s:g} s into the run')
    until(KILL_S)
    for proc in (sims[LOST], estimators[LOST]):
        proc.stop()
    until(BACK_S)
    sims[LOST] = sim(LOST, generation=1)
    estimators[LOST] = estimator(LOST, generation=1)
    for robot in TEAM:
        ros_client.spin_until(lambda robot=robot: sims[robot].returncode is not None,
                              DURATION_S - BACK_S + 60.0, f'the end of {robot} in the run')
        assert sims[robot].returncode == 0, sims[robot].output()
    ros_client.spin_for(1.5)

    tol_p, tol_h = RUN['position_rmse'], RUN['heading_rmse']
    phases = {'before': (KILL_S - PHASE_S, KILL_S), 'down': (KILL_S + 2.0, BACK_S),
              'after': (DURATION_S - PHASE_S, DURATION_S)}
    report, failures = [], []
    for phase, (begin, end) in phases.items():
        for local, target in pairs:
            if phase == 'down' and local == LOST:
                continue
            est_ns, est_x = stack(estimates[(local, target)])
            truth_ns, truth_x = stack(truth[(local, target)])
            within = in_phase(est_ns, start_ns, begin, end)
            position, heading, count = errors(est_ns, est_x, truth_ns, truth_x, within)
            report.append(f'{phase} {local}->{target}: {position:.3f} m, '
                          f'{np.degrees(heading):.1f} deg over {count}')
            if count < RUN['min_estimates']:
                failures.append(report[-1])
            elif phase == 'down' and target == LOST:
                # its odometry gone, its heading drifts away: not within the tolerance, but
                # within its covariance (the position error over the position sigma)
                ratio = position_error_over_sigma(estimates[(local, target)], truth_ns,
                                                  truth_x, within)
                report[-1] += f'; median error / sigma {ratio:.2f}'
                if not ratio <= RUN['lost_error_over_sigma']:
                    failures.append(report[-1])
            elif not (position <= tol_p and heading <= tol_h):
                failures.append(report[-1])
    print('\n'.join(report))
    assert not failures, '\n'.join(report)

    # The lost robot's covariance, as the others hold it: grown while down, shrunk after.
    for local in TEAM[:-1]:
        est = estimates[(local, LOST)]
        est_ns, _ = stack(est)
        level = sigma_by_phase(est_ns, [conversions.covariance_from_msg(m) for m in est],
                               start_ns, phases)
        print(f'{local}: position sigma of {LOST} (median, m): {level}')
        assert level['down'] > RUN['grown'] * level['before'], level
        assert level['after'] < level['down'], level

    # /diagnostics: while down, each of the others reports the lost robot's odometry silent
    # (WARN), and not once it is back
    down: dict[str, set[int]] = {robot: set() for robot in TEAM[:-1]}
    after: dict[str, set[int]] = {robot: set() for robot in TEAM[:-1]}
    for msg in diagnostics:
        local = next((s.hardware_id for s in msg.status if s.name.endswith(': team')), None)
        if local not in down:
            continue
        stamp = np.array([conversions.stamp_to_ns(msg.header.stamp)])
        for status in msg.status:
            if status.hardware_id != LOST or 'no odometry' not in status.message:
                continue
            if in_phase(stamp, start_ns, KILL_S, BACK_S)[0]:
                down[local].add(conversions.diagnostic_level(status))
            elif in_phase(stamp, start_ns, *phases['after'])[0]:
                after[local].add(conversions.diagnostic_level(status))
    assert all(levels == {1} for levels in down.values()), down
    assert not any(after.values()), after


def position_error_over_sigma(est: list, truth_ns: np.ndarray, truth_x: np.ndarray,
                              within: np.ndarray) -> float:
    """Return the median of |position error| / sqrt(trace of the position covariance)."""
    est_ns, est_x = stack(est)
    expected = metrics.interpolate_truth(est_ns, truth_ns, truth_x)
    scored = np.isfinite(expected[:, 0]) & within
    error = np.linalg.norm(est_x[scored, :3] - expected[scored, :3], axis=1)
    sigma = np.array([np.sqrt(np.trace(conversions.covariance_from_msg(m)[:3, :3]))
                      for m, keep in zip(est, scored) if keep])
    return float(np.median(error / sigma))
