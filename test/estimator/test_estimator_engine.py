"""The engine's compiled time line against a reference written with the filters' public steps.

The reference (:func:`reference`) is the time line of estimator.engine's docstring written out
in Python over a RelativeFilter (its predict and update, one step at a time), the dropout
model of estimator.dropout (numpy ``substeps``), the odometry period's running mean and the
first estimate from core.models. :func:`engine_run` feeds the same inputs to engine.run, the
loop every offline path uses. Both must agree on every state, covariance, outcome, gain,
NIS and score of the scale of H P H^T (the reference's from the numpy linearization of
filters.iekf and filters.ekf at the prior), through own and reciprocal sightings, gated
outliers, restarts, zero-length steps, dropouts and every process-noise mode.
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
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig, FilterKind, MeasurementModel, \
    RangeBearingForm
from relloc_ros.core.errors import MeasurementError
from relloc_ros.estimator import dropout, engine
from relloc_ros.estimator.timeline import make_filter
from relloc_ros.filters import ekf, iekf, kernels

FloatArray = npt.NDArray[np.float64]
ODO, OWN, RECIPROCAL = 0, 1, 2
ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-9


def make_inputs(model: MeasurementModel, seed: int, n: int = 600,
                gap: tuple[int, int] | None = None, outliers: float = 0.125) -> dict[str, Any]:
    """Make inputs near the relative pose [3, 1, 0.2, 0.4]: odometry of both robots, sightings.

    Every 6th input an own sighting (after the first few, a fraction ``outliers`` off by 3 m
    in range: the gate rejects them), every 15th (and the second input) a reciprocal one;
    some zero-length steps; twist variances on some samples only; with gap, robot 1 sends no
    odometry over those rows (a dropout).
    """
    rng = np.random.default_rng(seed)
    stamps = 1_000_000_000 + np.cumsum(rng.integers(0, 8_000_000, n)).astype(np.int64)
    kinds = np.zeros(n, dtype=np.int8)
    kinds[3::6] = OWN
    kinds[10::15] = RECIPROCAL
    kinds[1] = RECIPROCAL  # one before the first own sighting
    robots = rng.integers(0, 2, n).astype(np.int8)
    if gap is not None:
        robots[gap[0]:gap[1]] = 0
    values = np.zeros((n, 4))
    # small twists about zero, so the pose stays near x (the sightings' truth)
    values[:, 0] = rng.normal(0.0, 0.05, n)
    values[:, 1] = rng.normal(0.0, 0.05, n)
    values[:, 3] = rng.normal(0.0, 0.05, n)
    variances = np.abs(rng.normal(0.0, 1e-3, (n, 4)))
    has_variance = rng.uniform(size=n) < 0.5
    x = np.array([3.0, 1.0, 0.2, 0.4])
    for j in np.flatnonzero(kinds != ODO):
        if kinds[j] == RECIPROCAL:
            z = models.range_bearing(models.reciprocal_position(x))
        elif model is MeasurementModel.POSITION:
            z = x[:3].copy()
        else:
            z = models.range_bearing(x[:3])
        z = z + rng.normal(0.0, 0.02, 3)
        if kinds[j] == OWN and j > 30 and rng.uniform() < outliers:  # (not the first ones)
            z[0] += 3.0
        values[j, :3] = z
        values[j, 3] = 0.0
    return {'stamps': stamps, 'kinds': kinds, 'robots': robots, 'values': values,
            'variances': variances, 'has_variance': has_variance & (kinds == ODO)}


class Reference:
    """The time line with a RelativeFilter's public steps (module docstring)."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.c = config
        self.f = make_filter(config)
        self.time: int | None = None
        self.start: int | None = None
        self.started = False
        self.u, self.dens = np.zeros(8), np.zeros(8)
        self.period = [engine.DEFAULT_ODOM_PERIOD] * 2
        self.seen = [False, False]
        self.last: list[int | None] = [None, None]
        self.gated = 0
        # the estimate a restart replaced, until the sightings decide (engine.sighting)
        self.rival: Any = None
        self.rival_run = 0
        self.fallback = np.array(config.local_twist_variance + config.target_twist_variance)
        self.gain = np.array(config.local_twist_noise_gain + config.target_twist_noise_gain)
        self.timeout = int(round(config.sensor_timeout * 1e9))

    def predict_to(self, t: int) -> None:  # noqa: D102 (engine.predict_to's rule)
        if self.time is None:
            if self.started:
                self.time = t
            return
        if t <= self.time:
            return
        onset = []
        for r in (0, 1):
            ref = self.last[r] if self.last[r] is not None else self.start
            onset.append(np.iinfo(np.int64).max if ref is None else ref + self.timeout)
        onsets = np.array([onset], dtype=np.int64)
        b = np.array([t], dtype=np.int64)
        for f in (self.f, self.rival) if self.rival is not None else (self.f,):
            if not dropout.needs_cut(b, onsets):
                f.predict((t - self.time) * 1e-9, self.u, self.dens)
            else:
                pieces = dropout.substeps(np.array([self.time], dtype=np.int64), b, onsets,
                                          self.u[None, :],
                                          np.array(self.c.dropout_twist_variance))
                for dt, u, dd in zip(pieces.dt, pieces.u, pieces.dropout_density):
                    f.predict(float(dt), u, self.dens, dd)
        self.time = t

    def start_here(self, stamp: int) -> None:
        if not self.started and not self.c.init_from_first_sighting:
            self.started = True
            self.time = self.start = stamp

    def odometry(self, stamp: int, robot: int, twist: FloatArray,
                 variance: FloatArray | None) -> int:
        self.predict_to(stamp)
        self.start_here(stamp)
        out = engine.LATE_ODOMETRY if self.time is not None and stamp < self.time else engine.OK
        last = self.last[robot]
        if last is not None and stamp > last:
            spacing = (stamp - last) * 1e-9
            if self.seen[robot]:
                self.period[robot] += engine.PERIOD_SMOOTHING * (spacing - self.period[robot])
            else:
                self.period[robot], self.seen[robot] = spacing, True
        self.last[robot] = stamp if last is None else max(last, stamp)
        block = slice(4 * robot, 4 * robot + 4)
        var = variance if variance is not None and np.any(variance > 0.0) \
            else self.fallback[block]
        self.u[block] = twist
        self.dens[block] = var * self.period[robot] + self.gain[block] * np.abs(twist)
        return out

    def first(self, model: MeasurementModel, z: FloatArray,
              heading: float) -> tuple[FloatArray, FloatArray]:
        if model is MeasurementModel.POSITION:
            p, r = z, self.c.position_noise_matrix()
        else:
            p, r = models.converted_position(z, self.c.range_bearing_noise_matrix())
        p0 = np.zeros((4, 4))
        p0[:3, :3] = r
        p0[3, 3] = self.c.init_heading_variance
        return np.array([*p, heading]), p0

    def scale_score(self, model: MeasurementModel, z: FloatArray,
                    f: Any = None) -> FloatArray:
        """Return the score and information of the scale of H P H^T at a filter's state.

        The filter f, by default the estimator's.

        With the filter's own (nu, H, N) from the numpy linearization (iekf.linearize,
        ekf.linearize): M = H P H^T, S = M + N, g = (nu^T S^-1 M S^-1 nu - tr(S^-1 M)) / 2,
        I = tr(S^-1 M S^-1 M) / 2.
        """
        noise = (self.c.position_noise_matrix() if model is MeasurementModel.POSITION
                 else self.c.range_bearing_noise_matrix())
        f = self.f if f is None else f
        x, p = f.state, f.error_covariance
        if self.c.filter is FilterKind.EKF:
            nu, h, n = ekf.linearize(x, model, z, noise)
        else:
            nu, h, n = iekf.linearize(x, model, z, noise,
                                      self.c.range_bearing_form is RangeBearingForm.DIRECT)
        m = h @ p @ h.T
        s = m + n
        w, a = np.linalg.solve(s, nu), np.linalg.solve(s, m)
        return np.array([0.5 * (w @ m @ w - np.trace(a)), 0.5 * np.trace(a @ a)])

    def sighting(self, stamp: int, model: MeasurementModel,
                 z: FloatArray) -> tuple[int, float, FloatArray | None, FloatArray | None]:
        own = model is not MeasurementModel.RECIPROCAL
        self.start_here(stamp)
        if not self.started:
            if not own:
                return engine.BEFORE_START, math.nan, None, None
            if model is MeasurementModel.RANGE_BEARING and z[0] <= 0.0:
                return engine.INVALID, math.nan, None, None
            self.f.reset(*self.first(model, z, self.c.initial_state[3]))
            self.started = True
            self.time = self.start = stamp
            return engine.INITIALIZED, math.nan, None, None
        assert self.time is not None
        if stamp < self.time:
            return engine.STALE, math.nan, None, None
        self.predict_to(stamp)
        rival = rival_res = None
        if self.rival is not None:
            rival = copy.copy(self.rival)
            try:
                rival_score = self.scale_score(model, z, rival)
                rival_res = rival.update(model, z)
            except MeasurementError:
                rival_res = None
        try:
            score = self.scale_score(model, z)
            res = self.f.update(model, z)
        except MeasurementError:
            return engine.INVALID, math.nan, None, None
        if rival_res is not None and rival_res.accepted:
            if not res.accepted:  # a misidentification: back to the rival, updated
                self.f, self.rival, self.gated = rival, None, 0
                return engine.RECOVERED, rival_res.nis, rival_res.gain, rival_score
            self.rival = None
        elif rival is not None and res.accepted:
            self.rival_run += 1
            if self.rival_run >= self.c.reinit_after_gated:
                self.rival = None
        if res.accepted:
            if own:
                self.gated = 0
            return engine.ACCEPTED, res.nis, res.gain, score
        if own:
            self.gated += 1
            p = self.f.error_covariance
            lost = 0.0 < self.c.lost_position_sigma ** 2 <= p[0, 0] + p[1, 1]
            if self.c.reinit_after_gated and (self.gated >= self.c.reinit_after_gated or lost):
                if self.c.misidentification_check and self.rival is None:
                    self.rival, self.rival_run = copy.copy(self.f), 0
                self.f.reset(*self.first(model, z, float(self.f.state[3])))
                self.gated = 0
                return engine.REINITIALIZED, res.nis, None, score
        return engine.GATED, res.nis, None, score


