"""Replay time-stamped inputs through the estimator the way the node does, and record it.

The node buffers each message as it arrives and, on each tick, calls
``RelativeEstimator.advance(now)`` and publishes ``estimate_at(now)``. :func:`replay_stepwise`
does the same over recorded or simulated inputs: at each sample time it hands over every input that
arrived (``arrival_ns``) up to then, in arrival order, advances, and records the estimate
predicted to the sample time. The bag evaluation samples at the node's tick times; the Monte
Carlo study at the ground-truth stamps. :func:`replay_fast` computes the same with the
inputs prepared over whole arrays and the filter run through them in one compiled loop
(core.kernels.replay_segments); :func:`replay` picks it when it applies.
"""
from __future__ import annotations

from collections import Counter
import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.estimator import RelativeEstimator, Robot, SightingStatus
from relloc_ros.eval import metrics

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
    """

    stamps_ns: IntArray
    estimate: FloatArray
    covariance: FloatArray
    truth: FloatArray
    gain_stamps_ns: IntArray
    gains: FloatArray
    nis: FloatArray
    rejected: int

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
    g_stamps: list[int] = []
    gains: list[FloatArray] = []
    nis: list[float] = []
    updates = rejected = 0
    reciprocal: Counter[SightingStatus] = Counter()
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
            k += 1
    return Trace(stamps[:k], xs[:k], ps[:k], rows[:k], np.array(g_stamps, dtype=np.int64),
                 np.array(gains).reshape(-1, 4, 3), np.array(nis), updates, rejected,
                 dict(est.counters), reciprocal[SightingStatus.ACCEPTED],
                 sum(v for s, v in reciprocal.items() if s is not SightingStatus.ACCEPTED))


def scored_trace(trace: Trace, truth_ns: IntArray, truth: FloatArray) -> RunTrace:
    """Pair a trace with the truth interpolated at its stamps (rows outside the truth dropped)."""
    ref = metrics.interpolate_truth(trace.stamps_ns, truth_ns, truth)
    ok = ~np.isnan(ref[:, 0])
    return RunTrace(trace.stamps_ns[ok], trace.estimate[ok], trace.covariance[ok], ref[ok],
                    trace.gain_stamps_ns, trace.gains, trace.nis, trace.rejected)


def _four_columns(values: FloatArray, n: int) -> FloatArray:
    """Pad (n, m <= 4) values with zero columns to (n, 4)."""
    v = np.asarray(values, dtype=np.float64).reshape(n, -1)
    out = np.zeros((n, 4))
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


def _periods(stamps_ns: IntArray) -> FloatArray:
    """Return the estimator's running odometry period after each of a robot's samples (s)."""
    from relloc_ros.core.estimator import DEFAULT_ODOM_PERIOD, PERIOD_SMOOTHING
    from scipy.signal import lfilter
    spacing = np.diff(stamps_ns, prepend=stamps_ns[:1]) * 1e-9
    positive = spacing > 0.0
    positive[0] = False
    out = np.full(stamps_ns.size, DEFAULT_ODOM_PERIOD)
    if np.any(positive):
        sp = spacing[positive]
        alpha = PERIOD_SMOOTHING
        # y_0 = sp_0, y_n = y_{n-1} + alpha (sp_n - y_{n-1})
        y = lfilter([alpha], [1.0, alpha - 1.0], sp, zi=[(1.0 - alpha) * sp[0]])[0]
        idx = np.maximum.accumulate(np.where(positive, np.arange(stamps_ns.size), -1))
        rank = np.cumsum(positive) - 1
        has = idx >= 0
        out[has] = y[rank[has]]
    return out


#: status of a gated sighting that restarted the filter (beside kernels.ACCEPTED ... NON_FINITE).
_REINITIALIZED = 5


def replay_fast(events: InputEvents, config: EstimatorConfig,
                sample_ns: IntArray) -> Trace | None:
    """Compute what :func:`replay_stepwise` does, with the loop over the inputs compiled.

    Applies when the inputs' stamps are in arrival order (or each input arrives by its stamp)
    and no sample interval overflows the estimator's queue; returns None otherwise (then use
    :func:`replay`). The inputs are prepared over whole arrays (the estimator's validation,
    calibration, held twists and their noise densities), then RelativeFilter.replay_segments
    runs the filter through them: predictions between sightings, each sighting's update with
    its gate, the steps that reach an odometry dropout cut there (core.dropout), all compiled
    (core.kernels.replay_segments); it hands back to this function only the restarts after a
    run of gated sightings. Each sample is predicted from the last processed input as
    estimate_at does (RelativeFilter.predict_rows).
    """
    from relloc_ros.core.estimator import initial_estimate, make_filter
    from relloc_ros.core import dropout, kernels, validation
    keep = events.kinds != RECIPROCAL if not config.use_reciprocal else \
        np.ones(events.count, dtype=bool)
    # The estimator's add_* refusals (core.validation), counted, and never buffered.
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
    # the inputs' arrays, copied (by the selection, or below) only where they change
    owned = not bool(np.all(keep))
    kept = events.select(keep) if owned else events
    arrival, kinds, robots, stamps = kept.arrival_ns, kept.kinds, kept.robots, kept.stamps_ns
    values, variances = kept.values, kept.variances
    own_values = owned
    n = int(stamps.size)
    if n == 0 or np.any(np.diff(arrival) < 0):
        return None
    # The estimator's odometry calibration (add_odometry): scale, and the delay that moves
    # each twist's stamp (skipped at their defaults: x * 1.0 is x).
    is_odo = kinds == ODOMETRY
    lin, ang = config.odometry_scale
    delay_ns = int(round(config.odometry_delay * 1e9))
    if (lin, ang) != (1.0, 1.0):
        scale = np.array([lin, lin, lin, ang])
        if not own_values:
            values, variances, own_values = values.copy(), variances.copy(), True
        values[is_odo] *= scale
        variances[is_odo] *= scale ** 2
    if delay_ns:
        stamps = stamps if owned else stamps.copy()
        stamps[is_odo] += delay_ns
    pa = np.searchsorted(arrival, sample_ns, side='right')
    if np.any(np.diff(stamps) < 0):
        if np.any(arrival > stamps):
            return None
        # Every input arrives by its stamp: the estimator processes them in stamp order (ties
        # in arrival order), each once the samples reach its stamp.
        by_stamp = np.argsort(stamps, kind='stable')
        kinds, robots, stamps = kinds[by_stamp], robots[by_stamp], stamps[by_stamp]
        values, variances, own_values = values[by_stamp], variances[by_stamp], True
        prefix = np.searchsorted(stamps, sample_ns, side='right')
    else:
        prefix = np.minimum(pa, np.searchsorted(stamps, sample_ns, side='right'))
    pending = pa - np.concatenate([[0], prefix[:-1]])
    if np.any(pending > config.queue_limit):
        return None
    m = int(prefix[-1]) if prefix.size else 0
    odo = kinds == ODOMETRY
    # Each robot's twist as held after each input (core.estimator._set_twist): held[r, k] is
    # the row of robot r's last odometry up to input k (-1 before its first); density holds
    # each odometry row's noise density, its variance (the fallback when it has none) times
    # the running period, plus the noise gain times |twist|.
    fallback = (np.array(config.local_twist_variance), np.array(config.target_twist_variance))
    gain = (np.array(config.local_twist_noise_gain), np.array(config.target_twist_noise_gain))
    held = np.empty((2, n), dtype=np.int64)
    density = np.zeros((n, 4))
    index = np.arange(n)
    for r in (0, 1):
        mine = odo & (robots == r)
        held[r] = np.maximum.accumulate(np.where(mine, index, -1))
        if np.any(mine):
            var = variances[mine]
            var[~np.any(var > 0.0, axis=1)] = fallback[r]  # NaN > 0 is False
            density[mine] = var * _periods(stamps[mine])[:, None] + gain[r] * np.abs(values[mine])
    sighting = ~odo
    dropout_variance = np.array(config.dropout_twist_variance)
    # range-bearing calibration (core.estimator._sighting): corrected values, own noise
    noise: FloatArray | None = None
    if (any(config.range_correction) or any(config.range_noise_model)) and np.any(sighting):
        calibrated = sighting & ((kinds == RECIPROCAL)
                                 | (events.model is MeasurementModel.RANGE_BEARING))
        noise = np.repeat(np.diag(config.measurement_noise)[None, :, :], n, axis=0)
        if np.any(calibrated):
            values = values if own_values else values.copy()
            values[calibrated, :3], noise[calibrated] = \
                config.range_bearing_sightings(values[calibrated, :3])
        if events.model is MeasurementModel.POSITION:
            noise[sighting & (kinds == SIGHTING)] = config.position_noise_matrix()

    def sighting_noise(j: int) -> FloatArray | None:
        return None if noise is None else noise[j]
    # where the filter starts: the first usable sighting (or input) processed
    seen = np.flatnonzero(sighting[:m])
    valid = np.all(np.isfinite(values[seen, :3]), axis=1)
    if config.init_from_first_sighting:
        can_start = valid & (kinds[seen] == SIGHTING)
        if events.model is MeasurementModel.RANGE_BEARING:
            can_start &= values[seen, 0] > 0.0
        first = int(seen[np.argmax(can_start)]) if np.any(can_start) else m
    else:
        first = min(int(np.argmax(odo[:m])) if np.any(odo[:m]) else m,
                    int(seen[np.argmax(valid)]) if np.any(valid) else m)
    started = first < m
    counters: Counter[str] = Counter(refused)
    reciprocal: Counter[SightingStatus] = Counter()
    updates = rejected = 0
    # what happens to sightings before the start
    for early, ok in zip(seen[seen < first].tolist(), valid[seen < first].tolist()):
        if kinds[early] == RECIPROCAL and ok:
            counters['reciprocal_before_start'] += 1
            reciprocal[SightingStatus.STALE] += 1
        else:
            counters['invalid_sighting'] += 1
            if kinds[early] == RECIPROCAL:
                reciprocal[SightingStatus.INVALID] += 1
            else:
                rejected += 1
    filt = make_filter(config)
    # A robot's dropout onset as seen after each input (core.dropout): its last odometry
    # stamp so far (the start stamp before its first) plus sensor_timeout.
    start_ns = int(stamps[min(first, n - 1)])
    timeout_ns = int(round(config.sensor_timeout * 1e9))

    def held_rows(rows: IntArray) -> tuple[FloatArray, FloatArray, IntArray]:
        """Return the held twists (K, 8), their densities (K, 8), the onsets (K, 2) at rows."""
        u, dens = np.zeros((rows.size, 8)), np.zeros((rows.size, 8))
        onset = np.empty((rows.size, 2), dtype=np.int64)
        for r in (0, 1):
            h = held[r, rows]
            has = h >= 0
            u[has, 4 * r:4 * r + 4] = values[h[has]]
            dens[has, 4 * r:4 * r + 4] = density[h[has]]
            onset[:, r] = np.where(has, stamps[np.maximum(h, 0)], start_ns) + timeout_ns
        return u, dens, onset

    # the samples: estimate_at(T) from the last processed input, so only those inputs'
    # states are kept (slot: where in states and covs)
    e = prefix - 1
    rows = np.flatnonzero((e >= first) & (e >= 0) & started)
    ei = e[rows]
    # the distinct rows, ascending (ei is, the samples being)
    kept_rows = ei[np.flatnonzero(np.diff(ei, prepend=-1))] if np.all(np.diff(ei) >= 0) \
        else np.unique(ei)
    slot = np.full(n, -1, dtype=np.int64)
    slot[kept_rows] = np.arange(kept_rows.size)
    states, covs = np.empty((kept_rows.size, 4)), np.empty((kept_rows.size, 4, 4))
    status = np.full(n, -1, dtype=np.int8)
    own = int(np.count_nonzero(kinds[first:m] == SIGHTING))
    gains, nis = np.empty((own, 4, 3)), np.empty(own)
    tally = np.zeros(2, dtype=np.int64)
    if started:
        if config.init_from_first_sighting:
            filt.reset(*initial_estimate(config, events.model, values[first, :3],
                                         noise=sighting_noise(first)))
            counters['initialized'] += 1
        span = (first, m, not config.init_from_first_sighting and bool(sighting[first]))
        while True:
            why, at = filt.replay_segments(
                stamps, kinds, values, density, held, (start_ns, timeout_ns, dropout_variance),
                (None, events.model, MeasurementModel.RECIPROCAL), SIGHTING, noise,
                config.reinit_after_gated, span, slot, states, covs, status, gains, nis,
                tally)
            if why == kernels.REPLAY_DONE:
                break
            # a run of gated sightings ended at input `at`: restart from it
            filt.reset(*initial_estimate(config, events.model, values[at, :3],
                                         float(filt.state[3]), sighting_noise(at)))
            status[at] = _REINITIALIZED
            span = (at, m, False)
    # the sightings' outcomes, counted as the estimator counts them
    outcome = status[first:m]
    for kind in (SIGHTING, RECIPROCAL):
        c = np.bincount(outcome[(kinds[first:m] == kind) & (outcome >= 0)],
                        minlength=_REINITIALIZED + 1).tolist()
        invalid = c[kernels.UNDEFINED] + c[kernels.SINGULAR] + c[kernels.NON_FINITE]
        for key, count in (('accepted_sighting', c[kernels.ACCEPTED]),
                           ('gated_sighting', c[kernels.GATED] + c[_REINITIALIZED]),
                           ('invalid_sighting', invalid), ('reinitialized', c[_REINITIALIZED])):
            if count:
                counters[key] += count
        if kind == SIGHTING:
            updates += c[kernels.ACCEPTED]
            rejected += c[kernels.GATED] + invalid
        else:
            for st, count in ((SightingStatus.ACCEPTED, c[kernels.ACCEPTED]),
                              (SightingStatus.GATED, c[kernels.GATED]),
                              (SightingStatus.INVALID, invalid)):
                if count:
                    reciprocal[st] += count
    accepted_rows = first + np.flatnonzero((kinds[first:m] == SIGHTING)
                                           & (outcome == kernels.ACCEPTED))
    g = int(tally[0])
    assert accepted_rows.size == g
    t_samples = sample_ns[rows]
    at_rows = slot[ei]
    x_out, p_out = states[at_rows], covs[at_rows]
    dt = np.asarray((t_samples - stamps[ei]) * 1e-9, dtype=np.float64)
    ahead = dt > 0.0
    stamp_out = np.where(ahead, t_samples, stamps[ei])
    if np.any(ahead):
        ea = ei[ahead]
        u_a, dens_a, on_a = held_rows(ea)
        b = t_samples[ahead]
        if not dropout.needs_cut(b, on_a):
            xa, pa_ = filt.predict_rows(x_out[ahead], p_out[ahead], dt[ahead], u_a, dens_a)
        else:
            # estimate_at's pieces, one pass per piece rank (at most 3 per row)
            pieces = dropout.substeps(stamps[ea], b, on_a, u_a, dropout_variance)
            rank = np.arange(pieces.owner.size) - np.searchsorted(pieces.owner, pieces.owner)
            xa, pa_ = x_out[ahead], p_out[ahead]
            for k in range(int(rank.max()) + 1):
                sel = rank == k
                owner = pieces.owner[sel]
                xa[owner], pa_[owner] = filt.predict_rows(xa[owner], pa_[owner], pieces.dt[sel],
                                                          pieces.u[sel], dens_a[owner],
                                                          pieces.dropout_density[sel])
        x_out[ahead] = xa
        p_out[ahead] = pa_
    cov_out = filt.local_covariances(x_out, p_out) if rows.size else np.zeros((0, 4, 4))
    return Trace(stamp_out.astype(np.int64), x_out, cov_out, rows,
                 stamps[accepted_rows].astype(np.int64), gains[:g], nis[:g], updates, rejected,
                 dict(counters), reciprocal[SightingStatus.ACCEPTED],
                 sum(v for s, v in reciprocal.items() if s is not SightingStatus.ACCEPTED))
