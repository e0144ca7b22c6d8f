"""Every Monte Carlo run of a study at once: the batch path of ``relloc mc`` (run_study).

The per-run path (montecarlo.run_filter) feeds each simulated run through RelativeEstimator: both
robots' odometry and the sightings, in stamp order, sampled at the truth stamps. The runs of a
study share their stamps (one schedule, one SimConfig) and, without odometry noise, their
twists; they differ in their starts and sightings. This module computes the same traces and
summary for all N runs together (filters.batch.BatchFilter), equal to the per-run path to rounding
(test/studies/test_studies_batch_mc.py checks 1e-9):

    (1) timeline: the prediction steps the estimator takes on one run (estimator.engine.run's
        step log: from the filter's start to the last sample, each with the twists held),
        grouped into segments that end at the updates; one for all runs (:func:`timeline`)
    (2) composites of every segment's steps, all segments at once, the filter's own noise
        included (BatchFilter.composites; zero-length padding steps change nothing)
    (3) for each update in turn, all runs: predict over the segment (one composite), update
        (batched); each segment's start (states, heading-frame covariances B) is handed on
    (4) the samples: run n at a sample k steps into segment s has the state ``D_l^-1 x_s D_i``
        and the covariance ``W (B_s + C_k) W^T`` (filters.batch). The summary evaluates every
        needed sample of all runs from the segment starts as the filter runs, a few
        segments at a time (the NEES as ``y^T (B + C)^-1 y``, no covariance formed), so that
        nothing of size runs x samples is kept: first writes to fresh memory are slow (here
        milliseconds per megabyte). The traces are computed when read (:class:`BatchTraces`):
        the chunk of runs is filtered again, keeping its segment starts, then evaluated.

It declines (:class:`BatchUnsupported`, the caller falls back to the per-run path) whatever it
does not reproduce: runs whose odometry differs, twist noise densities in the process noise
(mode odometry, or auto with twist variances), reciprocal sightings, gating with
reinit_after_gated, calibrated range-bearing sightings, a sighting_delay, inputs the estimator
refuses, odometry dropouts, an overflowing queue, samples between inputs, sightings where the
model is undefined. Gating alone is batched (a rejected run keeps its estimate).
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
import dataclasses
import math
from typing import overload, Protocol

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import (EstimatorConfig, FilterKind, MeasurementModel,
                                    ProcessNoiseMode)
from relloc_ros.core.errors import MeasurementError, RellocError
from relloc_ros.estimator import engine, validation
from relloc_ros.eval import metrics, replay
from relloc_ros.eval.replay import RunTrace
from relloc_ros.filters import kalman
from relloc_ros.filters.batch import (BatchFilter, BatchUpdate, Composite, quadratic_inverse4,
                                      start_frame_covariances, start_frame_sample_errors,
                                      start_frame_states)
from relloc_ros.sim import SimResult
from relloc_ros.studies.summary import (CONVERGED_HEADING_RAD, CONVERGED_POSITION_M,
                                        FilterSummary, FINAL_WINDOW_S, start_state)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
IndexArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


class BatchUnsupported(RellocError):
    """The batch path does not reproduce this study (the message says why): run it per run."""


# --- (1) the timeline all runs share -----------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Timeline:
    """The prediction steps, segments and samples shared by every run of a study.

    Segment s (0 .. M) runs from the filter's start (s = 0) or update s to update s + 1 (or the
    last sample). Column 0 of the step grid is a zero-length step, so that composite [s, k]
    is the state after k steps of segment s and [s, 0] the segment's start.

    Attributes:
        start_ns: the filter's start stamp (ns).
        start_sighting: index of the sighting the filter starts from, -1 unless
            init_from_first_sighting.
        updates: (M,) indices of the sightings fused, in order; update_ns: (M,) their stamps.
        dt: (M + 1, K + 1) step durations (s), zero-padded; u: (M + 1, K + 1, 8) their twists.
        sample_ns: (S,) sample stamps (the truth stamps from the start on).
        sample_index: (S,) their index into the truth stamps.
        sample_segment: (S,) the segment of each sample; sample_step: (S,) steps into it.
    """

    start_ns: int
    start_sighting: int
    updates: IndexArray
    update_ns: IntArray
    dt: FloatArray
    u: FloatArray
    sample_ns: IntArray
    sample_index: IndexArray
    sample_segment: IndexArray
    sample_step: IndexArray


def config_decline(config: EstimatorConfig) -> str | None:
    """Why the batch path cannot run this configuration at all, or None."""
    if config.filter is FilterKind.IEKF_SCHEDULED:
        return 'the scheduled observer (iekf_scheduled) switches per run: not batched'
    if config.use_reciprocal:
        return 'reciprocal sightings (use_reciprocal) are not batched'
    if config.heading_hypotheses > 1:
        return 'a heading bank (heading_hypotheses > 1) weighs its hypotheses per run: not batched'
    if config.gate_threshold > 0.0 and config.reinit_after_gated:
        return 'gating with reinit_after_gated (per-run restarts) is not batched'
    if config.process_noise_mode is ProcessNoiseMode.ODOMETRY:
        return 'process_noise_mode odometry (noise from the twists at each state) is not batched'
    if config.sighting_delay:
        return 'sighting_delay (sightings applied off their stamps) is not batched'
    return None


def timeline(sim: SimResult, config: EstimatorConfig) -> Timeline:
    """Take the shared timeline from the estimator's run over one run (every run's stamps).

    The engine runs the reference run as the fast replay does (eval.replay.run_logged: the
    estimator's own validation, calibration, start, odometry hold, dropout onsets and noise
    density), logging each step it takes; the timeline is those steps, grouped into segments
    at the sightings it updates with. What the batch cannot reproduce from them is declined.

    Raises:
        BatchUnsupported: the configuration or the inputs need the per-run path (module
            docstring).
    """
    reason = config_decline(config)
    if reason is not None:
        raise BatchUnsupported(reason)
    if any(config.range_correction) or any(config.range_noise_model):
        raise BatchUnsupported('calibrated range-bearing sightings (range_correction, '
                               'range_noise_model: a covariance per sighting) are not batched')
    sight_ns = np.asarray(sim.sighting_stamps_ns, dtype=np.int64)
    if np.any(np.diff(sight_ns) <= 0):
        raise BatchUnsupported('sightings must have distinct, ascending stamps')
    truth_ns = np.asarray(sim.truth_stamps_ns, dtype=np.int64)
    ran = replay.run_logged(replay.sim_inputs(sim, config.measurement_model), config, truth_ns)
    if ran is None:
        raise BatchUnsupported('the estimator would need its history or overflow its queue '
                               '(more inputs between two samples than queue_limit)')
    prep, m = ran.prepared, ran.processed
    if prep.extra_index.size:
        raise BatchUnsupported('samples taken while a late input waits (the estimator has '
                               'taken later ones without it) are not batched')
    if prep.refused:
        raise BatchUnsupported('the estimator refuses some inputs ('
                               + ', '.join(sorted(prep.refused)) + ')')
    done = ran.outcome[0, :m]
    allowed = (engine.OK, engine.ACCEPTED, engine.GATED, engine.INITIALIZED)
    odd = sorted(set(np.unique(done).tolist()) - set(allowed))
    if odd:
        names = sorted({c for code in odd for c in engine.OUTCOME_COUNTERS.get(code, ('?',))})
        raise BatchUnsupported(f'inputs the batch does not reproduce ({", ".join(names)})')
    start = int(ran.start_ns[0])
    if start == engine.NONE:
        raise BatchUnsupported('no sighting to start from')
    sighting = prep.kinds[:m] != engine.ODOMETRY_INPUT
    ordinal = np.cumsum(sighting) - 1  # each input's sighting number (sim's order)
    initialized = np.flatnonzero(done == engine.INITIALIZED)
    start_sighting = int(ordinal[initialized[0]]) if initialized.size else -1
    updated = sighting & ((done == engine.ACCEPTED) | (done == engine.GATED))
    updates = np.asarray(ordinal[updated], dtype=np.intp)
    update_ns = sight_ns[updates]
    # the steps the engine took: input i predicted from the time after input i - 1 to the
    # time after it, with what was held after input i - 1
    time, held, onset = ran.log_time[0, :m], ran.log_held[0, :m], ran.log_onset[0, :m]
    step = np.flatnonzero((time[:-1] != engine.NONE) & (time[1:] > time[:-1]))
    a, b = time[step], time[step + 1]
    if np.any((onset[step] != engine.NONE) & (onset[step] < b)):
        raise BatchUnsupported('an odometry dropout (a robot silent for sensor_timeout) '
                               'is not batched')
    u = held[step, :8]
    if config.process_noise_mode is not ProcessNoiseMode.FIXED and any(
            kalman.uses_odometry_noise(config.process_noise_mode, d)
            for d in np.unique(held[step, 8:], axis=0)):
        raise BatchUnsupported('process_noise_mode auto with twist noise densities is not '
                               'batched')
    tau = np.concatenate([[start], b])
    # the samples: after the inputs up to each, at the filter's time (not predicted past it)
    sampled = ran.out_stamp[0] != engine.NONE
    sample_index = np.flatnonzero(sampled)
    sample_ns = truth_ns[sample_index]
    at = prep.prefix[sample_index] - 1
    if np.any(time[at] != sample_ns):
        raise BatchUnsupported('a sample stamp between inputs (an estimate_at step) is not '
                               'batched')
    where = np.searchsorted(tau, sample_ns)
    # the segments: a step belongs to the segment of the updates at or before its start
    n_updates = update_ns.size
    seg = np.searchsorted(update_ns, a, side='right')
    seg_start = np.searchsorted(tau, np.concatenate([[start], update_ns]))
    rank = np.arange(a.size) - seg_start[seg]
    width = int(rank.max()) + 1 if rank.size else 0
    dt = np.zeros((n_updates + 1, width + 1))
    grid_u = np.zeros((n_updates + 1, width + 1, 8))
    dt[seg, rank + 1] = (b - a) * 1e-9
    grid_u[seg, rank + 1] = u
    sample_segment = np.searchsorted(update_ns, sample_ns, side='right')
    return Timeline(start, start_sighting, updates, update_ns, dt, grid_u, sample_ns,
                    np.asarray(sample_index, dtype=np.intp),
                    np.asarray(sample_segment, dtype=np.intp),
                    np.asarray(where - seg_start[sample_segment], dtype=np.intp))


# --- the runs, stacked --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class StudyRuns:
    """Simulated runs sharing their stamps and odometry, stacked sample-major.

    The run axis is the second, so that one stamp of every run is contiguous (the batch path
    reads the runs stamp by stamp).

    Attributes:
        reference: the first run (its stamps and odometry are every run's).
        position: (M, N, 3) the runs' position sightings (m).
        range_bearing: (M, N, 3) their range-bearing sightings.
        truth: (K, N, 4) their true states at the truth stamps.
    """

    reference: SimResult
    position: FloatArray
    range_bearing: FloatArray
    truth: FloatArray

    @property
    def count(self) -> int:
        """Return the number of runs N."""
        return int(self.truth.shape[1])

    def sightings(self, model: MeasurementModel) -> FloatArray:
        """(M, N, 3) the sightings of one model."""
        return self.position if model is MeasurementModel.POSITION else self.range_bearing

    @classmethod
    def stack(cls, sims: Sequence[SimResult]) -> StudyRuns:
        """Stack runs (see :class:`RunStack`)."""
        stack = RunStack(len(sims))
        for sim in sims:
            stack.add(sim)
        return stack.result()


class RunStack:
    """Collects simulated runs one at a time into a :class:`StudyRuns` (the sims may go)."""

    def __init__(self, runs: int) -> None:
        """Make room for ``runs`` runs (>= 1)."""
        if runs < 1:
            raise ValueError('runs must be >= 1')
        self._runs = runs
        self._added = 0
        self._reference: SimResult | None = None
        self._arrays: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self.differs: str | None = None

    def add(self, sim: SimResult) -> None:
        """Add the next run; ``differs`` says why when it does not share the first one's inputs."""
        if self._added >= self._runs:
            raise ValueError(f'all {self._runs} runs are already added')
        ref = self._reference
        if ref is None:
            self._reference = ref = sim
            n = self._runs
            self._arrays = (np.empty((sim.position.shape[0], n, 3)),
                            np.empty((sim.range_bearing.shape[0], n, 3)),
                            np.empty((sim.truth.shape[0], n, 4)))
        elif self.differs is None:
            self.differs = _differs(ref, sim)
        if self.differs is None:
            assert self._arrays is not None
            pos, rb, truth = self._arrays
            r = self._added
            pos[:, r], rb[:, r], truth[:, r] = sim.position, sim.range_bearing, sim.truth
        self._added += 1

    def result(self) -> StudyRuns:
        """Return the stacked runs.

        Raises:
            BatchUnsupported: the runs do not share their stamps and odometry.
            ValueError: fewer runs were added than announced.
        """
        if self.differs is not None:
            raise BatchUnsupported(self.differs)
        if self._added != self._runs or self._reference is None or self._arrays is None:
            raise ValueError(f'{self._added} of {self._runs} runs added')
        return StudyRuns(self._reference, *self._arrays)


def _differs(ref: SimResult, sim: SimResult) -> str | None:
    """Why sim's inputs are not ref's (stamps, odometry), or None."""
    same = (np.array_equal(ref.truth_stamps_ns, sim.truth_stamps_ns)
            and np.array_equal(ref.sighting_stamps_ns, sim.sighting_stamps_ns))
    for a, b in ((ref.local_odom, sim.local_odom), (ref.target_odom, sim.target_odom)):
        same = same and np.array_equal(a.stamps_ns, b.stamps_ns) \
            and np.array_equal(a.twist, b.twist) and np.array_equal(a.variance, b.variance)
    return None if same else 'the runs differ in their stamps or odometry (odometry noise)'


# --- (2), (3) the filter over all runs -----------------------------------------------------------

def initial_estimates(config: EstimatorConfig, model: MeasurementModel,
                      z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return each run's first estimate (engine.first_estimate) from its first sighting.

    Args:
        config: the filter's configuration.
        model: the sightings' model.
        z: (N, 3) each run's first sighting.

    Returns:
        (N, 4) states and (N, 4, 4) local-frame covariances.
    """
    fp, _ = engine.settings(config)
    code = engine.MODEL_CODES[model]
    noise = np.ascontiguousarray(engine.own_noise(fp, code))
    heading = config.initial_state[3]
    n = z.shape[0]
    x0, p0 = np.empty((n, 4)), np.empty((n, 4, 4))
    zs = np.ascontiguousarray(z, dtype=np.float64)
    for r in range(n):
        engine.first_estimate(fp, code, zs[r], noise, heading, x0[r], p0[r])
    return x0, p0


class _Visitor(Protocol):
    """What _Plan.run reports: each segment's start, then each update."""

    def start(self, s: int, x: FloatArray, b: FloatArray) -> None:
        """Segment s starts at states x (n, 4) with start-frame covariances b (n, 4, 4)."""

    def updated(self, s: int, res: BatchUpdate) -> None:
        """Update s (which ends segment s) did res."""


@dataclasses.dataclass(frozen=True, eq=False)
class _Plan:
    """One configuration over the stacked runs: the timeline, composites, sightings, starts."""

    config: EstimatorConfig
    runs: StudyRuns
    timeline: Timeline
    composite: Composite
    sightings: FloatArray
    x0: FloatArray
    p0: FloatArray

    @classmethod
    def make(cls, runs: StudyRuns, config: EstimatorConfig,
             starts: FloatArray | None) -> _Plan:
        tl = timeline(runs.reference, config)
        model = config.measurement_model
        z_all = runs.sightings(model)
        n = runs.count
        stamps = runs.reference.sighting_stamps_ns
        for lo in range(0, stamps.size, CHUNK):  # (in chunks: large temporaries map slowly)
            block = z_all[lo:lo + CHUNK]
            codes = validation.sighting_rejections(np.repeat(stamps[lo:lo + CHUNK], n),
                                                   block.reshape(-1, 3), model, config)
            if np.any(codes):
                raise BatchUnsupported('the estimator refuses some sightings '
                                       f'({validation.SIGHTING_REASONS[int(codes.max())]})')
        if config.init_from_first_sighting:
            x0, p0 = initial_estimates(config, model, z_all[tl.start_sighting])
        else:
            if starts is None or np.shape(starts) != (n, 4):
                raise ValueError(f'starts must be ({n}, 4) without init_from_first_sighting')
            x0 = np.asarray(starts, dtype=np.float64)
            p0 = np.broadcast_to(np.diag(config.initial_covariance), (n, 4, 4))
        # (2) every segment's composites at once (they depend on the filter, not on the run)
        comp = BatchFilter(config, x0[:1], p0[:1]).composites(tl.dt, tl.u)
        return cls(config, runs, tl, comp, z_all, x0, p0)

    def run(self, rows: IndexArray | slice, visitor: _Visitor) -> bool:
        """(3) Filter the runs ``rows``: predict over each segment, update, report to visitor.

        Returns:
            Whether the runs shared one covariance (filters.batch) to the end.
        """
        tl, model = self.timeline, self.config.measurement_model
        filt = BatchFilter(self.config, self.x0[rows], self.p0[rows])
        ends = self.composite[:, tl.dt.shape[1] - 1]
        phis = filt.transitions(ends)
        zs = self.sightings[tl.updates][:, rows]
        try:
            for s in range(tl.updates.size):
                visitor.start(s, filt.state, filt.start_frame_covariance())
                filt.predict(ends[s], phis[s])
                visitor.updated(s, filt.update(model, zs[s]))
        except MeasurementError as err:
            raise BatchUnsupported(f'a sighting the per-run estimator would refuse: {err}') \
                from err
        visitor.start(tl.updates.size, filt.state, filt.start_frame_covariance())
        return filt.shared


#: Runs per chunk where runs are taken a chunk at a time (traces, input checks).
CHUNK = 64


def study_starts(runs: StudyRuns, config: EstimatorConfig, init: str,
                 seed: int) -> FloatArray | None:
    """(N, 4) each run's initial estimate as run_study draws it, None for init 'sighting'.

    Run r's start comes from ``np.random.default_rng([seed, r, 1])`` (summary.start_state):
    one seeded generator per run, so this is a loop over the runs, of a few microseconds each.
    """
    if init == 'sighting':
        return None
    out = np.empty((runs.count, 4))
    for r in range(runs.count):
        x0 = start_state(config, runs.truth[0, r], init, np.random.default_rng([seed, r, 1]))
        assert x0 is not None
        out[r] = x0
    return out


def run_batch(runs: StudyRuns, config: EstimatorConfig, starts: FloatArray | None,
              label: str, duration_s: float, start_ns: int = 0) -> BatchResult:
    """Run one filter configuration over every run at once (module docstring).

    Args:
        runs: the stacked runs.
        config: the filter's configuration (each run's, but for its initial_state).
        starts: (N, 4) each run's initial state; unused (may be None) with
            init_from_first_sighting.
        label, duration_s, start_ns: as summary.summarize.

    Returns:
        The summary (computed as the filter runs) and the traces (computed when read).

    Raises:
        BatchUnsupported: the study needs the per-run path (module docstring).
    """
    plan = _Plan.make(runs, config, starts)
    acc = _Summary(plan, duration_s, start_ns)
    shared = plan.run(slice(None), acc)
    return BatchResult(acc.result(label), BatchTraces(plan), shared)


@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult:
    """One filter configuration over N runs.

    Attributes:
        summary: summary.summarize of the runs' traces.
        traces: the traces (each chunk of runs filtered again when first read).
        shared_covariance: whether all runs shared one covariance (filters.batch).
    """

    summary: FilterSummary
    traces: BatchTraces
    shared_covariance: bool


# --- (4) the samples: the summary as the filter runs, the traces when read -----------------------

class _Summary:
    """Accumulates summary.summarize's sums over the samples, all runs, as the filter runs.

    Segment starts are buffered BLOCK at a time; each full buffer's samples are evaluated
    together (filters.batch: the states, and the NEES as ``y^T (B + C)^-1 y``).
    """

    BLOCK = 2

    def __init__(self, plan: _Plan, duration_s: float, start_ns: int) -> None:
        self._plan = plan
        tl = plan.timeline
        t = tl.sample_ns
        n = plan.x0.shape[0]
        self._half = t >= start_ns + int(duration_s * 0.5e9)
        self._window = t >= t[-1] - int(FINAL_WINDOW_S * 1e9)
        needed = np.flatnonzero(self._half | self._window)
        # the first segment with a needed sample, and the first such sample
        self._first_row = int(needed[0]) if needed.size else t.size
        self._first_seg = int(tl.sample_segment[needed[0]]) if needed.size else tl.dt.shape[0]
        self._truth0 = int(tl.sample_index[0]) if tl.sample_index.size else 0
        self.sum_p = self.sum_h = self.sum_nees = 0.0
        self.count = 0
        self.win_p, self.win_h = np.zeros(n), np.zeros(n)
        self.final = np.full(n, math.nan)
        self.rejected = np.zeros(n, dtype=np.int64)
        # component axes first (each entry a contiguous row over the runs)
        self._buf_x = np.empty((self.BLOCK, 4, n))
        self._buf_cs = np.empty((self.BLOCK, 2, n))  # cos, sin of the start heading
        self._buf_b = np.empty((self.BLOCK, 4, 4, 0))  # its last axis: N, or 1 when shared
        self._buf_from = -1
        self._buffered = 0
        # the gains: only the final window's are needed, as a running max and min per run;
        # with a gate, a run's window ends at its own last accepted update: all are kept
        upd = tl.update_ns
        self._gated = plan.config.gate_threshold > 0.0
        self._window_from = (int(np.searchsorted(upd, upd[-1] - FINAL_WINDOW_S * 1e9))
                             if upd.size and not self._gated else 0)
        self._high = np.full((n, 4, 3), -np.inf)
        self._low = np.full((n, 4, 3), np.inf)
        self._gains: list[FloatArray] = []
        self._accepted: list[BoolArray] = []

    def start(self, s: int, x: FloatArray, b: FloatArray) -> None:
        if s < self._first_seg:
            return
        if self._buffered == 0:
            self._buf_from = s
            if self._buf_b.shape[3] != b.shape[0]:
                self._buf_b = np.empty((self.BLOCK, 4, 4, b.shape[0]))
        k = self._buffered
        self._buf_x[k] = x.T
        self._buf_cs[k, 0], self._buf_cs[k, 1] = np.cos(x[:, 3]), np.sin(x[:, 3])
        self._buf_b[k] = np.moveaxis(b, 0, 2)
        self._buffered += 1
        if self._buffered == self.BLOCK or s == self._plan.timeline.dt.shape[0] - 1:
            self._flush()

    def _flush(self) -> None:
        """Evaluate the needed samples of the buffered segments."""
        plan, tl = self._plan, self._plan.timeline
        s0, g = self._buf_from, self._buffered
        self._buffered = 0
        lo, hi = (int(v) for v in np.searchsorted(tl.sample_segment, [s0, s0 + g]))
        lo = max(lo, self._first_row)
        if lo >= hi:
            return
        seg, step = tl.sample_segment[lo:hi], tl.sample_step[lo:hi]
        slot = seg - s0
        comp = plan.composite[seg, step]
        # the local-frame errors e and y = W^-1 e (filters.batch), component-first
        e, y = start_frame_sample_errors(self._buf_x[slot], self._buf_cs[slot], comp,
                                         plan.runs.truth[self._truth0 + lo:self._truth0 + hi])
        sq_p = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        sq_h = e[3] * e[3]
        h, w = self._half[lo:hi], self._window[lo:hi]
        n = sq_p.shape[1]
        self.sum_p += float(np.sum(sq_p[h]))
        self.sum_h += float(np.sum(sq_h[h]))
        self.count += int(np.count_nonzero(h)) * n
        self.win_p += np.sum(sq_p[w], axis=0)
        self.win_h += np.sum(sq_h[w], axis=0)
        # NEES of the local-frame error: y^T (B + C)^-1 y (filters.batch)
        final = hi == tl.sample_ns.size
        sel = h.copy()
        sel[-1] |= final
        if np.any(sel):
            at = slot[sel]
            noise = comp.noise[sel]
            a = np.empty((4, 4, at.size, self._buf_b.shape[3]))
            for i in range(4):
                for j in range(i + 1):
                    a[i, j] = self._buf_b[at, i, j] + noise[:, i, j, None]
            nees = quadratic_inverse4(a, y[:, sel])
            self.sum_nees += float(np.sum(nees[h[sel]]))
            if final:
                self.final = nees[-1]

    def updated(self, s: int, res: BatchUpdate) -> None:
        self.rejected += ~res.accepted
        if self._gated:
            self._gains.append(res.gain)
            self._accepted.append(res.accepted)
        elif s >= self._window_from:
            np.maximum(self._high, res.gain, out=self._high)
            np.minimum(self._low, res.gain, out=self._low)

    def result(self, label: str) -> FilterSummary:
        """Return the summary (summary.summarize's figures)."""
        n = self.win_p.size
        in_window = int(np.count_nonzero(self._window))
        converged = int(np.count_nonzero(
            (np.sqrt(self.win_p / in_window) < CONVERGED_POSITION_M)
            & (np.sqrt(self.win_h / in_window) < CONVERGED_HEADING_RAD)))
        q95 = metrics.chi2_quantile(0.95, 4)
        spread = self._gain_spread()
        count = self.count
        return FilterSummary(
            label=label, runs=n,
            position_rmse_m=float(math.sqrt(self.sum_p / count)) if count else math.nan,
            heading_rmse_deg=(float(math.degrees(math.sqrt(self.sum_h / count))) if count
                              else math.nan),
            nees_mean=self.sum_nees / count if count else math.nan,
            nees_band_95=metrics.chi2_bounds(4, n, 0.95),
            runs_in_95=int(np.count_nonzero(self.final <= q95)) / n,
            gain_spread=float(np.median(spread)) if spread.size else math.nan,
            converged=converged,
            rejected=int(np.sum(self.rejected)))

    def _gain_spread(self) -> FloatArray:
        """metrics.gain_spread of each run with at least 2 accepted updates (the others left out).

        Raises:
            ConfigError: as metrics.gain_spread, for a run with fewer than 2 in the window.
        """
        stamps = self._plan.timeline.update_ns
        if not self._gated:
            if stamps.size < 2:
                return np.zeros(0)
            if stamps.size - self._window_from < 2:
                metrics.gain_spread(stamps, np.zeros((stamps.size, 1)), FINAL_WINDOW_S)
            return np.asarray(np.max(self._high - self._low, axis=(1, 2)), dtype=np.float64)
        if not self._gains:
            return np.zeros(0)
        # gated: each run's window ends at its own last accepted update
        acc = np.array(self._accepted)
        runs = np.flatnonzero(np.count_nonzero(acc, axis=0) >= 2)
        if runs.size == 0:
            return np.zeros(0)
        acc = acc[:, runs]
        last = np.max(np.where(acc, stamps[:, None], np.iinfo(np.int64).min), axis=0)
        inside = acc & ((last[None, :] - stamps[:, None]) <= FINAL_WINDOW_S * 1e9)
        short = np.flatnonzero(np.count_nonzero(inside, axis=0) < 2)
        if short.size:
            ok = acc[:, short[0]]
            metrics.gain_spread(stamps[ok], np.zeros((int(ok.sum()), 1)), FINAL_WINDOW_S)
        rows = np.flatnonzero(np.any(inside, axis=1))
        g = np.array([self._gains[i][runs] for i in rows])
        mask = inside[rows][:, :, None, None]
        high = np.max(np.where(mask, g, -np.inf), axis=0)
        low = np.min(np.where(mask, g, np.inf), axis=0)
        return np.asarray(np.max(high - low, axis=(1, 2)), dtype=np.float64)


class _Recorder:
    """Keeps every segment's start and every update of a few runs (for their traces)."""

    def __init__(self, plan: _Plan, n: int) -> None:
        m = plan.timeline.updates.size
        self.states = np.empty((m + 1, n, 4))
        self.frames = np.empty((m + 1, n, 4, 4))
        self.gains = np.empty((m, n, 4, 3))
        self.nis = np.empty((m, n))
        self.accepted = np.empty((m, n), dtype=bool)

    def start(self, s: int, x: FloatArray, b: FloatArray) -> None:
        self.states[s], self.frames[s] = x, b

    def updated(self, s: int, res: BatchUpdate) -> None:
        self.gains[s], self.nis[s], self.accepted[s] = res.gain, res.nis, res.accepted


def _run_axis(c: Composite) -> Composite:
    """Insert a run axis after the leading (sample) axis, for broadcasting against runs."""
    return Composite(c.d_l[:, None], c.psi_l[:, None], c.d_i[:, None], c.psi_i[:, None],
                     c.noise[:, None])


class BatchTraces(Sequence[RunTrace]):
    """The runs' traces, as montecarlo.run_filter gives them, computed when read.

    Reading run r filters its chunk of CHUNK runs again, keeping every segment's start
    (state, start-frame covariance B), then evaluates each sample k steps into segment s as
    ``D_l^-1 x_s D_i`` and ``W (B_s + C_k) W^T`` (filters.batch). The last chunk is cached.
    """

    def __init__(self, plan: _Plan) -> None:
        """Traces of a plan's runs."""
        self._plan = plan
        self._chunk = -1
        self._traces: list[RunTrace] = []

    def __len__(self) -> int:
        """Return the number of runs."""
        return int(self._plan.x0.shape[0])

    @overload
    def __getitem__(self, index: int) -> RunTrace: ...

    @overload
    def __getitem__(self, index: slice) -> list[RunTrace]: ...

    def __getitem__(self, index: int | slice) -> RunTrace | list[RunTrace]:
        """Return one run's trace, or a list of them for a slice."""
        if isinstance(index, slice):
            return [self[r] for r in range(*index.indices(len(self)))]
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f'run {index} of {n}')
        r = index % n
        if r // CHUNK != self._chunk:
            self._traces = self._compute(r // CHUNK)
            self._chunk = r // CHUNK
        return self._traces[r % CHUNK]

    def __iter__(self) -> Iterator[RunTrace]:
        """Iterate over the runs' traces."""
        for r in range(len(self)):
            yield self[r]

    def _compute(self, chunk: int) -> list[RunTrace]:
        plan, tl = self._plan, self._plan.timeline
        rows = slice(chunk * CHUNK, min((chunk + 1) * CHUNK, len(self)))
        n = rows.stop - rows.start
        rec = _Recorder(plan, n)
        plan.run(rows, rec)
        seg = tl.sample_segment
        comp = _run_axis(plan.composite[seg, tl.sample_step])
        x0, b = rec.states[seg], rec.frames[seg]
        states = np.swapaxes(start_frame_states(x0, comp), 0, 1)
        covs = np.swapaxes(start_frame_covariances(x0[..., 3], b, comp), 0, 1)
        first = int(tl.sample_index[0])
        truth = np.swapaxes(plan.runs.truth[first:first + tl.sample_index.size, rows], 0, 1)
        out = []
        for j in range(n):
            ok = rec.accepted[:, j]
            out.append(RunTrace(tl.sample_ns, np.ascontiguousarray(states[j]),
                                np.ascontiguousarray(covs[j]), np.ascontiguousarray(truth[j]),
                                tl.update_ns[ok],
                                rec.gains[ok, j], rec.nis[ok, j],
                                int(np.count_nonzero(~ok))))
        return out