def reference(config: EstimatorConfig, inp: dict[str, Any]) -> dict[str, Any]:
    """Run the inputs through :class:`Reference`, the state recorded after each."""
    ref = Reference(config)
    n = inp['stamps'].size
    xs, ps = np.full((n, 4), np.nan), np.full((n, 4, 4), np.nan)
    outcome = np.empty(n, dtype=np.int8)
    nis = np.full(n, np.nan)
    gains = np.zeros((n, 4, 3))
    scores = np.full((n, 2), np.nan)
    for i in range(n):
        stamp = int(inp['stamps'][i])
        if inp['kinds'][i] == ODO:
            var = inp['variances'][i] if inp['has_variance'][i] else None
            outcome[i] = ref.odometry(stamp, int(inp['robots'][i]), inp['values'][i], var)
        else:
            model = MeasurementModel.RECIPROCAL if inp['kinds'][i] == RECIPROCAL \
                else config.measurement_model
            outcome[i], nis[i], gain, score = ref.sighting(stamp, model, inp['values'][i, :3])
            if gain is not None:
                gains[i] = gain
            if score is not None:
                scores[i] = score
        if ref.started:
            xs[i], ps[i] = ref.f.state, ref.f.covariance
    return {'xs': xs, 'ps': ps, 'outcome': outcome, 'nis': nis, 'gains': gains,
            'scores': scores}


