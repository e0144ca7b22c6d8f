"""relloc demo, as a user runs it: the pair and the team demo end with figures and exit 0.

Each runs its nodes as separate processes on the test's domain (the demo takes
ROS_DOMAIN_ID from the environment) and prints one JSON object.
"""
from __future__ import annotations

import json

import pytest


def _run(relloc_process, tmp_path, *args: str, name: str, timeout: float) -> dict:
    proc = relloc_process('demo', *args, '--json', '--log-dir', str(tmp_path / name),
                          '--plot', str(tmp_path / f'{name}.png'), name=name)
    assert proc.wait(timeout) == 0, proc.output()
    out = proc.output()
    return json.loads(out[out.index('{'):out.rindex('}') + 1])


@pytest.mark.ros
def test_the_pair_demo(relloc_process, tmp_path):
    r = _run(relloc_process, tmp_path, '--duration', '8', name='pair', timeout=120)
    assert r['estimates'] > 100 and r['position_rmse_m'] < 0.3
    assert r['estimator_exit'] == 0 and r['sim_exit'] == 0
    assert (tmp_path / 'pair.png').stat().st_size > 0


@pytest.mark.ros
def test_the_team_demo(relloc_process, tmp_path):
    # (two robots: three processes at the demo's rates beside another test's on two cores)
    r = _run(relloc_process, tmp_path, '--team', '2', '--duration', '15', name='team',
             timeout=180)
    assert r['robots'] == ['robot1', 'robot2']
    assert len(r['pairs']) == 2
    # (of two robots, one may not sight the other within the run: no teammate relays it)
    assert any(p['estimates'] > 0 for p in r['pairs'].values()), r['pairs']
    assert r['sim_exit'] == 0 and r['estimator_exit'] == [0, 0]
    assert r['median position RMSE m'] is not None and r['median position RMSE m'] < 1.0
