"""The time-ordered estimator: odometry and sightings at their stamps, through one filter.

This is the code path of every consumer: the ROS node calls :meth:`RelativeEstimator.advance`
once per timer tick, the offline tools call it as they walk a bag or a simulation.

Time line
    Each robot's odometry sample stamped t_k holds its twist over [t_k, next sample): the
    filter predicts over every interval between consecutive events (odometry samples of
    either robot, sightings) with the twists held at that moment, so no sample is skipped and
    no twist is held beyond its successor. A sighting is applied at its own stamp: predict to
    it, then update. Events are processed in stamp order and the filter's time is the stamp of
    the last one; :meth:`RelativeEstimator.estimate_at` predicts a copy to any later time (the
    node's tick) without moving the filter, so a sighting that arrives after a tick but is
    stamped before it is still applied in order. An event stamped before the filter's time is
    late. Within ``history_length`` of the filter's time it is applied where it belongs: the
    estimator goes back to its state just before the first input stamped after it and
    processes everything again in stamp order (counted once as ``replayed``; the replayed
    inputs are neither counted nor reported twice). Older than that, a late twist takes effect
    from the filter's time, after the inputs already taken at that time (``late_odometry``;
    a later replay keeps it there), and a late sighting is dropped (``stale_sighting``).

Odometry noise
    A twist sample's variance (from the message, else the config's ``*_twist_variance``) is
    turned into a density ``Q_u = variance * period`` with the robot's mean odometry period
    (a running mean of its stamp spacing), so that the noise of one sample held over its period
    integrates to ``G var G^T period^2`` whatever the sub-steps; ``*_twist_noise_gain`` adds
    ``gain * |twist|`` to the density, noise that grows with the distance travelled and the
    angle turned (wheel slip, a wrong wheel base) rather than with time.

Calibration
    ``odometry_scale`` multiplies each twist (its variance by the square) and a twist stamped s
    holds from ``s + odometry_delay``; ``range_correction`` and ``range_noise_model`` calibrate
    range-bearing sightings (EstimatorConfig.range_bearing_sightings), local and reciprocal.

Dropout
    From ``sensor_timeout`` after a robot's last odometry sample (or after the start, before its
    first one) its twist is unknown: predicted as zero with a variance that grows with the
    square of the time (core.dropout, ``dropout_twist_variance``), until its next sample.

Start
    With ``init_from_first_sighting`` the filter starts at the first sighting: position from
    it (covariance R, or J R J^T for range-bearing), heading ``initial_state[3]`` with
    variance ``init_heading_variance``. Otherwise it starts at ``initial_state`` at the stamp of
    the first event. With ``reinit_after_gated`` = N, N consecutive gated sightings (the
    estimate confidently disagrees with the sensor: it is lost) restart it from the last of
    them, keeping the heading estimate with the unknown-heading variance.
"""
from __future__ import annotations

import bisect
from collections import Counter
import copy
import dataclasses
from enum import IntEnum
import heapq
from typing import cast

import numpy as np
import numpy.typing as npt

from relloc_ros.core import dropout, models, validation
from relloc_ros.core.config import EstimatorConfig, FilterKind, MeasurementModel
from relloc_ros.core.ekf import EKF
from relloc_ros.core.errors import MeasurementError
from relloc_ros.core.iekf import IEKF
from relloc_ros.core.kalman import RelativeFilter, UpdateResult

FloatArray = npt.NDArray[np.float64]

#: Odometry period (s) assumed for a robot until two of its samples have been seen.
DEFAULT_ODOM_PERIOD = 0.02
#: Weight of the newest spacing in the running mean of a robot's odometry period.
PERIOD_SMOOTHING = 0.05


class Robot(IntEnum):
    """Whose odometry a sample is."""

    LOCAL = 0
    TARGET = 1


class SightingStatus(IntEnum):
    """What became of a sighting."""

    ACCEPTED = 0
    INITIALIZED = 1
    GATED = 2
    STALE = 3
    INVALID = 4