def engine_run(config: EstimatorConfig, inp: dict[str, Any]) -> dict[str, Any]:
    """Run the same inputs through engine.run, an estimate sampled at each input's stamp."""
    bank = engine.Bank.of([config])
    n = inp['stamps'].size
    codes = {ODO: engine.ODOMETRY_INPUT, OWN: engine.MODEL_CODES[config.measurement_model],
             RECIPROCAL: engine.MODEL_CODES[MeasurementModel.RECIPROCAL]}
    kinds = np.array([codes[int(k)] for k in inp['kinds']], dtype=np.int64)
    out_stamp = np.empty((1, n), dtype=np.int64)
    out_x, out_p = np.full((1, n, 4), np.nan), np.full((1, n, 4, 4), np.nan)
    outcome, nis = np.empty((1, n), dtype=np.int8), np.empty((1, n))
    gains = np.zeros((1, n, 4, 3))
    stamps = inp['stamps'].copy()
    log_time, log_onset = np.empty((1, n), dtype=np.int64), np.empty((1, n), dtype=np.int64)
    log_held = np.empty((1, n, 16))
    scores = np.empty((1, n, 2))
    engine.run(bank.fp, bank.ip, bank.fs, bank.is_, stamps, kinds, inp['robots'],
               inp['kinds'] == OWN, inp['values'][None].copy(), inp['variances'][None].copy(),
               inp['has_variance'].copy(), np.eye(3)[None], np.full(n, -1, dtype=np.int64),
               np.arange(1, n + 1, dtype=np.int64), stamps.copy(), out_stamp, out_x, out_p,
               outcome, nis, gains, log_time, log_held, log_onset,
               np.empty((1, n), dtype=np.int8), scores)
    none = out_stamp[0] == engine.NONE
    out_x[0, none], out_p[0, none] = np.nan, np.nan
    return {'xs': out_x[0], 'ps': out_p[0], 'outcome': outcome[0], 'nis': nis[0],
            'gains': gains[0], 'log_time': log_time[0], 'log_held': log_held[0],
            'log_onset': log_onset[0], 'scores': scores[0]}


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    np.testing.assert_array_equal(a['outcome'], b['outcome'])
    np.testing.assert_array_equal(np.isnan(a['xs']), np.isnan(b['xs']))
    np.testing.assert_allclose(a['xs'], b['xs'], atol=TOL, rtol=0)
    np.testing.assert_allclose(a['ps'], b['ps'], atol=TOL, rtol=0)
    np.testing.assert_allclose(a['nis'], b['nis'], atol=TOL, rtol=1e-9)
    np.testing.assert_allclose(a['gains'], b['gains'], atol=TOL, rtol=0)
    # the score where the NIS is (an update computed), NaN elsewhere
    np.testing.assert_array_equal(np.isnan(a['scores'][:, 0]), np.isnan(a['nis']))
    np.testing.assert_allclose(a['scores'], b['scores'], atol=TOL, rtol=1e-9)


