"""Replay time-stamped inputs through the estimator the way the node does, and record it.

The node buffers each message as it arrives and, on each tick, calls
``RelativeEstimator.advance(now)`` and publishes ``estimate_at(now)``. :func:`replay_stepwise`
does the same over recorded or simulated inputs: at each sample time it hands over every input that
arrived (``arrival_ns``) up to then, in arrival order, advances, and records the estimate
predicted to the sample time. The bag evaluation samples at the node's tick times; the Monte
Carlo study at the ground-truth stamps. :func:`replay_fast` computes the same with the
inputs validated and calibrated over whole arrays and run through the estimator's own rules in
one compiled loop (estimator.engine.run); :func:`replay` picks it when it applies, and
:func:`replay_many` runs several configurations side by side, one bank of filters.
"""
from __future__ import annotations

from collections import Counter
import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.estimator.timeline import RelativeEstimator, Robot, SightingStatus
from relloc_ros.eval import metrics
from relloc_ros.sim import OdomSeries, SimResult

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ODOMETRY, SIGHTING, RECIPROCAL = 0, 1, 2


@dataclasses.dataclass(frozen=True, eq=False)
class InputEvents:
    """Inputs of one run, in arrival order.

    Attributes:
        arrival_ns: (N,) when each input arrived (a bag's log time; a simulation's stamp).
        kinds: (N,) ODOMETRY, SIGHTING (of the local sensor) or RECIPROCAL (the target's
            range-bearing sighting of the local robot).
        robots: (N,) the Robot of an odometry input, -1 for sightings.
        stamps_ns: (N,) header stamps (measurement time).
        values: (N, 4) twist [vx, vy, vz, wz], or a sighting's 3 values then 0.
        variances: (N, 4) twist variances, NaN where the input carries none.
        model: the sensor of the sightings.
    """

    arrival_ns: IntArray
    kinds: npt.NDArray[np.int8]
    robots: npt.NDArray[np.int8]
    stamps_ns: IntArray
    values: FloatArray
    variances: FloatArray
    model: MeasurementModel

    @property
    def count(self) -> int:
        """Return the number of inputs."""
        return int(self.arrival_ns.size)

    def select(self, keep: npt.NDArray[np.bool_]) -> InputEvents:
        """Return the inputs where keep (N,) is true, in the same order."""
        return InputEvents(self.arrival_ns[keep], self.kinds[keep], self.robots[keep],
                           self.stamps_ns[keep], self.values[keep], self.variances[keep],
                           self.model)


