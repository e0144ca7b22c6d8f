"""The node's health bookkeeping: screening order, rates, missed ticks and the levels."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.estimator.health import (HealthMonitor, input_key, KNOWN_REASONS, Level,
                                         pose_reset_refusal, SIGHTINGS)

S = 1_000_000_000
T0 = 100 * S


def monitor(**changes: object) -> HealthMonitor:
    return HealthMonitor(EstimatorConfig().replace(**changes), T0)


def values(m: HealthMonitor, now: int, counters: dict[str, int] | None = None,
           cov: np.ndarray | None = None) -> tuple[Level, str, dict[str, str]]:
    report = m.report(now, counters or {}, cov)
    return report.level, report.message, dict(report.values)


def feed_all(m: HealthMonitor, now: int) -> None:
    for stream in ('local/odom', 'target/odom', SIGHTINGS):
        m.arrived(stream, now)


def test_duplicates_are_per_topic_and_bitwise() -> None:
    m = monitor()
    z = np.array([1.0, math.nan, 0.0])
    key = input_key(T0, z, frame_id='base_link')
    assert m.screen('relative_position', key, T0, T0, 'base_link') is None
    assert m.screen('relative_position', key, T0, T0, 'base_link') == 'duplicate'
    assert m.screen('range_bearing', key, T0, T0, 'base_link') is None  # other topic
    other = input_key(T0 + 1, z, frame_id='base_link')
    assert m.screen('relative_position', other, T0 + 1, T0, 'base_link') is None
    assert m.refusals == {'duplicate': 1}
    assert m.received['relative_position'] == 3


def test_future_stamps_refused_beyond_the_tolerance_unless_the_clock_is_unset() -> None:
    m = monitor(future_tolerance=0.5)
    assert m.screen('t', b'a', T0 + S // 2, T0) is None
    assert m.screen('t', b'b', T0 + S // 2 + 1, T0) == 'stamp_in_future'
    assert m.screen('t', b'c', T0 + 1000 * S, 0) is None  # sim time before the first /clock
    assert m.refusals == {'stamp_in_future': 1}


@pytest.mark.parametrize(('policy', 'passes', 'counted'), [
    ('ignore', True, 0), ('warn', True, 1), ('reject', False, 1)])
def test_frame_id_policy(policy: str, passes: bool, counted: int) -> None:
    m = monitor(frame_id_policy=policy)
    for k, frame in enumerate(['base_link', 'map', '']):
        refusal = m.screen('relative_position', bytes([k]), T0, T0, frame)
        if frame == 'base_link':
            assert refusal is None
        else:
            assert (refusal is None) == passes
    assert m.refusals['frame_id_mismatch'] == 2 * counted
    assert m.screen('local/odom', b'o', T0, T0, None) is None  # odometry is not checked


def test_rates_over_the_window() -> None:
    m = monitor()
    for k in range(100):  # 20 Hz for 5 s
        m.arrived('local/odom', T0 + k * S // 20)
    now = T0 + 5 * S
    assert m.rate('local/odom', now) == pytest.approx(20.0, rel=0.05)
    assert m.rate('local/odom', now + 10 * S) == 0.0
    assert m.rate('target/odom', now) == 0.0


def test_missed_ticks_only_beyond_one_and_a_half_periods_and_not_on_sim_time() -> None:
    m = monitor(frequency=50.0)  # 20 ms
    period = 20_000_000
    wall = [0, period, 2 * period + 9_000_000, 3 * period + 9_000_000, 5 * period]
    assert [m.tick(w) for w in wall] == [False, False, False, False, True]
    assert m.missed_ticks == 1
    sim = HealthMonitor(EstimatorConfig(frequency=50.0), T0, sim_time=True)
    # on sim time the node clock counts: wall gaps do not, a jump back does not
    assert not sim.tick(0, T0) and not sim.tick(10 * S, T0 + period) and sim.missed_ticks == 0
    assert sim.tick(10 * S + 1, T0 + 4 * period) and sim.missed_ticks == 1
    assert not sim.tick(10 * S + 2, T0) and not sim.tick(10 * S + 3, T0 + period)
    assert not sim.tick(10 * S + 4) and sim.missed_ticks == 1


def test_a_resumed_timer_counts_no_missed_ticks_for_its_pause() -> None:
    m = monitor(frequency=50.0)  # 20 ms
    period = 20_000_000
    assert not m.tick(0) and not m.tick(period)
    m.resume_ticks()  # stopped (a deactivated lifecycle node), started 10 s later
    assert not m.tick(10 * S) and not m.tick(10 * S + period)
    assert m.tick(10 * S + 3 * period) and m.missed_ticks == 1  # then late ticks count again


def test_replays_restarts_and_set_pose_are_not_refusals() -> None:
    m = monitor()
    for benign in ('replayed', 'reinitialized', 'set_state', 'accepted_sighting'):
        level, message, _ = values(m, T0 + S // 2, counters={benign: 5})
        assert 'refused' not in message, (benign, message)
    _, message, _ = values(m, T0 + S // 2, counters={'gated_sighting': 1})
    assert '1 input(s) refused' in message


def test_levels_and_thresholds() -> None:
    m = monitor(sensor_timeout=1.0)
    level, message, kv = values(m, T0 + S // 2)
    assert level is Level.OK and message == 'OK'
    assert kv['time since last sighting (s)'] == 'never'
    assert kv['covariance trace'] == 'n/a' and kv['last NIS'] == 'n/a'
    assert set(KNOWN_REASONS) <= set(kv)
    level, message, _ = values(m, T0 + 2 * S)  # nothing since the start, beyond the timeout
    assert level is Level.ERROR and 'no odometry' in message

    now = T0 + 10 * S
    feed_all(m, now)
    cov = np.diag([0.1, 0.2, 0.3, 0.4])
    level, _, kv = values(m, now, {'accepted_sighting': 4}, cov)
    assert level is Level.OK
    assert float(kv['covariance trace']) == pytest.approx(1.0)
    assert kv['accepted sightings'] == '4' and 'accepted_sighting' not in kv

    m.arrived('local/odom', now + 2 * S)  # target/odom silent for 2 s: WARN
    m.arrived(SIGHTINGS, now + 2 * S)
    level, message, _ = values(m, now + 2 * S, {}, cov)
    assert level is Level.WARN and 'no target/odom' in message

    feed_all(m, now + 3 * S)
    m.arrived('local/odom', now + 14 * S)
    m.arrived('target/odom', now + 14 * S)
    level, message, _ = values(m, now + 14 * S, {}, cov)  # sightings silent 11 s > 10 x 1 s
    assert level is Level.WARN and 'no sighting' in message

    feed_all(m, now + 15 * S)
    level, message, kv = values(m, now + 15 * S, {'odometry_non_finite': 2}, cov)
    assert level is Level.WARN and '2 input(s) refused' in message
    assert kv['odometry_non_finite'] == '2'
    level, _, _ = values(m, now + 15 * S, {'odometry_non_finite': 2}, cov)  # none new
    assert level is Level.OK

    for bad in (np.diag([0.1, 0.2, -0.3, 0.4]), np.full((4, 4), math.nan)):
        level, message, _ = values(m, now + 15 * S, {'odometry_non_finite': 2}, bad)
        assert level is Level.ERROR and 'covariance' in message


def test_node_refusals_reported_beside_the_core_counters() -> None:
    m = monitor()
    m.refuse('set_pose_non_finite')
    _, _, kv = values(m, T0, {'gated_sighting': 3, 'reinitialized': 1, 'initialized': 1})
    assert kv['set_pose_non_finite'] == '1' and kv['gated_sighting'] == '3'
    assert kv['reinitialized'] == '1' and 'initialized' not in kv


def test_pose_reset_refusals() -> None:
    x = np.array([1.0, 2.0, 0.0, 0.3])
    good = np.diag([0.1, 0.1, 0.1, 0.2])
    assert pose_reset_refusal(x, good) is None
    assert pose_reset_refusal(np.array([math.nan, 0, 0, 0]), good) == 'set_pose_non_finite'
    assert pose_reset_refusal(x, np.diag([0.1, math.inf, 0.1, 0.2])) == 'set_pose_non_finite'
    assert pose_reset_refusal(x, np.zeros((4, 4))) == 'set_pose_not_positive_definite'
    asym = good.copy()
    asym[0, 1] = 0.05
    assert pose_reset_refusal(x, asym) == 'set_pose_not_positive_definite'
    assert pose_reset_refusal(x, np.diag([0.1, -0.1, 0.1, 0.2])) == \
        'set_pose_not_positive_definite'


def test_self_check_and_heading_observability_in_the_report() -> None:
    from relloc_ros.estimator.consistency import HeadingObservability
    m = monitor(nis_window=10, nis_alarm_windows=2)
    now = T0 + 10 * S
    feed_all(m, now)
    cov = np.diag([0.1, 0.2, 0.3, 0.4])
    level, _, kv = values(m, now, {}, cov)
    assert level is Level.OK
    assert kv['NIS self-check'] == 'too few sightings' and kv['NIS window mean'] == 'n/a'
    rng = np.random.default_rng(0)
    for nis in 6.0 * rng.chisquare(3, 20):  # two windows far above the band
        m.sighting_nis(float(nis))
    level, message, kv = values(m, now, {}, cov)
    assert level is Level.WARN and message.startswith('overconfident: the mean NIS')
    assert kv['NIS self-check'] == 'overconfident'
    assert kv['last NIS'] != 'n/a'
    m.restart(now)  # a reset forgets the innovations of the old filter
    assert values(m, now, {}, cov)[2]['NIS self-check'] == 'too few sightings'

    heading = HeadingObservability()
    for k in range(8):  # the variance grows, no sighting takes any back
        heading.add(now + k * S // 10, 0.1 * (k + 1), 0.1 * (k + 1))
    report = m.report(now, {}, cov, heading)
    assert report.level is Level.OK  # a value, not a fault: a target may stand still
    assert dict(report.values)['heading observable'].startswith('no ')


def test_a_p_scale_alarm_warns_with_its_reason() -> None:
    """NIS inside its band, scores of a P too large: WARN underconfident, the P-scale said so."""
    m = monitor(nis_window=10, nis_alarm_windows=2, pscale_window=500)
    now = T0 + 10 * S
    feed_all(m, now)
    cov = np.diag([0.1, 0.2, 0.3, 0.4])
    for _ in range(40):  # NIS at its mean; every score as negative as a P 10x too large's
        m.sighting_nis(3.0, -0.5, 0.3)
    level, message, kv = values(m, now, {}, cov)
    assert level is Level.WARN
    assert message == ('underconfident: the P-scale Z (last 500 sightings) below -2.58 at the '
                       'last 2 checks')
    assert kv['NIS self-check'] == 'consistent'
    assert kv['P-scale self-check'] == kv['self-check'] == 'underconfident'
    assert float(kv['P-scale Z']) == pytest.approx(-0.5 * 40 / math.sqrt(0.3 * 40), abs=0.01)
    for nis in 6.0 * np.random.default_rng(1).chisquare(3, 20):  # the NIS too, above
        m.sighting_nis(float(nis), 5.0, 0.3)
    level, message, kv = values(m, now, {}, cov)
    assert message.startswith('overconfident: the mean NIS of the last 2 windows')
    assert kv['self-check'] == 'overconfident'
    m.restart(now)
    assert values(m, now, {}, cov)[2]['P-scale self-check'] == 'too few sightings'
