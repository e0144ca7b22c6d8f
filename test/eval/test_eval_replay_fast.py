"""The vectorized replay equals the node's step-by-step path (1e-9), in every mode."""
from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.estimator.timeline import make_filter
from relloc_ros.eval.replay import InputEvents, replay_fast, replay_stepwise, Trace
from relloc_ros.eval.replay import sim_inputs
from relloc_ros.sim import SimConfig, simulate, VelocitySchedule

IntArray = npt.NDArray[np.int64]
MRCLAM6 = Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mrclam' / 'MRCLAM_Dataset6'


def assert_same(a: Trace, b: Trace, tol: float = 1e-9) -> None:
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    np.testing.assert_array_equal(a.sample_index, b.sample_index)
    np.testing.assert_allclose(a.estimate, b.estimate, atol=tol, rtol=0)
    scale = max(1.0, float(np.max(np.abs(a.covariance))))
    np.testing.assert_allclose(a.covariance, b.covariance, atol=tol * scale, rtol=0)
    np.testing.assert_allclose(a.gains, b.gains, atol=tol, rtol=0)
    np.testing.assert_allclose(a.nis, b.nis, atol=tol, rtol=1e-9)
    assert (a.updates, a.rejected, a.reciprocal_updates, a.reciprocal_rejected) == \
        (b.updates, b.rejected, b.reciprocal_updates, b.reciprocal_rejected)
    assert a.counters == b.counters


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry', 'auto'])
def test_predict_many_equals_predict_steps(name: str, mode: str) -> None:
    rng = np.random.default_rng(0)
    k = 300
    dt = rng.uniform(0.0, 0.03, k)
    dt[7] = 0.0
    u = rng.normal(0.0, 0.5, (k, 8))
    density = np.abs(rng.normal(0.0, 0.01, (k, 8)))
    density[10:20, 0:4] = 0.0  # auto falls back to the fixed density there
    f = make_filter(EstimatorConfig(filter=name, process_noise_mode=mode,
                                    process_noise_floor=(1e-3, 1e-4, 1e-5, 1e-3)))
    f.reset(np.array([2.0, 1.0, 0.3, 0.5]), np.diag([0.1, 0.2, 0.3, 0.4]))
    g = copy.copy(f)
    states, covs = g.predict_many(dt, u, density)
    for j in range(k):
        f.predict(dt[j], u[j], density[j])
        np.testing.assert_allclose(states[j], f.state, atol=1e-12)
        np.testing.assert_allclose(covs[j], f.error_covariance, atol=1e-12)
    np.testing.assert_allclose(g.covariance, f.covariance, atol=1e-12)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('model', ['position', 'range_bearing'])
@pytest.mark.parametrize('mode,init', [('fixed', False), ('odometry', True), ('auto', True)])
def test_fast_replay_equals_stepwise_on_simulated_runs(name: str, model: str, mode: str,
                                                       init: bool) -> None:
    sim = simulate(VelocitySchedule.non_permanent(8.0),
                   SimConfig(duration_s=8.0, local_odom_noise=(1e-3, 0, 0, 1e-3),
                             target_odom_noise=(1e-3, 0, 0, 1e-3), target_odom_offset_s=0.003),
                   np.random.default_rng(1))
    cfg = EstimatorConfig(filter=name, measurement_model=model, process_noise_mode=mode,
                          init_from_first_sighting=init, gate_threshold=9.0,
                          local_twist_noise_gain=(1e-3, 1e-4, 0.0, 1e-2),
                          target_twist_noise_gain=(2e-3, 0.0, 1e-4, 2e-2))
    events = sim_inputs(sim, cfg.measurement_model)
    samples = np.arange(sim.truth_stamps_ns[0], sim.truth_stamps_ns[-1], 13_000_000)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    assert_same(replay_stepwise(events, cfg, samples), fast)


