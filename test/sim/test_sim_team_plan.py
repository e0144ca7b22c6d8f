"""The plan of a team run (sim.team_plan): every message once, in stamp order, by contract."""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from relloc_ros.core.errors import ConfigError
from relloc_ros.sim.team import simulate_team, TeamSimConfig
from relloc_ros.sim.team_plan import (
    base_frame, normalized_prefix, odom_frame, odom_topic, odometry_variance, robot_names,
    robots_part, sighting_topic, team_message_plan, team_topics, TeamKind, truth_topic)


def _team(robots: int = 3, seed: int = 0):
    return simulate_team(TeamSimConfig(robots=robots, duration_s=4.0, odom_rate_hz=50.0,
                                       sighting_rate_hz=10.0, miss_probability=0.3),
                         np.random.default_rng(seed))


def test_the_topics_are_named_as_the_contract_names_them():
    assert robot_names(3) == ('robot1', 'robot2', 'robot3')
    assert odom_topic('robot2') == '/robot2/odom'
    assert sighting_topic('robot1', 'robot3') == '/robot1/sightings/robot3'
    assert truth_topic('robot3', 'robot1') == '/ground_truth/robot3/robot1'
    assert odom_frame('robot2') == 'robot2/odom'
    assert base_frame('robot2') == 'robot2/base_link'
    topics = team_topics(3)
    assert [t.name for t in topics] == [
        '/robot1/odom', '/robot2/odom', '/robot3/odom',
        '/robot1/sightings/robot2', '/robot1/sightings/robot3', '/robot2/sightings/robot1',
        '/robot2/sightings/robot3', '/robot3/sightings/robot1', '/robot3/sightings/robot2',
        '/ground_truth/robot1/robot2', '/ground_truth/robot1/robot3',
        '/ground_truth/robot2/robot1', '/ground_truth/robot2/robot3',
        '/ground_truth/robot3/robot1', '/ground_truth/robot3/robot2']
    assert [t.frame_id for t in topics[:4]] == [
        'robot1/odom', 'robot2/odom', 'robot3/odom', 'robot1/base_link']
    assert topics[-1].frame_id == 'robot3/base_link'


@pytest.mark.parametrize('prefix', ['sim', '/sim', 'sim/', '/sim/'])
def test_a_prefix_puts_every_topic_under_it_and_no_frame(prefix):
    plain, prefixed = team_topics(4), team_topics(4, prefix)
    assert [t.name for t in prefixed] == ['/sim' + t.name for t in plain]
    assert [t.frame_id for t in prefixed] == [t.frame_id for t in plain]
    assert truth_topic('robot1', 'robot2', 'fleet/a') == '/fleet/a/ground_truth/robot1/robot2'


@pytest.mark.parametrize('prefix', ['a b', '1sim', 'sim//x', '~', 'sim-1', '{node}'])
def test_a_bad_prefix_is_refused_by_name(prefix):
    with pytest.raises(ConfigError, match='team_prefix'):
        normalized_prefix(prefix)
    with pytest.raises(ConfigError, match='team_prefix'):
        team_topics(2, prefix)


def test_every_message_appears_exactly_once_in_stamp_order():
    team = _team()
    plan = team_message_plan(team)
    n, steps, m = 3, team.stamps_ns.size, team.z.shape[0]
    assert m > 0
    assert plan.stamps_ns.size == n * steps + n * (n - 1) * steps + m
    assert np.all(np.diff(plan.stamps_ns) >= 0)
    assert plan.stamps_ns[0] == 0
    keys = Counter(zip(plan.topic.tolist(), plan.row.tolist()))
    assert max(keys.values()) == 1
    kinds = np.array([plan.topics[k].kind for k in plan.topic])
    grid = team.stamps_ns - team.config.start_ns
    for k, topic in enumerate(plan.topics):
        mine = plan.topic == k
        if topic.kind == TeamKind.SIGHTING:
            rows = plan.row[mine]
            # this pair's sightings, all of them, at their own stamps
            expected = np.flatnonzero((team.observer == topic.robot)
                                      & (team.target == topic.other))
            np.testing.assert_array_equal(np.sort(rows), expected)
            np.testing.assert_array_equal(plan.stamps_ns[mine],
                                          team.sighting_stamps_ns[rows] - team.config.start_ns)
        else:
            # odometry and truth: every grid stamp once, in order
            np.testing.assert_array_equal(plan.row[mine], np.arange(steps))
            np.testing.assert_array_equal(plan.stamps_ns[mine], grid)
    # within a stamp: odometry, then sightings, then truth
    for stamp in np.unique(plan.stamps_ns)[:20]:
        at = kinds[plan.stamps_ns == stamp]
        assert np.all(np.diff(at) >= 0), at


def test_sightings_go_to_their_observer_s_topic():
    team = _team(4, seed=2)
    plan = team_message_plan(team, 'sim')
    names = robot_names(4)
    picked = [(plan.topics[t], r) for t, r in zip(plan.topic.tolist(), plan.row.tolist())
              if plan.topics[t].kind == TeamKind.SIGHTING]
    assert len(picked) == team.z.shape[0]
    for topic, row in picked:
        o, t = int(team.observer[row]), int(team.target[row])
        assert topic.name == f'/sim/{names[o]}/sightings/{names[t]}'
        assert topic.frame_id == f'{names[o]}/base_link'


def test_the_odometry_variance_is_the_process_noise_per_sample():
    config = TeamSimConfig(odom_rate_hz=50.0, sighting_rate_hz=5.0,
                           process_noise=(1e-3, 2e-3, 0.0, 4e-3))
    np.testing.assert_allclose(odometry_variance(config), [0.05, 0.1, 0.0, 0.2])
    # the reported twist strays from the true one by that much, sample by sample
    team = simulate_team(TeamSimConfig(robots=2, duration_s=40.0, odom_rate_hz=50.0,
                                       sighting_rate_hz=5.0, process_noise=(1e-3, 1e-3, 1e-3,
                                                                            1e-3)),
                         np.random.default_rng(5))
    dt = 1.0 / 50.0
    yaw_rate = np.diff(team.world[0, :, 3]) / dt
    spread = np.var(yaw_rate - team.odometry[0, :-1, 3])
    assert spread == pytest.approx(odometry_variance(team.config)[3], rel=0.1)


def test_the_parts_of_the_robots_are_the_whole_plan_between_them():
    plan = team_message_plan(_team(3))
    parts = [robots_part(plan, (r,)) for r in range(3)]
    for r, part in enumerate(parts):
        assert {t.robot for t in part.topics} == {r}
        assert np.all(np.diff(part.stamps_ns) >= 0)
        assert np.all((part.topic >= 0) & (part.topic < len(part.topics)))
    # every message of the whole is in exactly one part, on the same topic, from the same row
    whole = Counter(zip(plan.stamps_ns.tolist(), [plan.topics[k].name for k in plan.topic],
                        plan.row.tolist()))
    split = Counter(m for part in parts for m in zip(
        part.stamps_ns.tolist(), [part.topics[k].name for k in part.topic], part.row.tolist()))
    assert split == whole
    assert robots_part(plan, (0, 1, 2)) is plan
    two = robots_part(plan, (0, 2))
    assert two.stamps_ns.size == parts[0].stamps_ns.size + parts[2].stamps_ns.size