@dataclasses.dataclass(frozen=True)
class SightingOutcome:
    """The fate of one sighting; ``result`` is None unless an update was computed."""

    stamp_ns: int
    status: SightingStatus
    result: UpdateResult | None
    model: MeasurementModel = MeasurementModel.RANGE_BEARING


@dataclasses.dataclass(frozen=True)
class Estimate:
    """The estimate at a time: state (4,) and covariance (4, 4), both in the local frame."""

    stamp_ns: int
    state: FloatArray
    covariance: FloatArray


def make_filter(config: EstimatorConfig) -> RelativeFilter:
    """Build the filter the config names ('iekf' or 'ekf')."""
    return IEKF(config) if config.filter is FilterKind.IEKF else EKF(config)


def initial_estimate(config: EstimatorConfig, model: MeasurementModel, z: FloatArray,
                     heading: float | None = None,
                     noise: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Return the start (x0 (4,), P0 (4, 4), local frame) from a first sighting z.

    Position from the sighting (covariance R, or J R J^T for range-bearing; noise, when given,
    replaces the config's R), heading ``heading`` (default ``initial_state[3]``) with variance
    ``init_heading_variance``, uncorrelated.
    """
    if model is MeasurementModel.POSITION:
        p, r = z, config.position_noise_matrix() if noise is None else noise
    else:
        p, r = models.converted_position(
            z, config.range_bearing_noise_matrix() if noise is None else noise)
    theta = config.initial_state[models.ITHETA] if heading is None else heading
    x0 = np.array([p[0], p[1], p[2], theta])
    p0 = np.zeros((4, 4))
    p0[:3, :3] = r
    p0[models.ITHETA, models.ITHETA] = config.init_heading_variance
    return x0, p0


_ODOM = 0
_SIGHTING = 1


@dataclasses.dataclass
class _Checkpoint:
    """The estimator's state just before processing one input, and the input."""

    stamp: int
    seq: int
    kind: int
    payload: object
    kalman: RelativeFilter
    time_ns: int | None
    u: FloatArray
    var: FloatArray
    density: FloatArray
    period: list[float]
    seen_period: list[bool]
    last_odom_ns: list[int | None]
    start_ns: int | None
    started: bool
    gated_run: int


def _history_key(c: _Checkpoint) -> tuple[int, int]:
    return c.stamp, c.seq


#: (robot, twist, variances or None, stamp): the stamp the sample holds from, which differs
#: from its queue stamp once it has been queued again at the filter's time (too late to
#: replay, see RelativeEstimator.advance).
_OdomPayload = tuple[Robot, FloatArray, FloatArray | None, int]
_SightingPayload = tuple[MeasurementModel, FloatArray]


class RelativeEstimator:
    """One filter fed by time-stamped odometry of both robots and sightings (module docs)."""

    def __init__(self, config: EstimatorConfig) -> None:
        """Create the estimator; it waits for data (see the module docstring)."""
        self._config = config
        self._filter = make_filter(config)
        self._fallback_variance = (np.array(config.local_twist_variance),
                                   np.array(config.target_twist_variance))
        self._noise_gain = (np.array(config.local_twist_noise_gain),
                            np.array(config.target_twist_noise_gain))
        self._dropout_variance = np.array(config.dropout_twist_variance)
        self._calibrated = any(config.range_correction) or any(config.range_noise_model)
        lin, ang = config.odometry_scale
        self._odometry_scale = np.array([lin, lin, lin, ang])
        self._scaled = (lin, ang) != (1.0, 1.0)
        self._odometry_delay_ns = int(round(config.odometry_delay * 1e9))
        self._timeout_ns = int(round(config.sensor_timeout * 1e9))
        self.counters: Counter[str] = Counter()
        self.reset()

    def reset(self) -> None:
        """Forget everything: filter, held twists, buffered events, the time (not counters)."""
        self._filter = make_filter(self._config)
        self._started = False
        self._time_ns: int | None = None
        self._u = np.zeros(8)
        self._var = np.zeros(8)
        self._density = np.zeros(8)
        self._has_var = [False, False]
        self._period = [DEFAULT_ODOM_PERIOD, DEFAULT_ODOM_PERIOD]
        self._seen_period = [False, False]
        self._last_odom_ns: list[int | None] = [None, None]
        self._start_ns: int | None = None
        self._events: list[tuple[int, int, int, object]] = []
        self._seq = 0
        self._gated_run = 0
        self._history: list[_Checkpoint] = []
        self._inversions = 0  # neighbours of the history out of (stamp, seq) order
        self._replay_seqs: set[int] = set()
        self._replaying = False

    @property
    def config(self) -> EstimatorConfig:
        """Return the configuration."""
        return self._config

    @property
    def kalman(self) -> RelativeFilter:
        """Give the filter: read its gain and covariances; do not drive it directly."""
        return self._filter

    @property
    def started(self) -> bool:
        """Whether the filter has been initialized (an estimate exists)."""
        return self._started

    @property
    def time_ns(self) -> int | None:
        """Stamp of the current estimate, None before the start."""
        return self._time_ns

    @property
    def pending(self) -> int:
        """Return the number of buffered events not yet processed."""
        return len(self._events)

    def estimate(self) -> Estimate | None:
        """Return the estimate at the filter's time, None before the start."""
        if not self._started or self._time_ns is None:
            return None
        return Estimate(self._time_ns, self._filter.state, self._filter.covariance)

    def estimate_at(self, t_ns: int) -> Estimate | None:
        """Return the estimate predicted to t_ns with the held twists; the filter stays put.

        A t_ns before the filter's time returns the estimate at the filter's time.
        """
        if not self._started or self._time_ns is None:
            return None
        if t_ns <= self._time_ns:
            return self.estimate()
        f = copy.copy(self._filter)
        self._predict(f, self._time_ns, t_ns)
        return Estimate(t_ns, f.state, f.covariance)

    def dropout_onsets_ns(self) -> tuple[int | None, int | None]:
        """Return when each robot's twist is (or will be) unknown (core.dropout), in ns.

        None for a robot before the start when it has sent no odometry.
        """
        out: list[int | None] = []
        for last in self._last_odom_ns:
            ref = last if last is not None else self._start_ns
            out.append(None if ref is None else ref + self._timeout_ns)
        return out[0], out[1]

    def _predict(self, f: RelativeFilter, t0_ns: int, t1_ns: int) -> None:
        """Predict f from t0 to t1 with the held twists, cut where a dropout starts."""
        onsets = self.dropout_onsets_ns()
        if all(o is None or o >= t1_ns for o in onsets):  # dropout.needs_cut, one step
            f.predict((t1_ns - t0_ns) * 1e-9, self._u, self._density)
            return
        big = np.iinfo(np.int64).max
        onset = np.array([[big if o is None else o for o in onsets]], dtype=np.int64)
        a, b = np.array([t0_ns], dtype=np.int64), np.array([t1_ns], dtype=np.int64)
        pieces = dropout.substeps(a, b, onset, self._u[None, :], self._dropout_variance)
        for dt, u, dd in zip(pieces.dt, pieces.u, pieces.dropout_density):
            f.predict(float(dt), u, self._density, dd)

    def set_state(self, x: FloatArray, covariance_local: FloatArray) -> None:
        """Restart the filter at x (4,) with a local-frame covariance, at the filter's time.

        The history is cleared, so a late input cannot rewind to before this reset.
        """
        self._filter.reset(np.asarray(x, dtype=np.float64),
                           np.asarray(covariance_local, dtype=np.float64))
        self._history.clear()
        self._inversions = 0
        self._gated_run = 0
        self.counters['set_state'] += 1

    def add_odometry(self, robot: Robot, stamp_ns: int, twist: FloatArray,
                     variance: FloatArray | None = None) -> str | None:
        """Buffer one odometry sample, unless core.validation refuses it.

        Args:
            robot: whose twist it is.
            stamp_ns: stamp (ns) from which the twist holds.
            twist: (4,) [vx, vy, vz, wz] in the robot's body frame (m/s, rad/s).
            variance: (4,) variances of the twist, or None (the config's fallback is used).

        Returns:
            None when buffered, else the reason it was refused (also counted).
        """
        tw = np.array(twist, dtype=np.float64)  # copies: the buffered input is ours
        var = None if variance is None else np.array(variance, dtype=np.float64)
        if tw.size != 4 or (var is not None and var.size != 4):
            self.counters['odometry_non_finite'] += 1
            return 'odometry_non_finite'
        tw = tw.reshape(4)
        var = None if var is None else var.reshape(4)
        code = validation.odometry_rejection(stamp_ns, tw.tolist(),
                                             None if var is None else var.tolist(), self._config)
        if code:
            reason = validation.ODOMETRY_REASONS[code]
            self.counters[reason] += 1
            return reason
        # calibration: scale, and the delay by which the odometry leads the motion
        if self._scaled:
            tw = tw * self._odometry_scale
            var = None if var is None else var * self._odometry_scale ** 2
        stamp = int(stamp_ns) + self._odometry_delay_ns
        self._push(stamp, _ODOM, (robot, tw, var, stamp))
        return None

    def add_sighting(self, stamp_ns: int, z: FloatArray,
                     model: MeasurementModel | None = None) -> str | None:
        """Buffer one sighting (position (m), or range, azimuth, elevation (m, rad)).

        Returns:
            None when buffered, else the reason core.validation refused it (also counted).
        """
        model = model or self._config.measurement_model
        values = np.asarray(z, dtype=np.float64)
        if values.size != 3:
            self.counters['sighting_non_finite'] += 1
            return 'sighting_non_finite'
        values = values.reshape(3)
        code = validation.sighting_rejection(stamp_ns, values.tolist(), model, self._config)
        if code:
            reason = validation.SIGHTING_REASONS[code]
            self.counters[reason] += 1
            return reason
        self._push(stamp_ns, _SIGHTING, (model, values))
        return None

    def advance(self, t_ns: int) -> list[SightingOutcome]:
        """Process every buffered event stamped at or before t_ns, in stamp order.

        Returns:
            The outcome of each sighting processed, in stamp order.
        """
        outcomes: list[SightingOutcome] = []
        events = self._events
        while events and events[0][0] <= t_ns:
            stamp, seq, kind, payload = heapq.heappop(events)
            late = self._time_ns is not None and stamp < self._time_ns
            if late and self._rewind(stamp, seq):
                heapq.heappush(events, (stamp, seq, kind, payload))
                continue
            if late and kind == _ODOM:
                # Too old to replay: its twist holds from the filter's time. It goes back into
                # the queue at that time, after every input taken so far (a new sequence
                # number), so the history stays in (stamp, seq) order.
                assert self._time_ns is not None
                renumbered = self._seq
                self._seq += 1
                if seq in self._replay_seqs:
                    self._replay_seqs.discard(seq)
                    self._replay_seqs.add(renumbered)
                heapq.heappush(events, (self._time_ns, renumbered, kind, payload))
                continue
            self._replaying = seq in self._replay_seqs
            self._replay_seqs.discard(seq)
            # A late sighting is refused (stale) without changing any state: nothing to keep.
            if self._history_ns and not late:
                self._remember(self._checkpoint(stamp, seq, kind, payload))
            if kind == _ODOM:
                robot, twist, variance, holds_from = cast(_OdomPayload, payload)
                self._predict_to(stamp)
                self._set_twist(robot, holds_from, twist, variance)
            else:
                model, z = cast(_SightingPayload, payload)
                outcome = self._sighting(stamp, model, z)
                if not self._replaying:
                    outcomes.append(outcome)
        self._replaying = False
        self._prune_history()
        return outcomes

    # --- history: late inputs are applied at their stamp and the later ones replayed ---

    @property
    def _history_ns(self) -> int:
        return int(self._config.history_length * 1e9)

    def _checkpoint(self, stamp: int, seq: int, kind: int, payload: object) -> _Checkpoint:
        """Everything processing an input may change, taken before it, with the input."""
        return _Checkpoint(stamp, seq, kind, payload, copy.copy(self._filter), self._time_ns,
                           self._u.copy(), self._var.copy(), self._density.copy(),
                           list(self._period), list(self._seen_period),
                           list(self._last_odom_ns), self._start_ns, self._started,
                           self._gated_run)

    def _remember(self, c: _Checkpoint) -> None:
        hist = self._history
        if hist and _history_key(c) < _history_key(hist[-1]):
            self._inversions += 1
        hist.append(c)

    def _inversions_in(self, lo: int, hi: int) -> int:
        """Count the neighbours (j - 1, j), lo <= j < hi, of the history out of order."""
        if not self._inversions:
            return 0
        hist = self._history
        return sum(1 for j in range(max(lo, 1), min(hi, len(hist)))
                   if _history_key(hist[j]) < _history_key(hist[j - 1]))

    def _rewind(self, stamp: int, seq: int) -> bool:
        """Go back to just before the first processed input after (stamp, seq).

        The inputs processed since go back into the queue (marked as replays: not counted or
        reported twice). Returns False when the history does not reach back that far.
        """
        hist = self._history
        if self._time_ns is None or stamp < self._time_ns - self._history_ns:
            return False
        # Pruning keeps every input stamped within the history, so the first one after
        # (stamp, seq) is here. The history is in processing order, which is (stamp, seq)
        # order (a bisection) unless inputs were taken out of order before the start (then
        # searched in full).
        if self._inversions:
            i = next((k for k, h in enumerate(hist) if _history_key(h) > (stamp, seq)),
                     len(hist))
        else:
            i = bisect.bisect_right(hist, (stamp, seq), key=_history_key)
        if i == len(hist):
            return False
        c = hist[i]
        self._filter, self._time_ns = c.kalman, c.time_ns
        self._u, self._var, self._density = c.u, c.var, c.density
        self._period, self._seen_period = c.period, c.seen_period
        self._last_odom_ns, self._started, self._gated_run = c.last_odom_ns, c.started, \
            c.gated_run
        self._start_ns = c.start_ns
        for h in hist[i:]:
            heapq.heappush(self._events, (h.stamp, h.seq, h.kind, h.payload))
            self._replay_seqs.add(h.seq)
        self._inversions -= self._inversions_in(i, len(hist))
        del hist[i:]
        self.counters['replayed'] += 1
        return True

    def _prune_history(self) -> None:
        hist = self._history
        if self._time_ns is None or not hist:
            return
        oldest = self._time_ns - self._history_ns
        k = 0
        while k < len(hist) and hist[k].stamp < oldest:
            k += 1
        if k:
            self._inversions -= self._inversions_in(1, k + 1)
            del hist[:k]

    def _count(self, reason: str) -> None:
        if not self._replaying:
            self.counters[reason] += 1

    def _push(self, stamp_ns: int, kind: int, payload: object) -> None:
        heapq.heappush(self._events, (int(stamp_ns), self._seq, kind, payload))
        self._seq += 1
        if len(self._events) > self._config.queue_limit:
            heapq.heappop(self._events)
            self.counters['queue_overflow'] += 1

    def _predict_to(self, stamp_ns: int) -> None:
        if self._time_ns is None:
            if self._started:
                self._time_ns = stamp_ns
            return
        if stamp_ns <= self._time_ns:
            return
        self._predict(self._filter, self._time_ns, stamp_ns)
        self._time_ns = stamp_ns

    def _set_twist(self, robot: Robot, stamp_ns: int, twist: FloatArray,
                   variance: FloatArray | None) -> None:
        if not self._started and not self._config.init_from_first_sighting:
            self._started = True
            self._time_ns = self._start_ns = stamp_ns
        if self._time_ns is not None and stamp_ns < self._time_ns:
            self._count('late_odometry')
        k = int(robot)
        last = self._last_odom_ns[k]
        if last is not None and stamp_ns > last:
            spacing = (stamp_ns - last) * 1e-9
            if self._seen_period[k]:
                self._period[k] += PERIOD_SMOOTHING * (spacing - self._period[k])
            else:
                self._period[k] = spacing
                self._seen_period[k] = True
        self._last_odom_ns[k] = stamp_ns if last is None else max(last, stamp_ns)
        block = slice(4 * k, 4 * k + 4)
        self._u[block] = twist
        var = variance if variance is not None and np.any(variance > 0.0) \
            else self._fallback_variance[k]
        self._var[block] = var
        self._density[block] = var * self._period[k] + self._noise_gain[k] * np.abs(twist)

    def _sighting(self, stamp_ns: int, model: MeasurementModel,
                  z: FloatArray) -> SightingOutcome:
        z = np.asarray(z, dtype=np.float64)
        if z.shape != (3,) or not np.all(np.isfinite(z)):
            self._count('invalid_sighting')
            return SightingOutcome(stamp_ns, SightingStatus.INVALID, None, model)
        if not self._started and not self._config.init_from_first_sighting:
            self._started = True
            self._time_ns = self._start_ns = stamp_ns
        noise: FloatArray | None = None
        if self._calibrated and model is not MeasurementModel.POSITION:
            zs, ns = self._config.range_bearing_sightings(z[None, :])
            z, noise = zs[0], ns[0]
        if not self._started:
            if model is MeasurementModel.RECIPROCAL:
                # Without the heading the target's sighting says nothing about p.
                self._count('reciprocal_before_start')
                return SightingOutcome(stamp_ns, SightingStatus.STALE, None, model)
            return self._initialize(stamp_ns, model, z, noise)
        assert self._time_ns is not None
        if stamp_ns < self._time_ns:
            self._count('stale_sighting')
            return SightingOutcome(stamp_ns, SightingStatus.STALE, None, model)
        self._predict_to(stamp_ns)
        try:
            result = self._filter.update(model, z, noise)
        except MeasurementError:
            self._count('invalid_sighting')
            return SightingOutcome(stamp_ns, SightingStatus.INVALID, None, model)
        if not result.accepted:
            self._count('gated_sighting')
            if model is not MeasurementModel.RECIPROCAL:
                self._gated_run += 1
                limit = self._config.reinit_after_gated
                if limit and self._gated_run >= limit:
                    # Lost: the sightings keep disagreeing with a confident estimate.
                    self._filter.reset(*initial_estimate(
                        self._config, model, z, float(self._filter.state[models.ITHETA]),
                        noise))
                    self._gated_run = 0
                    self._count('reinitialized')
                    return SightingOutcome(stamp_ns, SightingStatus.INITIALIZED, result, model)
            return SightingOutcome(stamp_ns, SightingStatus.GATED, result, model)
        if model is not MeasurementModel.RECIPROCAL:
            self._gated_run = 0
        self._count('accepted_sighting')
        return SightingOutcome(stamp_ns, SightingStatus.ACCEPTED, result, model)

    def _initialize(self, stamp_ns: int, model: MeasurementModel, z: FloatArray,
                    noise: FloatArray | None = None) -> SightingOutcome:
        if model is MeasurementModel.RANGE_BEARING and z[models.IRANGE] <= 0.0:
            self._count('invalid_sighting')
            return SightingOutcome(stamp_ns, SightingStatus.INVALID, None, model)
        self._filter.reset(*initial_estimate(self._config, model, z, noise=noise))
        self._started = True
        self._time_ns = self._start_ns = stamp_ns
        self._count('initialized')
        return SightingOutcome(stamp_ns, SightingStatus.INITIALIZED, None, model)
