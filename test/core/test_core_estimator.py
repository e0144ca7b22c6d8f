"""The time-ordered estimator: every odometry sample integrated, sightings at their stamps."""
from __future__ import annotations

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.estimator import (DEFAULT_ODOM_PERIOD, RelativeEstimator, Robot,
                                       SightingStatus)
from relloc_ros.core.iekf import IEKF

MS = 1_000_000
T0 = 1_000 * MS  # stamps start here: a zero stamp means 'unset' and is refused


def test_every_odometry_sample_is_integrated_in_stamp_order() -> None:
    """Interleaved samples of both robots give the same result as a hand-driven filter."""
    cfg = EstimatorConfig(init_from_first_sighting=False, initial_state=(2.0, 1.0, 0.0, 0.3),
                          process_noise_mode='fixed')
    est = RelativeEstimator(cfg)
    local = [(T0, [0.5, 0, 0, -0.5]), (T0 + 10 * MS, [0.6, 0, 0, -0.4]),
             (T0 + 20 * MS, [0.4, 0, 0, 0.1])]
    target = [(T0 + 5 * MS, [0.5, 0.1, 0, 0.5]), (T0 + 15 * MS, [0.2, 0, 0.1, 0.9])]
    # pushed out of order: the estimator sorts by stamp
    for stamp, tw in reversed(local):
        est.add_odometry(Robot.LOCAL, stamp, np.array(tw, dtype=float))
    for stamp, tw in target:
        est.add_odometry(Robot.TARGET, stamp, np.array(tw, dtype=float))
    est.advance(T0 + 30 * MS)
    assert est.time_ns == T0 + 20 * MS
    e = est.estimate_at(T0 + 30 * MS)
    assert e is not None and est.time_ns == T0 + 20 * MS

    ref = IEKF(cfg)
    u = np.zeros(8)
    events = sorted([(s, 0, tw) for s, tw in local] + [(s, 1, tw) for s, tw in target],
                    key=lambda e: e[0])
    t = T0
    for stamp, who, tw in events:
        ref.predict((stamp - t) * 1e-9, u)
        t = stamp
        u[4 * who:4 * who + 4] = tw
    ref.predict((T0 + 30 * MS - t) * 1e-9, u)
    np.testing.assert_allclose(e.state, ref.state, atol=1e-12)
    np.testing.assert_allclose(e.covariance, ref.covariance, atol=1e-12)


def test_sighting_is_applied_at_its_own_stamp() -> None:
    cfg = EstimatorConfig(init_from_first_sighting=False, initial_state=(2.0, 0.0, 0.0, 0.0),
                          measurement_model='position', process_noise_mode='fixed')
    est = RelativeEstimator(cfg)
    est.add_odometry(Robot.LOCAL, T0, np.array([1.0, 0.0, 0.0, 0.0]))
    est.add_odometry(Robot.TARGET, T0, np.zeros(4))
    est.add_sighting(T0 + 50 * MS, np.array([1.95, 0.0, 0.0]))
    outcomes = est.advance(T0 + 100 * MS)
    assert [o.status for o in outcomes] == [SightingStatus.ACCEPTED]

    ref = IEKF(cfg)
    u = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    ref.predict(0.05, u)
    ref.update(MeasurementModel.POSITION, np.array([1.95, 0.0, 0.0]))
    ref.predict(0.05, u)
    e = est.estimate_at(T0 + 100 * MS)
    assert e is not None
    np.testing.assert_allclose(e.state, ref.state, atol=1e-12)


def test_initialization_from_first_range_bearing_sighting() -> None:
    est = RelativeEstimator(EstimatorConfig())
    est.add_odometry(Robot.LOCAL, MS, np.zeros(4))
    assert est.estimate() is None and est.advance(10 * MS) == []
    z = np.array([3.0, 0.5, 0.1])
    est.add_sighting(20 * MS, z)
    (out,) = est.advance(20 * MS)
    assert out.status is SightingStatus.INITIALIZED
    e = est.estimate()
    assert e is not None and e.stamp_ns == 20 * MS
    np.testing.assert_allclose(e.state[:3], models.rb_to_position(z))
    assert e.covariance[3, 3] == pytest.approx(EstimatorConfig().init_heading_variance)
    j = models.J_position_rb(z)
    np.testing.assert_allclose(e.covariance[:3, :3],
                               j @ EstimatorConfig().range_bearing_noise_matrix() @ j.T,
                               atol=1e-12)


def test_late_and_bad_sightings_are_counted_not_applied() -> None:
    est = RelativeEstimator(EstimatorConfig(measurement_model='position', history_length=0.0))
    est.add_sighting(100 * MS, np.array([2.0, 0.0, 0.0]))
    est.add_odometry(Robot.LOCAL, 200 * MS, np.zeros(4))
    est.advance(200 * MS)
    est.add_sighting(150 * MS, np.array([2.0, 0.1, 0.0]))   # older than the filter's time
    # refused on arrival (core.validation), never buffered
    assert est.add_sighting(250 * MS, np.array([np.nan, 0.0, 0.0])) == 'sighting_non_finite'
    statuses = [o.status for o in est.advance(300 * MS)]
    assert statuses == [SightingStatus.STALE]
    assert est.counters['stale_sighting'] == 1 and est.counters['sighting_non_finite'] == 1


