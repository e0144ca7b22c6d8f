"""Team mode's live estimator: every teammate of the local robot in one joint filter.

The robot named ``local`` tracks every other robot of ``names`` (its teammates, in that order)
with estimator.team_engine's rules. Inputs are named by robot: each robot's odometry, and each
robot's range-bearing sightings of another (in the observer's frame). They go through the same
time line as the single pair's (estimator.timeline.TimeLine: the queue in stamp order, the
history that applies a late input at its stamp, the validation and calibration of each input),
so a sighting relayed late by a teammate is applied where it belongs.

Which sightings are used: the local robot's own (L -> T), a teammate's of the local robot
(T -> L, the reciprocal) and a teammate's of another (K -> T); all are range-bearing, with
``measurement_noise`` (calibrated by ``range_correction`` and ``range_noise_model``, and
applied at their stamp less ``sighting_delay``, like the pair's). An input naming a robot
outside the team is refused and counted (``unknown_robot``).
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
import dataclasses
from typing import cast

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.team import is_name
from relloc_ros.estimator import engine, team_engine
from relloc_ros.estimator.timeline import _ODOM, _SIGHTING, Estimate, TimeLine
from relloc_ros.filters import kernels

FloatArray = npt.NDArray[np.float64]

_NO_VARIANCE = np.zeros(4)
#: Outcomes that change a block without an update.
STARTS = (team_engine.INITIALIZED, team_engine.RESTARTED, team_engine.REINITIALIZED)


#: Settings of the pairwise estimator that the team's joint filter does not apply, with the
#: value that means "off".
PAIRWISE_ONLY = (('heading_hypotheses', 1), ('misidentification_check', False),
                 ('start_from_reciprocal', False))


def ignored_settings(config: EstimatorConfig) -> tuple[str, ...]:
    """Return the pairwise-only settings config turns on, which team mode ignores."""
    return tuple(name for name, off in PAIRWISE_ONLY if getattr(config, name) != off)


def check_team(names: Sequence[str], local: str) -> tuple[str, ...]:
    """Return the team's names after checking them with the local robot's.

    Raises:
        ConfigError: fewer than two names, a repeated or empty one, one that is not a valid ROS
            name token, or ``local`` not among them.
    """
    team = tuple(str(n) for n in names)
    if len(team) < 2:
        raise ConfigError(f'team: at least two robots, got {list(team)}')
    for name in team:
        if not is_name(name):
            raise ConfigError(f"team: '{name}' is not a valid robot name (letters, digits, "
                              'underscores; not starting with a digit)')
    repeated = sorted({n for n in team if team.count(n) > 1})
    if repeated:
        raise ConfigError(f'team: repeated robot names {repeated}')
    if local not in team:
        raise ConfigError(f"robot_name: '{local}' is not one of team {list(team)}")
    return team


@dataclasses.dataclass(frozen=True)
class TeamOutcome:
    """The fate of one sighting of the team: its robots, team_engine's outcome, its NIS."""

    stamp_ns: int
    observer: str
    target: str
    outcome: int
    nis: float


@dataclasses.dataclass(frozen=True, eq=False)
class TeamEstimate:
    """The estimate at a time, every teammate in the local frame.

    Attributes:
        stamp_ns: its time.
        states: (n, 4) each teammate's [x, y, z, theta].
        covariance: (4n, 4n) the joint covariance, local frame.
        started: (n,) whether each teammate's block has started.
    """

    stamp_ns: int
    states: FloatArray
    covariance: FloatArray
    started: npt.NDArray[np.bool_]

    def of(self, j: int) -> Estimate | None:
        """Return teammate j's estimate (state and its (4, 4) block), None before its start."""
        if not self.started[j]:
            return None
        return Estimate(self.stamp_ns, self.states[j].copy(),
                        self.covariance[4 * j:4 * j + 4, 4 * j:4 * j + 4].copy())


