"""core.kernels.replay_segments against the filters' own steps (predict_many, update).

The reference is the loop the kernel compiles, written with the filter's public steps: between
two sightings predict_many over the odometry steps (over core.dropout.substeps when a step
reaches a dropout onset), then update. The kernel must give the same numbers, bit for bit (the
same single-step kernels in the same order), and the same outcomes, gains and NIS.
"""
from __future__ import annotations

import copy
import math
import os
from pathlib import Path
import subprocess
import sys
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from relloc_ros.core import dropout, kernels, models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.errors import MeasurementError
from relloc_ros.core.estimator import make_filter
from relloc_ros.core.kalman import RelativeFilter

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ODO, OWN, RECIPROCAL = 0, 1, 2
ROOT = Path(__file__).resolve().parents[2]


def make_inputs(model: MeasurementModel, seed: int, n: int = 600,
                gap: tuple[int, int] | None = None, outliers: float = 0.125) -> dict[str, Any]:
    """Make inputs of a relative pose near [3, 1, 0.2, 0.4]: odometry, sightings.

    Every 6th input a sighting of the own sensor (a fraction ``outliers`` of them off by 3 m
    in range, so that the gate rejects them), every 15th a reciprocal one; a few zero-length
    steps; with gap, robot 1's odometry is missing over those rows (a dropout).
    """
    rng = np.random.default_rng(seed)
    stamps = 1_000_000_000 + np.cumsum(rng.integers(0, 8_000_000, n)).astype(np.int64)
    kinds = np.zeros(n, dtype=np.int8)
    kinds[3::6] = OWN
    kinds[10::15] = RECIPROCAL
    robots = rng.integers(0, 2, n)
    if gap is not None:
        robots[gap[0]:gap[1]] = 0
    values = np.zeros((n, 4))
    values[:, 0] = rng.normal(0.3, 0.05, n)
    values[:, 1] = rng.normal(0.0, 0.05, n)
    values[:, 3] = rng.normal(0.1, 0.1, n)
    x = np.array([3.0, 1.0, 0.2, 0.4])
    for j in np.flatnonzero(kinds != ODO):
        if kinds[j] == RECIPROCAL:
            z = models.range_bearing(models.reciprocal_position(x))
        elif model is MeasurementModel.POSITION:
            z = x[:3].copy()
        else:
            z = models.range_bearing(x[:3])
        z = z + rng.normal(0.0, 0.02, 3)
        if kinds[j] == OWN and rng.uniform() < outliers:
            z[0] += 3.0  # an outlier
        values[j, :3] = z
        values[j, 3] = 0.0
    held = np.empty((2, n), dtype=np.int64)
    for r in (0, 1):
        mine = (kinds == ODO) & (robots == r)
        held[r] = np.maximum.accumulate(np.where(mine, np.arange(n), -1))
    density = np.abs(rng.normal(0.0, 1e-3, (n, 4)))
    noise_rows = np.zeros((n, 3, 3))
    noise_rows[:] = np.diag(rng.uniform(1e-4, 1e-3, 3))
    return {'stamps': stamps, 'kinds': kinds, 'values': values, 'density': density,
            'held': held, 'noise_rows': noise_rows}


def held_rows(inp: dict[str, Any], rows: IntArray, start_ns: int,
              timeout_ns: int) -> tuple[FloatArray, FloatArray, IntArray]:
    """Return the held twists (K, 8), densities (K, 8) and dropout onsets (K, 2) at rows."""
    u, dens = np.zeros((rows.size, 8)), np.zeros((rows.size, 8))
    onset = np.empty((rows.size, 2), dtype=np.int64)
    for r in (0, 1):
        h = inp['held'][r, rows]
        has = h >= 0
        u[has, 4 * r:4 * r + 4] = inp['values'][h[has]]
        dens[has, 4 * r:4 * r + 4] = inp['density'][h[has]]
        onset[:, r] = np.where(has, inp['stamps'][np.maximum(h, 0)], start_ns) + timeout_ns
    return u, dens, onset


