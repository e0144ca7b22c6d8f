"""Team mode with each robot on a host of its own: network namespaces, one link cut and healed.

Each robot's processes (its estimator_node and its part of the simulated team, as in
test_ros_team_kill.py) run in a network namespace of their own, and an observer (netns_probe.py,
writing what it receives to a file) in another; the namespaces are joined by veth links to a
bridge in a namespace of its own (netns.py). DDS discovers across that network
(``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` inside the namespaces only, UDP only). The test
process itself talks no DDS.

The last robot's link is cut at CUT_S into the run for PARTITION_S and healed. Checked (run
time, s):
- before the cut, over the last PHASE_S: every pair within tolerance, across the network;
- while cut: the others report the cut-off robot in /diagnostics (odometry silent: WARN) and
  their covariance of it grows;
- from REJOIN_S after the heal on, every pair with the cut-off robot is within tolerance again
  and its covariance as the others hold it has shrunk below its level while cut.
The namespaces are deleted at the end, also when the test fails. Run and tolerances:
tolerances.yaml (team_hosts).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any

import netns
import numpy as np
import pytest
from team_runs import errors, estimator_args, in_phase, sigma_by_phase, sim_args
import yaml

RUN = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['team_hosts']
TEAM = tuple(f'robot{k + 1}' for k in range(RUN['robots']))
CUT_OFF = TEAM[-1]
CUT_S, PARTITION_S, REJOIN_S, DURATION_S, PHASE_S = (float(RUN[k]) for k in (
    'cut', 'partition', 'rejoin', 'duration', 'phase'))
HEAL_S = CUT_S + PARTITION_S
#: Wall seconds for the estimators to come up and be seen by the observer.
READY_S = 180.0
#: Seconds from then to the run's time zero (the sim_nodes' start-up).
LEAD_S = 6.0
PROBE = Path(__file__).parent / 'netns_probe.py'


class Seen:
    """What the observer wrote so far, read incrementally from its file."""

    def __init__(self, path: Path) -> None:
        """Start at the beginning of the file."""
        self.path, self.offset = path, 0
        self.lines: list[dict[str, Any]] = []

    def update(self) -> list[dict[str, Any]]:
        """Read the lines written since the last call; return every line so far."""
        if self.path.exists():
            with open(self.path) as f:
                f.seek(self.offset)
                text = f.read()
            complete = text[:text.rfind('\n') + 1]
            self.offset += len(complete.encode())
            self.lines += [json.loads(line) for line in complete.splitlines() if line]
        return self.lines

    def topic(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (stamps, states (N, 4), covariances (N, 4, 4) or empty) of a pose topic."""
        rows = [line for line in self.lines if line['topic'] == name]
        stamps = np.array([r['stamp'] for r in rows], dtype=np.int64)
        states = np.array([r['x'] for r in rows], dtype=np.float64).reshape(-1, 4)
        covs = np.array([r['cov'] for r in rows if 'cov' in r],
                        dtype=np.float64).reshape(-1, 4, 4)
        return stamps, states, covs


def _wait(what: str, timeout: float, predicate: Any, procs: list[Any]) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        dead = [p for p in procs if p.returncode is not None]
        assert not dead, f'{what}: exited early:\n' + '\n'.join(p.report() for p in dead)
        assert time.monotonic() < end, f'timed out waiting for {what}'
        time.sleep(0.1)


@pytest.mark.ros
@pytest.mark.exclusive
def test_a_robot_cut_off_from_its_team_is_reported_and_rejoins(ros_domain, tmp_path):
    why = netns.why_not()
    if why is not None:
        pytest.skip(why)
    tag = f'rl{os.getpid()}'
    hosts = (*TEAM, 'observer')
    out = tmp_path / 'observer.jsonl'
    try:
        with netns.Network(tag, hosts, ros_domain, tmp_path) as net:
            _run(net, out)
    finally:
        left = netns.namespaces_with(tag)
        for ns in left:  # (a failure while making the network: delete what was made)
            subprocess.run(['ip', 'netns', 'del', ns], check=False)
    assert not left, f'namespaces left behind: {left}'