@dataclasses.dataclass(frozen=True, eq=False)
class Trace:
    """What a replay recorded.

    Attributes:
        stamps_ns: (S,) sample times at which an estimate existed.
        estimate: (S, 4) estimates, local frame.
        covariance: (S, 4, 4) local-frame covariances.
        sample_index: (S,) index of each row in the requested sample times.
        gain_stamps_ns: (G,) stamps of the accepted updates.
        gains: (G, 4, 3) their gains, in the filter's error coordinates.
        nis: (G,) their normalized innovation squared.
        updates: accepted updates of the local sensor.
        rejected: local sightings not applied (gated, stale, invalid).
        counters: the estimator's counters at the end.
        reciprocal_updates: accepted reciprocal updates.
        reciprocal_rejected: reciprocal sightings not applied.
        mode: (S,) 1 where the filter ran on its table's gains (iekf_scheduled), else 0.
        nis_stamps_ns: (M,) stamps of every sighting whose innovation was computed (accepted
            or gated, local and reciprocal), in processing order: the self-check's input
            (estimator.consistency).
        all_nis: (M,) their NIS.
        all_score: (M, 2) their score and information of the scale of H P H^T
            (timeline.SightingOutcome.scale_score; NaN for a sighting taken on the table's
            gains).
    """

    stamps_ns: IntArray
    estimate: FloatArray
    covariance: FloatArray
    sample_index: npt.NDArray[np.intp]
    gain_stamps_ns: IntArray
    gains: FloatArray
    nis: FloatArray
    updates: int
    rejected: int
    counters: dict[str, int]
    reciprocal_updates: int = 0
    reciprocal_rejected: int = 0
    mode: npt.NDArray[np.int8] | None = None
    nis_stamps_ns: IntArray | None = None
    all_nis: FloatArray | None = None
    all_score: FloatArray | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class RunTrace:
    """One filter over one run, with the true state at each sample (for scoring and plots).

    Attributes:
        stamps_ns: (N,) sample stamps (the ground-truth stamps once the filter has started).
        estimate: (N, 4) estimates, local frame.
        covariance: (N, 4, 4) local-frame covariances.
        truth: (N, 4) true relative poses.
        gain_stamps_ns: (G,) stamps of the accepted updates.
        gains: (G, 4, 3) gains in the filter's own error coordinates.
        nis: (G,) normalized innovation squared of the accepted updates.
        rejected: number of sightings not applied (gated, stale, invalid).
        mode: (N,) for the scheduled observer, 1 where it ran on its table's gains; else None.
    """

    stamps_ns: IntArray
    estimate: FloatArray
    covariance: FloatArray
    truth: FloatArray
    gain_stamps_ns: IntArray
    gains: FloatArray
    nis: FloatArray
    rejected: int
    mode: npt.NDArray[np.int8] | None = None

    @property
    def errors(self) -> FloatArray:
        """(N, 4) true minus estimate, heading wrapped."""
        return metrics.state_errors(self.truth, self.estimate)

    @property
    def nees(self) -> FloatArray:
        """(N,) NEES of the full state (dof 4)."""
        return metrics.nees(self.errors, self.covariance)


def replay(events: InputEvents, config: EstimatorConfig, sample_ns: IntArray,
           fast: bool = True) -> Trace:
    """Record the estimator's estimate at each sample time (see the module docstring).

    Uses :func:`replay_fast` where it applies (``fast``), else :func:`replay_stepwise`; both
    give the same result (a test checks 1e-9).
    """
    if fast:
        trace = replay_fast(events, config, sample_ns)
        if trace is not None:
            return trace
    return replay_stepwise(events, config, sample_ns)


def replay_stepwise(events: InputEvents, config: EstimatorConfig, sample_ns: IntArray) -> Trace:
    """Feed the inputs one by one to a new RelativeEstimator, exactly as the node does.

    Args:
        events: the inputs, in arrival order.
        config: the estimator's configuration (its measurement_model must match the inputs').
        sample_ns: (S,) ascending sample times (ns).
    """
    est = RelativeEstimator(config)
    n_samples = int(sample_ns.size)
    stamps = np.empty(n_samples, dtype=np.int64)
    xs = np.empty((n_samples, 4))
    ps = np.empty((n_samples, 4, 4))
    rows = np.empty(n_samples, dtype=np.intp)
    mode = np.zeros(n_samples, dtype=np.int8)
    g_stamps: list[int] = []
    gains: list[FloatArray] = []
    nis: list[float] = []
    updates = rejected = 0
    reciprocal: Counter[SightingStatus] = Counter()
    nis_stamps: list[int] = []
    all_nis: list[float] = []
    all_score: list[tuple[float, float]] = []
    k = i = 0
    n = events.count
    arrival, kinds, robots = events.arrival_ns, events.kinds, events.robots
    stamps_ns, values, variances = events.stamps_ns, events.values, events.variances
    model = events.model
    for j, now in enumerate(sample_ns.tolist()):
        while i < n and arrival[i] <= now:
            if kinds[i] == ODOMETRY:
                var = variances[i]
                est.add_odometry(Robot(int(robots[i])), int(stamps_ns[i]), values[i],
                                 None if math.isnan(var[0]) else var)
            elif kinds[i] == SIGHTING:
                est.add_sighting(int(stamps_ns[i]), values[i, :3], model)
            elif config.use_reciprocal:
                est.add_sighting(int(stamps_ns[i]), values[i, :3], MeasurementModel.RECIPROCAL)
            i += 1
        for out in est.advance(now):
            if out.result is not None and math.isfinite(out.result.nis):
                nis_stamps.append(out.stamp_ns)
                all_nis.append(out.result.nis)
                all_score.append((out.scale_score, out.scale_information))
            if out.model is MeasurementModel.RECIPROCAL:
                reciprocal[out.status] += 1
                continue
            if out.status is SightingStatus.ACCEPTED and out.result is not None:
                updates += 1
                g_stamps.append(out.stamp_ns)
                gains.append(out.result.gain)
                nis.append(out.result.nis)
            elif out.status is not SightingStatus.INITIALIZED:
                rejected += 1
        e = est.estimate_at(now)
        if e is not None:
            stamps[k] = e.stamp_ns
            xs[k] = e.state
            ps[k] = e.covariance
            rows[k] = j
            mode[k] = est.scheduled
            k += 1
    return Trace(stamps[:k], xs[:k], ps[:k], rows[:k], np.array(g_stamps, dtype=np.int64),
                 np.array(gains).reshape(-1, 4, 3), np.array(nis), updates, rejected,
                 dict(est.counters),
                 # a reciprocal sighting that started the filter (start_from_reciprocal) is used
                 reciprocal[SightingStatus.ACCEPTED] + reciprocal[SightingStatus.INITIALIZED],
                 sum(v for s, v in reciprocal.items()
                     if s not in (SightingStatus.ACCEPTED, SightingStatus.INITIALIZED)),
                 mode[:k], np.array(nis_stamps, dtype=np.int64), np.array(all_nis),
                 np.array(all_score, dtype=np.float64).reshape(-1, 2))


