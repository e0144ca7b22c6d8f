"""The time-ordered estimator: odometry and sightings at their stamps, through one filter.

The ROS node calls :meth:`RelativeEstimator.advance` once per timer tick; the offline tools
call it as they walk a bag whose inputs arrive out of stamp order. Each input is processed by
the engine's compiled rules (estimator.engine: the same functions the offline paths run over
whole arrays); this class adds what only a live stream needs: the queue of inputs in stamp
order, the history that applies a late input at its stamp, and the counters.

Time line
    Each robot's odometry sample stamped t_k holds its twist over [t_k, next sample): the
    filter predicts over every interval between consecutive events (odometry samples of
    either robot, sightings) with the twists held at that moment, so no sample is skipped and
    no twist is held beyond its successor. A sighting is applied at its own stamp: predict to
    it, then update. Events are processed in stamp order and the filter's time is the stamp of
    the last one; :meth:`RelativeEstimator.estimate_at` predicts a copy to any later time (the
    node's tick) without moving the filter, so a sighting that arrives after a tick but is
    stamped before it is still applied in order. An event stamped before the filter's time
    (before the start: before the latest input taken) is late. Within ``history_length`` of
    the filter's time it is applied where it belongs: the estimator goes back to its state
    just before the first input stamped after it and processes everything again in stamp
    order (counted once as ``replayed``; the replayed inputs are neither counted nor reported
    twice). Older than that, a late twist takes effect from the filter's time, after the
    inputs already taken at that time (``late_odometry``; a later replay keeps it there), and
    a late sighting is dropped (``stale_sighting``).

Odometry noise
    A twist sample's variance (from the message, else the config's ``*_twist_variance``) is
    turned into a density ``Q_u = variance * period`` with the robot's mean odometry period
    (a running mean of its stamp spacing), so that the noise of one sample held over its period
    integrates to ``G var G^T period^2`` whatever the sub-steps; ``*_twist_noise_gain`` adds
    ``gain * |twist|`` to the density, noise that grows with the distance travelled and the
    angle turned (wheel slip, a wrong wheel base) rather than with time (estimator.engine).

Calibration
    ``odometry_scale`` multiplies each twist (its variance by the square) and a twist stamped s
    holds from ``s + odometry_delay``; a sighting stamped s (local or reciprocal) is applied at
    ``s - sighting_delay``, when it was taken (one that lands before the filter's time is late,
    like any other); ``range_correction`` and ``range_noise_model`` calibrate range-bearing
    sightings (EstimatorConfig.range_bearing_sightings), local and reciprocal.

Dropout
    From ``sensor_timeout`` after a robot's last odometry sample (or after the start, before its
    first one) its twist is unknown: predicted as zero with a variance that grows with the
    square of the time (estimator.dropout, ``dropout_twist_variance``), until its next sample.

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
import dataclasses
from enum import IntEnum
import heapq
import math
from typing import cast

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, FilterKind, MeasurementModel
from relloc_ros.estimator import consistency, engine, validation
from relloc_ros.filters import kalman, kernels, scheduled
from relloc_ros.filters.ekf import EKF
from relloc_ros.filters.iekf import IEKF
from relloc_ros.filters.kalman import RelativeFilter, UpdateResult

FloatArray = npt.NDArray[np.float64]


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


#: The status of each of the engine's sighting outcomes.
_STATUS = {engine.ACCEPTED: SightingStatus.ACCEPTED,
           engine.INITIALIZED: SightingStatus.INITIALIZED,
           engine.REINITIALIZED: SightingStatus.INITIALIZED, engine.GATED: SightingStatus.GATED,
           engine.STALE: SightingStatus.STALE, engine.BEFORE_START: SightingStatus.STALE,
           engine.INVALID: SightingStatus.INVALID, engine.RECOVERED: SightingStatus.ACCEPTED}


@dataclasses.dataclass(frozen=True)
class SightingOutcome:
    """The fate of one sighting; ``result`` is None unless an update was computed.

    ``scale_score`` and ``scale_information``: the score and Fisher information of the scale
    of H P H^T at the prior the update linearized at (filters.kernels.scale_score_at, summed
    by the self-check, estimator.consistency); NaN without an update, or when the sighting was
    taken on the table's gains (iekf_scheduled: no covariance propagated there).
    """

    stamp_ns: int
    status: SightingStatus
    result: UpdateResult | None
    model: MeasurementModel = MeasurementModel.RANGE_BEARING
    scale_score: float = math.nan
    scale_information: float = math.nan


@dataclasses.dataclass(frozen=True)
class Estimate:
    """The estimate at a time: state (4,) and covariance (4, 4), both in the local frame."""

    stamp_ns: int
    state: FloatArray
    covariance: FloatArray


def make_filter(config: EstimatorConfig) -> RelativeFilter:
    """Build the filter the config names ('iekf' or 'ekf')."""
    return IEKF(config) if config.filter is FilterKind.IEKF else EKF(config)


class FilterView:
    """Read-only view of the estimator's filter: its estimate, covariances and last gain."""

    def __init__(self, bank: engine.Bank) -> None:
        """View filter 0 of the bank."""
        self._bank = bank

    @property
    def state(self) -> FloatArray:
        """(4,) estimate [x, y, z, theta] in the local frame (a copy)."""
        return self._bank.state(0)

    @property
    def covariance(self) -> FloatArray:
        """(4, 4) covariance of ``[p - p_hat, wrap(theta - theta_hat)]`` in the local frame."""
        return self._bank.covariance(0)

    @property
    def error_covariance(self) -> FloatArray:
        """(4, 4) covariance in the filter's own error coordinates (a copy)."""
        return self._bank.error_covariance(0)

    @property
    def gain(self) -> FloatArray:
        """(4, 3) the gain of the last accepted update, in the filter's error coordinates."""
        return self._bank.gain(0)


