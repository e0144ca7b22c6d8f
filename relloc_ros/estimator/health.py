"""The estimator node's health: input screening, rates, missed ticks and the diagnostic level.

Pure (no ROS): the node feeds it arrival times, refusals and ticks, and turns the
:class:`HealthReport` it returns into a diagnostic_msgs/DiagnosticStatus. Times are int
nanoseconds: ``now_ns`` on the node clock (sim time when ``use_sim_time``), ``wall_ns`` on a
steady clock.

Screening (node side, before the core's own checks in estimator.validation), in this order
    duplicate            identical to the previous input on the same topic (same stamp and
                         values, bit for bit, so a repeated NaN is a duplicate too): dropped
    stamp_in_future      stamped more than ``future_tolerance`` ahead of the node clock:
                         refused. Skipped while the node clock reads zero (sim time before the
                         first /clock), where every stamp would look future.
    frame_id_mismatch    a sighting (range_bearing, relative_position) whose frame_id is empty
                         or not ``local_frame``: with ``frame_id_policy`` 'warn' counted and
                         used, with 'reject' counted and refused, with 'ignore' not checked.
                         The reciprocal sightings (target frame) are not checked.
Pose resets (``~/set_pose``)
    set_pose_non_finite             a pose or covariance entry is NaN or infinite
    set_pose_not_positive_definite  the x, y, z, yaw covariance is not symmetric positive
                                    definite

Levels (:class:`Level`, the DiagnosticStatus byte values), thresholds
    ERROR  neither local/odom nor target/odom received for ``sensor_timeout`` (or since the
           start, once ``sensor_timeout`` has passed), or the filter covariance is not finite
           or not symmetric positive definite
    WARN   one odometry stream missing for ``sensor_timeout``; no sighting for
           ``SIGHTING_TIMEOUT_FACTOR`` x ``sensor_timeout``; a refusal (any counter other
           than :data:`NOT_REFUSALS`) since the previous report; the self-check over- or
           underconfident (estimator.consistency.NisMonitor: the NIS of every sighting whose
           innovation was computed, and the P-scale Z of their scores, either one). Whether
           the heading is observable is a value (``heading observable``,
           consistency.HeadingObservability), not a level: a target standing still is no
           fault
    OK     otherwise
Rates are arrivals per second over the last :data:`RATE_WINDOW_S` seconds (node clock). A
tick is missed when its gap to the previous tick exceeds :data:`MISSED_TICK_FACTOR` timer
periods: of wall time, or on sim time of the node clock (a fast /clock whose messages the
timer cannot follow; a clock that is held fires no tick, so it counts nothing).
"""
from __future__ import annotations

from collections import Counter, deque
from collections.abc import Mapping
import dataclasses
from enum import IntEnum
import math

import numpy as np
import numpy.typing as npt

from relloc_ros.core.config import EstimatorConfig, FrameIdPolicy
from relloc_ros.estimator import consistency

FloatArray = npt.NDArray[np.float64]

#: Seconds of arrivals over which input rates are computed.
RATE_WINDOW_S = 5.0
#: A sighting gap of this many sensor_timeouts warns.
SIGHTING_TIMEOUT_FACTOR = 10.0
#: A tick whose wall-time gap exceeds this many timer periods is missed.
MISSED_TICK_FACTOR = 1.5
#: Counters that are not refusals: accepted and starting sightings, the history replays of
#: inputs that arrived after later-stamped ones (estimator.timeline), restarts, restarts
#: undone (the gated sightings were not the target: estimator.engine), ~/set_pose.
NOT_REFUSALS = frozenset({'accepted_sighting', 'initialized', 'replayed', 'reinitialized',
                          'misidentified', 'set_state'})
#: Of those, the ones reported as values of their own.
EVENTS = ('replayed', 'reinitialized', 'misidentified', 'set_state')
#: The odometry topics and the label of all sightings, as reported.
ODOMETRY_TOPICS = ('local/odom', 'target/odom')
SIGHTINGS = 'sightings'
#: Reasons the node itself counts (the core counts the others).
NODE_REASONS = ('duplicate', 'stamp_in_future', 'frame_id_mismatch', 'set_pose_non_finite',
                'set_pose_not_positive_definite')