def test_fast_replay_out_of_order_inputs() -> None:
    """Stamps out of arrival order: equal to stepwise while each input arrives by its stamp.

    Declined when one arrives after it (the estimator would rewind its history).
    """
    import dataclasses
    sim = simulate(VelocitySchedule.permanent(), SimConfig(duration_s=2.0),
                   np.random.default_rng(2))
    events = sim_inputs(sim, EstimatorConfig().measurement_model)
    swapped = events.stamps_ns.copy()
    swapped[[10, 11]] = swapped[[11, 10]] + np.array([0, 5_000_000])
    early = dataclasses.replace(events, stamps_ns=swapped)
    assert np.all(early.arrival_ns <= early.stamps_ns)
    fast = replay_fast(early, EstimatorConfig(), sim.truth_stamps_ns)
    assert fast is not None
    assert_same(replay_stepwise(early, EstimatorConfig(), sim.truth_stamps_ns), fast)
    late_stamps = events.stamps_ns.copy()
    late_stamps[40] -= 50_000_000
    late = dataclasses.replace(events, stamps_ns=late_stamps)
    assert replay_fast(late, EstimatorConfig(), sim.truth_stamps_ns) is None


@pytest.mark.skipif(not MRCLAM6.is_dir(), reason='shared MRCLAM data not present')
@pytest.mark.parametrize('reciprocal,reinit', [(False, 0), (True, 0), (False, 2)])
def test_fast_replay_equals_stepwise_on_real_data(reciprocal: bool, reinit: int) -> None:
    """MRCLAM Dataset 6, robots 3 -> 1, the first 120 s: gaps, bursts, gating, reciprocal."""
    from relloc_ros.studies.mrclam import load_dataset, pair
    from relloc_ros.studies.mrclam_report import pair_inputs, sample_times
    data = pair(load_dataset(MRCLAM6), 3, 1)
    events = pair_inputs(data)
    samples = sample_times(data)
    samples = samples[samples < samples[0] + 240_000_000_000]
    cfg = EstimatorConfig(measurement_noise=(0.01, 4e-4, 4e-4), process_noise_mode='odometry',
                          local_twist_variance=(0.05, 0.005, 0.0, 0.1),
                          target_twist_variance=(0.05, 0.005, 0.0, 0.1),
                          use_reciprocal=reciprocal, gate_threshold=16.0,
                          reinit_after_gated=reinit)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    assert_same(replay_stepwise(events, cfg, samples), fast)
    if reinit:
        assert fast.counters.get('reinitialized', 0) > 0  # the case is exercised


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry'])
def test_predict_many_with_dropout_noise_equals_predict_steps(name: str, mode: str) -> None:
    rng = np.random.default_rng(3)
    k = 200
    dt = rng.uniform(0.0, 0.03, k)
    u = rng.normal(0.0, 0.5, (k, 8))
    density = np.abs(rng.normal(0.0, 0.01, (k, 8)))
    unknown = np.zeros((k, 8))
    unknown[50:120, 4:8] = np.abs(rng.normal(0.0, 0.3, (70, 4)))
    unknown[90:150, 0:4] = np.abs(rng.normal(0.0, 0.3, (60, 4)))
    f = make_filter(EstimatorConfig(filter=name, process_noise_mode=mode))
    f.reset(np.array([2.0, 1.0, 0.3, 0.5]), np.diag([0.1, 0.2, 0.3, 0.4]))
    g, h = copy.copy(f), copy.copy(f)
    states, covs = g.predict_many(dt, u, density, unknown)
    without, _ = h.predict_many(dt, u, density)
    for j in range(k):
        f.predict(dt[j], u[j], density[j], unknown[j])
        np.testing.assert_allclose(states[j], f.state, atol=1e-12)
        np.testing.assert_allclose(covs[j], f.error_covariance, atol=1e-12)
    np.testing.assert_allclose(states, without, atol=1e-12)  # noise only, the mean is the same
    assert np.trace(g.covariance) > np.trace(h.covariance) + 0.1


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry'])
def test_fast_replay_equals_stepwise_through_odometry_dropouts(name: str, mode: str) -> None:
    """The target's odometry stops for 3 s, the local one ends 1.5 s before the samples do."""
    from relloc_ros.eval.replay import ODOMETRY
    sim = simulate(VelocitySchedule.non_permanent(9.0),
                   SimConfig(duration_s=9.0, local_odom_noise=(1e-3, 0, 0, 1e-3),
                             target_odom_noise=(1e-3, 0, 0, 1e-3)), np.random.default_rng(4))
    cfg = EstimatorConfig(filter=name, process_noise_mode=mode, gate_threshold=16.0,
                          local_twist_variance=(0.01, 0.001, 0.0, 0.01),
                          target_twist_variance=(0.01, 0.001, 0.0, 0.01),
                          sensor_timeout=0.5, dropout_twist_variance=(0.3, 0.1, 0.0, 0.2))
    events = sim_inputs(sim, cfg.measurement_model)
    t = (events.stamps_ns - events.stamps_ns[0]) * 1e-9
    odo = events.kinds == ODOMETRY
    lost = odo & (((events.robots == 1) & (t > 3.0) & (t < 6.0))
                  | ((events.robots == 0) & (t > 7.5)))
    events = events.select(~lost)
    samples = np.arange(sim.truth_stamps_ns[0], sim.truth_stamps_ns[-1], 7_000_000)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    stepwise = replay_stepwise(events, cfg, samples)
    assert_same(stepwise, fast)
    # the dropouts are exercised: the position variance grows during them
    trace = np.trace(fast.covariance[:, :3, :3], axis1=1, axis2=2)
    ts = (fast.stamps_ns - events.stamps_ns[0]) * 1e-9
    assert trace[np.searchsorted(ts, 5.9)] > 5.0 * trace[np.searchsorted(ts, 2.9)]


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('model', ['position', 'range_bearing'])
def test_fast_replay_equals_stepwise_with_calibration(name: str, model: str) -> None:
    """Odometry delay and scale, range correction and range noise model, reciprocal on."""
    sim = simulate(VelocitySchedule.non_permanent(8.0),
                   SimConfig(duration_s=8.0, local_odom_noise=(1e-3, 0, 0, 1e-3),
                             target_odom_noise=(1e-3, 0, 0, 1e-3)), np.random.default_rng(6))
    cfg = EstimatorConfig(filter=name, measurement_model=model, gate_threshold=16.0,
                          process_noise_mode='odometry',
                          local_twist_variance=(0.01, 0.001, 0.0, 0.01),
                          target_twist_variance=(0.01, 0.001, 0.0, 0.01),
                          odometry_delay=0.13, odometry_scale=(0.95, 1.04),
                          range_correction=(-0.04, 0.4), range_noise_model=(0.03, 0.02))
    events = sim_inputs(sim, cfg.measurement_model)
    samples = np.arange(sim.truth_stamps_ns[0], sim.truth_stamps_ns[-1], 9_000_000)
    before = [a.copy() for a in (events.stamps_ns, events.values, events.variances)]
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    # the calibration works on copies: the inputs are as they were
    for a, b in zip(before, (events.stamps_ns, events.values, events.variances)):
        np.testing.assert_array_equal(a, b)
    assert_same(replay_stepwise(events, cfg, samples), fast)
    plain = replay_fast(events, EstimatorConfig(filter=name, measurement_model=model,
                                                gate_threshold=16.0), samples)
    assert plain is not None and not np.allclose(plain.estimate, fast.estimate)