_ODOM = 0
_SIGHTING = 1


@dataclasses.dataclass
class _Checkpoint:
    """The estimator's state just before processing one input (the engine's rows), the input."""

    stamp: int
    seq: int
    kind: int
    payload: object
    fs: FloatArray
    is_: npt.NDArray[np.int64]
    taken: int | None  # the latest stamp taken before it (TimeLine._now_ns before the start)


def _history_key(c: _Checkpoint) -> tuple[int, int]:
    return c.stamp, c.seq


#: (robot, twist, variances or None, stamp): the stamp the sample holds from, which differs
#: from its queue stamp once it has been queued again at the filter's time (too late to
#: replay, see RelativeEstimator.advance).
_OdomPayload = tuple[Robot, FloatArray, FloatArray | None, int]
#: (model, values, covariance): the calibrated sighting and its covariance.
_SightingPayload = tuple[MeasurementModel, FloatArray, FloatArray]

_NO_VARIANCE = np.zeros(4)
#: Where the engine's state row holds the heading variance (P[3, 3] of the filter's error).
_HEADING_VARIANCE = engine.P + 15


class TimeLine:
    """The time line's queue and history, over an engine's state rows (module docstring).

    A subclass owns the state rows (``_fs``, ``_is``: the engine's float and integer rows,
    copied whole as checkpoints) and says how one input changes them (:meth:`_odometry_step`,
    :meth:`_sighting_step`); this class buffers the inputs, takes them in stamp order, applies
    a late one at its stamp from the history, and counts what became of them.
    """

    #: The counters each engine outcome adds to.
    OUTCOME_COUNTERS: dict[int, tuple[str, ...]] = engine.OUTCOME_COUNTERS

    def __init__(self, config: EstimatorConfig) -> None:
        """Read the settings the inputs' checks and calibration take from config."""
        self._config = config
        self._calibrated = any(config.range_correction) or any(config.range_noise_model)
        self._scale = tuple(config.odometry_scale)
        self._odometry_delay_ns = int(round(config.odometry_delay * 1e9))
        # whether engine.calibrated_odometry changes anything (at the defaults it is skipped)
        self._calibrate_odometry = self._scale != (1.0, 1.0) or self._odometry_delay_ns != 0
        self._sighting_delay_ns = int(round(config.sighting_delay * 1e9))
        self.counters: Counter[str] = Counter()
        self._fs: FloatArray = np.zeros(0)
        self._is: npt.NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._clear_queue()

    def _clear_queue(self) -> None:
        """Forget the buffered inputs and the history."""
        self._events: list[tuple[int, int, int, object]] = []
        self._seq = 0
        self._history: list[_Checkpoint] = []
        self._inversions = 0  # neighbours of the history out of (stamp, seq) order
        self._replay_seqs: set[int] = set()
        self._replaying = False
        self._taken_ns: int | None = None  # the latest stamp taken (before the start too)

    @property
    def _now_ns(self) -> int | None:
        """Give the stamp inputs are late against.

        The filter's time, or before the start the latest input's (so that the inputs are
        taken in stamp order before the start too).
        """
        now = self.time_ns
        return self._taken_ns if now is None else now

    @property
    def config(self) -> EstimatorConfig:
        """Return the configuration."""
        return self._config

    @property
    def time_ns(self) -> int | None:
        """Stamp of the current state, None before the start."""
        raise NotImplementedError

    @property
    def pending(self) -> int:
        """Return the number of buffered events not yet processed."""
        return len(self._events)

    def _checked_odometry(self, stamp_ns: int, twist: FloatArray,
                          variance: FloatArray | None) -> tuple[int, FloatArray,
                                                                FloatArray | None] | str:
        """Check and calibrate one odometry sample: (stamp it holds from, twist, variance).

        Returns:
            The calibrated sample, or the reason estimator.validation refused it (counted).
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
        stamp = int(stamp_ns)
        if self._calibrate_odometry:
            stamp = engine.calibrated_odometry(stamp, tw, _NO_VARIANCE.copy() if var is None
                                               else var, self._scale[0], self._scale[1],
                                               self._odometry_delay_ns)
        return stamp, tw, var

    def _checked_sighting(self, stamp_ns: int, z: FloatArray, model: MeasurementModel,
                          noise: FloatArray) -> tuple[int, FloatArray, FloatArray] | str:
        """Check and calibrate one sighting: (stamp it is applied at, values, covariance).

        Returns:
            The calibrated sighting, or the reason estimator.validation refused it (counted).
        """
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
        if self._calibrated and model is not MeasurementModel.POSITION:
            zs, ns = self._config.range_bearing_sightings(values[None, :])
            values, noise = zs[0], ns[0]
        return int(stamp_ns) - self._sighting_delay_ns, values, noise

    def _odometry_step(self, stamp: int, payload: object) -> int:
        """Run one buffered odometry input through the engine; return its outcome."""
        raise NotImplementedError

    def _sighting_step(self, stamp: int, payload: object) -> object:
        """Run one buffered sighting through the engine; return what advance reports."""
        raise NotImplementedError

    def _advance(self, t_ns: int) -> list[object]:
        """Process every buffered event stamped at or before t_ns, in stamp order.

        Returns:
            What :meth:`_sighting_step` returned for each sighting processed, in stamp order.
        """
        outcomes: list[object] = []
        events = self._events
        while events and events[0][0] <= t_ns:
            stamp, seq, kind, payload = heapq.heappop(events)
            now = self._now_ns
            late = now is not None and stamp < now
            if late and self._rewind(stamp, seq):  # (the state rows restored in place)
                heapq.heappush(events, (stamp, seq, kind, payload))
                continue
            if late and kind == _ODOM:
                # Too old to replay: its twist holds from the filter's time. It goes back into
                # the queue at that time, after every input taken so far (a new sequence
                # number), so the history stays in (stamp, seq) order.
                assert now is not None
                renumbered = self._seq
                self._seq += 1
                if seq in self._replay_seqs:
                    self._replay_seqs.discard(seq)
                    self._replay_seqs.add(renumbered)
                heapq.heappush(events, (now, renumbered, kind, payload))
                continue
            self._replaying = seq in self._replay_seqs
            self._replay_seqs.discard(seq)
            # A late sighting is refused (stale) without changing any state: nothing to keep.
            if self._history_ns and not late:
                self._remember(_Checkpoint(stamp, seq, kind, payload, self._fs.copy(),
                                           self._is.copy(), self._taken_ns))
            self._taken_ns = stamp if now is None else max(now, stamp)
            if kind == _ODOM:
                outcome = self._odometry_step(stamp, payload)
                if outcome != engine.OK:
                    self._count(outcome)
            else:
                result = self._sighting_step(stamp, payload)
                if not self._replaying:
                    outcomes.append(result)
        self._replaying = False
        self._prune_history()
        return outcomes

    # --- history: late inputs are applied at their stamp and the later ones replayed ---

    @property
    def _history_ns(self) -> int:
        return int(self._config.history_length * 1e9)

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
        now = self._now_ns
        if now is None or stamp < now - self._history_ns:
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
        self._fs[:] = c.fs
        self._is[:] = c.is_
        self._taken_ns = c.taken
        for h in hist[i:]:
            heapq.heappush(self._events, (h.stamp, h.seq, h.kind, h.payload))
            self._replay_seqs.add(h.seq)
        self._inversions -= self._inversions_in(i, len(hist))
        del hist[i:]
        self.counters['replayed'] += 1
        return True

    def _prune_history(self) -> None:
        hist = self._history
        now = self._now_ns
        if now is None or not hist:
            return
        oldest = now - self._history_ns
        k = 0
        while k < len(hist) and hist[k].stamp < oldest:
            k += 1
        if k:
            self._inversions -= self._inversions_in(1, k + 1)
            del hist[:k]

    def _count(self, outcome: int) -> None:
        if not self._replaying:
            for reason in self.OUTCOME_COUNTERS[outcome]:
                self.counters[reason] += 1

    def _push(self, stamp_ns: int, kind: int, payload: object) -> None:
        heapq.heappush(self._events, (int(stamp_ns), self._seq, kind, payload))
        self._seq += 1
        if len(self._events) > self._config.queue_limit:
            heapq.heappop(self._events)
            self.counters['queue_overflow'] += 1


class RelativeEstimator(TimeLine):
    """One filter fed by time-stamped odometry of both robots and sightings (module docs)."""

    def __init__(self, config: EstimatorConfig) -> None:
        """Create the estimator; it waits for data (see the module docstring)."""
        super().__init__(config)
        self._bank = engine.Bank.of([config])
        self._fp, self._ip = self._bank.fp[0], self._bank.ip[0]
        self._noise = {MeasurementModel.POSITION: config.position_noise_matrix(),
                       MeasurementModel.RANGE_BEARING: config.range_bearing_noise_matrix(),
                       MeasurementModel.RECIPROCAL: config.range_bearing_noise_matrix()}
        self.heading = consistency.HeadingObservability()
        self.reset()

    def reset(self) -> None:
        """Forget everything: filter, held twists, buffered events, the time (not counters)."""
        self._bank.reset(0)
        self.heading.reset()
        self._fs, self._is = self._bank.fs[0], self._bank.is_[0]
        self._clear_queue()

    @property
    def kalman(self) -> FilterView:
        """Give the filter's estimate, covariances and last gain (read-only)."""
        return FilterView(self._bank)

    @property
    def started(self) -> bool:
        """Whether the filter has been initialized (an estimate exists)."""
        return self._bank.started(0)

    @property
    def scheduled(self) -> bool:
        """Whether the filter (iekf_scheduled) runs on its table's gains now."""
        return self._bank.scheduled(0)

    def observer_status(self) -> tuple[tuple[str, str], ...]:
        """Say, for iekf_scheduled, what the observer runs on and why (diagnostics key-values).

        ``observer``: the table (gain looked up, covariance the tabulated steady state, none
        propagated) or the full IEKF, with the reason the table does not apply; ``sighting
        period``: the running mean the table is read at.
        """
        period = self.sighting_period
        shown = 'unknown' if period is None else f'{period:.4f} s'
        if not self.started:
            return (('observer', 'not started'), ('sighting period', shown))
        if self.scheduled:
            return (('observer', 'scheduled gains: tabulated gain and covariance, none '
                                 'propagated'), ('sighting period', shown))
        fs = self._fs
        vx, vy, w = (float(fs[engine.U + c]) for c in (4, 5, 7))
        t = self.time_ns
        onsets = [o for o in self.dropout_onsets_ns() if o is not None]
        if t is not None and any(o < t for o in onsets):
            why = 'odometry dropout'
        elif period is None:
            why = 'sighting period not known yet'
        elif kalman.uses_odometry_noise(self._config.process_noise_mode,
                                        fs[engine.DENSITY:engine.DENSITY + 8]):
            why = 'process noise from the odometry (process_noise_mode auto)'
        else:
            table = scheduled.table_for(self._config)
            range_m = float(np.linalg.norm(fs[engine.X:engine.X + 3]))
            if table.lookup(vx, vy, w, period, range_m) is None:
                why = (f'target twist ({vx:.2f} m/s, {vy:.2f} m/s, {w:.2f} rad/s), sighting '
                       f'period {period:.3f} s or range {range_m:.1f} m outside the table')
            else:
                why = "gain converging to the table's (schedule_threshold)"
        return (('observer', f'full IEKF: {why}'), ('sighting period', shown))

    @property
    def heading_hypotheses(self) -> int:
        """Give how many heading hypotheses the filter's bank holds; 0 when it is closed."""
        return self._bank.hypotheses(0)

    @property
    def heading_weights(self) -> FloatArray:
        """Give the weights of the bank's heading hypotheses, heaviest first (empty: closed)."""
        return self._bank.weights(0)

    def bank_status(self) -> tuple[tuple[str, str], ...]:
        """Say what the heading bank holds (heading_hypotheses > 1; diagnostics key-value)."""
        n = self.heading_hypotheses
        if not self.started:
            text = 'not started'
        elif n == 0:
            text = 'one (the bank has closed on a heading)'
        else:
            text = f'{n} open, the best weighs {self.heading_weights[0]:.2f}'
        return (('heading hypotheses', text),)

    @property
    def sighting_period(self) -> float | None:
        """Return the running mean period of the local sightings (s), None before two."""
        return self._bank.sighting_period(0)

    @property
    def time_ns(self) -> int | None:
        """Stamp of the current estimate, None before the start."""
        return self._bank.time_ns(0)

    def estimate(self) -> Estimate | None:
        """Return the estimate at the filter's time, None before the start."""
        t = self.time_ns
        if not self.started or t is None:
            return None
        return self.estimate_at(t)

    def estimate_at(self, t_ns: int) -> Estimate | None:
        """Return the estimate predicted to t_ns with the held twists; the filter stays put.

        A t_ns before the filter's time returns the estimate at the filter's time.
        """
        x, p = np.empty(4), np.empty((4, 4))
        stamp = engine.estimate_at(self._fp, self._ip, self._fs, self._is, int(t_ns), x, p)
        if stamp == engine.NONE:
            return None
        return Estimate(int(stamp), x, p)

    def dropout_onsets_ns(self) -> tuple[int | None, int | None]:
        """Return when each robot's twist is (or will be) unknown (estimator.dropout), in ns.

        None for a robot before the start when it has sent no odometry.
        """
        out = [engine.dropout_onset(self._fp, self._ip, self._is, r) for r in (0, 1)]
        return (None if out[0] == engine.NONE else int(out[0]),
                None if out[1] == engine.NONE else int(out[1]))

    def set_state(self, x: FloatArray, covariance_local: FloatArray) -> None:
        """Restart the filter at x (4,) with a local-frame covariance, at the filter's time.

        The history is cleared, so a late input cannot rewind to before this reset.
        """
        engine.set_estimate(int(self._ip[engine.I_KIND]), self._fs,
                            np.asarray(x, dtype=np.float64),
                            np.asarray(covariance_local, dtype=np.float64))
        self._history.clear()
        self._inversions = 0
        self._is[engine.GATED_RUN] = 0
        self._is[engine.SCHEDULED] = 0
        self._is[engine.HYPOTHESES] = 0
        self._is[engine.HAS_RIVAL] = 0
        self.heading.restart(float(self._fs[_HEADING_VARIANCE]))
        self.counters['set_state'] += 1

    def add_odometry(self, robot: Robot, stamp_ns: int, twist: FloatArray,
                     variance: FloatArray | None = None) -> str | None:
        """Buffer one odometry sample, unless estimator.validation refuses it.

        Args:
            robot: whose twist it is.
            stamp_ns: stamp (ns) from which the twist holds.
            twist: (4,) [vx, vy, vz, wz] in the robot's body frame (m/s, rad/s).
            variance: (4,) variances of the twist, or None (the config's fallback is used).

        Returns:
            None when buffered, else the reason it was refused (also counted).
        """
        checked = self._checked_odometry(stamp_ns, twist, variance)
        if isinstance(checked, str):
            return checked
        stamp, tw, var = checked
        self._push(stamp, _ODOM, (robot, tw, var, stamp))
        return None

    def add_sighting(self, stamp_ns: int, z: FloatArray,
                     model: MeasurementModel | None = None) -> str | None:
        """Buffer one sighting (position (m), or range, azimuth, elevation (m, rad)).

        It is applied at ``stamp_ns - sighting_delay`` (the module docstring's calibration).

        Returns:
            None when buffered, else the reason estimator.validation refused it (also counted).
        """
        model = model or self._config.measurement_model
        checked = self._checked_sighting(stamp_ns, z, model, self._noise[model])
        if isinstance(checked, str):
            return checked
        stamp, values, noise = checked
        self._push(stamp, _SIGHTING, (model, values, noise))
        return None

    def advance(self, t_ns: int) -> list[SightingOutcome]:
        """Process every buffered event stamped at or before t_ns, in stamp order.

        Returns:
            The outcome of each sighting processed, in stamp order.
        """
        return cast(list[SightingOutcome], self._advance(t_ns))

    def _odometry_step(self, stamp: int, payload: object) -> int:
        robot, twist, variance, holds_from = cast(_OdomPayload, payload)
        return int(engine.odometry(self._fp, self._ip, self._fs, self._is, stamp, holds_from,
                                   int(robot), twist,
                                   _NO_VARIANCE if variance is None else variance,
                                   variance is not None))

    def _sighting_step(self, stamp: int, payload: object) -> object:
        model, z, noise = cast(_SightingPayload, payload)
        return self._sighting(stamp, model, z, noise)

    def _sighting(self, stamp: int, model: MeasurementModel, z: FloatArray,
                  noise: FloatArray) -> SightingOutcome:
        """Run one sighting through the engine; count it and describe its outcome."""
        k = np.zeros((4, 3))  # a new array each time: it is handed out in the result
        nu, s = np.empty(3), np.empty((3, 3))
        before = float(self._fs[_HEADING_VARIANCE])
        on_table = bool(self._is[engine.SCHEDULED])
        # the state rows before the sighting: predicted to its stamp, the prior it updates
        prior = None if on_table else (self._fs.copy(), self._is.copy())
        code, nis = engine.sighting(self._fp, self._ip, self._fs, self._is, stamp,
                                    engine.MODEL_CODES[model],
                                    model is not MeasurementModel.RECIPROCAL, z, noise, nu, s, k)
        self._count(code)
        if not self._replaying and not on_table and not self._is[engine.SCHEDULED]:
            # (the table's observer propagates no covariance: nothing to judge there)
            after = float(self._fs[_HEADING_VARIANCE])
            if code in (engine.INITIALIZED, engine.REINITIALIZED):
                self.heading.restart(after)
            elif code in (engine.ACCEPTED, engine.GATED, engine.RECOVERED):
                self.heading.add(stamp, before, after)
        result = None
        score = np.full(2, math.nan)
        if code in (engine.ACCEPTED, engine.GATED, engine.REINITIALIZED, engine.RECOVERED):
            # (kernels.update writes K only when it accepts: zeros otherwise)
            result = UpdateResult(code in engine.UPDATED, nu, s, float(nis), k)
            if prior is not None:  # (as engine.run does, at the prior of the one that took it)
                fs, is_ = prior
                engine.predict_to(self._fp, self._ip, fs, is_, stamp)
                at = engine.RIVAL if code == engine.RECOVERED else engine.X
                kernels.scale_score_at(int(self._ip[engine.I_KIND]), fs[at:at + 4],
                                       fs[at + engine.P:at + engine.P + 16].reshape((4, 4)),
                                       engine.MODEL_CODES[model], bool(self._ip[engine.I_DIRECT]),
                                       z, noise, score)
        return SightingOutcome(stamp, _STATUS[code], result, model, float(score[0]),
                               float(score[1]))