def scored_trace(trace: Trace, truth_ns: IntArray, truth: FloatArray) -> RunTrace:
    """Pair a trace with the truth interpolated at its stamps (rows outside the truth dropped)."""
    ref = metrics.interpolate_truth(trace.stamps_ns, truth_ns, truth)
    ok = ~np.isnan(ref[:, 0])
    return RunTrace(trace.stamps_ns[ok], trace.estimate[ok], trace.covariance[ok], ref[ok],
                    trace.gain_stamps_ns, trace.gains, trace.nis, trace.rejected)


def _four_columns(values: FloatArray, n: int) -> FloatArray:
    """Pad (n, m <= 4) values with zero columns to (n, 4) (n = 0: an empty stream)."""
    out = np.zeros((n, 4))
    if n == 0:
        return out
    v = np.asarray(values, dtype=np.float64).reshape(n, -1)
    out[:, :v.shape[1]] = v
    return out


def merge_inputs(parts: list[tuple[IntArray, int, int, IntArray, FloatArray, FloatArray]],
                 model: MeasurementModel,
                 sequence: list[IntArray] | None = None) -> InputEvents:
    """Merge input streams into one InputEvents in arrival order (stable for ties).

    Args:
        parts: per stream (arrival_ns (n,), kind, robot, stamps_ns (n,), values (n, 4 or 3),
            variances (n, 4), NaN where unknown).
        model: the sensor of the sightings.
        sequence: per stream, each input's position in the recording (a bag's message order);
            when given the result follows it instead of sorting by arrival.
    """
    arrival = np.concatenate([p[0] for p in parts]).astype(np.int64)
    kinds = np.concatenate([np.full(p[0].size, p[1], dtype=np.int8) for p in parts])
    robots = np.concatenate([np.full(p[0].size, p[2], dtype=np.int8) for p in parts])
    stamps = np.concatenate([p[3] for p in parts]).astype(np.int64)
    values = np.concatenate([_four_columns(p[4], p[0].size) for p in parts])
    variances = np.concatenate([np.asarray(p[5], dtype=np.float64).reshape(-1, 4)
                                for p in parts])
    if sequence is None:
        order = np.argsort(arrival, kind='stable')
    else:
        position = np.concatenate(sequence).astype(np.int64, copy=False)
        order = np.full(position.size, -1, dtype=np.int64)
        if position.size and 0 <= position.min() and position.max() < position.size:
            order[position] = np.arange(position.size)  # positions 0..N-1: invert them
        if np.any(order < 0):  # not each position once: sort (stable for ties)
            order = np.argsort(position, kind='stable')
    return InputEvents(arrival[order], kinds[order], robots[order], stamps[order],
                       values[order], variances[order], model)