@pytest.mark.skipif(not MRCLAM6.is_dir(), reason='shared MRCLAM data not present')
def test_fast_replay_equals_stepwise_on_real_data_with_calibration() -> None:
    from relloc_ros.studies.mrclam import load_dataset, pair
    from relloc_ros.studies.mrclam_report import pair_inputs, sample_times
    data = pair(load_dataset(MRCLAM6), 2, 4)
    events = pair_inputs(data)
    samples = sample_times(data)
    samples = samples[samples < samples[0] + 200_000_000_000]
    cfg = EstimatorConfig(measurement_noise=(0.01, 1e-4, 1e-4), process_noise_mode='odometry',
                          local_twist_variance=(0.1, 0.005, 0.0, 0.1),
                          target_twist_variance=(0.1, 0.005, 0.0, 0.1), use_reciprocal=True,
                          gate_threshold=16.27, reinit_after_gated=3, odometry_delay=0.2,
                          odometry_scale=(0.94, 0.94), range_correction=(-0.042, 0.473),
                          range_noise_model=(0.03, 0.013))
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    assert_same(replay_stepwise(events, cfg, samples), fast)


def reciprocal_case(seed: int, outliers: float = 0.3) -> tuple[InputEvents, IntArray]:
    """Simulate a run and add the target's range-bearing sightings of the local robot.

    Those at every third sighting stamp, from the truth there (its nearest sample), noise
    0.02; a fraction ``outliers`` of the local sightings 3 m long in range (then gated).

    Returns:
        (the inputs, the sample times).
    """
    from relloc_ros.core import models
    from relloc_ros.eval.replay import RECIPROCAL, SIGHTING
    sim = simulate(VelocitySchedule.non_permanent(8.0),
                   SimConfig(duration_s=8.0, local_odom_noise=(1e-3, 0, 0, 1e-3),
                             target_odom_noise=(1e-3, 0, 0, 1e-3)), np.random.default_rng(seed))
    events = sim_inputs(sim, MeasurementModel.RANGE_BEARING)
    rng = np.random.default_rng(seed)
    values = events.values.copy()
    own = np.flatnonzero(events.kinds == SIGHTING)
    values[own[rng.uniform(size=own.size) < outliers], 0] += 3.0
    stamps = np.asarray(sim.sighting_stamps_ns)[1::3]
    near = np.clip(np.searchsorted(sim.truth_stamps_ns, stamps), 0, sim.truth.shape[0] - 1)
    z = np.zeros((stamps.size, 4))
    z[:, :3] = [models.range_bearing(models.reciprocal_position(sim.truth[k])) for k in near]
    z[:, :3] += rng.normal(0.0, 0.02, (stamps.size, 3))
    arrival = np.concatenate([events.arrival_ns, stamps])
    order = np.argsort(arrival, kind='stable')
    merged = InputEvents(
        arrival[order],
        np.concatenate([events.kinds, np.full(stamps.size, RECIPROCAL, np.int8)])[order],
        np.concatenate([events.robots, np.full(stamps.size, -1, np.int8)])[order],
        np.concatenate([events.stamps_ns, stamps])[order], np.concatenate([values, z])[order],
        np.concatenate([events.variances, np.full((stamps.size, 4), np.nan)])[order],
        events.model)
    return merged, np.arange(sim.truth_stamps_ns[0], sim.truth_stamps_ns[-1], 11_000_000)