def reference(filt: RelativeFilter, inp: dict[str, Any], model: MeasurementModel,
              use_noise_rows: bool, reinit_after: int, timeout_ns: int,
              variance: FloatArray) -> dict[str, Any]:
    """Run the replay loop with the filter's public steps, stopping where the kernel would."""
    stamps, kinds, values = inp['stamps'], inp['kinds'], inp['values']
    n = stamps.size
    xs, ps = np.full((n, 4), np.nan), np.full((n, 4, 4), np.nan)
    status = np.full(n, -1, dtype=np.int8)
    gains: list[FloatArray] = []
    nis: list[float] = []
    gated = 0
    last = 0
    xs[0], ps[0] = filt.state, filt.error_covariance
    while last < n - 1:
        j = last + 1
        while j < n - 1 and kinds[j] == ODO:
            j += 1
        steps = np.arange(last, j)
        u, dens, onset = held_rows(inp, steps, int(stamps[0]), timeout_ns)
        if dropout.needs_cut(stamps[steps + 1], onset):
            pieces = dropout.substeps(stamps[steps], stamps[steps + 1], onset, u, variance)
            x_run, p_run = filt.predict_many(pieces.dt, pieces.u, dens[pieces.owner],
                                             pieces.dropout_density)
            x_run, p_run = x_run[pieces.last], p_run[pieces.last]
        else:
            x_run, p_run = filt.predict_many(np.diff(stamps[last:j + 1]) * 1e-9, u, dens)
        xs[last + 1:j + 1], ps[last + 1:j + 1] = x_run, p_run
        last = j
        if kinds[j] == ODO:
            continue
        m = MeasurementModel.RECIPROCAL if kinds[j] == RECIPROCAL else model
        try:
            res = filt.update(m, values[j, :3], inp['noise_rows'][j] if use_noise_rows else None)
        except MeasurementError:
            status[j] = kernels.UNDEFINED
        else:
            status[j] = kernels.ACCEPTED if res.accepted else kernels.GATED
            if kinds[j] == OWN and res.accepted:
                gains.append(res.gain)
                nis.append(res.nis)
                gated = 0
            elif kinds[j] == OWN:
                gated += 1
                if reinit_after and gated >= reinit_after:
                    return {'xs': xs[:j], 'ps': ps[:j], 'status': status, 'gains': gains,
                            'nis': nis, 'stop': j, 'filter': filt}
        xs[j], ps[j] = filt.state, filt.error_covariance
    return {'xs': xs, 'ps': ps, 'status': status, 'gains': gains, 'nis': nis, 'stop': n - 1,
            'filter': filt}


def compiled(filt: RelativeFilter, inp: dict[str, Any], model: MeasurementModel,
             use_noise_rows: bool, reinit_after: int, timeout_ns: int,
             variance: FloatArray) -> dict[str, Any]:
    """Run the same through RelativeFilter.replay_segments, every row recorded."""
    n = inp['stamps'].size
    slot = np.arange(n, dtype=np.int64)
    xs, ps = np.full((n, 4), np.nan), np.full((n, 4, 4), np.nan)
    status = np.full(n, -1, dtype=np.int8)
    own = int(np.count_nonzero(inp['kinds'] == OWN))
    gains, nis, tally = np.empty((own, 4, 3)), np.empty(own), np.zeros(2, dtype=np.int64)
    why, at = filt.replay_segments(
        inp['stamps'], inp['kinds'], inp['values'], inp['density'], inp['held'],
        (int(inp['stamps'][0]), timeout_ns, variance),
        (None, model, MeasurementModel.RECIPROCAL), OWN,
        inp['noise_rows'] if use_noise_rows else None, reinit_after, (0, n, False), slot, xs,
        ps, status, gains, nis, tally)
    if why == kernels.REPLAY_REINIT:
        xs[at:], ps[at:] = np.nan, np.nan  # the caller records the restarted filter there
    else:
        assert at == n - 1
    g = int(tally[0])
    return {'xs': xs[:at] if why == kernels.REPLAY_REINIT else xs,
            'ps': ps[:at] if why == kernels.REPLAY_REINIT else ps, 'status': status,
            'gains': list(gains[:g]), 'nis': list(nis[:g]), 'stop': at, 'filter': filt}


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a['stop'] == b['stop']
    np.testing.assert_array_equal(a['xs'], b['xs'])
    np.testing.assert_array_equal(a['ps'], b['ps'])
    np.testing.assert_array_equal(a['status'], b['status'])
    np.testing.assert_array_equal(np.reshape(a['gains'], (-1, 4, 3)),
                                  np.reshape(b['gains'], (-1, 4, 3)))
    np.testing.assert_array_equal(a['nis'], b['nis'])
    np.testing.assert_array_equal(a['filter'].state, b['filter'].state)
    np.testing.assert_array_equal(a['filter'].error_covariance, b['filter'].error_covariance)
    np.testing.assert_array_equal(a['filter'].gain, b['filter'].gain)


def run_both(config: EstimatorConfig, inp: dict[str, Any], use_noise_rows: bool = False,
             reinit_after: int = 0,
             timeout_ns: int = 10**12) -> tuple[dict[str, Any], dict[str, Any]]:
    filt = make_filter(config)
    filt.reset(np.array([2.8, 1.1, 0.1, 0.3]), np.diag([0.2, 0.2, 0.05, 0.1]))
    variance = np.array(config.dropout_twist_variance)
    args = (config.measurement_model, use_noise_rows, reinit_after, timeout_ns, variance)
    return (reference(copy.copy(filt), inp, *args), compiled(copy.copy(filt), inp, *args))


@pytest.mark.parametrize('name,form', [('iekf', 'converted'), ('iekf', 'direct'),
                                       ('ekf', 'converted')])
