"""The scheduled-gain observer in the engine: the IEKF, then the table, then the IEKF again.

Each test runs a simulated run through the engine (eval.replay.run_logged, the loop every
offline path runs; the live estimator steps the same functions) with filter iekf_scheduled,
and checks when it runs on the table and what it computes there against numpy: the state
propagated with models.propagate and corrected with the table's gain (GainTable.lookup), the
covariance ``P+ + (tau / T) (P- - P+)`` in the local frame.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.estimator import engine
from relloc_ros.estimator.timeline import RelativeEstimator, Robot
from relloc_ros.eval.replay import EngineRun, InputEvents, ODOMETRY, run_logged, SIGHTING, \
    sim_inputs
from relloc_ros.filters import iekf, scheduled
from relloc_ros.filters.kalman import heading_frame
from relloc_ros.sim import SimConfig, SimResult, simulate, VelocitySchedule

IEKF = EstimatorConfig(filter='iekf', measurement_model='position', process_noise_mode='fixed',
                       gate_threshold=16.0, sensor_timeout=0.5)
AXES = {'vx': (0.25, 0.5, 0.75), 'vy': (-0.1, 0.0, 0.1), 'w': (0.25, 0.5, 0.75),
        'period': (0.04, 0.05, 0.1)}
SIM = SimConfig(duration_s=30.0)
T_SIGHT = 0.05


@pytest.fixture(scope='module')
def table_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp('gains') / 'gains.json'
    scheduled.build(IEKF, AXES).write(path)
    return path


@pytest.fixture(scope='module')
def sim() -> SimResult:
    return simulate(VelocitySchedule.permanent(), SIM, np.random.default_rng(3))


def config(table_path: Path, **changes: object) -> EstimatorConfig:
    return IEKF.replace(filter='iekf_scheduled', gain_table=str(table_path), **changes)


def run(events: InputEvents, cfg: EstimatorConfig, sim: SimResult) -> EngineRun:
    ran = run_logged(events, cfg, sim.truth_stamps_ns)
    assert ran is not None
    return ran


def seconds(sim: SimResult, stamp: int) -> float:
    return (stamp - int(sim.truth_stamps_ns[0])) * 1e-9


def test_the_iekf_until_the_switch_then_the_table(table_path, sim):
    events = sim_inputs(sim, IEKF.measurement_model)
    full, sched = run(events, IEKF, sim), run(events, config(table_path), sim)
    mode = sched.out_mode[0]
    switch = int(np.argmax(mode))
    assert mode[switch] == 1 and np.all(mode[switch:] == 1), 'leaves the table on a steady run'
    assert 1.0 < seconds(sim, sim.truth_stamps_ns[switch]) < 10.0
    # (1) until the switch, exactly the IEKF
    before = np.flatnonzero(full.out_stamp[0, :switch] != engine.NONE)
    np.testing.assert_array_equal(sched.out_stamp[0, :switch], full.out_stamp[0, :switch])
    assert before.size > 100
    np.testing.assert_array_equal(sched.out_x[0, before], full.out_x[0, before])
    np.testing.assert_array_equal(sched.out_p[0, before], full.out_p[0, before])
    # (2) from there, numpy: models.propagate, and the table's gain on each sighting
    table = scheduled.load(table_path)
    prep = sched.prepared
    time, held = sched.log_time[0], sched.log_held[0]
    first = int(prep.prefix[switch]) - 1  # the last input before the switch's sample
    x = sched.out_x[0, switch].copy()
    states = {first: x.copy()}
    last_sight = None
    sightings = 0
    for i in range(first + 1, sched.processed):
        dt = (time[i] - time[i - 1]) * 1e-9
        if dt > 0.0:
            x = models.propagate(x, held[i - 1, :8], dt)
        if prep.kinds[i] != engine.ODOMETRY_INPUT:
            u = held[i - 1]
            gain, _, _ = table.lookup(u[4], u[5], u[7], T_SIGHT)
            np.testing.assert_allclose(sched.out_gain[0, i], gain, atol=1e-9, rtol=0)
            assert sched.outcome[0, i] == engine.ACCEPTED
            nu = heading_frame(x[3])[:3, :3].T @ (prep.values[0, i, :3] - x[:3])
            x = iekf.correct(x, gain @ nu)
            last_sight = int(prep.stamps[i])
            sightings += 1
        states[i] = x.copy()
    assert sightings > 300
    checked = 0
    for j in range(switch, sim.truth_stamps_ns.size):
        i = int(prep.prefix[j]) - 1
        if i not in states or time[i] != sim.truth_stamps_ns[j]:
            continue
        np.testing.assert_allclose(sched.out_x[0, j], states[i], atol=1e-9, rtol=0)
        checked += 1
    assert checked > 1000
    # (3) the published covariance: the steady one between sightings, in the local frame
    j = sim.truth_stamps_ns.size - 1
    u = held[int(prep.prefix[j]) - 1]
    _, post, prior = table.lookup(u[4], u[5], u[7], T_SIGHT)
    tau = (int(sim.truth_stamps_ns[j]) - last_sight) * 1e-9
    t = heading_frame(sched.out_x[0, j, 3])
    want = t @ (post + tau / T_SIGHT * (prior - post)) @ t.T
    np.testing.assert_allclose(sched.out_p[0, j], want, atol=1e-9, rtol=0)


def test_sightings_on_the_table_have_no_p_scale_score(table_path, sim):
    """The IEKF's sightings have the IEKF's scores; those taken on the table none (NaN)."""
    events = sim_inputs(sim, IEKF.measurement_model)
    full, sched = run(events, IEKF, sim), run(events, config(table_path), sim)
    prep = sched.prepared
    sights = np.flatnonzero(prep.kinds[:sched.processed] != engine.ODOMETRY_INPUT)
    scored = np.isfinite(sched.out_score[0, sights, 0])
    # before the switch: the IEKF's own (the same steps, the same scores)
    first_on_table = int(np.argmin(scored[1:])) + 1
    assert np.all(scored[1:first_on_table]) and first_on_table > 20
    np.testing.assert_array_equal(sched.out_score[0, sights[1:first_on_table]],
                                  full.out_score[0, sights[1:first_on_table]])
    # on the table: the rest of this steady run, none
    assert not np.any(scored[first_on_table:]) and sights.size - first_on_table > 300
    assert np.all(np.isfinite(full.out_score[0, sights[1:]]))
    assert np.all(np.isnan(sched.out_score[0, sights[0]]))  # the first: it starts the filter


def _held_back(sched: EngineRun, sim: SimResult, after_s: float) -> tuple[float, float]:
    """Return when the observer first left the table after after_s, and when it came back."""
    mode = sched.out_mode[0]
    t = np.array([seconds(sim, s) for s in sim.truth_stamps_ns])
    off = np.flatnonzero((t > after_s) & (mode == 0))
    assert off.size, 'the observer never left the table'
    back = np.flatnonzero((t > t[off[0]]) & (mode == 1))
    return float(t[off[0]]), float(t[back[0]]) if back.size else float('inf')


def test_a_dropout_hands_back_to_the_iekf_from_the_tabulated_covariance(table_path, sim):
    """The target's odometry stops for 2 s: past sensor_timeout the full filter predicts."""
    events = sim_inputs(sim, IEKF.measurement_model)
    t = (events.stamps_ns - int(sim.truth_stamps_ns[0])) * 1e-9
    gap = (events.kinds == ODOMETRY) & (events.robots == int(Robot.TARGET)) & (t > 15.0) & \
        (t < 17.0)
    sched = run(events.select(~gap), config(table_path), sim)
    left, back = _held_back(sched, sim, 10.0)
    assert 15.0 + IEKF.sensor_timeout - 0.02 < left < 15.0 + IEKF.sensor_timeout + 0.02
    assert 17.0 < back < 25.0
    # the covariance grows in the gap beyond anything the table holds
    j = int(np.searchsorted(sim.truth_stamps_ns, sim.truth_stamps_ns[0] + int(16.9e9)))
    table = scheduled.load(table_path)
    assert np.trace(sched.out_p[0, j]) > 1.5 * np.trace(table.lookup(0.5, 0.0, 0.5, 0.05)[2])