def reciprocal_config(name: str, reinit: int, **more: object) -> EstimatorConfig:
    """Return the configuration the reciprocal case is run with: gate 9, twist noise."""
    return EstimatorConfig(filter=name, use_reciprocal=True, gate_threshold=9.0,
                           reinit_after_gated=reinit, process_noise_mode='odometry',
                           local_twist_variance=(0.01, 0.001, 0.0, 0.01),
                           target_twist_variance=(0.01, 0.001, 0.0, 0.01), **more)


@pytest.mark.parametrize('name,form', [('iekf', 'converted'), ('iekf', 'direct'),
                                       ('ekf', 'converted')])
@pytest.mark.parametrize('reinit', [0, 2])
def test_fast_replay_equals_stepwise_with_reciprocal_gating_and_reinit(name: str, form: str,
                                                                       reinit: int) -> None:
    """Reciprocal sightings, outliers gated, restarts after two gated sightings in a row."""
    events, samples = reciprocal_case(seed=7)
    cfg = reciprocal_config(name, reinit, range_bearing_form=form)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    assert_same(replay_stepwise(events, cfg, samples), fast)
    assert fast.reciprocal_updates > 0 and fast.counters.get('gated_sighting', 0) > 0
    if reinit:
        assert fast.counters.get('reinitialized', 0) > 0