#: Reasons always listed in the report, zero or not, so the keys are stable.
KNOWN_REASONS = (
    'stamp_not_positive', 'odometry_non_finite', 'odometry_bad_variance', 'odometry_too_fast',
    'sighting_non_finite', 'range_non_positive', 'range_too_far', 'azimuth_out_of_range',
    'elevation_out_of_range', 'invalid_sighting', 'gated_sighting', 'stale_sighting',
    'late_odometry', 'queue_overflow', 'reciprocal_before_start') + NODE_REASONS
_NS = 1_000_000_000


class Level(IntEnum):
    """Diagnostic level, numbered as diagnostic_msgs/DiagnosticStatus."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclasses.dataclass(frozen=True)
class HealthReport:
    """One diagnostic status: level, a one-line summary, and (key, value) pairs in order."""

    level: Level
    message: str
    values: tuple[tuple[str, str], ...]


def input_key(stamp_ns: int, *arrays: FloatArray | None, frame_id: str = '') -> bytes:
    """Identity of an input for duplicate detection: stamp, frame and the values' bits."""
    parts = [int(stamp_ns).to_bytes(16, 'little', signed=True), frame_id.encode()]
    parts += [b'-' if a is None else np.ascontiguousarray(a, dtype=np.float64).tobytes()
              for a in arrays]
    return b'|'.join(parts)


