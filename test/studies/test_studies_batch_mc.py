"""The batch Monte Carlo path equals the per-run path (1e-9), and declines what it cannot do."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
from relloc_ros.studies import batch_mc
from relloc_ros.studies.montecarlo import run_study, StudyResult
from relloc_ros.studies.summary import FilterSummary

TOL = 1e-9


def _config(name: str, model: str, **extra: object) -> EstimatorConfig:
    return EstimatorConfig.from_mapping({'filter': name, 'measurement_model': model,
                                         'process_noise_mode': 'fixed', **extra})


def _filters(model: str, **extra: object) -> list[tuple[str, EstimatorConfig]]:
    out = [('ekf', _config('ekf', model, **extra)), ('iekf', _config('iekf', model, **extra))]
    if model == 'range_bearing':
        out.append(('iekf-direct', _config('iekf', model, range_bearing_form='direct',
                                           **extra)))
    return out


def assert_same_summary(a: FilterSummary, b: FilterSummary) -> None:
    da, db = a.as_dict(), b.as_dict()
    assert da.keys() == db.keys()
    for key, value in da.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(db[key]), key
        elif isinstance(value, float):
            assert value == pytest.approx(db[key], abs=TOL, rel=0), key
        elif isinstance(value, list):
            np.testing.assert_allclose(value, db[key], atol=TOL, rtol=0)
        else:
            assert value == db[key], key


def assert_same_study(batch: StudyResult, per_run: StudyResult) -> None:
    assert not batch.fallbacks, batch.fallbacks
    assert set(per_run.fallbacks) == set(per_run.traces)
    for a, b in zip(batch.summaries, per_run.summaries):
        assert_same_summary(a, b)
    for label, traces in batch.traces.items():
        assert len(traces) == len(per_run.traces[label])
        for a, b in zip(traces, per_run.traces[label]):
            np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
            np.testing.assert_array_equal(a.gain_stamps_ns, b.gain_stamps_ns)
            np.testing.assert_array_equal(a.truth, b.truth)
            assert a.rejected == b.rejected
            np.testing.assert_allclose(a.estimate, b.estimate, atol=TOL, rtol=0)
            np.testing.assert_allclose(a.covariance, b.covariance, atol=TOL, rtol=0)
            np.testing.assert_allclose(a.gains, b.gains, atol=TOL, rtol=0)
            np.testing.assert_allclose(a.nis, b.nis, atol=TOL, rtol=1e-9)
            np.testing.assert_allclose(a.nees, b.nees, atol=TOL, rtol=1e-9)


def _both(filters: list[tuple[str, EstimatorConfig]], schedule: VelocitySchedule,
          sim_config: SimConfig, runs: int, init: str,
          seed: int = 7) -> tuple[StudyResult, StudyResult]:
    return (run_study(filters, schedule, sim_config, runs, init, seed),
            run_study(filters, schedule, sim_config, runs, init, seed, batch=False))


@pytest.mark.parametrize('model', ['position', 'range_bearing'])
def test_twenty_random_starts_equal_the_per_run_path(model: str) -> None:
    """20 runs from random starts, every filter of the model: traces and summary to 1e-9."""
    batch, per_run = _both(_filters(model), VelocitySchedule.permanent(),
                           SimConfig(duration_s=6.0), 20, 'random')
    assert_same_study(batch, per_run)


@pytest.mark.parametrize('model', ['position', 'range_bearing'])
def test_unaligned_sightings_and_a_first_sighting_start(model: str) -> None:
    """Switching twists, a target odometry offset, 30 Hz sightings between odometry samples."""
    sim_config = SimConfig(duration_s=4.0, sighting_rate_hz=30.0, target_odom_offset_s=0.004)
    for init in ('sighting', 'truth'):
        batch, per_run = _both(_filters(model), VelocitySchedule.non_permanent(4.0),
                               sim_config, 5, init)
        assert_same_study(batch, per_run)


def test_gated_sightings_are_batched() -> None:
    batch, per_run = _both(_filters('position', gate_threshold=3.0),
                           VelocitySchedule.non_permanent(4.0), SimConfig(duration_s=4.0), 5,
                           'random')
    assert all(s.rejected > 0 for s in batch.summaries)
    assert_same_study(batch, per_run)


def test_calibrated_odometry_is_batched_as_the_estimator_calibrates_it() -> None:
    """odometry_scale: the batch takes the twists as the estimator scales them."""
    filters = _filters('range_bearing', odometry_scale=(1.05, 0.97))
    batch, per_run = _both(filters, VelocitySchedule.non_permanent(3.0),
                           SimConfig(duration_s=3.0), 3, 'truth')
    assert_same_study(batch, per_run)
    plain, _ = _both(_filters('range_bearing'), VelocitySchedule.non_permanent(3.0),
                     SimConfig(duration_s=3.0), 3, 'truth')
    assert batch.summaries[0].as_dict() != plain.summaries[0].as_dict()


def test_calibrated_range_bearing_sightings_and_delayed_inputs_decline() -> None:
    """Decline range_correction, range_noise_model, odometry_delay and sighting_delay.

    The first two give each sighting its own covariance; odometry_delay moves the odometry off
    the truth stamps (samples between inputs), sighting_delay the sightings (either sign).
    """
    for extra, why in (({'range_correction': (0.02, 1.01)}, 'calibrated range-bearing'),
                       ({'range_noise_model': (0.0, 0.01)}, 'calibrated range-bearing'),
                       ({'odometry_delay': 0.013}, 'between inputs'),
                       ({'sighting_delay': 0.013}, 'sighting_delay'),
                       ({'sighting_delay': -0.013}, 'sighting_delay')):
        filters = [('iekf', _config('iekf', 'range_bearing', **extra))]
        study = run_study(filters, VelocitySchedule.permanent(), SimConfig(duration_s=2.0), 2,
                          'truth', seed=3)
        assert why in study.fallbacks['iekf']
        reference = run_study(filters, VelocitySchedule.permanent(), SimConfig(duration_s=2.0),
                              2, 'truth', seed=3, batch=False)
        assert_same_summary(study.summaries[0], reference.summaries[0])


def test_the_iekf_covariance_is_shared_only_where_it_is_the_same_in_every_run() -> None:
    """One covariance for all runs: the IEKF, position noise isotropic in x-y, no gate."""
    sims = [simulate(VelocitySchedule.permanent(), SimConfig(duration_s=2.0),
                     np.random.default_rng([0, r])) for r in range(3)]
    runs = batch_mc.StudyRuns.stack(sims)

    def shared(cfg: EstimatorConfig) -> bool:
        cfg = cfg.replace(init_from_first_sighting=False)
        starts = batch_mc.study_starts(runs, cfg, 'random', 0)
        return batch_mc.run_batch(runs, cfg, starts, 'x', 2.0).shared_covariance

    assert shared(_config('iekf', 'position'))
    assert not shared(_config('ekf', 'position'))
    assert not shared(_config('iekf', 'range_bearing'))
    assert not shared(_config('iekf', 'position', position_noise=(0.05, 0.06, 0.05)))
    assert not shared(_config('iekf', 'position', initial_covariance=(1.0, 2.0, 1.0, 1.0)))
    assert not shared(_config('iekf', 'position', gate_threshold=9.0))


def test_a_non_isotropic_start_is_batched_without_sharing() -> None:
    filters = [('iekf', _config('iekf', 'position', initial_covariance=(0.5, 2.0, 1.0, 0.3)))]
    batch, per_run = _both(filters, VelocitySchedule.permanent(), SimConfig(duration_s=3.0), 4,
                           'random')
    assert_same_study(batch, per_run)


@pytest.mark.parametrize('extra,why', [
    ({'use_reciprocal': True}, 'reciprocal'),
    ({'process_noise_mode': 'odometry'}, 'odometry'),
    ({'gate_threshold': 9.0, 'reinit_after_gated': 3}, 'reinit_after_gated'),
    ({'sensor_timeout': 0.005}, 'dropout'),
    ({'max_range': 1.5}, 'refuses'),
    ({'process_noise_mode': 'auto', 'local_twist_variance': (1e-4, 0.0, 0.0, 1e-4),
      'target_twist_variance': (1e-4, 0.0, 0.0, 1e-4)}, 'auto'),
])
def test_unsupported_configurations_decline_and_run_per_run(
        extra: dict[str, object], why: str) -> None:
    cfg = _config('iekf', 'position', **extra)
    sims = [simulate(VelocitySchedule.permanent(), SimConfig(duration_s=2.0),
                     np.random.default_rng([1, r])) for r in range(2)]
    runs = batch_mc.StudyRuns.stack(sims)
    with pytest.raises(batch_mc.BatchUnsupported, match=why):
        batch_mc.run_batch(runs, cfg.replace(init_from_first_sighting=False),
                           batch_mc.study_starts(runs, cfg, 'random', 1), 'iekf', 2.0)
    study = run_study([('iekf', cfg)], VelocitySchedule.permanent(), SimConfig(duration_s=2.0),
                      2, 'random', seed=1)
    assert why in study.fallbacks['iekf']
    reference = run_study([('iekf', cfg)], VelocitySchedule.permanent(),
                          SimConfig(duration_s=2.0), 2, 'random', seed=1, batch=False)
    assert_same_summary(study.summaries[0], reference.summaries[0])


def test_runs_with_noisy_odometry_decline() -> None:
    """Odometry noise makes each run's twists its own: the batch path does not apply."""
    sim_config = SimConfig(duration_s=2.0, local_odom_noise=(1e-3, 0.0, 0.0, 1e-3))
    stack = batch_mc.RunStack(2)
    for r in range(2):
        stack.add(simulate(VelocitySchedule.permanent(), sim_config,
                           np.random.default_rng([0, r])))
    with pytest.raises(batch_mc.BatchUnsupported, match='odometry'):
        stack.result()
    filters = _filters('position')
    study = run_study(filters, VelocitySchedule.permanent(), sim_config, 2, 'random')
    reference = run_study(filters, VelocitySchedule.permanent(), sim_config, 2, 'random',
                          batch=False)
    assert set(study.fallbacks) == {'ekf', 'iekf'}
    for a, b in zip(study.summaries, reference.summaries):
        assert_same_summary(a, b)


def test_traces_are_a_sequence_computed_chunk_by_chunk() -> None:
    sims = [simulate(VelocitySchedule.permanent(), SimConfig(duration_s=1.0),
                     np.random.default_rng([2, r])) for r in range(batch_mc.CHUNK + 3)]
    runs = batch_mc.StudyRuns.stack(sims)
    cfg = _config('ekf', 'position', init_from_first_sighting=False)
    traces = batch_mc.run_batch(runs, cfg, batch_mc.study_starts(runs, cfg, 'truth', 0),
                                'ekf', 1.0).traces
    assert len(traces) == batch_mc.CHUNK + 3
    last = traces[-1]
    np.testing.assert_array_equal(last.estimate, traces[batch_mc.CHUNK + 2].estimate)
    pair = traces[1:3]
    assert len(pair) == 2
    np.testing.assert_array_equal(pair[1].covariance, traces[2].covariance)
    np.testing.assert_allclose(traces[0].estimate[0], sims[0].truth[0], atol=1e-12)
    with pytest.raises(IndexError):
        traces[batch_mc.CHUNK + 3]