def _run(net: netns.Network, out: Path) -> None:
    seen = Seen(out)
    probe = net.start('observer', 'netns_probe', name='observer',
                      command=[sys.executable, str(PROBE), str(out), *TEAM])
    estimators = [net.start(robot, 'estimator_node', *estimator_args(robot, TEAM, RUN),
                            name=f'estimator_{robot}') for robot in TEAM]

    def reporting() -> set[str]:
        return {s[1] for line in seen.update() if line['topic'] == '/diagnostics'
                for s in line['statuses'] if s[0].endswith(': team')}
    _wait('every estimator seen by the observer across the network', READY_S,
          lambda: reporting() >= set(TEAM), [probe, *estimators])
    start_s = time.time() + LEAD_S
    start_ns = int(round(start_s * 1e9))
    sims = [net.start(robot, 'sim_node', *sim_args(robot, TEAM, RUN, start_s),
                      name=f'sim_{robot}') for robot in TEAM]
    everyone = [probe, *estimators, *sims]

    def until(run_s: float) -> None:
        _wait(f'{run_s:g} s into the run', run_s + LEAD_S + 30.0,
              lambda: time.time() >= start_s + run_s, everyone)
    until(CUT_S)
    net.cut(CUT_OFF)
    until(HEAL_S)
    net.heal(CUT_OFF)
    _wait('the end of the run', DURATION_S - HEAL_S + 60.0,
          lambda: all(s.returncode is not None for s in sims), [probe, *estimators])
    assert all(s.returncode == 0 for s in sims), '\n'.join(s.report() for s in sims)
    time.sleep(1.5)
    seen.update()

    tol_p, tol_h = RUN['position_rmse'], RUN['heading_rmse']
    pairs = [(a, b) for a in TEAM for b in TEAM if a != b]
    phases = {'before': (CUT_S - PHASE_S, CUT_S), 'cut': (CUT_S + 2.0, HEAL_S),
              'rejoined': (HEAL_S + REJOIN_S, DURATION_S)}
    report, failures = [], []
    for phase, (begin, end) in phases.items():
        for local, target in pairs:
            if phase == 'cut' and CUT_OFF in (local, target):
                continue
            if phase == 'rejoined' and CUT_OFF not in (local, target):
                continue
            est_ns, est_x, _ = seen.topic(f'/{local}/relative_pose/{target}')
            truth_ns, truth_x, _ = seen.topic(f'/ground_truth/{local}/{target}')
            position, heading, count = errors(est_ns, est_x, truth_ns, truth_x,
                                              in_phase(est_ns, start_ns, begin, end))
            report.append(f'{phase} {local}->{target}: {position:.3f} m, '
                          f'{np.degrees(heading):.1f} deg over {count}')
            if not count >= RUN['min_estimates'] or not position <= tol_p or \
                    not heading <= tol_h:
                failures.append(report[-1])
    print('\n'.join(report))
    assert not failures, '\n'.join(report)

    for local in TEAM[:-1]:
        est_ns, _, covs = seen.topic(f'/{local}/relative_pose/{CUT_OFF}')
        level = sigma_by_phase(est_ns, covs, start_ns, phases)
        print(f'{local}: position sigma of {CUT_OFF} (median, m): {level}')
        assert level['cut'] > RUN['grown'] * level['before'], level
        assert level['rejoined'] < level['cut'], level

    # /diagnostics: while cut, each of the others reports the cut-off robot's odometry silent
    cut: dict[str, set[int]] = {robot: set() for robot in TEAM[:-1]}
    for line in seen.lines:
        if line['topic'] != '/diagnostics' or \
                not in_phase(np.array([line['stamp']]), start_ns, CUT_S, HEAL_S)[0]:
            continue
        local = next((s[1] for s in line['statuses'] if s[0].endswith(': team')), None)
        if local in cut:
            cut[local] |= {s[2] for s in line['statuses']
                           if s[1] == CUT_OFF and 'no odometry' in s[3]}
    assert all(levels == {1} for levels in cut.values()), cut