def sim_inputs(sim: SimResult, model: MeasurementModel) -> InputEvents:
    """Return a simulated run's inputs: both robots' odometry and the sightings of one model.

    Each input arrives at its stamp.
    """
    lo, to = sim.local_odom, sim.target_odom
    nan4 = np.full((1, 4), np.nan)

    def variances(odom: OdomSeries) -> FloatArray:
        known = np.any(odom.variance > 0.0)
        return np.repeat(odom.variance.reshape(1, 4) if known else nan4, odom.stamps_ns.size, 0)

    z = sim.position if model is MeasurementModel.POSITION else sim.range_bearing
    m = sim.sighting_stamps_ns.size
    return merge_inputs([
        (lo.stamps_ns, ODOMETRY, int(Robot.LOCAL), lo.stamps_ns, lo.twist, variances(lo)),
        (to.stamps_ns, ODOMETRY, int(Robot.TARGET), to.stamps_ns, to.twist, variances(to)),
        (sim.sighting_stamps_ns, SIGHTING, -1, sim.sighting_stamps_ns, z,
         np.repeat(nan4, m, 0)),
    ], model)


#: The fields of a configuration that decide how the inputs are prepared for the engine
#: (validation, calibration, which sightings count) and whether the fast path applies;
#: configurations equal in them run side by side in one bank (:func:`replay_many`).
PREPARATION_FIELDS = ('measurement_model', 'use_reciprocal', 'max_speed', 'max_yaw_rate',
                      'max_range', 'odometry_scale', 'odometry_delay', 'sighting_delay',
                      'range_correction', 'range_noise_model', 'queue_limit')


def _preparation_key(config: EstimatorConfig) -> tuple[object, ...]:
    key = tuple(getattr(config, name) for name in PREPARATION_FIELDS)
    calibrated = any(config.range_correction) or any(config.range_noise_model)
    # calibrated sightings carry their own covariances, built from measurement_noise
    return key + ((config.measurement_noise,) if calibrated else ())


@dataclasses.dataclass(frozen=True, eq=False)
class _Prepared:
    """Inputs ready for engine.run, in processing order, and what was refused on the way.

    extra_from, extra_to, extra_index: the inputs a sample is taken with beyond its prefix
    (:func:`_late_inputs`); replayed: how often the estimator goes back into its history.
    """

    stamps: IntArray
    kinds: IntArray
    robots: npt.NDArray[np.int8]
    own: npt.NDArray[np.bool_]
    values: FloatArray
    variances: FloatArray
    has_variance: npt.NDArray[np.bool_]
    noise: FloatArray
    noise_of: IntArray
    prefix: IntArray
    refused: Counter[str]
    extra_from: IntArray
    extra_to: IntArray
    extra_index: IntArray
    replayed: int