@pytest.mark.parametrize('name,reinit', [('iekf', 2), ('ekf', 2), ('iekf', 0)])
def test_fast_replay_equals_stepwise_with_a_heading_bank(name: str, reinit: int) -> None:
    """Reciprocal sightings, gating, restarts undone: both paths run the same bank (1e-9)."""
    events, samples = reciprocal_case(seed=7)
    cfg = reciprocal_config(name, reinit, heading_hypotheses=8,
                            misidentification_check=reinit > 0)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    assert_same(replay_stepwise(events, cfg, samples), fast)
    if reinit:
        assert fast.counters.get('reinitialized', 0) > 0
        assert fast.counters.get('misidentified', 0) > 0


@pytest.mark.parametrize('name,reinit', [('iekf', 2), ('ekf', 2), ('iekf', 0)])
def test_fast_replay_equals_stepwise_from_a_reciprocal_start(name: str, reinit: int) -> None:
    """The target's sightings first (own ones dropped for 3 s): a ring started from them."""
    from relloc_ros.eval.replay import SIGHTING
    events, samples = reciprocal_case(seed=7)
    first = int(events.stamps_ns[events.kinds == SIGHTING].min())
    keep = ~((events.kinds == SIGHTING) & (events.stamps_ns < first + 3 * 10 ** 9))
    events = InputEvents(events.arrival_ns[keep], events.kinds[keep], events.robots[keep],
                         events.stamps_ns[keep], events.values[keep], events.variances[keep],
                         events.model)
    cfg = reciprocal_config(name, reinit, heading_hypotheses=8, start_from_reciprocal=True,
                            misidentification_check=reinit > 0)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    stepwise = replay_stepwise(events, cfg, samples)
    assert_same(stepwise, fast)
    # estimates from the ring on, before the first own sighting
    assert int(fast.stamps_ns[0]) < first + 3 * 10 ** 9
    assert fast.counters.get('reciprocal_before_start', 0) == 0
    off = replay_fast(events, cfg.replace(start_from_reciprocal=False), samples)
    assert off is not None and off.counters['reciprocal_before_start'] > 0
    assert int(off.stamps_ns[0]) >= first + 3 * 10 ** 9


def stamped_earlier(events: InputEvents, shift_ns: int) -> InputEvents:
    """Return the inputs with every sighting (local and reciprocal) stamped shift_ns earlier."""
    from relloc_ros.eval.replay import ODOMETRY
    stamps = events.stamps_ns.copy()
    stamps[events.kinds != ODOMETRY] -= shift_ns
    return InputEvents(events.arrival_ns, events.kinds, events.robots, stamps, events.values,
                       events.variances, events.model)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('delay_ms,ahead_ms', [(45, 0), (-30, 0), (45, 200)])