def pose_reset_refusal(x: FloatArray, covariance: FloatArray) -> str | None:
    """Why a requested pose (x (4,), covariance (4, 4), local frame) is refused, or None."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(covariance))):
        return 'set_pose_non_finite'
    if not is_spd(covariance):
        return 'set_pose_not_positive_definite'
    return None


def is_spd(p: FloatArray) -> bool:
    """Whether p is finite, symmetric (to rounding) and positive definite."""
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] != p.shape[1] or not np.all(np.isfinite(p)):
        return False
    scale = max(float(np.max(np.abs(p))), 1e-300)
    if float(np.max(np.abs(p - p.T))) > 1e-9 * scale:
        return False
    return bool(np.linalg.eigvalsh(0.5 * (p + p.T)).min() > 0.0)


class InputLog:
    """What came on each input: counts, arrival times, and the screening every input gets.

    The part of the node's bookkeeping the single pair (:class:`HealthMonitor`, by stream) and
    team mode (:class:`TeamHealth`, by robot) share: messages received per topic, refusals by
    reason, arrivals per stream over the last RATE_WINDOW_S, and the screening before the core
    (an input identical to the previous one on its topic: 'duplicate'; stamped more than
    future_tolerance ahead of the node clock: 'stamp_in_future').

    Args:
        config: future_tolerance.
        streams: the streams whose arrivals are kept.
        start_ns: node clock at the start (the reference of rates and silences until data).
    """

    def __init__(self, config: EstimatorConfig, streams: tuple[str, ...], start_ns: int) -> None:
        """Start with nothing received."""
        self._future_ns = int(config.future_tolerance * _NS)
        self.refusals: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self._arrivals: dict[str, deque[int]] = {s: deque() for s in streams}
        self._last: dict[str, int | None] = dict.fromkeys(streams)
        self._last_keys: dict[str, bytes] = {}
        self._start_ns = start_ns

    def restart(self, now_ns: int) -> None:
        """Forget the arrival times (after a reset or a clock jump); counters stay."""
        self._start_ns = now_ns
        self._last = dict.fromkeys(self._arrivals)
        for arrivals in self._arrivals.values():
            arrivals.clear()
        self._last_keys.clear()

    def _screen(self, topic: str, key: bytes, stamp_ns: int, now_ns: int) -> str | None:
        """Record an arrival on topic; return 'duplicate', 'stamp_in_future' (counted) or None."""
        self.received[topic] += 1
        previous = self._last_keys.get(topic)
        self._last_keys[topic] = key
        if previous == key:
            return self._refuse('duplicate')
        if now_ns > 0 and stamp_ns > now_ns + self._future_ns:
            return self._refuse('stamp_in_future')
        return None

    def _refuse(self, reason: str) -> str:
        self.refusals[reason] += 1
        return reason

    def arrived(self, stream: str, now_ns: int) -> None:
        """Record that an input of a stream was taken."""
        arrivals = self._arrivals[stream]
        arrivals.append(now_ns)
        self._last[stream] = now_ns
        horizon = now_ns - int(RATE_WINDOW_S * _NS)
        while arrivals and arrivals[0] < horizon:
            arrivals.popleft()

    def rate(self, stream: str, now_ns: int) -> float:
        """Arrivals per second of a stream over the last RATE_WINDOW_S (node clock)."""
        horizon = now_ns - int(RATE_WINDOW_S * _NS)
        count = sum(1 for t in self._arrivals[stream] if t >= horizon)
        span = min(RATE_WINDOW_S, max((now_ns - self._start_ns) / _NS, 1e-9))
        return count / span

    def silence_s(self, stream: str, now_ns: int) -> float:
        """Seconds since the last input of a stream (since the start when none came yet)."""
        last = self._last[stream]
        return (now_ns - (self._start_ns if last is None else last)) / _NS


class HealthMonitor(InputLog):
    """What the node has received, refused and missed; see the module docstring.

    Args:
        config: sensor_timeout, frequency, frame_id_policy, future_tolerance, local_frame.
        start_ns: node clock at the start (the reference of the timeouts until data comes).
        sim_time: whether the node runs on sim time (missed ticks are then not counted).
    """

    def __init__(self, config: EstimatorConfig, start_ns: int, sim_time: bool = False) -> None:
        """Start with nothing received."""
        super().__init__(config, (*ODOMETRY_TOPICS, SIGHTINGS), start_ns)
        self._config = config
        self._timeout_ns = int(config.sensor_timeout * _NS)
        self._period_ns = _NS / config.frequency
        self._sim_time = sim_time
        self.missed_ticks = 0
        self.last_nis: float | None = None
        self.nis = consistency.NisMonitor(config.nis_window, config.nis_alarm_windows,
                                          pscale_window=config.pscale_window)
        self._last_wall_ns: int | None = None  # of the clock ticks are timed on
        self._reported_refusals = 0

    def restart(self, now_ns: int) -> None:
        """Forget the arrival times (after a reset or a clock jump); counters stay."""
        super().restart(now_ns)
        self.last_nis = None
        self.nis.reset()

    def sighting_nis(self, nis: float, score: float = math.nan,
                     information: float = math.nan) -> None:
        """Count a sighting whose innovation was computed (accepted or gated).

        Args:
            nis: its NIS.
            score: its score of the scale of H P H^T (timeline.SightingOutcome.scale_score),
                NaN when it has none.
            information: that score's Fisher information.
        """
        self.last_nis = finite_or_none(nis)
        self.nis.add(nis, score, information)

    def screen(self, topic: str, key: bytes, stamp_ns: int, now_ns: int,
               frame_id: str | None = None) -> str | None:
        """Record an arrival and screen it (module docstring); return the refusal or None.

        Args:
            topic: the topic it came on (duplicates are per topic).
            key: its identity, from :func:`input_key`.
            stamp_ns: its stamp.
            now_ns: node clock.
            frame_id: a sighting's frame_id to check against local_frame; None skips the check.

        Returns:
            'duplicate', 'stamp_in_future' or (policy 'reject') 'frame_id_mismatch', counted;
            None when the input goes on to the core (a 'warn' mismatch is counted and passes).
        """
        refusal = self._screen(topic, key, stamp_ns, now_ns)
        if refusal is not None:
            return refusal
        policy = self._config.frame_id_policy
        if (frame_id is not None and policy is not FrameIdPolicy.IGNORE
                and frame_id != self._config.local_frame):
            self.refusals['frame_id_mismatch'] += 1
            if policy is FrameIdPolicy.REJECT:
                return 'frame_id_mismatch'
        return None

    def refuse(self, reason: str) -> str:
        """Count a refusal decided by the node (e.g. a set_pose); return the reason."""
        return self._refuse(reason)

    def tick(self, wall_ns: int, now_ns: int | None = None) -> bool:
        """Record a timer tick; return whether ticks were missed before it.

        Args:
            wall_ns: steady-clock time of the tick.
            now_ns: node-clock time of the tick; on sim time the gap is taken on it (without
                it a sim-time tick counts nothing).
        """
        t = (now_ns if self._sim_time else wall_ns)
        last, self._last_wall_ns = self._last_wall_ns, t
        if t is None or last is None or (self._sim_time and t <= last):
            return False
        if t - last > MISSED_TICK_FACTOR * self._period_ns:
            self.missed_ticks += 1
            return True
        return False

    def resume_ticks(self) -> None:
        """Forget the last tick: the timer (re)starts, and the gap to its next one is no miss."""
        self._last_wall_ns = None

    def report(self, now_ns: int, counters: Mapping[str, int],
               covariance: FloatArray | None,
               heading: consistency.HeadingObservability | None = None) -> HealthReport:
        """Build the status at now_ns and start a new period (for 'refusals in the period').

        Args:
            now_ns: node clock.
            counters: the core estimator's counters (refusals and outcomes by reason).
            covariance: the filter's (4, 4) local-frame covariance, None before the start.
            heading: the live estimator's heading observability, or None.
        """
        refusals = Counter({k: v for k, v in counters.items() if k not in NOT_REFUSALS})
        refusals.update(self.refusals)
        total = sum(refusals.values())
        new_refusals = total - self._reported_refusals
        self._reported_refusals = total
        timeout_s = self._config.sensor_timeout
        errors: list[str] = []
        warnings: list[str] = []
        missing = [t for t in ODOMETRY_TOPICS if self.silence_s(t, now_ns) > timeout_s]
        if len(missing) == len(ODOMETRY_TOPICS):
            errors.append(f'no odometry for {timeout_s:g} s')
        else:
            warnings += [f'no {t} for {self.silence_s(t, now_ns):.1f} s' for t in missing]
        healthy = covariance is None or is_spd(covariance)
        if not healthy:
            errors.append('covariance not finite or not positive definite')
        sighting_gap = self.silence_s(SIGHTINGS, now_ns)
        if sighting_gap > SIGHTING_TIMEOUT_FACTOR * timeout_s:
            warnings.append(f'no sighting for {sighting_gap:.1f} s')
        if new_refusals > 0:
            warnings.append(f'{new_refusals} input(s) refused')
        warnings += self._self_check_warnings()
        level = Level.ERROR if errors else Level.WARN if warnings else Level.OK
        message = '; '.join(errors + warnings) or 'OK'

        values: list[tuple[str, str]] = []
        for stream in (*ODOMETRY_TOPICS, SIGHTINGS):
            values.append((f'{stream} rate (Hz)', f'{self.rate(stream, now_ns):.2f}'))
        for stream in (*ODOMETRY_TOPICS, SIGHTINGS):
            values.append((f'{stream} received', str(self._received(stream))))
        values.append(('accepted sightings', str(counters.get('accepted_sighting', 0))))
        for reason in sorted(set(KNOWN_REASONS) | set(refusals)):
            values.append((reason, str(refusals.get(reason, 0))))
        for event in EVENTS:  # counted, not refusals
            values.append((event, str(counters.get(event, 0))))
        last = self._last[SIGHTINGS]
        values.append(('time since last sighting (s)',
                       'never' if last is None else f'{(now_ns - last) / _NS:.3f}'))
        trace = None if covariance is None else float(np.trace(covariance))
        values.append(('covariance trace', 'n/a' if trace is None else f'{trace:.6g}'))
        values.append(('last NIS', 'n/a' if self.last_nis is None else f'{self.last_nis:.4g}'))
        values.extend(self.nis.values())
        if heading is not None:
            values.extend(heading.values())
        values.append(('missed ticks', str(self.missed_ticks)))
        return HealthReport(level, message, tuple(values))

    def _self_check_warnings(self) -> list[str]:
        """Return the self-check's warning (consistency.combine), with what it rests on."""
        nis = self.nis
        verdict = nis.verdict
        if verdict not in (consistency.Verdict.OVERCONFIDENT,
                           consistency.Verdict.UNDERCONFIDENT):
            return []
        over = verdict is consistency.Verdict.OVERCONFIDENT
        reasons = []
        if nis.nis_verdict is verdict:
            reasons.append(f'the mean NIS of the last {nis.alarm_windows} windows of '
                           f'{nis.window} sightings {"above" if over else "below"} its '
                           f'{100 * nis.level:g}% band')
        if nis.pscale_verdict is verdict:
            reasons.append(f'the P-scale Z (last {nis.pscale_window} sightings) '
                           f'{"above" if over else "below"} '
                           f'{"" if over else "-"}{nis.pscale_bound:.2f} at the last '
                           f'{nis.alarm_windows} checks')
        return [f'{verdict.value}: {" and ".join(reasons)}']

    def _received(self, stream: str) -> int:
        if stream == SIGHTINGS:
            return sum(n for t, n in self.received.items() if t not in ODOMETRY_TOPICS)
        return self.received[stream]