def _prepare(events: InputEvents, config: EstimatorConfig,
             sample_ns: IntArray) -> _Prepared | None:
    """Validate, calibrate and order the inputs as the estimator takes them.

    Returns None where the engine cannot follow the estimator's history (:func:`_late_inputs`)
    or its queue would overflow.
    """
    from relloc_ros.estimator import engine, validation
    keep = events.kinds != RECIPROCAL if not config.use_reciprocal else \
        np.ones(events.count, dtype=bool)
    # The estimator's add_* refusals (estimator.validation), counted, and never buffered.
    refused: Counter[str] = Counter()
    is_odo = events.kinds == ODOMETRY
    codes = np.zeros(events.count, dtype=np.int8)
    codes[is_odo] = validation.odometry_rejections(
        events.stamps_ns[is_odo], events.values[is_odo], events.variances[is_odo], config)
    sights = ~is_odo & keep
    models: list[MeasurementModel] | MeasurementModel = events.model
    if np.any(events.kinds[sights] == RECIPROCAL):
        models = [MeasurementModel.RECIPROCAL if k == RECIPROCAL else events.model
                  for k in events.kinds[sights]]
    codes[sights] = validation.sighting_rejections(
        events.stamps_ns[sights], events.values[sights, :3], models, config)
    for rows, reasons in ((keep & is_odo, validation.ODOMETRY_REASONS),
                          (sights, validation.SIGHTING_REASONS)):
        for code, count in enumerate(np.bincount(codes[rows], minlength=len(reasons))):
            if code and count:
                refused[reasons[code]] += int(count)
    keep &= codes == 0
    kept = events.select(keep)  # (copies: calibrated below in place)
    arrival, kinds, robots, stamps = kept.arrival_ns, kept.kinds, kept.robots, kept.stamps_ns
    values, variances = kept.values, kept.variances
    n = int(stamps.size)
    if n == 0 or np.any(np.diff(arrival) < 0):
        return None
    is_odo = kinds == ODOMETRY
    has_variance = is_odo & ~np.all(np.isnan(variances), axis=1)
    # the estimator's odometry calibration (engine.calibrated_odometry), row by row
    lin, ang = config.odometry_scale
    delay_ns = int(round(config.odometry_delay * 1e9))
    if (lin, ang) != (1.0, 1.0) or delay_ns:
        engine.calibrate_rows(stamps, values, variances, np.flatnonzero(is_odo), lin, ang,
                              delay_ns)
    # and its sighting calibration (timeline.TimeLine._checked_sighting): applied when taken
    sighting_delay_ns = int(round(config.sighting_delay * 1e9))
    if sighting_delay_ns:
        stamps[~is_odo] -= sighting_delay_ns
    pa = np.searchsorted(arrival, sample_ns, side='right')
    extra_from = extra_to = np.zeros(sample_ns.size, dtype=np.int64)
    extra_index = np.zeros(0, dtype=np.int64)
    replayed = 0
    if np.any(np.diff(stamps) < 0):
        # The estimator processes the inputs in stamp order (ties in arrival order), each once
        # it has arrived and the samples reach its stamp.
        order = np.argsort(stamps, kind='stable')
        kinds, robots, stamps = kinds[order], robots[order], stamps[order]
        values, variances, has_variance = values[order], variances[order], has_variance[order]
        is_odo = is_odo[order]
        late = _late_inputs(arrival[order], stamps, sample_ns, is_odo, config)
        if late is None:
            return None
        prefix, extra_from, extra_to, extra_index, replayed = late
    else:
        prefix = np.minimum(pa, np.searchsorted(stamps, sample_ns, side='right'))
    pending = pa - np.concatenate([[0], prefix[:-1]])
    if np.any(pending > config.queue_limit):
        return None
    # the sightings' covariances: the config's per model (-1: the engine's own), or each
    # calibrated range-bearing sighting's own (EstimatorConfig.range_bearing_sightings)
    noise_of = np.full(n, -1, dtype=np.int64)
    noise = np.zeros((1, 3, 3))
    polar = (kinds == RECIPROCAL) | ((kinds == SIGHTING)
                                     & (events.model is not MeasurementModel.POSITION))
    if (any(config.range_correction) or any(config.range_noise_model)) and np.any(polar):
        rows = np.flatnonzero(polar)
        values[rows, :3], noise = config.range_bearing_sightings(values[rows, :3])
        noise_of[rows] = np.arange(rows.size)
    engine_kind = np.full(n, engine.ODOMETRY_INPUT, dtype=np.int64)
    engine_kind[kinds == SIGHTING] = engine.MODEL_CODES[events.model]
    engine_kind[kinds == RECIPROCAL] = engine.MODEL_CODES[MeasurementModel.RECIPROCAL]
    return _Prepared(np.ascontiguousarray(stamps, dtype=np.int64), engine_kind,
                     np.ascontiguousarray(np.maximum(robots, 0), dtype=np.int8),
                     kinds == SIGHTING, np.ascontiguousarray(values[None], dtype=np.float64),
                     np.ascontiguousarray(np.nan_to_num(variances)[None], dtype=np.float64),
                     has_variance, np.ascontiguousarray(noise, dtype=np.float64), noise_of,
                     np.ascontiguousarray(prefix, dtype=np.int64), refused,
                     np.ascontiguousarray(extra_from, dtype=np.int64),
                     np.ascontiguousarray(extra_to, dtype=np.int64),
                     np.ascontiguousarray(extra_index, dtype=np.int64), replayed)