@pytest.mark.parametrize('name,form', [('iekf', 'converted'), ('iekf', 'direct'),
                                       ('ekf', 'converted')])
@pytest.mark.parametrize('model', ['range_bearing', 'position'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry', 'auto'])
def test_engine_equals_the_filter_steps(name: str, form: str, model: str, mode: str) -> None:
    """Own and reciprocal sightings, gated outliers, zero-length steps, every noise mode."""
    cfg = EstimatorConfig(filter=name, range_bearing_form=form, measurement_model=model,
                          process_noise_mode=mode, gate_threshold=16.0,
                          initial_state=(1.0, 0.0, 0.0, 0.4), init_heading_variance=0.01,
                          local_twist_variance=(1e-3, 1e-3, 0.0, 1e-3),
                          target_twist_noise_gain=(1e-3, 0.0, 0.0, 1e-3))
    inp = make_inputs(cfg.measurement_model, seed=1)
    ref, fast = reference(cfg, inp), engine_run(cfg, inp)
    assert_same(ref, fast)
    own = fast['outcome'][inp['kinds'] == OWN]
    recip = fast['outcome'][inp['kinds'] == RECIPROCAL]
    assert np.any(own == engine.GATED) and np.any(own == engine.ACCEPTED)
    assert np.any(own == engine.INITIALIZED)
    assert np.any(recip == engine.ACCEPTED) and np.any(recip == engine.BEFORE_START)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_engine_restarts_after_gated_sightings(name: str) -> None:
    cfg = EstimatorConfig(filter=name, gate_threshold=16.0, reinit_after_gated=2)
    inp = make_inputs(cfg.measurement_model, seed=3, outliers=0.5)
    ref, fast = reference(cfg, inp), engine_run(cfg, inp)
    assert_same(ref, fast)
    assert np.any(fast['outcome'] == engine.REINITIALIZED)
    assert not np.any(fast['outcome'] == engine.RECOVERED)
    # with the check, outliers in a row are found out: the restart they made is undone
    cfg = cfg.replace(misidentification_check=True)
    ref, fast = reference(cfg, inp), engine_run(cfg, inp)
    assert_same(ref, fast)
    assert np.any(fast['outcome'] == engine.RECOVERED)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_engine_restarts_a_lost_estimate_at_its_first_gated_sighting(name: str) -> None:
    """lost_position_sigma: a gated own sighting restarts at once where P is that wide."""
    base = EstimatorConfig(filter=name, gate_threshold=16.0, reinit_after_gated=3)
    inp = make_inputs(base.measurement_model, seed=3, outliers=0.5)
    own = inp['kinds'] == OWN
    runs = {}
    for sigma in (0.0, 1e3, 1e-3):
        cfg = base.replace(lost_position_sigma=sigma)
        ref, fast = reference(cfg, inp), engine_run(cfg, inp)
        assert_same(ref, fast)
        runs[sigma] = fast
    # a sigma no estimate reaches changes nothing; without it some gated ones wait for a run
    assert_same(runs[0.0], runs[1e3])
    assert np.any(runs[0.0]['outcome'][own] == engine.GATED)
    # one every estimate reaches: each gated own sighting restarts, none waits
    assert np.any(runs[1e-3]['outcome'][own] == engine.REINITIALIZED)
    assert not np.any(runs[1e-3]['outcome'][own] == engine.GATED)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry'])
def test_engine_through_a_dropout(name: str, mode: str) -> None:
    """Robot 1's odometry stops for 200 inputs: the steps reaching its onset are cut."""
    cfg = EstimatorConfig(filter=name, process_noise_mode=mode, sensor_timeout=0.1,
                          dropout_twist_variance=(0.3, 0.1, 0.0, 0.2),
                          init_from_first_sighting=False)
    inp = make_inputs(cfg.measurement_model, seed=4, gap=(150, 350))
    ref, fast = reference(cfg, inp), engine_run(cfg, inp)
    assert_same(ref, fast)
    quiet = engine_run(cfg.replace(sensor_timeout=1000.0), inp)
    assert np.trace(fast['ps'][340]) > np.trace(quiet['ps'][340]) + 1e-3


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_the_step_log_is_what_the_engine_did(name: str) -> None:
    """Each logged step, predicted again from the state before it, gives the state after it.

    Between two odometry inputs the engine only predicts: from the logged time before to the
    logged time after, with the logged held twists (a wrong time, twist or order would not
    reproduce the state). The onset is each robot's last stamp plus sensor_timeout.
    """
    cfg = EstimatorConfig(filter=name, sensor_timeout=0.1, init_from_first_sighting=False,
                          dropout_twist_variance=(0.3, 0.1, 0.0, 0.2))
    inp = make_inputs(cfg.measurement_model, seed=7, gap=(150, 350))
    fast = engine_run(cfg, inp)
    time, held, onset = fast['log_time'], fast['log_held'], fast['log_onset']
    assert np.all(time == inp['stamps'])  # started at the first input, no late ones
    odo = inp['kinds'] == ODO
    q = np.diag(cfg.process_noise)
    kind = int(engine.Bank.of([cfg]).ip[0, engine.I_KIND])
    checked = 0
    for i in np.flatnonzero(odo[1:] & odo[:-1]) + 1:
        dt = (time[i] - time[i - 1]) * 1e-9
        if dt <= 0.0 or onset[i - 1] < time[i]:
            continue
        x = fast['xs'][i - 1].copy()
        kernels.predict(kind, x, np.eye(4),
                        held[i - 1, :8].copy(), dt, q, q, kernels.FIXED, held[i - 1, 8:].copy(),
                        True, np.zeros(8), False)
        np.testing.assert_allclose(x, fast['xs'][i], atol=1e-12, rtol=0)
        checked += 1
    assert checked > 100
    last = np.full(2, engine.NONE)
    for i in range(inp['stamps'].size):
        if odo[i]:
            last[inp['robots'][i]] = max(last[inp['robots'][i]], inp['stamps'][i])
        refs = [t if t != engine.NONE else time[0] for t in last]
        assert onset[i] == min(refs) + int(round(cfg.sensor_timeout * 1e9))
    assert np.any(onset[:-1] < time[1:])  # the gap: robot 1's dropout


def test_engine_marks_an_undefined_sighting_invalid() -> None:
    """Range-bearing with the estimate overhead: INVALID, the filter untouched."""
    cfg = EstimatorConfig(filter='ekf', init_from_first_sighting=False,
                          initial_state=(0.0, 0.0, 1.0, 0.0))
    inp = make_inputs(cfg.measurement_model, seed=5, n=30)
    inp['values'][:, :] = np.where(inp['kinds'][:, None] == ODO, 0.0, inp['values'])
    ref, fast = reference(cfg, inp), engine_run(cfg, inp)
    assert_same(ref, fast)
    assert np.all(fast['outcome'][inp['kinds'] != ODO] == engine.INVALID)


def test_a_bank_steps_filters_side_by_side() -> None:
    """Two filters in one bank give what each gives alone."""
    configs = [EstimatorConfig(filter='iekf', gate_threshold=16.0),
               EstimatorConfig(filter='ekf', process_noise_mode='fixed')]
    inp = make_inputs(MeasurementModel.RANGE_BEARING, seed=6)
    alone = [engine_run(c, inp) for c in configs]
    bank = engine.Bank.of(configs)
    n = inp['stamps'].size
    codes = np.where(inp['kinds'] == ODO, engine.ODOMETRY_INPUT,
                     np.where(inp['kinds'] == OWN,
                              engine.MODEL_CODES[configs[0].measurement_model],
                              engine.MODEL_CODES[MeasurementModel.RECIPROCAL])).astype(np.int64)
    out_stamp = np.empty((2, n), dtype=np.int64)
    out_x, out_p = np.empty((2, n, 4)), np.empty((2, n, 4, 4))
    outcome, nis = np.empty((2, n), dtype=np.int8), np.empty((2, n))
    gains = np.zeros((2, n, 4, 3))
    engine.run(bank.fp, bank.ip, bank.fs, bank.is_, inp['stamps'].copy(), codes, inp['robots'],
               inp['kinds'] == OWN, inp['values'][None].copy(), inp['variances'][None].copy(),
               inp['has_variance'].copy(), np.eye(3)[None], np.full(n, -1, dtype=np.int64),
               np.arange(1, n + 1, dtype=np.int64), inp['stamps'].copy(), out_stamp, out_x,
               out_p, outcome, nis, gains, np.empty((2, 0), dtype=np.int64),
               np.empty((2, 0, 16)), np.empty((2, 0), dtype=np.int64),
               np.empty((2, n), dtype=np.int8), np.empty((2, n, 2)))
    for f in range(2):
        ok = out_stamp[f] != engine.NONE
        np.testing.assert_array_equal(outcome[f], alone[f]['outcome'])
        np.testing.assert_array_equal(out_x[f][ok], alone[f]['xs'][ok])
        np.testing.assert_array_equal(out_p[f][ok], alone[f]['ps'][ok])
    assert not np.allclose(out_p[0][ok], out_p[1][ok])


@pytest.mark.skipif(os.environ.get('NUMBA_DISABLE_JIT') == '1', reason='already without JIT')
def test_the_same_holds_with_the_jit_disabled() -> None:
    """NUMBA_DISABLE_JIT=1 (for debugging) runs the compiled code as Python: the same tests pass.

    This module's tests, the fast replay's against the stepwise one with reciprocal
    sightings, gating and restarts, and through odometry dropouts, and the MCAP scan's.
    """
    env = {**os.environ, 'NUMBA_DISABLE_JIT': '1'}
    result = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', str(Path(__file__)),
         str(ROOT / 'test' / 'eval' / 'test_eval_replay_fast.py'),
         str(ROOT / 'test' / 'dataio' / 'test_dataio_mcap.py'), '-k',
         'not jit_disabled and (engine or bank or reciprocal_gating or through_odometry_dropouts'
         ' or mcap)'],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    assert ' passed' in result.stdout and 'skipped' not in result.stdout
