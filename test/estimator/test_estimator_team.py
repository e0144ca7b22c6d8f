"""The live team estimator (estimator.team) on a simulated team (sim.team).

Every robot's odometry is noisy, the sightings are limited by field of view, range and misses.
Each robot as observer must track every teammate consistently, and the teammates' sightings of
each other must make it better than its own and the reciprocal ones alone.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.estimator import team_engine
from relloc_ros.estimator.team import check_team, TeamEstimator, TeamOutcome
from relloc_ros.eval import metrics
from relloc_ros.sim.team import simulate_team, TeamSimConfig, TeamSimResult

NAMES = ('robot1', 'robot2', 'robot3', 'robot4')


def team_config(sim: TeamSimConfig, **changes: object) -> EstimatorConfig:
    """Return the estimator config that matches the simulated noise."""
    per_sample = tuple(float(q) * sim.odom_rate_hz for q in sim.process_noise)
    cfg = EstimatorConfig(process_noise_mode='odometry', local_twist_variance=per_sample,
                          target_twist_variance=per_sample,
                          measurement_noise=sim.range_bearing_noise, gate_threshold=16.27,
                          reinit_after_gated=3,
                          sensor_timeout=5.0, target_lost_timeout=0.0)
    return cfg.replace(**changes)


#: Seconds after a teammate's start before it is scored: its heading starts unknown and the
#: linearized filter needs its motion or the sightings to find it.
SETTLE_NS = 10_000_000_000


def run_observer(sim: TeamSimResult, local: int, cfg: EstimatorConfig,
                 teammates: bool = True) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Feed the whole run to robot local's estimator; return per teammate (errors, NEES).

    Every 10th grid stamp from SETTLE_NS after the teammate's first estimate is scored.
    """
    est = TeamEstimator(cfg, NAMES[:sim.config.robots], NAMES[local])
    sightings = list(zip(sim.sighting_stamps_ns.tolist(), sim.observer.tolist(),
                         sim.target.tolist(), sim.z))
    k = 0
    errors: list[list[np.ndarray]] = [[] for _ in est.targets]
    nees: list[list[float]] = [[] for _ in est.targets]
    first: list[int | None] = [None for _ in est.targets]
    for row, stamp in enumerate(sim.stamps_ns.tolist()):
        for r in range(sim.config.robots):
            est.add_odometry(NAMES[r], stamp, sim.odometry[r, row])
        while k < len(sightings) and sightings[k][0] == stamp:
            _, o, t, z = sightings[k]
            if teammates or local in (o, t):
                est.add_sighting(NAMES[o], NAMES[t], stamp, z)
            k += 1
        est.advance(stamp)
        if row % 10:
            continue
        estimate = est.estimate_at(stamp)
        if estimate is None:
            continue
        for j, name in enumerate(est.targets):
            one = estimate.of(j)
            if one is None:
                continue
            first[j] = stamp if first[j] is None else first[j]
            if stamp < first[j] + SETTLE_NS:
                continue
            truth = sim.relative(local, NAMES.index(name))[row]
            e = metrics.state_errors(truth[None], one.state[None])[0]
            errors[j].append(e)
            nees[j].append(float(e @ np.linalg.solve(one.covariance, e)))
    return [np.array(e) for e in errors], [np.array(n) for n in nees]


@pytest.fixture(scope='module')
def sims() -> list[TeamSimResult]:
    config = TeamSimConfig(robots=4, duration_s=60.0, process_noise=(1e-3, 1e-5, 1e-5, 1e-3))
    return [simulate_team(config, np.random.default_rng(seed)) for seed in range(3)]


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_every_observer_tracks_every_teammate_consistently(sims: list[TeamSimResult],
                                                           name: str) -> None:
    """NEES over every (observer, teammate) of three runs inside a generous 4-dof band."""
    means = []
    for sim in sims:
        cfg = team_config(sim.config, filter=name)
        for local in range(sim.config.robots):
            _, nees = run_observer(sim, local, cfg)
            for values in nees:
                assert values.size > 50, 'a teammate was not tracked for long'
                means.append(float(values.mean()))
    middle = float(np.median(means))
    # 36 runs of at most 500 correlated samples each; dof 4. A start that finds a wrong heading
    # from the motion (the linearized filter, nothing to tell it otherwise) may stay off for a
    # while: at most one pair of the 36.
    assert 3.0 < middle < 6.0, f'median NEES {middle:.2f}, per pair {np.round(means, 1)}'
    assert sum(m > 10.0 for m in means) <= 1, f'per pair {np.round(means, 1)}'


def test_teammates_sightings_make_it_better(sims: list[TeamSimResult]) -> None:
    """Robot 1's median position error with every sighting against with its own only."""
    joint, alone = [], []
    for sim in sims:
        cfg = team_config(sim.config)
        for use, out in ((True, joint), (False, alone)):
            errors, _ = run_observer(sim, 0, cfg, teammates=use)
            out.extend(float(np.median(np.linalg.norm(e[:, :3], axis=1))) for e in errors
                       if e.size)
    assert np.median(joint) < 0.8 * np.median(alone), (joint, alone)