def _late_inputs(arrival: IntArray, stamps: IntArray, sample_ns: IntArray,
                 is_odo: npt.NDArray[np.bool_], config: EstimatorConfig
                 ) -> tuple[IntArray, IntArray, IntArray, IntArray, int] | None:
    """Which inputs the estimator has processed at each sample, inputs in stamp order.

    At sample t the estimator has processed, in stamp order, every input that has arrived and
    is stamped at or before t (its history applies a late one at its stamp: timeline, 3.3).
    That is a prefix of the inputs unless one arrives after its stamp (a sighting applied
    ``sighting_delay`` before the stamp it arrives at): until it arrives, the inputs stamped
    after it are processed without it. The engine then takes the sample from a copy of the
    state after the prefix, with those inputs (the extras) applied to the copy.

    Args:
        arrival, stamps: (N,) the inputs' arrival and stamps (processing stamps), in stamp
            order.
        sample_ns: (S,) the samples.
        is_odo: (N,) which inputs are odometry.
        config: gives ``history_length``.

    Returns:
        (prefix (S,), extra_from (S,), extra_to (S,), extra_index (E,), replays): sample j's
        extras are extra_index[extra_from[j]:extra_to[j]]; replays, the times the estimator
        goes back into its history. None where the engine cannot follow the estimator: an
        input later than its history reaches, or extras that are sightings (the estimator
        would report their first outcome, not the one replayed).
    """
    ready = np.maximum(arrival, stamps)
    prefix = np.searchsorted(np.maximum.accumulate(ready), sample_ns, side='right')
    empty = np.zeros(sample_ns.size, dtype=np.int64)
    late = arrival > stamps
    if not np.any(late):
        return prefix, empty, empty, np.zeros(0, dtype=np.int64), 0
    history_ns = int(config.history_length * 1e9)
    if history_ns <= 0 or np.any(arrival[late] - stamps[late] >= history_ns):
        return None
    total = np.searchsorted(np.sort(ready), sample_ns, side='right')
    extra_from, extra_to = empty.copy(), empty.copy()
    index: list[IntArray] = []
    count = 0
    for j in np.flatnonzero(total > prefix).tolist():
        stop = int(np.searchsorted(stamps, sample_ns[j], side='right'))
        rows = prefix[j] + np.flatnonzero(ready[prefix[j]:stop] <= sample_ns[j])
        if not np.all(is_odo[rows]):
            return None
        extra_from[j], extra_to[j] = count, count + rows.size
        count += rows.size
        index.append(rows)
    # A replay at each sample where an input comes in stamped before the latest one taken.
    tick = np.searchsorted(sample_ns, ready, side='left')
    taken = tick < sample_ns.size
    latest = np.full(sample_ns.size, np.iinfo(np.int64).min)
    earliest = np.full(sample_ns.size, np.iinfo(np.int64).max)
    np.maximum.at(latest, tick[taken], stamps[taken])
    np.minimum.at(earliest, tick[taken], stamps[taken])
    before = np.concatenate([[np.iinfo(np.int64).min], np.maximum.accumulate(latest)[:-1]])
    replays = int(np.count_nonzero(earliest < before))
    return (prefix, extra_from, extra_to,
            np.concatenate(index) if index else np.zeros(0, dtype=np.int64), replays)


