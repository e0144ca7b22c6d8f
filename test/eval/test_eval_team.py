"""relloc eval on a team bag: every robot's estimate of every teammate, scored.

The offline replay is the node's time line (estimator.team.TeamEstimator with the node's ticks),
so it is checked against the same estimator fed by hand; the scores are those of a pair bag
(bag_eval.score) for each (observer, teammate); the shipped team bag gives every pair a score
and the command line prints and writes them.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from relloc_ros import cli
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio.teambag import read_team_bag
from relloc_ros.estimator.team import TeamEstimator
from relloc_ros.eval import bag_eval
from relloc_ros.eval.team_eval import evaluate_team, replay_team, TEAM_DEFAULTS, team_inputs

ROOT = Path(__file__).resolve().parents[2]
BAG = ROOT / 'bags' / 'team'
CONFIG = EstimatorConfig().replace(**TEAM_DEFAULTS)


def test_the_inputs_are_every_message_in_stamp_order():
    rec = read_team_bag(BAG)
    rows = team_inputs(rec)
    assert len(rows) == sum(len(s) for s in rec.odometry.values()) + \
        sum(len(s) for s in rec.sightings.values())
    stamps = [r[0] for r in rows]
    assert stamps == sorted(stamps)


def test_the_replay_is_the_estimator_at_the_ticks():
    """Robot 2's estimates at a few ticks, again from an estimator fed by hand."""
    rec = read_team_bag(BAG)
    out = replay_team(rec, CONFIG, 'robot2')
    stamps, states, covs = out['robot3']
    assert stamps.size > 100
    est = TeamEstimator(CONFIG, rec.names, 'robot2')
    rows = team_inputs(rec)
    checked = 0
    i = 0
    for k in (10, stamps.size // 2, stamps.size - 1):
        tick = int(stamps[k])
        while i < len(rows) and rows[i][0] <= tick:
            stamp, kind, who, whom, values, variances = rows[i]
            if kind == 0:
                est.add_odometry(who, stamp, values, variances)
            else:
                est.add_sighting(who, whom, stamp, values)
            i += 1
        est.advance(tick)
        one = est.estimate_at(tick).of(est.targets.index('robot3'))
        np.testing.assert_array_equal(one.state, states[k])
        np.testing.assert_array_equal(one.covariance, covs[k])
        checked += 1
    assert checked == 3


def test_every_pair_of_the_shipped_bag_is_scored():
    result = evaluate_team(BAG, {'iekf': CONFIG, 'ekf': CONFIG.replace(filter='ekf')})
    assert result['team'] and result['has_ground_truth']
    assert result['robots'] == ['robot1', 'robot2', 'robot3', 'robot4']
    for label in ('iekf', 'ekf'):
        pairs = result[label]['pairs']
        assert len(pairs) == 12
        rec = read_team_bag(BAG)
        for name, figures in pairs.items():
            local, target = name.split('->')
            assert figures['scored'] > 100, name
            truth = rec.truth[(local, target)]
            t, x, p = replay_team(rec, CONFIG.replace(filter=label), local)[target]
            again = bag_eval.score(t, x, p, truth.stamps_ns, truth.pose)
            assert again['position_rmse_m'] == pytest.approx(figures['position_rmse_m'])
        # measured: median position RMSE 0.27 m (iekf and ekf), NEES 5.2 and 4.3
        assert result[label]['median position RMSE m'] < 0.5
        assert 2.0 < result[label]['median NEES'] < 10.0


def test_a_window_and_a_stray_observer():
    late = evaluate_team(BAG, {'iekf': CONFIG}, bag_eval.Window(20.0, None),
                         observers=['robot1'])
    assert set(late['iekf']['pairs']) == {'robot1->robot2', 'robot1->robot3', 'robot1->robot4'}
    whole = evaluate_team(BAG, {'iekf': CONFIG}, observers=['robot1'])
    fewer = 0
    for pair, f in late['iekf']['pairs'].items():
        # from 20 s on: at most the last half of the run's 2000 ticks
        assert f['scored'] <= min(1001, whole['iekf']['pairs'][pair]['scored'])
        fewer += f['scored'] < whole['iekf']['pairs'][pair]['scored']
    assert fewer
    with pytest.raises(ConfigError, match='robot9'):
        evaluate_team(BAG, {'iekf': CONFIG}, observers=['robot9'])


def test_the_command_line_prints_and_writes_every_pair(capsys):
    assert cli.main(['eval', str(BAG)]) == 0
    text = capsys.readouterr().out
    assert 'team of 4' in text and 'robot4->robot3' in text and 'median' in text
    assert cli.main(['eval', str(BAG), '--filter', 'ekf', '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert list(result['ekf']['pairs']) and 'iekf' not in result