def test_sighting_delay_replays_as_sightings_stamped_earlier(name: str, delay_ms: int,
                                                             ahead_ms: int) -> None:
    """sighting_delay d: offline as live, the sightings stamped s are those stamped s - d.

    Local and reciprocal sightings, gated outliers. Inputs arriving at their stamps with d > 0:
    each sighting is applied before it arrives, which needs the estimator's history (counted
    replayed); the fast path follows it, samples taken before the sighting arrives without
    it, and equals the node's path. With d < 0, or every input arriving ahead_ms before its
    stamp, nothing is late.
    """
    from relloc_ros.eval.replay import replay, replay_many
    events, samples = reciprocal_case(seed=3)
    events = InputEvents(events.arrival_ns - ahead_ms * 1_000_000, events.kinds, events.robots,
                         events.stamps_ns, events.values, events.variances, events.model)
    plain = reciprocal_config(name, 2)
    cfg = plain.replace(sighting_delay=delay_ms * 1e-3)
    live = replay_stepwise(events, cfg, samples)
    fast = replay_fast(events, cfg, samples)
    assert fast is not None
    assert_same(live, fast)
    assert_same(live, replay(events, cfg, samples))
    earlier = stamped_earlier(events, delay_ms * 1_000_000)
    for trace in (live, replay(earlier, plain, samples), replay_stepwise(earlier, plain, samples)):
        assert_same(live, trace)
    assert live.reciprocal_updates > 0 and live.counters.get('gated_sighting', 0) > 0
    # late on arrival (applied from the history) only with d > 0 and inputs at their stamps
    assert (live.counters.get('replayed', 0) > 100) == (delay_ms > 0 and ahead_ms == 0)
    # side by side: the two configurations do not share one preparation of the inputs
    undelayed, delayed = replay_many(events, [plain, cfg], samples)
    assert undelayed is not None and delayed is not None
    assert_same(delayed, live)
    assert_same(undelayed, replay(events, plain, samples))
    assert not np.allclose(undelayed.estimate[-1], delayed.estimate[-1])


def _arriving_late(events: InputEvents, own_ms: int, reciprocal_ms: int) -> InputEvents:
    """Give the same inputs with the own and the reciprocal sightings arriving that late."""
    from relloc_ros.eval.replay import RECIPROCAL, SIGHTING
    late = np.zeros(events.count, dtype=np.int64)
    late[events.kinds == SIGHTING] = own_ms * 1_000_000
    late[events.kinds == RECIPROCAL] = reciprocal_ms * 1_000_000
    arrival = events.arrival_ns + late
    order = np.argsort(arrival, kind='stable')
    return InputEvents(arrival[order], events.kinds[order], events.robots[order],
                       events.stamps_ns[order], events.values[order], events.variances[order],
                       events.model)


def test_late_inputs_by_hand() -> None:
    """Which inputs each sample is taken after, worked out by hand (eval.replay._late_inputs).

    In stamp order: odometry at 10, 20, 30, 40 ms and a sighting stamped 15 ms that arrives at
    35 ms; samples at 12, 25, 32, 37 and 45 ms. At 25 and 32 ms the sighting has not arrived:
    the state has taken the odometry up to 10 ms (the prefix, 1 input) and the sample also the
    odometry at 20 (and 30) ms (the extras). At 37 ms it has arrived: one replay, from 20 ms.
    """
    from relloc_ros.eval.replay import _late_inputs
    ms = 1_000_000
    stamps = np.array([10, 15, 20, 30, 40]) * ms
    arrival = np.array([10, 35, 20, 30, 40]) * ms
    is_odo = np.array([True, False, True, True, True])
    samples = np.array([12, 25, 32, 37, 45]) * ms
    late = _late_inputs(arrival, stamps, samples, is_odo, EstimatorConfig())
    assert late is not None
    prefix, start, stop, index, replays = late
    assert prefix.tolist() == [1, 1, 1, 4, 5]
    assert [index[a:b].tolist() for a, b in zip(start, stop)] == [[], [2], [2, 3], [], []]
    assert replays == 1
    # a sighting among the extras: declined; an input later than the history: declined
    assert _late_inputs(arrival, stamps, samples, np.ones(5, dtype=bool) & (stamps != 20 * ms),
                        EstimatorConfig()) is None
    assert _late_inputs(arrival, stamps, samples, is_odo,
                        EstimatorConfig(history_length=0.01)) is None
    # nothing late: the prefixes by stamp, no extras, no replay
    on_time = _late_inputs(stamps, stamps, samples, is_odo, EstimatorConfig())
    assert on_time is not None
    assert on_time[0].tolist() == [1, 3, 4, 4, 5] and on_time[3].size == 0 and on_time[4] == 0


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_sightings_arriving_late_within_the_history(name: str) -> None:
    """Sightings 150 ms late (history 2 s): the fast path follows the node's replays.

    Every sighting as late: while one waits, the estimator takes only odometry after it, and
    the fast path equals the node's path, replays counted alike. Own sightings late and the
    reciprocal ones on time: a reciprocal sighting is taken while an own one waits (the node
    reports its outcome before the replay), so the fast path declines and replay steps.
    """
    events, samples = reciprocal_case(seed=5)
    cfg = reciprocal_config(name, 2)
    both = _arriving_late(events, 150, 150)
    live = replay_stepwise(both, cfg, samples)
    fast = replay_fast(both, cfg, samples)
    assert fast is not None
    assert_same(live, fast)
    assert live.counters['replayed'] > 50 and live.reciprocal_updates > 0
    # samples were taken without a sighting that had not arrived: the first estimate comes
    # only once the first sighting has arrived, later than with the sightings in time
    in_time = replay_stepwise(events, cfg, samples)
    assert live.stamps_ns[0] > in_time.stamps_ns[0]
    mixed = _arriving_late(events, 150, 0)
    assert replay_fast(mixed, cfg, samples) is None
    from relloc_ros.eval.replay import replay
    assert_same(replay_stepwise(mixed, cfg, samples), replay(mixed, cfg, samples))