def replay_fast(events: InputEvents, config: EstimatorConfig,
                sample_ns: IntArray) -> Trace | None:
    """Compute what :func:`replay_stepwise` does, with the loop over the inputs compiled.

    Applies when the inputs' stamps are in arrival order, or each input arrives by its stamp or
    within the history after it (:func:`_late_inputs`), and no sample interval overflows the
    estimator's queue; returns None otherwise (then use :func:`replay`). The inputs are
    validated and calibrated over whole arrays (the estimator's own rules, estimator.validation
    and estimator.engine), then the engine runs them (estimator.engine.run_with_extras: the
    same steps the estimator takes one input at a time).
    """
    traces = replay_many(events, [config], sample_ns, fast_only=True)
    return traces[0]


def replay_many(events: InputEvents, configs: list[EstimatorConfig], sample_ns: IntArray,
                fast_only: bool = False) -> list[Trace | None]:
    """Replay several configurations over the same inputs, side by side where they can be.

    Configurations that prepare the inputs alike (PREPARATION_FIELDS) run in one bank of the
    engine, one filter each; a configuration the fast path does not apply to runs step by
    step (:func:`replay_stepwise`), or gives None with ``fast_only``.
    """
    out: list[Trace | None] = [None] * len(configs)
    groups: dict[tuple[object, ...], list[int]] = {}
    for k, cfg in enumerate(configs):
        groups.setdefault(_preparation_key(cfg), []).append(k)
    for members in groups.values():
        prep = _prepare(events, configs[members[0]], sample_ns)
        if prep is None:
            for k in members:
                out[k] = None if fast_only else replay_stepwise(events, configs[k], sample_ns)
            continue
        ran = _run_bank(prep, [configs[k] for k in members], sample_ns, logged=False)
        for row, k in enumerate(members):
            out[k] = _trace(prep, ran.processed, ran.out_stamp[row], ran.out_x[row],
                            ran.out_p[row], ran.outcome[row], ran.out_nis[row],
                            ran.out_gain[row], ran.out_mode[row], ran.out_score[row])
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class EngineRun:
    """What engine.run wrote for a bank of F filters over prepared inputs (engine.run's args).

    Attributes:
        prepared: the inputs, in processing order.
        processed: how many of them were processed (those before the last sample).
        start_ns: (F,) each filter's start stamp, engine.NONE where it has not started.
        out_stamp, out_x, out_p: the estimates at the samples; outcome, out_nis, out_gain:
            per input; log_time, log_held, log_onset: the steps taken (empty unless logged);
            out_mode: 1 where a filter ran on its table's gains at a sample (iekf_scheduled);
            out_score: per input, the score and information of the scale of H P H^T.
    """

    prepared: _Prepared
    processed: int
    start_ns: IntArray
    out_stamp: IntArray
    out_x: FloatArray
    out_p: FloatArray
    outcome: npt.NDArray[np.int8]
    out_nis: FloatArray
    out_gain: FloatArray
    log_time: IntArray
    log_held: FloatArray
    log_onset: IntArray
    out_mode: npt.NDArray[np.int8]
    out_score: FloatArray


