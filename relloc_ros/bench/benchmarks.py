"""``relloc bench``: the performance benchmarks, each against a baseline run beside it.

This machine is noisy, so every figure comes with the absolute numbers and, where a baseline
exists, the ratio against it, measured in the same process and interleaved with it (best of
several repeats). Nothing here asserts a speed: the only checks are of correctness (our EKF
equals filterpy's to 1e-9 after every step), and a failed one raises BenchmarkCheckError.

Benchmarks (``--only NAME``)
    filter_step      microseconds per predict + update of our EKF and IEKF (position and
                     range-bearing), against filterpy's ExtendedKalmanFilter set up as our EKF
                     (models.propagate as predict_x, F = models.J_propagate_x, Q as the EKF's
                     discrete process noise, HJacobian / Hx / a residual wrapping the angles).
                     Ratio: filterpy / ours (target >= 10).
    batch_mc         ``relloc mc``'s batch path (studies.batch_mc.run_batch, what run_study uses),
                     ekf and iekf, position sightings at 20 Hz, 30 s at 100 Hz odometry, 1000
                     runs (smoke: 8 runs x 5 s, extrapolated): seconds for both filters, filter
                     and summary (target <= 2 s), the runs' simulation timed apart; against the
                     per-run path (run_filter) on a few of the same runs, extrapolated (ratio:
                     per-run / batch); checked equal to it to 1e-9 (traces and summary).
    eval_throughput  a simulated bag (about 1 M messages; smoke 20 k): rosbags' raw iteration
                     over every message against ``relloc eval``'s path (bag_eval.evaluate, one
                     filter), messages/s (target ratio >= 0.8); and the split decode (load_bag)
                     against filter (run_on_bag).
    mrclam_report    ``relloc mrclam-report`` (mrclam_report.run_report) on Dataset 6 with
                     config/mrclam.yaml (target <= 10 s); skipped when the data are absent.
    scaling          cost per input sample of N independent RelativeEstimators fed the same
                     inputs (N = 1 .. 16, best of 5 round robin), and eval time against bag
                     length (5 simulated bags of 125 k to 1 M messages, best of 3 each, timed
                     round robin; smoke: 4 bags of 5 k to 20 k, best of 2): linear fits. Each
                     bag is evaluated in a process of its own, as ``relloc eval`` runs (the
                     target), and all in this process (for the record).
    node             estimator_node over DDS, fed by a separate load process
                     (relloc_ros.bench.load) at 2 x 1 kHz odometry + 200 Hz sightings for
                     20 s (smoke: 2 x 100 Hz + 20 Hz, 2 s), per executor and with
                     publish_on_sighting (NODE_RUNS), beside
                     a bare rclpy subscriber under the same load: CPU (target <= 1.25x bare),
                     messages received (no loss), sighting latency p50/p99 (target p99 <= timer
                     period + 2 ms); relloc_ros.bench.nodeload explains each figure. First, how
                     late this machine wakes a thread from 1 ms sleeps (10 s; smoke 0.5 s).
                     Then team mode: robot1's estimator_node in a team of 5, fed 5 x 100 Hz
                     odometry + 20 x 5 Hz sightings for 20 s (smoke: 3 robots, 20 Hz, 2 Hz,
                     2 s), beside a bare subscriber to the same topics: CPU (target <= 1.25x
                     bare), messages received (no loss).
    heading_bank     the cost of ``heading_hypotheses: 12`` (the fast replay, range-bearing
                     sightings at 5 Hz, 100 Hz odometry, 30 s; smoke 10 s) beside one hypothesis
                     on the same inputs, interleaved: a driving target, where the data pick a
                     heading and the bank closes, and a target standing still, where it stays
                     open (ratio: bank / single).
    startup          whole processes, median of 7 (smoke 2): ``relloc --help`` (target
                     <= 0.3 s), ``relloc eval`` on a 5-minute 102 k-message bag (target
                     <= 1.5 s), estimator_node from exec until its inputs are matched (target
                     <= 1.2 s, timed by relloc_ros.bench.startup_probe).

Smoke mode (``--smoke``) runs every benchmark on small inputs so that CI keeps them working;
its figures are not meant to be read (extrapolations say so).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import dataclasses
import datetime
import json
import math
import os
from pathlib import Path
import platform
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.errors import RellocError
from relloc_ros.eval.tables import text_table

FloatArray = npt.NDArray[np.float64]

#: Tolerance of the filterpy equivalence check (states and covariances, absolute).
FILTERPY_TOLERANCE = 1e-9


class BenchmarkCheckError(RellocError):
    """A benchmark's correctness check failed (e.g. our EKF and filterpy's disagree)."""


@dataclasses.dataclass(frozen=True)
class Row:
    """One line of the table.

    Attributes:
        benchmark: the benchmark's name (what ``--only`` takes).
        case: which variant (filter, model, ...).
        figure: the measured figure, in ``unit``.
        unit: its unit.
        baseline: the baseline's figure measured beside it (same unit), None without one.
        baseline_label: what the baseline is.
        ratio: the ratio the target is stated on (``ratio_label`` says which way), or None.
        ratio_label: e.g. 'filterpy/ours'.
        target: the target the figure is held to, as text.
        met: whether the target is met (None: no target for this row, or skipped).
        note: how the figure was obtained (extrapolations, skips).
        details: further absolute numbers.
    """

    benchmark: str
    case: str
    figure: float
    unit: str
    baseline: float | None = None
    baseline_label: str = ''
    ratio: float | None = None
    ratio_label: str = ''
    target: str = ''
    met: bool | None = None
    note: str = ''
    details: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Machine:
    """Where and when the benchmarks ran."""

    cpu: str
    cores: int
    python: str
    numpy: str
    date: str

    @classmethod
    def current(cls) -> Machine:
        """Describe this machine (CPU model from /proc/cpuinfo) and the time now (UTC)."""
        cpu = platform.processor() or platform.machine()
        with contextlib.suppress(OSError):
            with open('/proc/cpuinfo', encoding='utf-8') as f:
                for line in f:
                    if line.startswith('model name'):
                        cpu = line.split(':', 1)[1].strip()
                        break
        return cls(cpu, os.cpu_count() or 1, platform.python_version(), np.__version__,
                   datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'))


@dataclasses.dataclass(frozen=True)
class Report:
    """The rows of one ``relloc bench`` run, with the machine and the mode."""

    machine: Machine
    smoke: bool
    rows: list[Row]
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        """Plain values for JSON; every row carries the machine and the date."""
        machine = dataclasses.asdict(self.machine)
        return {'machine': machine, 'smoke': self.smoke, 'seconds': self.seconds,
                'rows': [{**dataclasses.asdict(r), 'machine': f'{self.machine.cpu}, '
                          f'{self.machine.cores} cores', 'date': self.machine.date}
                         for r in self.rows]}


def _best(fn: Callable[[], object], repeats: int) -> float:
    """Return the shortest of ``repeats`` wall-clock timings of fn() (s)."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _side_by_side(ours: Callable[[], object], baseline: Callable[[], object],
                  repeats: int) -> tuple[float, float]:
    """Time ours and the baseline alternately, ``repeats`` times each; return both minima."""
    t_ours = t_base = math.inf
    for _ in range(repeats):
        t_ours = min(t_ours, _best(ours, 1))
        t_base = min(t_base, _best(baseline, 1))
    return t_ours, t_base


