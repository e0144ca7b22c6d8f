"""The time-ordered estimator: every odometry sample integrated, sightings at their stamps."""
from __future__ import annotations

from collections.abc import Callable

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.estimator.engine import DEFAULT_ODOM_PERIOD
from relloc_ros.estimator.timeline import RelativeEstimator, Robot, SightingStatus
from relloc_ros.filters.iekf import IEKF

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
    # refused on arrival (estimator.validation), never buffered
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


def _feed_by_arrival(est: RelativeEstimator, events: list[tuple], arrival: list[int],
                     after: Callable[[RelativeEstimator], None] | None = None) -> None:
    """Push events in arrival order (stable), advancing to each arrival; after(est) each time."""
    for idx in sorted(range(len(events)), key=lambda i: arrival[i]):
        kind, stamp, value = events[idx]
        if kind == 'rb':
            est.add_sighting(stamp, value)
        else:
            est.add_odometry(Robot.LOCAL if kind == 'local' else Robot.TARGET, stamp, value)
        est.advance(arrival[idx])
        if after is not None:
            after(est)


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
    _feed_by_arrival(delayed, events, [e[1] + (150 * MS if e[0] == 'rb' else 0)
                                       for e in events])
    delayed.advance(t_end)
    a, b = in_order.estimate(), delayed.estimate()
    assert a is not None and b is not None and a.stamp_ns == b.stamp_ns
    np.testing.assert_allclose(b.state, a.state, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-12)
    assert delayed.counters['replayed'] == 40
    assert delayed.counters['accepted_sighting'] == in_order.counters['accepted_sighting'] == 40
    assert delayed.counters['stale_sighting'] == 0


def _events_with_reciprocal() -> list[tuple]:
    """Return :func:`_events` with the target's sightings of the local robot added ('recip')."""
    rng = np.random.default_rng(8)
    out = _events()
    for k in range(3, 200, 7):
        out.append(('recip', T0 + k * 10 * MS + 7 * MS,
                    np.array([2.0 + 0.1 * rng.normal(), 2.8 + 0.05 * rng.normal(), 0.0])))
    return sorted(out, key=lambda e: e[1])


def _feed_at_stamps(est: RelativeEstimator, events: list[tuple], shift_ns: int) -> list:
    """Push events in stamp order, each at its stamp; return the sightings' outcomes.

    Each event arrives at its stamp and the estimator advances to it, as the node would; the
    sightings are stamped shift_ns earlier.
    """
    outcomes = []
    for kind, stamp, value in events:
        if kind in ('rb', 'recip'):
            model = MeasurementModel.RECIPROCAL if kind == 'recip' else None
            assert est.add_sighting(stamp - shift_ns, value, model) is None
        else:
            est.add_odometry(Robot.LOCAL if kind == 'local' else Robot.TARGET, stamp, value)
        outcomes += est.advance(stamp)
    return outcomes


@pytest.mark.parametrize('delay_ms', [45, -30])
def test_a_sighting_delay_applies_each_sighting_when_it_was_taken(delay_ms: int) -> None:
    """A sighting stamped s with sighting_delay d gives what one stamped s - d does without.

    Local and reciprocal sightings, each arriving at its stamp: with d > 0 odometry stamped
    after s - d has been taken by then, so each is late and applied from the history (replayed),
    exactly like a late sighting stamped s - d; with d < 0 it waits in the queue.
    """
    events = _events_with_reciprocal()
    d = delay_ms * MS
    base = EstimatorConfig(init_from_first_sighting=False, use_reciprocal=True)
    delayed = RelativeEstimator(base.replace(sighting_delay=delay_ms * 1e-3))
    stamped = RelativeEstimator(base)
    out_delayed = _feed_at_stamps(delayed, events, 0)
    out_stamped = _feed_at_stamps(stamped, events, d)
    t_end = T0 + 2_100 * MS
    out_delayed += delayed.advance(t_end)
    out_stamped += stamped.advance(t_end)
    sightings = [e for e in events if e[0] in ('rb', 'recip')]
    assert len(out_delayed) == len(sightings) == 69
    assert [(o.stamp_ns, o.status, o.model) for o in out_delayed] == \
        [(o.stamp_ns, o.status, o.model) for o in out_stamped]
    assert [o.stamp_ns for o in out_delayed] == [e[1] - d for e in sightings]
    for a, b in zip(out_delayed, out_stamped):
        assert a.result is not None and b.result is not None
        np.testing.assert_array_equal(a.result.innovation, b.result.innovation)
    a, b = delayed.estimate(), stamped.estimate()
    assert a is not None and b is not None and a.stamp_ns == b.stamp_ns
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert delayed.counters == stamped.counters
    assert delayed.counters['accepted_sighting'] == 69  # (local and reciprocal)
    # late by d: each sighting went through the history (d > 0), or none did (d < 0)
    assert delayed.counters['replayed'] == (69 if d > 0 else 0)
    # and the history's replay is the in-order result
    in_order = RelativeEstimator(base)
    for kind, stamp, value in sorted(events, key=lambda e: e[1] - (d if e[0] in ('rb', 'recip')
                                                                   else 0)):
        if kind in ('rb', 'recip'):
            in_order.add_sighting(stamp - d, value,
                                  MeasurementModel.RECIPROCAL if kind == 'recip' else None)
        else:
            in_order.add_odometry(Robot.LOCAL if kind == 'local' else Robot.TARGET, stamp,
                                  value)
    in_order.advance(t_end)
    c = in_order.estimate()
    assert c is not None and c.stamp_ns == a.stamp_ns and in_order.counters['replayed'] == 0
    np.testing.assert_allclose(a.state, c.state, atol=1e-9)
    np.testing.assert_allclose(a.covariance, c.covariance, atol=1e-12)