def test_odometry_density_uses_the_robots_period() -> None:
    """Odometry noise of one sample held over its period integrates to G var G^T period^2."""
    var = np.array([0.0, 0.0, 0.0, 0.04])
    cfg = EstimatorConfig(init_from_first_sighting=False, initial_state=(10.0, 0.0, 0.0, 0.0),
                          initial_covariance=(1e-12,) * 4, process_noise_mode='odometry')
    est = RelativeEstimator(cfg)
    period = 10 * MS
    for k in range(101):
        est.add_odometry(Robot.LOCAL, T0 + k * period, np.zeros(4), var)
        est.add_odometry(Robot.TARGET, T0 + k * period, np.zeros(4), np.zeros(4))
    est.advance(T0 + 100 * period)
    assert est.time_ns == T0 + 100 * period
    # heading variance: 100 samples, each var * period^2, but the first, held before the
    # period is known, counts with DEFAULT_ODOM_PERIOD in place of one period
    expected = 0.04 * 0.01 * (99 * 0.01 + DEFAULT_ODOM_PERIOD)
    assert est.kalman.covariance[3, 3] == pytest.approx(expected, rel=1e-9)


def _feed_run(est: RelativeEstimator, order: list[int], events: list[tuple], step_ms: int,
              t_end: int) -> None:
    """Push events in the given order, advancing to each arrival time as the node would."""
    for idx in order:
        kind, stamp, value = events[idx]
        if kind == 'local':
            est.add_odometry(Robot.LOCAL, stamp, value)
        elif kind == 'target':
            est.add_odometry(Robot.TARGET, stamp, value)
        else:
            est.add_sighting(stamp, value)
        est.advance(stamp + step_ms * MS)
    est.advance(t_end)


def _events() -> list[tuple]:
    rng = np.random.default_rng(5)
    out: list[tuple] = []
    for k in range(200):
        t = T0 + k * 10 * MS
        out.append(('local', t, np.array([0.5, 0.0, 0.0, -0.5])))
        out.append(('target', t + 3 * MS, np.array([0.5, 0.0, 0.0, 0.5])))
        if k % 5 == 2:
            out.append(('rb', t + 5 * MS, np.array([2.0 + 0.1 * rng.normal(),
                                                    0.3 + 0.05 * rng.normal(), 0.0])))
    return out


def test_delayed_sightings_within_history_give_the_in_order_result() -> None:
    events = _events()
    t_end = T0 + 2_100 * MS
    in_order = RelativeEstimator(EstimatorConfig(init_from_first_sighting=False))
    _feed_run(in_order, list(range(len(events))), events, 0, t_end)
    # each sighting arrives 150 ms late, after later odometry was processed
    delayed = RelativeEstimator(EstimatorConfig(init_from_first_sighting=False,
                                                history_length=1.0))
    arrival = [e[1] + (150 * MS if e[0] == 'rb' else 0) for e in events]
    order = sorted(range(len(events)), key=lambda i: arrival[i])
    for idx in order:
        kind, stamp, value = events[idx]
        if kind == 'rb':
            delayed.add_sighting(stamp, value)
        else:
            delayed.add_odometry(Robot.LOCAL if kind == 'local' else Robot.TARGET, stamp, value)
        delayed.advance(arrival[idx])
    delayed.advance(t_end)
    a, b = in_order.estimate(), delayed.estimate()
    assert a is not None and b is not None and a.stamp_ns == b.stamp_ns
    np.testing.assert_allclose(b.state, a.state, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-12)
    assert delayed.counters['replayed'] == 40
    assert delayed.counters['accepted_sighting'] == in_order.counters['accepted_sighting'] == 40
    assert delayed.counters['stale_sighting'] == 0


def test_sightings_older_than_the_history_are_refused() -> None:
    est = RelativeEstimator(EstimatorConfig(init_from_first_sighting=False, history_length=0.1))
    for k in range(50):
        est.add_odometry(Robot.LOCAL, T0 + k * 10 * MS, np.zeros(4))
    est.advance(T0 + 500 * MS)
    est.add_sighting(T0 + 300 * MS, np.array([2.0, 0.1, 0.0]))  # 190 ms old > 100 ms
    (out,) = est.advance(T0 + 500 * MS)
    assert out.status is SightingStatus.STALE and est.counters['stale_sighting'] == 1


def test_set_state_is_not_undone_by_a_late_input() -> None:
    est = RelativeEstimator(EstimatorConfig(init_from_first_sighting=False, history_length=1.0))
    for k in range(20):
        est.add_odometry(Robot.LOCAL, T0 + k * 10 * MS, np.zeros(4))
    est.advance(T0 + 200 * MS)
    est.set_state(np.array([5.0, 1.0, 0.0, 0.3]), np.eye(4) * 0.01)
    est.add_odometry(Robot.TARGET, T0 + 50 * MS, np.zeros(4))  # late, within the history
    est.advance(T0 + 300 * MS)
    e = est.estimate()
    assert e is not None
    np.testing.assert_allclose(e.state, [5.0, 1.0, 0.0, 0.3], atol=1e-12)
    assert est.counters['replayed'] == 0 and est.counters['late_odometry'] == 1