def linear_fit(x: Sequence[float], y: Sequence[float]) -> tuple[float, float, float]:
    """Least-squares line ``y = slope x + intercept``; return (slope, intercept, R^2)."""
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    slope, intercept = (float(v) for v in np.polyfit(xa, ya, 1))
    resid = ya - (slope * xa + intercept)
    total = float(np.sum((ya - ya.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid ** 2)) / total if total > 0.0 else 1.0
    return slope, intercept, r2


# --- 1. filter step -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Steps:
    """Inputs of a sequence of predict + update steps: dt (s), twists u (8,), sightings z (3,)."""

    dt: list[float]
    u: list[FloatArray]
    position: list[FloatArray]
    range_bearing: list[FloatArray]
    initial_state: tuple[float, ...]

    def sightings(self, model: MeasurementModel) -> list[FloatArray]:
        """Return the sightings of one model."""
        return self.position if model is MeasurementModel.POSITION else self.range_bearing


def simulated_steps(duration_s: float, seed: int = 0) -> Steps:
    """Simulate a run (permanent trajectory) with odometry and sightings both at 100 Hz.

    Step k predicts from sighting k-1 (or the first odometry stamp) to sighting k with both
    robots' twists of that interval (their odometry stamps coincide), then fuses sighting k.
    The filters start 0.3 m and 0.2 rad off the truth.
    """
    from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
    sim = simulate(VelocitySchedule.permanent(),
                   SimConfig(duration_s=duration_s, odom_rate_hz=100.0, sighting_rate_hz=100.0),
                   np.random.default_rng(seed))
    lo, to = sim.local_odom, sim.target_odom
    stamps = np.concatenate([lo.stamps_ns[:1], sim.sighting_stamps_ns])
    rows = np.searchsorted(lo.stamps_ns, stamps[:-1], side='right') - 1
    u = np.hstack([lo.twist[rows], to.twist[rows]])
    x0 = np.asarray(sim.truth[0], dtype=np.float64) + np.array([0.3, -0.2, 0.1, 0.2])
    return Steps([float(d) for d in np.diff(stamps) * 1e-9], list(u), list(sim.position),
                 list(sim.range_bearing), tuple(float(v) for v in x0))


def step_config(filter_name: str, model: MeasurementModel, steps: Steps,
                form: str = 'converted') -> EstimatorConfig:
    """Return the filters' config for the step benchmark: fixed process noise, no gate."""
    return EstimatorConfig.from_mapping({
        'filter': filter_name, 'measurement_model': model.value, 'process_noise_mode': 'fixed',
        'range_bearing_form': form, 'initial_state': steps.initial_state})


def _run_ours(config: EstimatorConfig, steps: Steps) -> None:
    from relloc_ros.estimator.timeline import make_filter
    f = make_filter(config)
    model = config.measurement_model
    for dt, u, z in zip(steps.dt, steps.u, steps.sightings(model)):
        f.predict(dt, u)
        f.update(model, z)


def _filterpy_ekf(config: EstimatorConfig) -> Any:
    """Build filterpy's ExtendedKalmanFilter set up as our EKF (module docstring)."""
    from filterpy.kalman import ExtendedKalmanFilter
    from relloc_ros.core import models

    class PropagatingEKF(ExtendedKalmanFilter):  # type: ignore[misc]
        """filterpy's EKF with the exact propagation as its state prediction."""

        x: FloatArray  # (4, 1) column, as filterpy keeps it

        def predict_x(self, u: tuple[FloatArray, float] = (np.zeros(8), 0.0)) -> None:
            twists, dt = u
            self.x = models.propagate(self.x[:, 0], twists, dt).reshape(4, 1)

    kf = PropagatingEKF(dim_x=4, dim_z=3)
    kf.x = np.array(config.initial_state, dtype=np.float64).reshape(4, 1)
    kf.P = np.diag(config.initial_covariance).astype(np.float64)
    kf.R = (config.position_noise_matrix() if config.measurement_model is
            MeasurementModel.POSITION else config.range_bearing_noise_matrix())
    return kf


def _filterpy_functions(model: MeasurementModel) -> tuple[Callable[[FloatArray], FloatArray],
                                                          Callable[[FloatArray], FloatArray],
                                                          Callable[[FloatArray, FloatArray],
                                                                   FloatArray]]:
    """HJacobian, Hx and residual of one sensor, on filterpy's (4, 1) column states."""
    from relloc_ros.core import models
    from relloc_ros.core.geometry import wrap_angle
    if model is MeasurementModel.POSITION:
        h_pos = np.hstack([np.eye(3), np.zeros((3, 1))])

        def jac_pos(x: FloatArray) -> FloatArray:
            return h_pos

        def hx_pos(x: FloatArray) -> FloatArray:
            return x[:3]

        def sub(a: FloatArray, b: FloatArray) -> FloatArray:
            return a - b
        return jac_pos, hx_pos, sub

    def jac_rb(x: FloatArray) -> FloatArray:
        h = np.zeros((3, 4))
        h[:, :3] = models.J_rb_p(x[:3, 0])
        return h

    def hx_rb(x: FloatArray) -> FloatArray:
        return models.range_bearing(x[:3, 0]).reshape(3, 1)

    def wrapped(a: FloatArray, b: FloatArray) -> FloatArray:
        y = a - b
        y[models.IAZIMUTH, 0] = wrap_angle(float(y[models.IAZIMUTH, 0]))
        y[models.IELEVATION, 0] = wrap_angle(float(y[models.IELEVATION, 0]))
        return y
    return jac_rb, hx_rb, wrapped


def _run_filterpy(config: EstimatorConfig, steps: Steps,
                  check: Callable[[int, Any], None] | None = None,
                  q_scale: float = 1.0) -> None:
    """Run filterpy's EKF over the steps; ``check(k, kf)`` after each (when given)."""
    from relloc_ros.core import models
    from relloc_ros.filters.kalman import heading_frame
    kf = _filterpy_ekf(config)
    jac, hx, residual = _filterpy_functions(config.measurement_model)
    q = np.diag(config.process_noise) * q_scale
    zs = [z.reshape(3, 1) for z in steps.sightings(config.measurement_model)]
    for k, (dt, u, z) in enumerate(zip(steps.dt, steps.u, zs)):
        x = kf.x[:, 0]
        # the same F and Qd = M Q M^T dt (M = diag(R(theta_hat), 1)) as EKF.predict
        kf.F = models.J_propagate_x(x, u, dt)
        m = heading_frame(float(x[models.ITHETA]))
        kf.Q = m @ q @ m.T * dt
        kf.predict(u=(u, dt))
        kf.update(z, jac, hx, residual=residual)
        if check is not None:
            check(k, kf)


def compare_with_filterpy(config: EstimatorConfig, steps: Steps,
                          q_scale: float = 1.0) -> dict[str, float]:
    """Run our EKF and filterpy's side by side; check states and covariances after every step.

    Both use the Joseph form ``(I - K H) P (I - K H)^T + K R K^T``; ours also symmetrizes and
    wraps the heading, so headings are compared wrapped. ``q_scale`` perturbs filterpy's
    process noise (to show that the check catches a difference).

    Returns:
        max_state_diff, max_covariance_diff over all steps, and the number of steps checked.

    Raises:
        BenchmarkCheckError: a state or covariance differs by more than FILTERPY_TOLERANCE.
    """
    from relloc_ros.core import models
    from relloc_ros.core.geometry import wrap_angle
    from relloc_ros.estimator.timeline import make_filter
    ours = make_filter(config)
    model = config.measurement_model
    zs = steps.sightings(model)
    worst = {'max_state_diff': 0.0, 'max_covariance_diff': 0.0, 'steps': 0.0}

    def check(k: int, kf: Any) -> None:
        ours.predict(steps.dt[k], steps.u[k])
        ours.update(model, zs[k])
        dx = ours.state - kf.x[:, 0]
        dx[models.ITHETA] = wrap_angle(float(dx[models.ITHETA]))
        sx = float(np.max(np.abs(dx)))
        sp = float(np.max(np.abs(ours.covariance - kf.P)))
        worst['max_state_diff'] = max(worst['max_state_diff'], sx)
        worst['max_covariance_diff'] = max(worst['max_covariance_diff'], sp)
        worst['steps'] = k + 1.0
        if not (sx <= FILTERPY_TOLERANCE and sp <= FILTERPY_TOLERANCE):
            raise BenchmarkCheckError(
                f'{config.filter.value} {model.value}: ours and filterpy differ at step {k}: '
                f'state by {sx:.3g}, covariance by {sp:.3g} (tolerance {FILTERPY_TOLERANCE:g})')

    _run_filterpy(config, steps, check, q_scale)
    return worst


def bench_filter_step(smoke: bool, workdir: Path) -> list[Row]:
    """Microseconds per predict + update, ours against filterpy's EKF (module docstring)."""
    del workdir
    steps = simulated_steps(2.0 if smoke else 30.0)
    repeats = 2 if smoke else 7
    n = len(steps.dt)
    rows = []
    for model in (MeasurementModel.POSITION, MeasurementModel.RANGE_BEARING):
        reference = step_config('ekf', model, steps)
        try:
            checked: dict[str, float] | None = compare_with_filterpy(reference, steps)
        except ImportError:
            checked = None
        cases = [('ekf', 'converted'), ('iekf', 'converted')]
        if model is MeasurementModel.RANGE_BEARING:
            cases.append(('iekf', 'direct'))
        for name, form in cases:
            cfg = step_config(name, model, steps, form)
            label = f'{name} {model.value}' + (f' ({form})' if name == 'iekf' and
                                               model is MeasurementModel.RANGE_BEARING else '')
            if checked is None:
                t = _best(lambda: _run_ours(cfg, steps), repeats)
                rows.append(Row('filter_step', label, t / n * 1e6, 'us/step',
                                target='filterpy/ours >= 10',
                                note='filterpy not installed: no baseline'))
                continue
            t_ours, t_fp = _side_by_side(lambda: _run_ours(cfg, steps),
                                         lambda: _run_filterpy(reference, steps), repeats)
            ratio = t_fp / t_ours
            note = ('equal to filterpy to 1e-9 after every step (checked)' if name == 'ekf'
                    else "baseline: filterpy's EKF on the same model (no IEKF in filterpy)")
            rows.append(Row('filter_step', label, t_ours / n * 1e6, 'us/step',
                            t_fp / n * 1e6, 'filterpy ExtendedKalmanFilter', ratio,
                            'filterpy/ours', '>= 10', ratio >= 10.0, note,
                            {'steps': n, 'repeats': repeats,
                             **({'filterpy_check': checked} if name == 'ekf' else {})}))
        rows.append(scheduled_step_row(model, steps, repeats, rows))
    return rows


def scheduled_step_row(model: MeasurementModel, steps: Steps, repeats: int,
                       rows: Sequence[Row]) -> Row:
    """Time the scheduled observer's step against our IEKF's, both compiled, side by side.

    The same steps (100 Hz predictions and sightings, the permanent scenario) through
    bench.steps: the IEKF (predict + update) and the scheduled observer (state prediction,
    gain and S^-1 from the table as the engine reads them, correction; and, for the note,
    with a fresh lookup at every step). The table covers the scenario's
    twist at the 0.01 s sighting period. filterpy's step and our IEKF's through its Python API
    are the rows above (same run).
    """
    from relloc_ros.bench import steps as compiled
    from relloc_ros.filters import kernels, scheduled
    cfg = step_config('iekf', model, steps).replace(filter='iekf_scheduled')
    table = scheduled.build(cfg, {'vx': (0.25, 0.5, 0.75), 'vy': (-0.1, 0.0, 0.1),
                                  'w': (0.25, 0.5, 0.75), 'period': (0.005, 0.01, 0.02),
                                  'range': (1.0, 2.0, 4.0, 8.0)}, odometry_period=0.01)
    flat = table.flat()
    dt = np.array(steps.dt)
    u = np.array(steps.u)
    z = np.array(steps.sightings(model))
    code = kernels.POSITION if model is MeasurementModel.POSITION else kernels.RANGE_BEARING
    noise = (cfg.position_noise_matrix() if model is MeasurementModel.POSITION
             else cfg.range_bearing_noise_matrix())
    q = np.diag(cfg.process_noise)
    x0 = np.array(steps.initial_state)
    n = dt.size
    full_states, sched_states = np.empty((n, 4)), np.empty((n, 4))
    missed = [0]

    def full() -> None:
        compiled.iekf_steps(x0.copy(), np.diag(cfg.initial_covariance), dt, u, z, code, q,
                            noise, full_states)

    def sched() -> None:
        missed[0] = compiled.scheduled_steps(x0.copy(), dt, u, z, code, noise, flat, 0.01,
                                             True, sched_states)

    def every_step() -> None:
        compiled.scheduled_steps(x0.copy(), dt, u, z, code, noise, flat, 0.01, False,
                                 np.empty((n, 4)))

    full()
    sched()  # (compiled or loaded from the cache before the timing)
    every_step()
    t_sched, t_full = _side_by_side(sched, full, repeats * 3)
    t_every = _best(every_step, repeats * 3)
    ratio = t_full / t_sched
    late = slice(n // 2, None)
    gap = float(np.abs(full_states[late, :3] - sched_states[late, :3]).max())
    label = f'iekf {model.value}' + (' (converted)' if model is MeasurementModel.RANGE_BEARING
                                     else '')
    python_iekf = next((r for r in rows if r.case == label), None)
    context = ''
    if python_iekf is not None and python_iekf.baseline is not None:
        context = (f'; the same step through the Python API: ours (IEKF) '
                   f'{python_iekf.figure:.2f} us, filterpy {python_iekf.baseline:.1f} us')
    return Row('filter_step', f'iekf_scheduled {model.value} (compiled steps)',
               t_sched / n * 1e6, 'us/step', t_full / n * 1e6, 'our IEKF step, compiled loop',
               ratio, 'iekf/scheduled', '>= 5', ratio >= 5.0,
               f'table {" x ".join(map(str, table.shape))}, the gain read as the engine '
               f'reads it (again when the twist, period or range moves); read at every step '
               f'{t_every / n * 1e6:.3f} us/step ({t_full / t_every:.2f}x); {missed[0]} '
               f"reads outside; second-half positions within {gap:.1e} m of the IEKF's"
               + context,
               {'steps': n, 'iekf_seconds': t_full, 'scheduled_seconds': t_sched,
                'every_step_lookup_seconds': t_every, 'missed_lookups': missed[0],
                'max_position_gap_m': gap})


# --- 2. batch Monte Carlo -----------------------------------------------------------------------

def mc_filters() -> list[tuple[str, EstimatorConfig]]:
    """``relloc mc --filter ekf iekf --model position``'s configurations."""
    return [(name, EstimatorConfig.from_mapping({
        'filter': name, 'measurement_model': 'position', 'process_noise_mode': 'fixed',
        **({'range_bearing_form': 'converted'} if name == 'iekf' else {})}))
        for name in ('ekf', 'iekf')]


#: Tolerance of the batch Monte Carlo equality check (states, covariances, summary figures).
BATCH_TOLERANCE = 1e-9


def compare_batch_with_per_run(sims: Sequence[Any],
                               filters: Sequence[tuple[str, EstimatorConfig]],
                               results: dict[str, Any], duration_s: float,
                               start_ns: int) -> dict[str, float]:
    """Check batch results against the per-run path on their first ``len(sims)`` runs.

    Args:
        sims: the first runs' SimResults (seeds [0, r], random starts [0, r, 1]).
        filters: (label, config) pairs; results: label -> batch_mc.BatchResult over all runs.
        duration_s, start_ns: the summary's (SimConfig's).

    Returns:
        Largest differences: of the states, covariances, gains, of the summary figures of the
        checked runs (a batch over them against summarize of their per-run traces), and the
        number of runs checked.

    Raises:
        BenchmarkCheckError: a difference above BATCH_TOLERANCE.
    """
    from relloc_ros.studies import batch_mc
    from relloc_ros.studies.montecarlo import initial_config, run_filter
    from relloc_ros.studies.summary import summarize
    n = len(sims)
    sub = batch_mc.StudyRuns.stack(sims)
    worst = {'max_state_diff': 0.0, 'max_covariance_diff': 0.0, 'max_gain_diff': 0.0,
             'max_summary_diff': 0.0, 'runs_checked': float(n)}
    for label, cfg in filters:
        per_run = [run_filter(sim, initial_config(cfg, sim, 'random',
                                                  np.random.default_rng([0, r, 1])))
                   for r, sim in enumerate(sims)]
        for r, tr in enumerate(per_run):
            b = results[label].traces[r]
            if not (np.array_equal(b.stamps_ns, tr.stamps_ns)
                    and np.array_equal(b.gain_stamps_ns, tr.gain_stamps_ns)):
                raise BenchmarkCheckError(f'batch {label}: run {r} is sampled differently')
            for key, x, y in (('max_state_diff', b.estimate, tr.estimate),
                              ('max_covariance_diff', b.covariance, tr.covariance),
                              ('max_gain_diff', b.gains, tr.gains)):
                worst[key] = max(worst[key], float(np.max(np.abs(x - y))))
        small = batch_mc.run_batch(sub, cfg.replace(init_from_first_sighting=False),
                                   batch_mc.study_starts(sub, cfg, 'random', 0), label,
                                   duration_s, start_ns).summary.as_dict()
        ref = summarize(label, per_run, duration_s, start_ns).as_dict()
        for key, value in small.items():
            other = ref[key]
            if isinstance(value, float) and isinstance(other, float):
                if not (math.isnan(value) and math.isnan(other)):
                    worst['max_summary_diff'] = max(worst['max_summary_diff'],
                                                    abs(value - other))
            elif value != other:
                raise BenchmarkCheckError(f'batch {label}: summary {key} {value!r} != per-run '
                                          f'{ref[key]!r}')
    bad = {k: v for k, v in worst.items() if k != 'runs_checked' and not v <= BATCH_TOLERANCE}
    if bad:
        raise BenchmarkCheckError(f'batch and per-run Monte Carlo differ: {bad} (tolerance '
                                  f'{BATCH_TOLERANCE:g})')
    return worst


def bench_batch_mc(smoke: bool, workdir: Path) -> list[Row]:
    """Seconds of ``relloc mc``'s batch path for 1000 runs x 30 s x 100 Hz, both filters."""
    del workdir
    from relloc_ros.sim import SimConfig, simulate_runs, VelocitySchedule
    from relloc_ros.studies import batch_mc
    from relloc_ros.studies.montecarlo import initial_config, run_filter, SIM_CHUNK
    runs, duration, baseline_runs, repeats = (8, 5.0, 2, 1) if smoke else (1000, 30.0, 3, 2)
    schedule = VelocitySchedule.permanent()
    sim_config = SimConfig(duration_s=duration, odom_rate_hz=100.0, sighting_rate_hz=20.0)
    filters = mc_filters()
    # the runs, simulated as run_study does (timed apart: not part of the figure)
    start = time.perf_counter()
    stack = batch_mc.RunStack(runs)
    first: list[Any] = []
    for c0 in range(0, runs, SIM_CHUNK):
        for r, sim in enumerate(simulate_runs(
                schedule, sim_config, [np.random.default_rng([0, r])
                                       for r in range(c0, min(runs, c0 + SIM_CHUNK))]), c0):
            stack.add(sim)
            if r < baseline_runs:
                first.append(sim)
    stacked = stack.result()
    t_sim = time.perf_counter() - start
    results: dict[str, Any] = {}
    per_filter: dict[str, float] = {}

    def batch() -> None:
        for label, cfg in filters:
            t0 = time.perf_counter()
            results[label] = batch_mc.run_batch(
                stacked, cfg.replace(init_from_first_sighting=False),
                batch_mc.study_starts(stacked, cfg, 'random', 0), label, duration,
                sim_config.start_ns)
            per_filter[label] = min(per_filter.get(label, math.inf), time.perf_counter() - t0)

    def per_run() -> None:
        for label, cfg in filters:
            for r, sim in enumerate(first):
                run_filter(sim, initial_config(cfg, sim, 'random',
                                               np.random.default_rng([0, r, 1])))

    t_batch, t_per_run = _side_by_side(batch, per_run, repeats)
    checked = compare_batch_with_per_run(first, filters, results, duration,
                                         sim_config.start_ns)
    start = time.perf_counter()
    results[filters[0][0]].traces[-1]  # a chunk of traces not read yet: filtered again
    t_traces = time.perf_counter() - start
    scale = 1000.0 / runs * 30.0 / duration
    figure = t_batch * scale
    baseline = t_per_run / baseline_runs * 1000.0 * 30.0 / duration
    measured = (f'smoke: measured {runs} runs x {duration:g} s, extrapolated linearly to 1000 '
                'runs x 30 s' if smoke else f'measured {runs} runs x {duration:g} s')
    shared = {label: bool(results[label].shared_covariance) for label, _ in filters}
    note = (f'{measured}, both filters, filter + summary (best of {repeats}); simulating the '
            f'runs (sim.simulate_runs, {SIM_CHUNK} at a time) took {t_sim:.2f} s more, not '
            f'included; per-run path measured on {baseline_runs} runs, extrapolated to 1000; '
            f'equal to it to '
            f'{max(checked["max_state_diff"], checked["max_covariance_diff"]):.1g} (traces) and '
            f'{checked["max_summary_diff"]:.1g} (summary), checked; one covariance shared by '
            f'all runs: {", ".join(k for k, v in shared.items() if v) or "none"}')
    return [Row('batch_mc', 'ekf + iekf, position, 30 s, 100 Hz', figure, 's/1000 runs',
                baseline, f'per-run path (run_filter), {baseline_runs} runs', baseline / figure,
                'per-run/batch', '<= 2 s', figure <= 2.0, note,
                {'runs': runs, 'duration_s': duration, 'seconds': t_batch,
                 'seconds_per_filter': per_filter, 'simulate_seconds': t_sim,
                 'per_run_seconds': t_per_run, 'baseline_runs': baseline_runs,
                 'traces_chunk_seconds': t_traces, 'traces_chunk_runs': batch_mc.CHUNK,
                 'shared_covariance': shared, 'check': checked})]


# --- 3. offline evaluation throughput -----------------------------------------------------------

#: Messages per simulated second of a bag written by write_sim_bag (100 Hz odometry of both
#: robots and truth, 20 Hz range-bearing and position sightings).
_SIM_BAG_RATE = 340.0


def write_long_bag(path: Path, messages: int, seed: int = 0) -> int:
    """Write a simulated bag of about ``messages`` messages (permanent trajectory).

    Returns:
        The number of messages written.
    """
    return write_sim_seconds(path, max(2.0, round(messages / _SIM_BAG_RATE)), seed)


def write_sim_seconds(path: Path, duration: float, seed: int = 0) -> int:
    """Write a simulated bag of ``duration`` seconds (permanent trajectory); return its count."""
    from relloc_ros.dataio.bags import write_sim_bag
    from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
    sim = simulate(VelocitySchedule.permanent(), SimConfig(duration_s=duration),
                   np.random.default_rng(seed))
    return write_sim_bag(path, sim)


def raw_iteration(path: Path, topics: Sequence[str] | None = None) -> tuple[int, int]:
    """Iterate over a bag's serialized messages with rosbags; return (messages, bytes)."""
    from relloc_ros.dataio.bags import BagReader
    count = size = 0
    with BagReader(path) as reader:
        for _, _, _, data in reader.raw(topics):
            count += 1
            size += len(data)
    return count, size


def bench_eval_throughput(smoke: bool, workdir: Path) -> list[Row]:
    """Messages/s of ``relloc eval`` against rosbags' raw iteration over the same bag."""
    from relloc_ros.eval.bag_eval import evaluate, load_bag, run_on_bag
    path = workdir / 'eval_throughput'
    target_messages = 20_000 if smoke else 1_000_000
    t0 = time.perf_counter()
    written = write_long_bag(path, target_messages)
    t_write = time.perf_counter() - t0
    config = EstimatorConfig()  # iekf, range-bearing: `relloc eval --filter iekf`
    t_raw = _best(lambda: raw_iteration(path), 2)
    start = time.perf_counter()
    result = evaluate(path, {'iekf': config})
    t_eval = time.perf_counter() - start
    t_raw_used = _best(lambda: raw_iteration(path, ['/local/odom', '/target/odom',
                                                    '/range_bearing',
                                                    '/ground_truth/relative_pose']), 1)
    start = time.perf_counter()
    data = load_bag(path, config.measurement_model)
    t_decode = time.perf_counter() - start
    start = time.perf_counter()
    run_on_bag(data, config)
    t_filter = time.perf_counter() - start
    read = int(result['messages'])
    raw_rate, eval_rate = written / t_raw, read / t_eval
    ratio = eval_rate / raw_rate
    common = {'bag_messages': written, 'eval_messages': read, 'write_seconds': t_write}
    return [
        Row('eval_throughput', 'relloc eval (iekf) vs raw rosbags', eval_rate, 'msg/s',
            raw_rate, 'rosbags raw iteration, all messages', ratio, 'eval/raw', '>= 0.8',
            ratio >= 0.8,
            f'{written} messages in the bag; eval reads {read} (its topics) in {t_eval:.2f} s,'
            f' raw iterates all in {t_raw:.2f} s',
            {**common, 'eval_seconds': t_eval, 'raw_seconds': t_raw,
             'raw_used_topics_msg_per_s': read / t_raw_used}),
        Row('eval_throughput', 'split: decode (load_bag) vs filter (run_on_bag)', t_decode, 's',
            t_filter, 'filter s', t_decode / (t_decode + t_filter), 'decode share',
            note=f'decode {read / t_decode:,.0f} msg/s, filter {read / t_filter:,.0f} msg/s',
            details={**common, 'decode_seconds': t_decode, 'filter_seconds': t_filter}),
    ]


# --- 4. MRCLAM report ---------------------------------------------------------------------------

def mrclam_dataset_path() -> Path:
    """Return shared/data/mrclam/MRCLAM_Dataset6 beside the repository holding this package."""
    return Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mrclam' / 'MRCLAM_Dataset6'


def mrclam_config_path() -> Path:
    """config/mrclam.yaml of the repository holding this package (else the installed share)."""
    local = Path(__file__).resolve().parents[2] / 'config' / 'mrclam.yaml'
    if local.exists():
        return local
    from relloc_ros.dataio.paths import share_file
    return Path(share_file('config/mrclam.yaml'))


def bench_mrclam_report(smoke: bool, workdir: Path) -> list[Row]:
    """Seconds of ``relloc mrclam-report`` on Dataset 6 (smoke: 2 pairs, extrapolated)."""
    del workdir
    from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
    from relloc_ros.studies.mrclam import load_dataset, pair
    from relloc_ros.studies.mrclam_report import evaluate_pair, run_report
    path = mrclam_dataset_path()
    case = 'Dataset 6, config/mrclam.yaml, 20 pairs'
    if not path.is_dir():
        return [Row('mrclam_report', case, math.nan, 's', target='<= 10 s',
                    note=f'skipped: {path} not found')]
    config = EstimatorConfig.from_mapping(
        without_ros_parameters(node_parameters(mrclam_config_path())))
    start = time.perf_counter()
    dataset = load_dataset(path)
    t_load = time.perf_counter() - start
    start = time.perf_counter()
    if smoke:
        for a, b in ((1, 2), (2, 1)):
            evaluate_pair(pair(dataset, a, b), config)
        seconds = (time.perf_counter() - start) * 10.0
        note = 'smoke: 2 pairs measured, x10 for 20 pairs'
    else:
        run_report(dataset, {'default (mrclam.yaml)': config})
        seconds = time.perf_counter() - start
        note = 'run_report over the 20 ordered pairs (dataset loading not included)'
    return [Row('mrclam_report', case, seconds, 's', target='<= 10 s', met=seconds <= 10.0,
                ratio=seconds / 10.0, ratio_label='of target', note=note,
                details={'load_seconds': t_load})]


# --- 5. scaling ---------------------------------------------------------------------------------

def scaling_inputs(duration_s: float, seed: int = 0) -> list[tuple[int, Any, int, FloatArray]]:
    """Simulate inputs (kind, robot, stamp_ns, values), range-bearing sightings at 20 Hz."""
    from relloc_ros.estimator.timeline import Robot
    from relloc_ros.eval.replay import ODOMETRY
    from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
    from relloc_ros.eval.replay import sim_inputs
    sim = simulate(VelocitySchedule.permanent(), SimConfig(duration_s=duration_s),
                   np.random.default_rng(seed))
    ev = sim_inputs(sim, MeasurementModel.RANGE_BEARING)
    return [(int(k), Robot(int(r)) if k == ODOMETRY else Robot.LOCAL, int(s), v)
            for k, r, s, v in zip(ev.kinds, ev.robots, ev.stamps_ns, ev.values)]


def feed_estimators(count: int, inputs: Sequence[tuple[int, Any, int, FloatArray]]) -> float:
    """Feed ``count`` independent RelativeEstimators the same inputs, one by one; return s.

    Each input (odometry of either robot at 100 Hz, range-bearing sightings at 20 Hz) is
    added to every estimator, which then advances to its stamp, as the node would on a tick
    per input.
    """
    from relloc_ros.estimator.timeline import RelativeEstimator
    from relloc_ros.eval.replay import ODOMETRY
    estimators = [RelativeEstimator(EstimatorConfig()) for _ in range(count)]
    start = time.perf_counter()
    for kind, robot, stamp, value in inputs:
        for est in estimators:
            if kind == ODOMETRY:
                est.add_odometry(robot, stamp, value)
            else:
                est.add_sighting(stamp, value[:3], MeasurementModel.RANGE_BEARING)
            est.advance(stamp)
    return time.perf_counter() - start


def bench_scaling(smoke: bool, workdir: Path) -> list[Row]:
    """Cost per input sample against targets tracked, eval time against bag length."""
    counts = (1, 2, 4, 8, 16)
    duration = 1.0 if smoke else 10.0
    inputs = scaling_inputs(duration)
    best = dict.fromkeys(counts, math.inf)
    # Round robin over N, best of the repeats: a run is short (0.03 s for N = 1), so one
    # slowed by another process would otherwise bend the fit.
    for _ in range(2 if smoke else 5):
        for n in counts:
            best[n] = min(best[n], feed_estimators(n, inputs))
    per_sample = [best[n] / len(inputs) * 1e6 for n in counts]
    slope, intercept, r2 = linear_fit(counts, per_sample)
    linear = r2 >= 0.99
    rows = [Row('scaling', 'targets tracked: 1, 2, 4, 8, 16 estimators', slope,
                'us/sample per target', per_sample[0], '1 target us/sample',
                per_sample[-1] / (counts[-1] * per_sample[0]), 't(16) / (16 t(1))',
                'linear in N (R^2 >= 0.99)', linear,
                f'fit {slope:.1f} us x N + {intercept:.1f} us, R^2 {r2:.4f}; per N: '
                + ', '.join(f'{t:.0f}' for t in per_sample) + ' us',
                {'targets': list(counts), 'us_per_sample': per_sample, 'slope_us': slope,
                 'intercept_us': intercept, 'r2': r2})]
    # Five lengths up to 1 M messages, every bag written first, then timed round robin (best
    # of the repeats per length): a slow run on a shared machine then costs one repeat, not the
    # fit. Every length is kept in the fit. Timed twice: each bag in a process of its own, as
    # `relloc eval` runs (the target), and all in this process.
    lengths = (5_000, 10_000, 15_000, 20_000) if smoke else \
        (125_000, 250_000, 500_000, 750_000, 1_000_000)
    repeats = 2 if smoke else 3
    paths = [workdir / f'scaling_{k}' for k in range(len(lengths))]
    for k, (path, n) in enumerate(zip(paths, lengths)):
        write_long_bag(path, n, seed=k)
    # Not timed: a first evaluation in a new process, so that no timed one compiles what a
    # fresh install has not yet in numba's cache.
    eval_in_new_process(paths[0])
    for fresh in (True, False):
        sizes = [0.0] * len(lengths)
        seconds_eval = [math.inf] * len(lengths)
        for _ in range(repeats):
            for k, path in enumerate(paths):
                messages, seconds = eval_in_new_process(path) if fresh else timed_eval(path)
                seconds_eval[k] = min(seconds_eval[k], seconds)
                sizes[k] = float(messages)
        rows.append(_length_row(sizes, seconds_eval, repeats, fresh))
    return rows


def timed_eval(path: Path) -> tuple[int, float]:
    """Run ``relloc eval``'s evaluation (iekf) on a bag: (messages read, seconds)."""
    from relloc_ros.eval.bag_eval import evaluate
    start = time.perf_counter()
    result = evaluate(path, {'iekf': EstimatorConfig()})
    return int(result['messages']), time.perf_counter() - start


def eval_in_new_process(path: Path) -> tuple[int, float]:
    """:func:`timed_eval` in a new Python process (timed inside it: without start-up and imports).

    Raises:
        BenchmarkCheckError: the process failed.
    """
    code = ('import json, sys; from relloc_ros.bench.benchmarks import timed_eval; '
            'print(json.dumps(timed_eval(sys.argv[1])))')
    done = subprocess.run([sys.executable, '-c', code, str(path)], capture_output=True,
                          text=True, timeout=600)
    if done.returncode != 0:
        raise BenchmarkCheckError(f'eval of {path} in a new process failed: '
                                  f'{done.stderr.strip()[-2000:]}')
    messages, seconds = json.loads(done.stdout.strip().splitlines()[-1])
    return int(messages), float(seconds)


def _length_row(sizes: list[float], seconds: list[float], repeats: int, fresh: bool) -> Row:
    """Build the eval-against-length row: a linear fit, with the target for one process per bag."""
    slope, intercept, r2 = linear_fit(sizes, seconds)
    where = 'one process per bag, as relloc eval' if fresh else 'all in one process'
    return Row('scaling', f'eval time vs bag length ({len(sizes)} lengths, best of {repeats}, '
               f'{where})', slope * 1e6, 's per M messages', seconds[0] / sizes[0] * 1e6,
               'shortest bag s per M', seconds[-1] / sizes[-1] * sizes[0] / seconds[0],
               'rate(longest)/rate(shortest)',
               'linear in length (R^2 >= 0.99)' if fresh else '', r2 >= 0.99 if fresh else None,
               f'fit {slope * 1e6:.1f} s/M x messages + {intercept:.2f} s, R^2 {r2:.4f}; '
               + ', '.join(f'{int(m)}: {t:.2f} s' for m, t in zip(sizes, seconds)),
               {'messages': sizes, 'seconds': seconds, 'intercept_s': intercept, 'r2': r2,
                'repeats': repeats, 'new_process_per_bag': fresh})


# --- 6. node throughput and latency -------------------------------------------------------------

#: The node benchmark's runs: (executor (relloc_ros.ros.run), extra estimator parameters,
#: label). Smoke mode runs the default only.
NODE_RUNS: tuple[tuple[str, dict[str, Any], str], ...] = (
    ('single', {}, 'single executor'),
    ('single', {'publish_on_sighting': True}, 'single executor, publish_on_sighting'),
    ('events', {}, 'events executor'),
    ('multi', {}, 'multi executor'),
)
#: estimator_node's timer period (its default frequency, 50 Hz), s.
NODE_PERIOD_S = 0.02


#: Seconds of 1 ms sleeps the node benchmark times first (smoke: WAKEUP_SMOKE_S).
WAKEUP_S = 10.0
WAKEUP_SMOKE_S = 0.5


def wakeup_lateness(seconds: float, sleep_s: float = 0.001) -> FloatArray:
    """Time repeated ``sleep_s`` sleeps for ``seconds``: how late each woke (s, >= 0).

    A limit of the machine, not of the node: a timer tick or a message's wake-up can come no
    sooner than the scheduler wakes the thread.
    """
    late: list[float] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        start = time.monotonic()
        time.sleep(sleep_s)
        late.append(max(time.monotonic() - start - sleep_s, 0.0))
    return np.array(late)


def _wakeup_row(seconds: float) -> Row:
    late = wakeup_lateness(seconds) * 1e3
    p50, p99, p999 = (float(np.percentile(late, q)) for q in (50, 99, 99.9))
    over = int((late > 10.0).sum())
    return Row('node', 'machine: wake-up lateness of 1 ms sleeps, p99', p99, 'ms',
               note=f'{late.size} sleeps over {seconds:g} s, before the node runs: p50 {p50:.2f}, '
                    f'p99.9 {p999:.1f}, max {late.max():.1f} ms; {over} woke more than 10 ms '
                    'late (what a timer tick or a message wake-up can meet on this machine)',
               details={'sleeps': int(late.size), 'p50_ms': p50, 'p99_ms': p99,
                        'p999_ms': p999, 'max_ms': float(late.max()), 'over_10ms': over})


def bench_node(smoke: bool, workdir: Path) -> list[Row]:
    """estimator_node and a bare subscriber under the same load, per executor (nodeload).

    The bare subscriber runs before each estimator run with the same executor (one bare run
    serves the runs that differ only in the estimator's parameters).
    """
    from relloc_ros.bench import nodeload
    odom_rate, sighting_rate, duration = (100.0, 20.0, 2.0) if smoke else (1000.0, 200.0, 20.0)
    runs: Sequence[tuple[str | None, dict[str, Any], str]] = (
        ((None, {}, 'default executor'),) if smoke else NODE_RUNS)
    load = f'2 x {odom_rate:g} Hz odometry + {sighting_rate:g} Hz sightings, {duration:g} s'
    rows: list[Row] = [_wakeup_row(WAKEUP_SMOKE_S if smoke else WAKEUP_S)]
    with nodeload.reserved_domain() as domain:
        bare = None
        for k, (executor, params, name) in enumerate(runs):
            if bare is None or runs[k - 1][0] != executor:
                bare = nodeload.measure('bare_subscriber', odom_rate, sighting_rate, duration,
                                        domain, workdir, executor)
            node = nodeload.measure('estimator_node', odom_rate, sighting_rate, duration,
                                    domain, workdir, executor, params)
            rows += _node_rows(name, load, node, bare)
        rows += _team_node_rows(smoke, domain, workdir)
    return rows


#: Team mode's node load: robots, odometry rate (Hz, each), sighting rate (Hz, each ordered
#: pair), seconds measured; and the smoke run's.
TEAM_NODE_LOAD, TEAM_NODE_SMOKE = (5, 100.0, 5.0, 20.0), (3, 20.0, 2.0, 2.0)


def _team_node_rows(smoke: bool, domain: int, workdir: Path) -> list[Row]:
    """estimator_node in team mode beside a bare subscriber to the same team topics."""
    from relloc_ros.bench import nodeload
    robots, odom_rate, sighting_rate, duration = TEAM_NODE_SMOKE if smoke else TEAM_NODE_LOAD
    figures = {module: nodeload.measure_team(module, robots, odom_rate, sighting_rate,
                                             duration, domain, workdir)
               for module in ('bare_subscriber', 'estimator_node')}
    bare, node = figures['bare_subscriber'], figures['estimator_node']
    topics = robots * (robots - 1)
    load = (f'{robots} x {odom_rate:g} Hz odometry + {topics} x {sighting_rate:g} Hz sightings, '
            f'{duration:g} s')
    name = f'team of {robots} (robot1 tracks {robots - 1})'
    return _load_rows(name, load, node, bare, _load_details(load, node, bare),
                      f'{load}; utime+stime from /proc over the load', "team status's")


def _load_details(load: str, node: Any, bare: Any, **more: Any) -> dict[str, Any]:
    """Return the details of every row of a node under load (node, bare: NodeFigures)."""
    return {'load': load, **more, 'load_cpu': node.load_cpu, 'bare_load_cpu': bare.load_cpu,
            'publisher_skipped': node.record['skipped'],
            'publisher_late_max_s': node.record['publisher_late_max_s']}


def _load_rows(name: str, load: str, node: Any, bare: Any, common: dict[str, Any],
               cpu_note: str, counters: str) -> list[Row]:
    """Build the CPU row (against the bare subscriber) and the messages-received row.

    Args:
        name: the case.
        load: what the load was.
        node: the node's NodeFigures.
        bare: the bare subscriber's.
        common: the details of both rows.
        cpu_note: the CPU row's note.
        counters: whose 'received' counters the node's counts are ("node's", ...).
    """
    ratio = node.cpu / bare.cpu
    return [
        Row('node', f'{name}: CPU', node.cpu * 100.0, '% of a core', bare.cpu * 100.0,
            'bare rclpy subscriber', ratio, 'node/bare', '<= 1.25x bare', ratio <= 1.25,
            cpu_note, common),
        Row('node', f'{name}: messages received', node.received_share * 100.0, '%',
            bare.received_share * 100.0, 'bare rclpy subscriber', target='100 % (no loss)',
            met=node.lost == 0,
            note=f'lost {node.lost} (bare {bare.lost}) of '
                 f'{sum(p for p, _ in node.received.values())}; received: the '
                 f"{counters} 'received' counters on /diagnostics",
            details={**common, 'received': node.received, 'bare_received': bare.received}),
    ]


def _node_rows(name: str, load: str, node: Any, bare: Any) -> list[Row]:
    """Build the CPU, loss and latency rows of one executor (``node``, ``bare``: NodeFigures)."""
    common = _load_details(load, node, bare, missed_ticks=node.missed_ticks)
    lat = node.latency
    arrival = np.asarray(lat.to_arrival_s) * 1e3
    stamp = np.asarray(lat.to_stamp_s) * 1e3
    p50, p99 = (float(np.percentile(arrival, q)) for q in (50, 99))
    target_ms = NODE_PERIOD_S * 1e3 + 2.0
    latency = {**common, 'sightings': int(arrival.size), 'never_included': lat.never,
               'estimates_unmatched': node.estimates.unmatched,
               'p50_ms': p50, 'p99_ms': p99, 'max_ms': float(arrival.max()),
               'to_stamp_p50_ms': float(np.percentile(stamp, 50)),
               'to_stamp_p99_ms': float(np.percentile(stamp, 99)),
               'to_callback_p99_ms': float(np.percentile(np.asarray(lat.to_taken_s) * 1e3, 99)),
               'to_sent_p99_ms': float(np.percentile(np.asarray(lat.to_sent_s) * 1e3, 99))}
    how = ('publication to the first estimate including it, received at a subscriber (its '
           "reception timestamp; sightings counted from the estimate's covariance: "
           'relloc_ros.bench.nodeload)')
    return [
        *_load_rows(name, load, node, bare, common,
                    f'{load}; utime+stime from /proc over the load; missed ticks '
                    f'{node.missed_ticks}', "node's"),
        Row('node', f'{name}: sighting latency p50', p50, 'ms', note=how, details=latency),
        Row('node', f'{name}: sighting latency p99', p99, 'ms', ratio=p99 / target_ms,
            ratio_label='of target', target=f'<= {target_ms:g} ms (period + 2 ms)',
            met=p99 <= target_ms,
            note=f'max {latency["max_ms"]:.1f} ms; to the estimate stamp (tick time) p50 '
                 f'{latency["to_stamp_p50_ms"]:.1f}, p99 {latency["to_stamp_p99_ms"]:.1f} ms; '
                 f'sent by the node p99 {latency["to_sent_p99_ms"]:.1f} ms; '
                 f'to the subscriber\'s callback p99 {latency["to_callback_p99_ms"]:.1f} ms; '
                 f'{lat.never} sighting(s) in no estimate, {node.estimates.unmatched} '
                 'estimate(s) unreadable',
            details=latency),
    ]


# --- 7. start-up, whole processes --------------------------------------------------------------

#: Start-up targets (s): ``relloc --help``, ``relloc eval`` on a 5-minute 100 k-message bag,
#: estimator_node from exec until its three inputs are matched.
HELP_TARGET_S, EVAL_TARGET_S, NODE_START_TARGET_S = 0.3, 1.5, 1.2


def _process_seconds(command: list[str], runs: int) -> list[float]:
    """Wall seconds of ``command`` as a new process, ``runs`` times (after one untimed run).

    Raises:
        BenchmarkCheckError: the command failed.
    """
    out = []
    for k in range(runs + 1):
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, timeout=600)
        seconds = time.perf_counter() - start
        if done.returncode != 0:
            raise BenchmarkCheckError(f'{" ".join(command)} failed: {done.stderr[-2000:]}')
        if k:
            out.append(seconds)
    return out


#: The peers' participant announcement period (s) of the start-up target row.
PEER_ANNOUNCEMENT_S = 0.1


def bench_startup(smoke: bool, workdir: Path) -> list[Row]:
    """Whole-process start-up: relloc --help, relloc eval on a 5-minute bag, the node's start.

    Each is the median of new processes (the first run untimed: it may fill numba's cache).
    The node's start is timed by a separate ROS process (relloc_ros.bench.startup_probe) from
    just before it starts the node until the node's three input subscriptions are matched
    with its publishers, on a domain of its own, each start at a random phase: once with the
    probe announcing itself every PEER_ANNOUNCEMENT_S (the node's own start, the target), once
    at Fast DDS's default 3 s (the node then waits for that announcement: informational).
    """
    from relloc_ros.bench import nodeload
    runs = 2 if smoke else 7
    relloc = [sys.executable, '-m', 'relloc_ros.cli']
    rows = []
    help_s = _process_seconds([*relloc, '--help'], runs)
    rows.append(Row('startup', 'relloc --help', float(np.median(help_s)), 's', target=(
        f'<= {HELP_TARGET_S:g} s'), met=float(np.median(help_s)) <= HELP_TARGET_S,
        note=f'median of {runs} processes; ' + ', '.join(f'{s:.3f}' for s in help_s)))
    duration = 30.0 if smoke else 300.0
    bag = workdir / 'startup_bag'
    messages = write_sim_seconds(bag, duration, seed=3)
    eval_s = _process_seconds([*relloc, 'eval', str(bag)], max(runs // 2, 1) + 1)
    rows.append(Row('startup', f'relloc eval, {duration:g} s bag ({messages} messages, both '
                    'filters)', float(np.median(eval_s)), 's',
                    target='' if smoke else f'<= {EVAL_TARGET_S:g} s',
                    met=None if smoke else float(np.median(eval_s)) <= EVAL_TARGET_S,
                    note=f'median of {len(eval_s)} processes; '
                    + ', '.join(f'{s:.2f}' for s in eval_s)))
    for announce, case, target in (
            (PEER_ANNOUNCEMENT_S, f'peers announcing every {PEER_ANNOUNCEMENT_S:g} s', True),
            (0.0, 'peers at the Fast DDS default (3 s)', False)):
        with nodeload.reserved_domain() as domain:
            command = [sys.executable, '-m', 'relloc_ros.bench.startup_probe', str(runs),
                       '--pause', '3.0'] + (['--announce', str(announce)] if announce else [])
            done = subprocess.run(command, env=nodeload.ros_env(domain), capture_output=True,
                                  text=True, timeout=120 + 45 * runs)
        if done.returncode != 0:
            raise BenchmarkCheckError(f'startup_probe failed: {done.stderr[-2000:]}')
        probe = json.loads(done.stdout.strip().splitlines()[-1])
        node_s = [float(s) for s in probe['seconds']]
        median = float(np.median(node_s)) if node_s else math.inf
        why = ("the node's own start: the wait for the peer's announcement is at most "
               f'{announce:g} s' if target else 'informational: the node waits for the '
               "running peer's next periodic participant announcement, uniform over its "
               "period (the peer's setting)")
        rows.append(Row('startup', f'estimator_node, exec to inputs matched ({case})', median,
                        's', target=f'<= {NODE_START_TARGET_S:g} s' if target else '',
                        met=(median <= NODE_START_TARGET_S) if target else None,
                        note=f'median of {len(node_s)} starts at random phases '
                        f'({probe["timeouts"]} timed out): '
                        + ', '.join(f'{s:.2f}' for s in node_s) + f'; {why}'))
    return rows


# --- team mode -----------------------------------------------------------------------------------

def team_inputs(targets: int, duration_s: float,
                seed: int = 0) -> tuple[tuple[str, ...], list[tuple[int, int, str, str, Any]]]:
    """Simulate a team of targets + 1 robots for the team benchmark (sim.team, 100 Hz odometry).

    Returns:
        (the names, the inputs in stamp order: (stamp ns, kind 0 odometry / 1 sighting, robot
        or observer, '' or target, values)): every robot's odometry, and the sightings of the
        local robot (robot1) of each teammate and each teammate's of it, every 0.1 s, all in
        view (a wide field of view and range).
    """
    from relloc_ros.core.team import robot_names
    from relloc_ros.sim.team import simulate_team, TeamSimConfig
    config = TeamSimConfig(robots=targets + 1, duration_s=duration_s, odom_rate_hz=100.0,
                           sighting_rate_hz=10.0, field_of_view=2 * math.pi,
                           max_range=1000.0, miss_probability=0.0, arena_radius=6.0,
                           process_noise=(1e-3, 1e-5, 1e-5, 2e-3))
    sim = simulate_team(config, np.random.default_rng(seed))
    names = robot_names(config.robots)
    rows: list[tuple[int, int, str, str, Any]] = []
    for r in range(config.robots):
        for k, stamp in enumerate(sim.stamps_ns.tolist()):
            rows.append((stamp, 0, names[r], '', sim.odometry[r, k]))
    for stamp, o, t, z in zip(sim.sighting_stamps_ns.tolist(), sim.observer.tolist(),
                              sim.target.tolist(), sim.z):
        if o == 0 or t == 0:
            rows.append((stamp, 1, names[o], names[t], z))
    rows.sort(key=lambda r: (r[0], r[1], r[2], r[3]))
    return names, rows


def feed_team(names: tuple[str, ...], inputs: Sequence[tuple[int, int, str, str, Any]],
              pairwise: bool, transport: bool = True) -> float:
    """Feed robot1's estimator(s) the inputs one by one, advancing to each; return s.

    ``pairwise``: one single-target estimator per teammate (its robot's odometry, robot1's and
    the reciprocal sightings), the package's default without team mode; else the team
    estimator (estimator.team), with team_covariance_transport as ``transport``.
    """
    from relloc_ros.estimator.team import TeamEstimator
    from relloc_ros.estimator.timeline import RelativeEstimator, Robot
    config = EstimatorConfig(use_reciprocal=True, gate_threshold=16.27,
                             team_covariance_transport=transport)
    local = names[0]
    start = time.perf_counter()
    if not pairwise:
        team = TeamEstimator(config, names, local)
        for stamp, kind, who, whom, values in inputs:
            if kind == 0:
                team.add_odometry(who, stamp, values)
            else:
                team.add_sighting(who, whom, stamp, values)
            team.advance(stamp)
        return time.perf_counter() - start
    pairs = {name: RelativeEstimator(config) for name in names[1:]}
    for stamp, kind, who, whom, values in inputs:
        if kind == 0:
            for name, est in pairs.items():
                if who == local or who == name:
                    est.add_odometry(Robot.LOCAL if who == local else Robot.TARGET, stamp,
                                     values)
                    est.advance(stamp)
        else:
            est = pairs[whom if who == local else who]
            est.add_sighting(stamp, values, MeasurementModel.RANGE_BEARING if who == local
                             else MeasurementModel.RECIPROCAL)
            est.advance(stamp)
    return time.perf_counter() - start


def bench_team(smoke: bool, workdir: Path) -> list[Row]:
    """Team mode: cost per input against teammates (1 to 16), beside pairwise filters; eval."""
    counts = (1, 2, 4) if smoke else (1, 2, 4, 8, 16)
    duration = 1.0 if smoke else 5.0
    feeds = {n: team_inputs(n, duration) for n in counts}
    best = {(n, p): math.inf for n in counts for p in (False, True)}
    for _ in range(2 if smoke else 3):
        for n in counts:
            for pairwise in (False, True):
                best[(n, pairwise)] = min(best[(n, pairwise)],
                                          feed_team(*feeds[n], pairwise=pairwise))
    team_us = [best[(n, False)] / len(feeds[n][1]) * 1e6 for n in counts]
    pair_us = [best[(n, True)] / len(feeds[n][1]) * 1e6 for n in counts]
    slope, intercept, r2 = linear_fit(counts, team_us)
    quad = [float(c) for c in np.polyfit(np.asarray(counts, dtype=np.float64), team_us, 2)] \
        if len(counts) > 2 else [0.0, slope, intercept]
    rows = [Row('team', f'one team filter of {counts[-1]} teammates (fit over '
                f'{", ".join(map(str, counts))})', team_us[-1], 'us/input', pair_us[-1],
                f'{counts[-1]} pair filters', team_us[-1] / pair_us[-1], 'team/pairwise',
                note=f'per input: team {", ".join(f"{t:.0f}" for t in team_us)} us, pairwise '
                     f'{", ".join(f"{t:.0f}" for t in pair_us)} us; linear fit '
                     f'{slope:.2f} us x n + {intercept:.1f} us (R^2 {r2:.4f}), quadratic '
                     f'{quad[0]:.3f} n^2 + {quad[1]:.2f} n + {quad[2]:.1f} us',
                details={'teammates': list(counts), 'team_us_per_input': team_us,
                         'pairwise_us_per_input': pair_us, 'slope_us': slope,
                         'intercept_us': intercept, 'r2': r2,
                         'quadratic': quad})]
    # the transport after a teammate's sighting (here the reciprocal ones): its cost
    names, feed = feeds[counts[-1]]
    with_t, without_t = _side_by_side(lambda: feed_team(names, feed, False),
                                      lambda: feed_team(names, feed, False, transport=False),
                                      2 if smoke else 3)
    rows.append(Row('team', f"the transport after a teammate's sighting, {counts[-1]} "
                    'teammates', with_t / len(feed) * 1e6, 'us/input',
                    without_t / len(feed) * 1e6, 'team_covariance_transport: false',
                    with_t / without_t, 'with/without',
                    note='one team filter fed the same inputs with and without it, interleaved',
                    details={'teammates': counts[-1], 'inputs': len(feed)}))
    from relloc_ros.dataio.teambag import sim_recording, write_team_bag
    from relloc_ros.eval.team_eval import evaluate_team, TEAM_DEFAULTS
    from relloc_ros.sim.team import simulate_team, TeamSimConfig
    # the shipped team bag's run (bags/README.md), written here
    bag = workdir / 'team'
    write_team_bag(bag, sim_recording(simulate_team(TeamSimConfig(
        robots=4, duration_s=40.0, odom_rate_hz=20.0, sighting_rate_hz=10.0,
        process_noise=(1e-3, 1e-5, 1e-5, 2e-3)), np.random.default_rng(3)), 2))
    config = {'iekf': EstimatorConfig().replace(**TEAM_DEFAULTS)}
    evaluate_team(bag, config, observers=['robot1'])  # (compiled, cached: not timed)
    seconds = math.inf
    for _ in range(1 if smoke else 3):
        start = time.perf_counter()
        result = evaluate_team(bag, config)
        seconds = min(seconds, time.perf_counter() - start)
    rate = result['messages'] / seconds
    rows.append(Row('team', 'relloc eval of a team bag (bags/team), 4 observers, iekf', rate,
                    'messages/s',
                    note=f'{result["messages"]} messages, every robot as observer of every '
                         f'teammate, in {seconds:.2f} s (each message taken by 4 observers)'))
    return rows


def bench_heading_bank(smoke: bool, workdir: Path) -> list[Row]:
    """Time a run's replay with a bank of 12 heading hypotheses beside one (module docstring)."""
    del workdir
    from relloc_ros.eval.replay import replay_fast, sim_inputs
    from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
    duration = 10.0 if smoke else 30.0
    repeats = 2 if smoke else 5
    single = EstimatorConfig()
    bank = single.replace(heading_hypotheses=12)
    rows = []
    for case, schedule in (('driving target (the bank closes)', VelocitySchedule.permanent()),
                           ('target standing still (the bank stays open)',
                            VelocitySchedule.from_rows([[0.0] * 9]))):
        sim = simulate(schedule, SimConfig(duration_s=duration, sighting_rate_hz=5.0),
                       np.random.default_rng(3))
        events = sim_inputs(sim, MeasurementModel.RANGE_BEARING)
        samples = sim.truth_stamps_ns[::2]

        def run(config: EstimatorConfig) -> Any:
            trace = replay_fast(events, config, samples)
            if trace is None:
                raise BenchmarkCheckError(f'{case}: the fast replay declined the configuration')
            return trace

        sigma_end = math.degrees(math.sqrt(run(bank).covariance[-1, 3, 3]))
        t_bank, t_single = _side_by_side(lambda: run(bank), lambda: run(single), repeats)
        rows.append(Row('heading_bank', f'{case}, {duration:.0f} s', t_bank * 1e3, 'ms',
                        t_single * 1e3, 'one hypothesis', t_bank / t_single, 'bank/single',
                        note=f'{events.stamps_ns.size} inputs, {samples.size} samples; '
                             f"the bank's heading sigma at the end {sigma_end:.1f} deg",
                        details={'inputs': int(events.stamps_ns.size), 'repeats': repeats,
                                 'heading_sigma_end_deg': sigma_end}))
    return rows


BENCHMARKS: dict[str, Callable[[bool, Path], list[Row]]] = {
    'filter_step': bench_filter_step,
    'batch_mc': bench_batch_mc,
    'eval_throughput': bench_eval_throughput,
    'mrclam_report': bench_mrclam_report,
    'scaling': bench_scaling,
    'node': bench_node,
    'startup': bench_startup,
    'team': bench_team,
    'heading_bank': bench_heading_bank,
}
#: What ``relloc bench --only`` takes.
BENCHMARK_NAMES = tuple(BENCHMARKS)


@contextlib.contextmanager
def _workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix='relloc_bench_') as d:
        yield Path(d)


def run_benchmarks(names: Sequence[str] | None = None, smoke: bool = False,
                   progress: Callable[[str], None] | None = None) -> Report:
    """Run the named benchmarks (all by default) in order; bags go to a temporary directory.

    Raises:
        BenchmarkCheckError: a correctness check failed.
        ValueError: an unknown benchmark name.
    """
    chosen = list(BENCHMARK_NAMES) if not names else list(dict.fromkeys(names))
    unknown = [n for n in chosen if n not in BENCHMARKS]
    if unknown:
        raise ValueError(f'unknown benchmark(s) {", ".join(unknown)}; known: '
                         f'{", ".join(BENCHMARK_NAMES)}')
    machine = Machine.current()
    rows: list[Row] = []
    start = time.perf_counter()
    with _workdir() as work:
        for name in chosen:
            if progress is not None:
                progress(name)
            rows.extend(BENCHMARKS[name](smoke, work))
    return Report(machine, smoke, rows, time.perf_counter() - start)


def _number(value: float | None, unit: str = '') -> str:
    if value is None or not math.isfinite(value):
        return '-'
    text = f'{value:,.0f}' if abs(value) >= 1000 else f'{value:.3g}'
    return f'{text} {unit}'.rstrip()


def format_report(report: Report) -> str:
    """Format the table: one row per benchmark case, then each row's note."""
    m = report.machine
    mode = 'SMOKE mode (tiny inputs: figures not meaningful)' if report.smoke else 'full mode'
    lines = [f'relloc bench, {mode}: {m.cpu}, {m.cores} cores, Python {m.python}, numpy '
             f'{m.numpy}, {m.date}; {report.seconds:.1f} s']
    head = ('benchmark', 'case', 'measured', 'baseline', 'ratio', 'target', 'status')
    table = []
    for r in report.rows:
        status = ('skipped' if not math.isfinite(r.figure) else
                  '-' if r.met is None else 'met' if r.met else 'MISSED')
        base = _number(r.baseline, r.unit) + (f' ({r.baseline_label})'
                                              if r.baseline is not None else '')
        ratio = '-' if r.ratio is None else f'{r.ratio:.3g} {r.ratio_label}'
        table.append((r.benchmark, r.case, _number(r.figure, r.unit), base, ratio,
                      r.target or '-', status))
    lines += text_table(head, table, align='<').split('\n')
    lines.append('')
    lines += [f'{r.benchmark} / {r.case}: {r.note}' for r in report.rows if r.note]
    return '\n'.join(lines)