def test_a_gated_sighting_hands_back_and_the_iekf_decides(table_path, sim):
    events = sim_inputs(sim, IEKF.measurement_model)
    t = (events.stamps_ns - int(sim.truth_stamps_ns[0])) * 1e-9
    k = int(np.flatnonzero((events.kinds == SIGHTING) & (t > 20.0))[0])
    values = events.values.copy()
    values[k, :3] += np.array([3.0, 0.0, 0.0])  # an outlier
    bad = InputEvents(events.arrival_ns, events.kinds, events.robots, events.stamps_ns, values,
                      events.variances, events.model)
    sched = run(bad, config(table_path), sim)
    i = int(np.flatnonzero(sched.prepared.stamps == events.stamps_ns[k])[-1])
    assert sched.outcome[0, i] == engine.GATED
    left, back = _held_back(sched, sim, 15.0)
    assert abs(left - t[k]) < 0.011
    assert back < 30.0


def test_missed_sightings_hand_back(table_path, sim):
    """No sighting for 1 s: two periods after the last one the full filter takes over."""
    events = sim_inputs(sim, IEKF.measurement_model)
    t = (events.stamps_ns - int(sim.truth_stamps_ns[0])) * 1e-9
    quiet = (events.kinds == SIGHTING) & (t > 15.0) & (t < 16.0)
    sched = run(events.select(~quiet), config(table_path), sim)
    last = float(t[(events.kinds == SIGHTING) & (t <= 15.0)].max())
    left, back = _held_back(sched, sim, 10.0)
    assert last + 2 * T_SIGHT <= left <= last + 2 * T_SIGHT + 0.011
    assert 16.0 < back < 25.0