def finite_or_none(value: float | None) -> float | None:
    """Return value when it is a finite number, else None."""
    return value if value is not None and math.isfinite(value) else None


@dataclasses.dataclass(frozen=True)
class TeammateView:
    """What the team estimator knows of one teammate at a report (team_status's input).

    Attributes:
        name: the teammate.
        started: whether its block has started.
        lost: whether it has had no fix for target_lost_timeout.
        last_fix_ns: the stamp of its last fix, None before its start.
        covariance: its (4, 4) local-frame covariance, None before its start.
        outcomes: its sightings' outcomes by name (estimator.team.OUTCOME_NAMES).
    """

    name: str
    started: bool
    lost: bool
    last_fix_ns: int | None
    covariance: FloatArray | None
    outcomes: Mapping[str, int]


class TeamHealth(InputLog):
    """Team mode's screening and per-teammate status (the pair's HealthMonitor, by robot).

    Screening is :class:`InputLog`'s (duplicates per topic, stamps in the future; the team's
    sightings are in the observer's frame, so no frame check); the arrivals kept are each
    robot's odometry (the streams are the robots' names).

    Args:
        config: sensor_timeout, future_tolerance, target_lost_timeout.
        robots: every robot's name.
        start_ns: node clock at the start.
    """

    def __init__(self, config: EstimatorConfig, robots: tuple[str, ...], start_ns: int) -> None:
        """Start with nothing received."""
        super().__init__(config, robots, start_ns)
        self._config = config

    def screen(self, topic: str, key: bytes, stamp_ns: int, now_ns: int) -> str | None:
        """Record an arrival on topic and screen it: 'duplicate', 'stamp_in_future' or None."""
        return self._screen(topic, key, stamp_ns, now_ns)

    def odometry_arrived(self, robot: str, now_ns: int) -> None:
        """Record that one of a robot's odometry samples was taken."""
        self.arrived(robot, now_ns)

    def odometry_rate(self, robot: str, now_ns: int) -> float:
        """Return a robot's odometry arrivals per second over the last RATE_WINDOW_S."""
        return self.rate(robot, now_ns)

    def odometry_silence_s(self, robot: str, now_ns: int) -> float:
        """Return seconds since a robot's last odometry (since the start when none came)."""
        return self.silence_s(robot, now_ns)

    def teammate_report(self, now_ns: int, filter_ns: int | None,
                        mate: TeammateView) -> HealthReport:
        """Build one teammate's status.

        ERROR: its covariance not finite or not positive definite. WARN: not seen yet; lost
        (no fix for target_lost_timeout: the covariance reported is the grown one); its
        odometry silent for sensor_timeout (then it follows the dropout model). OK otherwise.

        Args:
            now_ns: node clock.
            filter_ns: the filter's time (the stamp fixes are measured against), or None.
            mate: what the estimator knows of the teammate.
        """
        errors: list[str] = []
        warnings: list[str] = []
        since = None if mate.last_fix_ns is None or filter_ns is None \
            else (filter_ns - mate.last_fix_ns) / _NS
        if not mate.started:
            warnings.append('not seen yet')
        elif mate.lost:
            warnings.append(f'lost: no sighting fixed it for {since:.1f} s; restarted when seen '
                            'again')
        if mate.covariance is not None and not is_spd(mate.covariance):
            errors.append('covariance not finite or not positive definite')
        silent = self.odometry_silence_s(mate.name, now_ns)
        if silent > self._config.sensor_timeout:
            warnings.append(f'no odometry for {silent:.1f} s (dropout)')
        level = Level.ERROR if errors else Level.WARN if warnings else Level.OK
        state = 'lost' if mate.lost else 'tracked' if mate.started else 'not seen yet'
        values: list[tuple[str, str]] = [('teammate', mate.name), ('state', state)]
        values.append(('time since last fix (s)', 'never' if since is None else f'{since:.3f}'))
        if mate.covariance is not None and np.all(np.isfinite(mate.covariance)):
            c = mate.covariance
            values.append(('covariance trace', f'{float(np.trace(c)):.6g}'))
            position = math.sqrt(max(float(np.trace(c[:3, :3])), 0.0))
            heading = math.degrees(math.sqrt(max(float(c[3, 3]), 0.0)))
            values.append(('position sigma (m)', f'{position:.4f}'))
            values.append(('heading sigma (deg)', f'{heading:.3f}'))
        else:
            values.append(('covariance trace', 'n/a'))
        values.append(('odometry rate (Hz)', f'{self.odometry_rate(mate.name, now_ns):.2f}'))
        for word in ('accepted', 'gated', 'started', 'restarted', 'heading set',
                     'heading forgotten', 'observer not tracked', 'stale', 'invalid'):
            values.append((f'sightings {word}', str(mate.outcomes.get(word, 0))))
        return HealthReport(level, '; '.join(errors + warnings) or 'OK', tuple(values))