def _run_bank(prep: _Prepared, configs: list[EstimatorConfig], sample_ns: IntArray,
              logged: bool) -> EngineRun:
    """Run prepared inputs through one bank of the engine, a filter per config."""
    from relloc_ros.estimator import engine
    bank = engine.Bank.of(configs)
    f, n, s = bank.size, prep.stamps.size, sample_ns.size
    out_stamp = np.empty((f, s), dtype=np.int64)
    out_x, out_p = np.empty((f, s, 4)), np.empty((f, s, 4, 4))
    outcome = np.empty((f, n), dtype=np.int8)
    out_nis, out_gain = np.empty((f, n)), np.empty((f, n, 4, 3))
    nl = n if logged else 0
    log_time, log_onset = np.empty((f, nl), dtype=np.int64), np.empty((f, nl), dtype=np.int64)
    log_held = np.empty((f, nl, 16))
    out_mode = np.empty((f, s), dtype=np.int8)
    out_score = np.empty((f, n, 2))
    engine.run_with_extras(bank.fp, bank.ip, bank.fs, bank.is_, prep.stamps, prep.kinds,
                           prep.robots, prep.own, prep.values, prep.variances,
                           prep.has_variance, prep.noise, prep.noise_of, prep.prefix,
                           prep.extra_from, prep.extra_to, prep.extra_index,
                           np.require(sample_ns, np.int64, ['C_CONTIGUOUS', 'WRITEABLE']),
                           out_stamp, out_x, out_p, outcome, out_nis, out_gain, log_time,
                           log_held, log_onset, out_mode, out_score)
    start = np.where(bank.is_[:, engine.STARTED] != 0, bank.is_[:, engine.START], engine.NONE)
    return EngineRun(prep, int(prep.prefix[-1]) if prep.prefix.size else 0, start, out_stamp,
                     out_x, out_p, outcome, out_nis, out_gain, log_time, log_held, log_onset,
                     out_mode, out_score)


def run_logged(events: InputEvents, config: EstimatorConfig,
               sample_ns: IntArray) -> EngineRun | None:
    """Run one configuration through the engine as :func:`replay_fast` does, logging its steps.

    What the estimator did, step by step (engine.run's log): the batch Monte Carlo path
    (studies.batch_mc) takes its time line from this. None where :func:`replay_fast` does not
    apply.
    """
    prep = _prepare(events, config, sample_ns)
    return None if prep is None else _run_bank(prep, [config], sample_ns, logged=True)


def _trace(prep: _Prepared, m: int, out_stamp: IntArray, out_x: FloatArray, out_p: FloatArray,
           outcome: npt.NDArray[np.int8], nis: FloatArray, gains: FloatArray,
           mode: npt.NDArray[np.int8], score: FloatArray) -> Trace:
    """Turn one filter's engine outputs into the Trace replay_stepwise records."""
    from relloc_ros.estimator import engine
    rows = np.flatnonzero(out_stamp != engine.NONE)
    done = outcome[:m]
    counters: Counter[str] = Counter(prep.refused)
    if prep.replayed:
        counters['replayed'] += prep.replayed
    # the odometry the estimator took at the last sample beyond the processed ones (their
    # outcome from the copy the sample was taken from)
    last = (prep.extra_index[prep.extra_from[-1]:prep.extra_to[-1]] if prep.extra_from.size
            else prep.extra_index[:0])
    taken = np.concatenate([done, outcome[last]])
    for code, count in enumerate(np.bincount(taken, minlength=len(engine.OUTCOME_COUNTERS) + 2)
                                 .tolist()):
        for reason in engine.OUTCOME_COUNTERS.get(code, ()):
            if count:
                counters[reason] += count
    own = prep.own[:m]
    reciprocal = (prep.kinds[:m] == engine.MODEL_CODES[MeasurementModel.RECIPROCAL])
    updated = np.isin(done, engine.UPDATED)
    accepted = np.flatnonzero(own & updated)
    started = (done == engine.INITIALIZED) | (done == engine.REINITIALIZED)
    rejected = int(np.count_nonzero(own & ~updated & ~started))
    # a reciprocal sighting that started the filter (start_from_reciprocal) is used
    recip_used = updated | (done == engine.INITIALIZED)
    recip_ok = int(np.count_nonzero(reciprocal & recip_used))
    recip_not = int(np.count_nonzero(reciprocal & ~recip_used))
    computed = np.flatnonzero(np.isfinite(nis[:m]))
    return Trace(out_stamp[rows], out_x[rows], out_p[rows], rows.astype(np.intp),
                 prep.stamps[accepted], gains[accepted], nis[accepted], int(accepted.size),
                 rejected, dict(counters), recip_ok, recip_not, mode[rows],
                 prep.stamps[computed], nis[computed], score[computed])
