"""Velocity schedules: the piecewise-constant body twists both robots are commanded to hold.

A schedule is a table of K rows. Row k starts at ``starts_s[k]`` (s, relative to the start of the
run; the first row starts at 0) and holds until the next row starts (the last row holds for
ever). Each row gives the local robot's and the target robot's body twist ``[vx, vy, vz, wz]``
(m/s, rad/s, in the robot's own body frame).

The named scenarios are the paper's simulated study (De Silva et al. 2014, section IV;
docs/design.md section 1):

- ``permanent``: v_lx = 0.5 m/s, w_l = -0.5 rad/s, v_ix = 0.5 m/s, w_i = 0.5 rad/s throughout
  (the invariants v_i, w_i are constant, so the IEKF gains settle).
- ``non_permanent``: the local robot as above; the target's (v_ix, w_i) goes through
  (0.8, 0.8), (0.8, -0.8), (-0.8, -0.8), (-0.8, 0.8) in four equal windows.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
import numpy.typing as npt

from relloc_ros.core.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

#: Columns of one schedule row: start time (s), local twist (4), target twist (4).
ROW_COLUMNS: tuple[str, ...] = (
    't_start', 'vlx', 'vly', 'vlz', 'wl', 'vix', 'viy', 'viz', 'wi')
ROW_LENGTH = len(ROW_COLUMNS)

#: Names accepted by :meth:`VelocitySchedule.by_name`.
SCENARIO_NAMES: tuple[str, ...] = ('permanent', 'non_permanent')

_PERMANENT_LOCAL = (0.5, 0.0, 0.0, -0.5)
_PERMANENT_TARGET = (0.5, 0.0, 0.0, 0.5)
_NON_PERMANENT_TARGET = ((0.8, 0.8), (0.8, -0.8), (-0.8, -0.8), (-0.8, 0.8))


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class VelocitySchedule:
    """Piecewise-constant body twists of both robots.

    Attributes:
        starts_s: (K,) start time of each row (s from the start of the run), strictly
            ascending, ``starts_s[0] == 0``.
        local: (K, 4) local robot's body twist [vx, vy, vz, wz] per row (m/s, rad/s, local
            body frame).
        target: (K, 4) target robot's body twist per row (m/s, rad/s, target body frame).

    Raises:
        ConfigError: on a wrong shape, a non-finite value, start times that are not strictly
            ascending, or a first start time other than 0.
    """

    starts_s: FloatArray
    local: FloatArray
    target: FloatArray

    def __post_init__(self) -> None:
        """Validate and freeze the arrays (copies, read-only)."""
        starts = np.array(self.starts_s, dtype=np.float64, copy=True)
        local = np.array(self.local, dtype=np.float64, copy=True)
        target = np.array(self.target, dtype=np.float64, copy=True)
        if starts.ndim != 1 or starts.size == 0:
            raise ConfigError(
                f'schedule starts_s must be a non-empty 1-D array, got shape {starts.shape}')
        k = starts.size
        for name, arr in (('local', local), ('target', target)):
            if arr.shape != (k, 4):
                raise ConfigError(
                    f'schedule {name} must have shape ({k}, 4) (one [vx, vy, vz, wz] per '
                    f'row), got {arr.shape}')
        for name, arr in (('starts_s', starts), ('local', local), ('target', target)):
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f'schedule {name} must be finite, got {arr.tolist()}')
        if starts[0] != 0.0:
            raise ConfigError(f'schedule starts_s[0] must be 0, got {starts[0]}')
        if k > 1 and not np.all(np.diff(starts) > 0.0):
            raise ConfigError(
                f'schedule starts_s must be strictly ascending, got {starts.tolist()}')
        object.__setattr__(self, 'starts_s', _readonly(starts))
        object.__setattr__(self, 'local', _readonly(local))
        object.__setattr__(self, 'target', _readonly(target))

    def __eq__(self, other: object) -> bool:
        """Compare element-wise (the dataclass default would compare arrays ambiguously)."""
        if not isinstance(other, VelocitySchedule):
            return NotImplemented
        return bool(
            np.array_equal(self.starts_s, other.starts_s)
            and np.array_equal(self.local, other.local)
            and np.array_equal(self.target, other.target))

    def __hash__(self) -> int:
        """Hash the table's bytes (consistent with ``__eq__``)."""
        return hash((self.starts_s.tobytes(), self.local.tobytes(), self.target.tobytes()))

    def at(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """Return the twists commanded at time ``t_s``.

        Args:
            t_s: time (s from the start of the run). Times before 0 get the first row.

        Returns:
            (local, target): (4,) body twists [vx, vy, vz, wz] (m/s, rad/s), copies.
        """
        k = self._row(np.array([t_s], dtype=np.float64))[0]
        return self.local[k].copy(), self.target[k].copy()

    def sample(self, t_s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Vectorized :meth:`at`.

        Args:
            t_s: (N,) times (s from the start of the run).

        Returns:
            (local, target): (N, 4) body twists (m/s, rad/s).
        """
        rows = self._row(np.atleast_1d(np.asarray(t_s, dtype=np.float64)))
        return self.local[rows], self.target[rows]

    def _row(self, t_s: FloatArray) -> npt.NDArray[np.intp]:
        rows = np.searchsorted(self.starts_s, t_s, side='right') - 1
        return np.asarray(np.maximum(rows, 0), dtype=np.intp)

    def to_rows(self) -> list[list[float]]:
        """Return the table as rows ``[t_start, vlx, vly, vlz, wl, vix, viy, viz, wi]``."""
        table = np.column_stack([self.starts_s, self.local, self.target])
        return [[float(v) for v in row] for row in table]

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]] | npt.ArrayLike) -> VelocitySchedule:
        """Build a schedule from rows ``[t_start, vlx, vly, vlz, wl, vix, viy, viz, wi]``.

        Args:
            rows: (K, 9) table; t_start in s, velocities in m/s, yaw rates in rad/s.

        Returns:
            The schedule.

        Raises:
            ConfigError: if the table is not (K, 9) numbers or fails the schedule checks.
        """
        try:
            table = np.array(rows, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ConfigError(
                f'schedule rows must be a (K, {ROW_LENGTH}) table of numbers: {err}') from err
        if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] != ROW_LENGTH:
            raise ConfigError(
                f'schedule rows must have shape (K, {ROW_LENGTH}) with columns '
                f'{list(ROW_COLUMNS)}, got {table.shape}')
        return cls(starts_s=table[:, 0], local=table[:, 1:5], target=table[:, 5:9])

    @classmethod
    def from_flat(cls, values: Sequence[float] | npt.ArrayLike) -> VelocitySchedule:
        """Build a schedule from a flat list of rows, as a ROS ``double[]`` parameter holds it.

        Args:
            values: (9 K,) concatenated rows ``[t_start, vlx, vly, vlz, wl, vix, viy, viz, wi]``.

        Returns:
            The schedule.

        Raises:
            ConfigError: if the length is not a positive multiple of 9 or the rows are invalid.
        """
        flat = np.array(values, dtype=np.float64).ravel()
        if flat.size == 0 or flat.size % ROW_LENGTH != 0:
            raise ConfigError(
                f'a flat schedule must hold a positive multiple of {ROW_LENGTH} values '
                f'{list(ROW_COLUMNS)}, got {flat.size}')
        return cls.from_rows(flat.reshape(-1, ROW_LENGTH))

    @classmethod
    def permanent(cls) -> VelocitySchedule:
        """Return the paper's permanent trajectory (constant twists, both robots on circles).

        Local: v_lx = 0.5 m/s, w_l = -0.5 rad/s; target: v_ix = 0.5 m/s, w_i = 0.5 rad/s.
        """
        return cls(
            starts_s=np.zeros(1),
            local=np.array([_PERMANENT_LOCAL]),
            target=np.array([_PERMANENT_TARGET]))

    @classmethod
    def non_permanent(cls, duration_s: float = 30.0) -> VelocitySchedule:
        """Return the paper's non-permanent trajectory.

        The local robot moves as in :meth:`permanent`; the target's (v_ix, w_i) goes through
        (0.8, 0.8), (0.8, -0.8), (-0.8, -0.8), (-0.8, 0.8) (m/s, rad/s) in four equal windows
        of ``duration_s / 4``.

        Args:
            duration_s: length of the run (s), > 0.

        Raises:
            ConfigError: if ``duration_s`` is not a positive finite number.
        """
        if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s)
                and duration_s > 0.0):
            raise ConfigError(f'duration_s must be a positive finite number, got {duration_s!r}')
        n = len(_NON_PERMANENT_TARGET)
        starts = np.arange(n, dtype=np.float64) * (float(duration_s) / n)
        local = np.tile(np.array(_PERMANENT_LOCAL), (n, 1))
        target = np.array([[v, 0.0, 0.0, w] for v, w in _NON_PERMANENT_TARGET])
        return cls(starts_s=starts, local=local, target=target)

    @classmethod
    def by_name(cls, name: str, duration_s: float = 30.0) -> VelocitySchedule:
        """Return a named scenario.

        Args:
            name: one of :data:`SCENARIO_NAMES` ('permanent', 'non_permanent').
            duration_s: length of the run (s); used by 'non_permanent' to size its windows.

        Raises:
            ConfigError: on an unknown name (the message lists the allowed names).
        """
        if name == 'permanent':
            return cls.permanent()
        if name == 'non_permanent':
            return cls.non_permanent(duration_s)
        raise ConfigError(
            f'unknown scenario {name!r}; allowed: {", ".join(SCENARIO_NAMES)}')