@pytest.mark.parametrize('model', ['range_bearing', 'position'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry', 'auto'])
def test_replay_segments_equals_the_filter_steps(name: str, form: str, model: str,
                                                 mode: str) -> None:
    """Own and reciprocal sightings, gated outliers, zero-length steps, every noise mode."""
    cfg = EstimatorConfig(filter=name, range_bearing_form=form, measurement_model=model,
                          process_noise_mode=mode, gate_threshold=16.0)
    inp = make_inputs(cfg.measurement_model, seed=1)
    ref, fast = run_both(cfg, inp)
    assert_same(ref, fast)
    outcomes = fast['status'][inp['kinds'] != ODO]
    assert np.any(outcomes == kernels.GATED) and np.any(outcomes == kernels.ACCEPTED)
    recip = fast['status'][inp['kinds'] == RECIPROCAL]
    assert np.any(recip == kernels.ACCEPTED)  # the reciprocal sightings are fused
    own_accepted = fast['status'][inp['kinds'] == OWN] == kernels.ACCEPTED
    assert len(fast['gains']) == np.count_nonzero(own_accepted)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_replay_segments_with_per_sighting_noise(name: str) -> None:
    cfg = EstimatorConfig(filter=name, gate_threshold=16.0)
    inp = make_inputs(cfg.measurement_model, seed=2)
    ref, fast = run_both(cfg, inp, use_noise_rows=True)
    assert_same(ref, fast)
    plain, _ = run_both(cfg, inp)
    assert not np.array_equal(plain['xs'], fast['xs'])  # the rows' noise is used


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_replay_segments_stops_for_a_reinitialization(name: str) -> None:
    """After reinit_after gated sightings in a row the kernel hands back at that sighting."""
    cfg = EstimatorConfig(filter=name, gate_threshold=16.0)
    inp = make_inputs(cfg.measurement_model, seed=3, outliers=0.5)
    ref, fast = run_both(cfg, inp, reinit_after=2)
    assert fast['stop'] < inp['stamps'].size - 1
    assert inp['kinds'][fast['stop']] == OWN
    assert fast['status'][fast['stop']] == kernels.GATED
    assert_same(ref, fast)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry'])
def test_replay_segments_through_a_dropout(name: str, mode: str) -> None:
    """Robot 1's odometry stops for 200 inputs: the steps reaching its onset are cut."""
    cfg = EstimatorConfig(filter=name, process_noise_mode=mode, gate_threshold=0.0,
                          dropout_twist_variance=(0.3, 0.1, 0.0, 0.2))
    inp = make_inputs(cfg.measurement_model, seed=4, gap=(150, 350))
    ref, fast = run_both(cfg, inp, timeout_ns=100_000_000)
    assert_same(ref, fast)
    quiet, _ = run_both(cfg, inp)  # no timeout reached: no dropout noise
    i = 340
    assert np.trace(fast['ps'][i]) > np.trace(quiet['ps'][i]) + 1e-3
    # the dropout is exercised: some step ends past robot 1's onset
    _, _, onset = held_rows(inp, np.arange(inp['stamps'].size - 1), int(inp['stamps'][0]),
                            100_000_000)
    assert np.any(onset[:, 1] < inp['stamps'][1:])


def test_replay_segments_marks_an_undefined_sighting() -> None:
    """A range-bearing sighting with the estimate overhead: UNDEFINED, the filter untouched."""
    cfg = EstimatorConfig(filter='ekf', gate_threshold=0.0)
    inp = make_inputs(cfg.measurement_model, seed=5, n=30)
    filt = make_filter(cfg)
    filt.reset(np.array([0.0, 0.0, 1.0, 0.0]), np.diag([0.2, 0.2, 0.05, 0.1]))
    inp['values'][:, :] = np.where(inp['kinds'][:, None] == ODO, 0.0, inp['values'])
    variance = np.array(cfg.dropout_twist_variance)
    fast = compiled(copy.copy(filt), inp, cfg.measurement_model, False, 0, 10**12, variance)
    ref = reference(copy.copy(filt), inp, cfg.measurement_model, False, 0, 10**12, variance)
    assert_same(ref, fast)
    assert np.all(fast['status'][inp['kinds'] != ODO] == kernels.UNDEFINED)
    assert not math.isnan(fast['xs'][-1, 0])


@pytest.mark.skipif(os.environ.get('NUMBA_DISABLE_JIT') == '1', reason='already without JIT')
def test_the_same_holds_with_the_jit_disabled() -> None:
    """NUMBA_DISABLE_JIT=1 (for debugging) runs the kernels as Python: the same tests pass.

    This module's tests, the fast replay's against the stepwise one with reciprocal
    sightings, gating and restarts, and through odometry dropouts, and the MCAP scan's.
    """
    env = {**os.environ, 'NUMBA_DISABLE_JIT': '1'}
    result = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', str(Path(__file__)),
         str(ROOT / 'test' / 'eval' / 'test_eval_replay_fast.py'),
         str(ROOT / 'test' / 'eval' / 'test_eval_mcap.py'), '-k',
         'not jit_disabled and (segments or reciprocal_gating or through_odometry_dropouts'
         ' or mcap)'],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    assert ' passed' in result.stdout and 'skipped' not in result.stdout