def test_a_delayed_sighting_older_than_the_history_is_stale() -> None:
    est = RelativeEstimator(EstimatorConfig(measurement_model='position', history_length=0.0,
                                            sighting_delay=0.1))
    est.add_sighting(T0, np.array([2.0, 0.0, 0.0]))  # the start, at T0 - 100 ms
    est.add_odometry(Robot.LOCAL, T0 + 200 * MS, np.zeros(4))
    (start,) = est.advance(T0 + 200 * MS)
    assert start.status is SightingStatus.INITIALIZED and start.stamp_ns == T0 - 100 * MS
    # stamped after the filter's time, taken before it: late, with no history to replay
    est.add_sighting(T0 + 250 * MS, np.array([2.0, 0.1, 0.0]))
    (out,) = est.advance(T0 + 300 * MS)
    assert out.status is SightingStatus.STALE and out.stamp_ns == T0 + 150 * MS
    assert est.counters['stale_sighting'] == 1


def _history_inversions(est: RelativeEstimator) -> int:
    keys = [(h.stamp, h.seq) for h in est._history]
    return sum(1 for a, b in zip(keys, keys[1:]) if b < a)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 300), min_size=12, max_size=12), st.booleans(),
       st.integers(0, 2**32 - 1))
def test_any_delays_within_the_history_give_the_in_order_result(
        delays_ms: list[int], first_sighting: bool, seed: int) -> None:
    """Odometry and sightings delayed by up to 300 ms (history 1 s): the same final estimate.

    Also holds the history's bookkeeping: it is in (stamp, seq) order, searched by bisection,
    except for the inputs taken out of order before the start, which are counted exactly.
    """
    events = _events()
    rng = np.random.default_rng(seed)
    pattern = np.array(delays_ms)[rng.integers(0, len(delays_ms), len(events))] * MS
    cfg = EstimatorConfig(init_from_first_sighting=first_sighting, history_length=1.0)
    in_order = RelativeEstimator(cfg)
    _feed_run(in_order, list(range(len(events))), events, 0, T0 + 2_500 * MS)
    delayed = RelativeEstimator(cfg)
    inverted = []  # whether the history ever held inputs taken out of order (before the start)

    def bookkept(est: RelativeEstimator) -> None:
        assert est._inversions == _history_inversions(est)
        inverted.append(est._inversions > 0)
    _feed_by_arrival(delayed, events, [e[1] + int(d) for e, d in zip(events, pattern)],
                     bookkept)
    delayed.advance(T0 + 2_500 * MS)
    a, b = in_order.estimate(), delayed.estimate()
    assert a is not None and b is not None and a.stamp_ns == b.stamp_ns
    # Inputs late before the start are replayed too (late against the latest input taken):
    # the history never holds inputs out of order, and a start from a sighting taken after
    # later odometry is the in-order start. (Before, with delays [0 x 6, 9 ms, 0 x 5] and seed
    # 1467928, two inputs had been held out of order before the start and the heading differed
    # by 4e-8 rad.)
    assert not any(inverted)
    np.testing.assert_allclose(b.state, a.state, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-12)
    assert delayed.counters['stale_sighting'] == 0 and delayed.counters['late_odometry'] == 0