@pytest.mark.parametrize('sequence', [[[4, 0, 2], [1, 3]], [[7, 0, 7], [2, 2]]])
def test_merge_inputs_follows_the_recorded_sequence(sequence: list[list[int]]) -> None:
    """Positions 0..N-1 are inverted, any others sorted stably: the same order either way."""
    from relloc_ros.eval.replay import merge_inputs, ODOMETRY, SIGHTING
    odo = (np.array([10, 11, 12]), ODOMETRY, 0, np.array([10, 11, 12]), np.arange(12.0)
           .reshape(3, 4), np.full((3, 4), np.nan))
    sight = (np.array([5, 6]), SIGHTING, -1, np.array([5, 6]), np.ones((2, 3)),
             np.full((2, 4), np.nan))
    merged = merge_inputs([odo, sight], MeasurementModel.POSITION,
                          [np.array(s, dtype=np.int64) for s in sequence])
    expected = np.argsort(np.concatenate(sequence), kind='stable')
    np.testing.assert_array_equal(merged.arrival_ns, np.array([10, 11, 12, 5, 6])[expected])
    np.testing.assert_array_equal(merged.kinds, np.array([0, 0, 0, 1, 1])[expected])


@pytest.mark.skipif(os.environ.get('NUMBA_DISABLE_JIT') == '1', reason='nothing is compiled')
def test_the_replay_kernel_is_compiled_once_at_warm_up() -> None:
    """The fast replay passes the argument types engine.warm_up compiled: no compilation later.

    With and without per-sighting noise, with restarts, position and range-bearing, both
    filters: one signature only.
    """
    from relloc_ros.estimator import engine
    engine.warm_up()
    assert len(engine.run.signatures) == 1
    events, samples = reciprocal_case(seed=8)
    for cfg in (EstimatorConfig(filter='ekf', use_reciprocal=True, gate_threshold=9.0,
                                reinit_after_gated=2),
                EstimatorConfig(use_reciprocal=True, range_correction=(-0.04, 0.4),
                                range_noise_model=(0.03, 0.02))):
        assert replay_fast(events, cfg, samples) is not None
    sim = simulate(VelocitySchedule.permanent(), SimConfig(duration_s=2.0),
                   np.random.default_rng(9))
    cfg = EstimatorConfig(measurement_model='position')
    assert replay_fast(sim_inputs(sim, cfg.measurement_model), cfg, sim.truth_stamps_ns)
    assert len(engine.run.signatures) == 1