class TeamEstimator(TimeLine):
    """The local robot's joint filter over its teammates (module docstring).

    Args:
        config: the estimator settings (filter iekf or ekf).
        names: every robot of the team.
        local: this robot's name, one of names.

    Raises:
        ConfigError: a bad team (:func:`check_team`) or filter (team_engine.team_settings).
    """

    OUTCOME_COUNTERS = team_engine.OUTCOME_COUNTERS

    def __init__(self, config: EstimatorConfig, names: Sequence[str], local: str) -> None:
        """Create the estimator; it waits for data."""
        super().__init__(config)
        self.names = check_team(names, local)
        self.local = local
        self.targets = tuple(n for n in self.names if n != local)
        self._robot = {local: 0, **{t: 1 + j for j, t in enumerate(self.targets)}}
        self._index = {local: team_engine.LOCAL, **{t: j for j, t in enumerate(self.targets)}}
        self.filter = team_engine.TeamFilter.of(config, len(self.targets))
        self._fs, self._is = self.filter.fs, self.filter.is_
        self._noise = config.range_bearing_noise_matrix()
        m = 4 * self.filter.n
        self._nu, self._s, self._k = np.empty(3), np.empty((3, 3)), np.zeros((m, 3))
        #: Per teammate: its sightings' outcomes by team_engine outcome name.
        self.per_target: dict[str, Counter[str]] = {t: Counter() for t in self.targets}
        self.reset()

    def reset(self) -> None:
        """Forget everything: the filter, held twists, buffered inputs (not the counters)."""
        self.filter.reset()
        self._clear_queue()

    @property
    def n(self) -> int:
        """Return the number of teammates."""
        return self.filter.n

    @property
    def time_ns(self) -> int | None:
        """Stamp of the joint state, None before any teammate started."""
        return self.filter.time_ns()

    def started(self, target: str) -> bool:
        """Tell whether a teammate's block has started."""
        return self.filter.started(self.targets.index(target))

    def lost(self, target: str) -> bool:
        """Tell whether a teammate has had no fix for target_lost_timeout."""
        return self.filter.lost(self.targets.index(target))

    def last_fix_ns(self, target: str) -> int | None:
        """Return the stamp of the last sighting that fixed a teammate, None before its start."""
        return self.filter.last_fix_ns(self.targets.index(target))

    def add_odometry(self, robot: str, stamp_ns: int, twist: FloatArray,
                     variance: FloatArray | None = None) -> str | None:
        """Buffer one robot's odometry sample, unless it is refused.

        Args:
            robot: whose twist it is (a name of the team).
            stamp_ns: stamp (ns) from which the twist holds.
            twist: (4,) [vx, vy, vz, wz] in the robot's body frame (m/s, rad/s).
            variance: (4,) variances of the twist, or None (the config's fallback).

        Returns:
            None when buffered, else the reason it was refused (also counted).
        """
        r = self._robot.get(robot)
        if r is None:
            self.counters['unknown_robot'] += 1
            return 'unknown_robot'
        checked = self._checked_odometry(stamp_ns, twist, variance)
        if isinstance(checked, str):
            return checked
        stamp, tw, var = checked
        self._push(stamp, _ODOM, (r, tw, var, stamp))
        return None

    def add_sighting(self, observer: str, target: str, stamp_ns: int,
                     z: FloatArray) -> str | None:
        """Buffer observer's range-bearing sighting of target, in observer's frame.

        It is applied at ``stamp_ns - sighting_delay``, as the pair's (estimator.timeline).

        Returns:
            None when buffered, else the reason it was refused (also counted).
        """
        o, t = self._index.get(observer), self._index.get(target)
        if o is None or t is None:
            self.counters['unknown_robot'] += 1
            return 'unknown_robot'
        if o == t:
            self.counters['invalid_sighting'] += 1
            return 'invalid_sighting'
        model = MeasurementModel.RECIPROCAL if t == team_engine.LOCAL \
            else MeasurementModel.RANGE_BEARING
        checked = self._checked_sighting(stamp_ns, z, model, self._noise)
        if isinstance(checked, str):
            return checked
        stamp, values, noise = checked
        self._push(stamp, _SIGHTING, (o, t, values, noise))
        return None

    def advance(self, t_ns: int) -> list[TeamOutcome]:
        """Process every buffered input stamped at or before t_ns, in stamp order.

        Returns:
            The outcome of each sighting processed, in stamp order.
        """
        return cast(list[TeamOutcome], self._advance(t_ns))

    def estimate_at(self, t_ns: int) -> TeamEstimate | None:
        """Return the estimate predicted to t_ns with the held twists; the filter stays put."""
        f = self.filter
        m = 4 * f.n
        x, p = np.empty(m), np.empty((m, m))
        started = np.empty(f.n, dtype=np.int8)
        stamp = team_engine.estimate_at(f.fp, f.ip, f.n, f.fs, f.is_, int(t_ns), x, p, started)
        if stamp == engine.NONE:
            return None
        return TeamEstimate(int(stamp), x.reshape(f.n, 4), p, started.astype(bool))

    def _odometry_step(self, stamp: int, payload: object) -> int:
        robot, twist, variance, holds_from = cast(
            tuple[int, FloatArray, FloatArray | None, int], payload)
        f = self.filter
        return int(team_engine.odometry(f.fp, f.ip, f.n, f.fs, f.is_, stamp, holds_from, robot,
                                        twist, _NO_VARIANCE if variance is None else variance,
                                        variance is not None))

    def _sighting_step(self, stamp: int, payload: object) -> object:
        o, t, z, noise = cast(tuple[int, int, FloatArray, FloatArray], payload)
        f = self.filter
        code, nis = team_engine.sighting(f.fp, f.ip, f.n, f.lost_ns, f.fs, f.is_, stamp,
                                         kernels.RANGE_BEARING, o, t, z, noise, self._nu,
                                         self._s, self._k)
        self._count(code)
        observer = self.local if o == team_engine.LOCAL else self.targets[o]
        target = self.local if t == team_engine.LOCAL else self.targets[t]
        if not self._replaying:
            # a start or restart concerns the robot seen, a heading the observer, the rest both
            names = {target} if code in STARTS else {observer} \
                if code in (team_engine.HEADING_SET, team_engine.HEADING_FORGOTTEN) \
                else {observer, target}
            for name in names - {self.local}:
                self.per_target[name][OUTCOME_NAMES[code]] += 1
        return TeamOutcome(stamp, observer, target, int(code), float(nis))


#: A word for each outcome of a team sighting (diagnostics' per-teammate counts).
OUTCOME_NAMES = {team_engine.ACCEPTED: 'accepted', team_engine.INITIALIZED: 'started',
                 team_engine.RESTARTED: 'restarted', team_engine.REINITIALIZED: 'restarted',
                 team_engine.GATED: 'gated', team_engine.STALE: 'stale',
                 team_engine.BEFORE_START: 'observer not tracked',
                 team_engine.OBSERVER_UNKNOWN: 'observer not tracked',
                 team_engine.INVALID: 'invalid', team_engine.HEADING_SET: 'heading set',
                 team_engine.HEADING_FORGOTTEN: 'heading forgotten'}