def test_odometry_older_than_the_history_holds_from_the_filter_time_also_when_replayed() -> None:
    """A twist too old to replay takes effect at the filter's time, and stays there in replays."""
    cfg = EstimatorConfig(init_from_first_sighting=False, history_length=0.1,
                          sensor_timeout=30.0)
    late, ref = RelativeEstimator(cfg), RelativeEstimator(cfg)
    fast = np.array([1.0, 0.0, 0.0, 0.2])
    for k in range(51):
        for est in (late, ref):
            est.add_odometry(Robot.LOCAL, T0 + k * 10 * MS, np.zeros(4))
    for est in (late, ref):
        est.advance(T0 + 500 * MS)
    late.add_odometry(Robot.TARGET, T0 + 100 * MS, fast)  # 400 ms old: beyond the history
    ref.add_odometry(Robot.TARGET, T0 + 500 * MS, fast)   # what it amounts to
    for k in range(51, 56):
        for est in (late, ref):
            est.add_odometry(Robot.LOCAL, T0 + k * 10 * MS, np.zeros(4))
    for est in (late, ref):
        est.advance(T0 + 560 * MS)
    # a late input within the history: the replay goes back over the twist held from 500 ms
    for est in (late, ref):
        est.add_odometry(Robot.LOCAL, T0 + 485 * MS, np.zeros(4))
        est.advance(T0 + 600 * MS)
    a, b = ref.estimate_at(T0 + 700 * MS), late.estimate_at(T0 + 700 * MS)
    assert a is not None and b is not None
    np.testing.assert_allclose(b.state, a.state, atol=1e-12)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-12)
    # the target moved 1 m/s from 500 ms (the test is not vacuous)
    assert a.state[0] - cfg.initial_state[0] == pytest.approx(0.2, abs=1e-3)
    assert late.counters['late_odometry'] == 1 and late.counters['replayed'] == 1
    assert ref.counters['replayed'] == 1
    assert _history_inversions(late) == late._inversions == 0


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


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_odometry_dropout_covariance_grows_with_the_square_of_the_time(name: str) -> None:
    """Target odometry stops: after sensor_timeout its twist is zero with Sigma tau^2 growth.

    The local robot stands still and the fixed process noise is zero, so the covariance changes
    only through the dropout: position block R(theta) diag(Sigma'_vx, Sigma'_vy) R^T tau^2,
    z Sigma'_vz tau^2, heading Sigma'_wz tau^2, Sigma' = dropout_twist_variance + u_last^2.
    """
    sigma = np.array([0.25, 0.1, 0.05, 0.3])
    last = np.array([0.4, 0.0, 0.0, 0.2])
    cfg = EstimatorConfig(filter=name, init_from_first_sighting=False, process_noise_mode='fixed',
                          process_noise=(0.0, 0.0, 0.0, 0.0), initial_state=(2.0, 1.0, 0.0, 0.7),
                          initial_covariance=(1e-12, 1e-12, 1e-12, 1e-12), sensor_timeout=1.0,
                          dropout_twist_variance=tuple(sigma))
    est = RelativeEstimator(cfg)
    est.add_odometry(Robot.TARGET, T0, last)
    for k in range(0, 301):
        est.add_odometry(Robot.LOCAL, T0 + k * 10 * MS, np.zeros(4))
    est.advance(T0)
    assert est.dropout_onsets_ns()[Robot.TARGET] == T0 + 1000 * MS
    theta = 0.7 + 0.2 * 1.0  # the last twist is held until the onset, then zero
    full = sigma + last ** 2
    for t_ms in (1000, 1005, 1500, 2400, 3000, 3700):
        est.advance(T0 + t_ms * MS)
        e = est.estimate_at(T0 + t_ms * MS)
        assert e is not None
        tau = max(0.0, (t_ms - 1000) * 1e-3)
        r = models.rot_z(theta)
        want = np.zeros((4, 4))
        want[:3, :3] = r @ np.diag(full[:3]) @ r.T * tau ** 2
        want[3, 3] = full[3] * tau ** 2
        np.testing.assert_allclose(e.covariance, want, atol=1e-9)
        np.testing.assert_allclose(e.state[models.ITHETA], theta, atol=1e-12)
    # the target's odometry returns: the twist is used again and the variance stops growing
    est.add_odometry(Robot.TARGET, T0 + 3000 * MS, np.zeros(4))
    for k in range(301, 500):
        est.add_odometry(Robot.LOCAL, T0 + k * 10 * MS, np.zeros(4))
        est.add_odometry(Robot.TARGET, T0 + k * 10 * MS, np.zeros(4))
    est.advance(T0 + 5000 * MS)
    at_return = est.estimate_at(T0 + 3000 * MS)
    later = est.estimate_at(T0 + 4990 * MS)
    assert at_return is not None and later is not None
    np.testing.assert_allclose(later.covariance, at_return.covariance, atol=1e-12)