def test_a_twist_outside_the_grid_keeps_the_iekf(tmp_path):
    """The non-permanent scenario turns to w = -0.8 rad/s at 7.5 s: not in this grid."""
    path = tmp_path / 'gains.json'
    scheduled.build(IEKF, dict(AXES, vx=(0.5, 0.8, 1.0), w=(0.5, 0.8, 1.0))).write(path)
    sim = simulate(VelocitySchedule.non_permanent(30.0), SIM, np.random.default_rng(4))
    events = sim_inputs(sim, IEKF.measurement_model)
    sched = run(events, config(path, schedule_threshold=0.2), sim)
    mode = sched.out_mode[0]
    t = np.array([seconds(sim, s) for s in sim.truth_stamps_ns])
    assert np.any(mode[t < 7.5] == 1)
    assert np.all(mode[t > 7.6] == 0)  # (0.8, -0.8), (-0.8, -0.8), (-0.8, 0.8): none inside


def test_odometry_noise_in_auto_mode_keeps_the_iekf(table_path, sim):
    events = sim_inputs(sim, IEKF.measurement_model)
    noisy = config(table_path, process_noise_mode='auto',
                   local_twist_variance=(1e-4, 1e-4, 0.0, 1e-4),
                   target_twist_variance=(1e-4, 1e-4, 0.0, 1e-4))
    assert not np.any(run(events, noisy, sim).out_mode[0])
    assert np.any(run(events, config(table_path, process_noise_mode='auto'), sim).out_mode[0])


def _feed(est: RelativeEstimator, events: InputEvents, until: int, skip=None) -> None:
    for i in range(events.count):
        if events.stamps_ns[i] > until:
            break
        if skip is not None and skip[i]:
            continue
        if events.kinds[i] == ODOMETRY:
            est.add_odometry(Robot(int(events.robots[i])), int(events.stamps_ns[i]),
                             events.values[i])
        else:
            est.add_sighting(int(events.stamps_ns[i]), events.values[i, :3],
                             est.config.measurement_model)
    est.advance(until)


def test_the_live_estimator_runs_the_same_and_a_reset_forgets_the_table(table_path, sim):
    cfg = config(table_path)
    est = RelativeEstimator(cfg)
    events = sim_inputs(sim, IEKF.measurement_model)
    replayed = run(events, cfg, sim)
    switch = int(np.argmax(replayed.out_mode[0]))
    until = int(sim.truth_stamps_ns[switch + 50])
    _feed(est, events, until)
    assert est.scheduled
    e = est.estimate_at(until)
    assert e is not None
    np.testing.assert_allclose(e.state, replayed.out_x[0, switch + 50], atol=1e-12)
    np.testing.assert_allclose(e.covariance, replayed.out_p[0, switch + 50], atol=1e-12)
    est.set_state(e.state, e.covariance)
    assert not est.scheduled
    est.reset()
    assert not est.scheduled


def test_a_table_that_does_not_match_is_refused(table_path):
    with pytest.raises(ConfigError, match='process_noise'):
        RelativeEstimator(config(table_path, process_noise=(1e-2, 1e-5, 1e-5, 2e-2)))
    with pytest.raises(ConfigError, match='needs a gain table'):
        RelativeEstimator(IEKF.replace(filter='iekf_scheduled'))


def test_the_observer_status_says_why_the_table_is_not_used(table_path, sim, tmp_path):
    events = sim_inputs(sim, IEKF.measurement_model)
    t0 = int(sim.truth_stamps_ns[0])
    est = RelativeEstimator(config(table_path))
    assert dict(est.observer_status())['observer'] == 'not started'
    _feed(est, events, t0 + int(0.07e9))  # the first sighting only
    status = dict(est.observer_status())
    assert status['observer'] == 'full IEKF: sighting period not known yet'
    _feed(est, events, t0 + int(10e9))
    status = dict(est.observer_status())
    assert status['observer'].startswith('scheduled gains') and status['sighting period'] == \
        '0.0500 s'
    # the target's odometry stops: past sensor_timeout a dropout
    est = RelativeEstimator(config(table_path))
    t = events.stamps_ns - t0
    gone = (events.kinds == ODOMETRY) & (events.robots == int(Robot.TARGET)) & (t > 10e9)
    _feed(est, events, t0 + int(11e9), gone)
    assert dict(est.observer_status())['observer'] == 'full IEKF: odometry dropout'
    # a grid that does not hold the target's twist
    path = tmp_path / 'fast.json'
    scheduled.build(IEKF, dict(AXES, vx=(1.0, 1.5))).write(path)
    est = RelativeEstimator(config(path))
    _feed(est, events, t0 + int(10e9))
    assert 'outside the table' in dict(est.observer_status())['observer']