def test_the_outcomes_are_counted_per_teammate(sims: list[TeamSimResult]) -> None:
    sim = sims[0]
    est = TeamEstimator(team_config(sim.config), NAMES, 'robot1')
    assert est.add_sighting('robot9', 'robot2', 1, np.array([1.0, 0.0, 0.0])) == \
        'unknown_robot'
    assert est.add_odometry('robot9', 1, np.zeros(4)) == 'unknown_robot'
    assert est.add_sighting('robot2', 'robot2', 1, np.array([1.0, 0.0, 0.0])) == \
        'invalid_sighting'
    assert est.counters['unknown_robot'] == 2
    for row, stamp in enumerate(sim.stamps_ns.tolist()):
        for r in range(4):
            est.add_odometry(NAMES[r], stamp, sim.odometry[r, row])
    for stamp, o, t, z in zip(sim.sighting_stamps_ns.tolist(), sim.observer.tolist(),
                              sim.target.tolist(), sim.z):
        est.add_sighting(NAMES[o], NAMES[t], stamp, z)
    outcomes = est.advance(int(sim.stamps_ns[-1]))
    assert outcomes and all(o.outcome != team_engine.INVALID for o in outcomes)
    for name in est.targets:
        assert est.per_target[name]['accepted'] > 0, est.per_target[name]
        assert est.per_target[name]['started'] == 1, est.per_target[name]
    assert sum(c['heading set'] for c in est.per_target.values()) >= 1


@pytest.mark.parametrize('delay_ms', [60, -40])
def test_a_sighting_delay_applies_each_sighting_when_it_was_taken(delay_ms: int) -> None:
    """A team sighting stamped s with sighting_delay d gives what one stamped s - d does without.

    Every sighting (own, reciprocal, a teammate's of another) arrives at its stamp; with
    d > 0 it is then late and applied from the history.
    """
    sim = simulate_team(TeamSimConfig(robots=3, duration_s=12.0, field_of_view=1.8 * math.pi,
                                      max_range=20.0), np.random.default_rng(4))
    d = delay_ms * 1_000_000
    cfg = team_config(sim.config)
    delayed = TeamEstimator(cfg.replace(sighting_delay=delay_ms * 1e-3), NAMES[:3], 'robot1')
    stamped = TeamEstimator(cfg, NAMES[:3], 'robot1')
    outcomes: dict[int, list[tuple[int, str, str, int, float | None]]] = {0: [], d: []}

    def seen(c: TeamOutcome) -> tuple[int, str, str, int, float | None]:
        return c.stamp_ns, c.observer, c.target, c.outcome, None if math.isnan(c.nis) else c.nis

    sightings = list(zip(sim.sighting_stamps_ns.tolist(), sim.observer.tolist(),
                         sim.target.tolist(), sim.z))
    for est, shift in ((delayed, 0), (stamped, d)):
        k = 0
        for row, stamp in enumerate(sim.stamps_ns.tolist()):
            for r in range(3):
                est.add_odometry(NAMES[r], stamp, sim.odometry[r, row])
            while k < len(sightings) and sightings[k][0] == stamp:
                _, o, t, z = sightings[k]
                assert est.add_sighting(NAMES[o], NAMES[t], stamp - shift, z) is None
                k += 1
            outcomes[shift] += [seen(c) for c in est.advance(stamp)]
        outcomes[shift] += [seen(c) for c in est.advance(int(sim.stamps_ns[-1]) + 10 * abs(d))]
    assert len(outcomes[0]) == len(sightings) > 100
    assert outcomes[0] == outcomes[d]
    assert sorted(o[0] for o in outcomes[0]) == sorted(s - d for s, *_ in sightings)
    a = delayed.estimate_at(int(sim.stamps_ns[-1]))
    b = stamped.estimate_at(int(sim.stamps_ns[-1]))
    assert a is not None and b is not None and a.stamp_ns == b.stamp_ns
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert delayed.counters == stamped.counters
    # d > 0: the sightings of each stamp in one replay from the history, the first too
    # (before any teammate started, late against the latest input taken); d < 0: none
    looks = len(set(sim.sighting_stamps_ns.tolist()))
    assert delayed.counters['replayed'] == (looks if d > 0 else 0)
    assert delayed.per_target == stamped.per_target


def test_bad_teams_are_refused() -> None:
    with pytest.raises(ConfigError, match='at least two'):
        check_team(['robot1'], 'robot1')
    with pytest.raises(ConfigError, match='repeated'):
        check_team(['a', 'b', 'a'], 'a')
    with pytest.raises(ConfigError, match='not one of'):
        check_team(['a', 'b'], 'c')
    with pytest.raises(ConfigError, match='valid robot name'):
        check_team(['a', 'b/c'], 'a')
    with pytest.raises(ConfigError, match='valid robot name'):
        check_team(['a', '2b'], 'a')


def test_pairwise_only_settings_are_named_when_set() -> None:
    """Team mode logs, at its start, the pairwise-only settings it does not apply."""
    from relloc_ros.estimator.team import ignored_settings
    assert ignored_settings(EstimatorConfig()) == ()
    assert ignored_settings(EstimatorConfig(heading_hypotheses=12,
                                            misidentification_check=True)) == \
        ('heading_hypotheses', 'misidentification_check')
    assert ignored_settings(EstimatorConfig(heading_hypotheses=12,
                                            start_from_reciprocal=True)) == \
        ('heading_hypotheses', 'start_from_reciprocal')
