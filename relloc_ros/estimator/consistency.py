"""The filter's self-check from its innovations: windowed NIS against its chi-square band.

Without ground truth the NEES cannot be measured, but a consistent filter's sightings have a
normalized innovation squared ``NIS = nu^T S^-1 nu`` distributed as chi-square with 3 degrees
of freedom (range, azimuth, elevation, or a position), independent from one sighting to the
next. Over a window of W sightings the sum is chi-square with 3W dof, so the window's mean NIS
lies, with probability ``level``, inside::

    [chi2.ppf((1 - level) / 2, 3W) / W,  chi2.ppf((1 + level) / 2, 3W) / W]

A mean above the band says the filter's S is too small for what it sees (overconfident: the
covariance it publishes cannot be trusted); below, S too large (underconfident: the filter
throws information away). Every sighting whose innovation was computed counts, the gated ones
too (leaving them out would hide an overconfident filter, whose large innovations are the
ones gated); reciprocal sightings count as well (3 dof each).

:class:`NisMonitor` is what the node runs: the mean over the last W sightings (sliding, for
/diagnostics), and an alarm when the last ``alarm_windows`` completed windows, each W sightings
apart (disjoint, so independent), were all above the band (overconfident) or all below
(underconfident). :func:`self_check` applies the same rule to a whole recorded run (``relloc
eval``): per window values, and the verdict the node would have reached.

Heading observability (:class:`HeadingObservability`)
    The relative heading is seen only through the target's motion (a position or a
    range-bearing sighting carries theta through the correlation the target's translation
    builds between position and heading) or through reciprocal sightings. A target that does
    not translate, sighted only by the local robot, leaves it unobservable: its variance then
    grows by the process noise and no sighting takes any of it back. The test is on the
    heading variance P_theta_theta (the same entry in the EKF's and the IEKF's error): over
    the sightings of the last ``window_s`` seconds, the fraction of its growth (predictions,
    from one sighting to the next) that the updates removed::

        rho = sum_k (P-_k - P+_k) / sum_k (P-_k - P+_{k-1})

    about 1 in a steady state, above 1 while it converges, and about 0 when nothing is learned
    of the heading; below ``fraction`` (0.5) the heading is reported not observable.
"""
from __future__ import annotations

from collections import deque
import dataclasses
from enum import Enum
import functools
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from relloc_ros.core.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Degrees of freedom of one sighting's NIS.
SIGHTING_DOF = 3
#: Probability mass of the band.
LEVEL = 0.99


class Verdict(Enum):
    """What the innovations say of the filter's covariance."""

    CONSISTENT = 'consistent'
    OVERCONFIDENT = 'overconfident'
    UNDERCONFIDENT = 'underconfident'
    TOO_FEW = 'too few sightings'


@functools.lru_cache(maxsize=64)
def nis_band(window: int, level: float = LEVEL) -> tuple[float, float]:
    """Return the band (lo, hi) of the mean NIS of ``window`` sightings at probability level.

    Raises:
        ConfigError: window < 1 or level outside (0, 1).
    """
    if window < 1 or not 0.0 < level < 1.0:
        raise ConfigError(f'nis_band: window must be >= 1 and level in (0, 1), got {window}, '
                          f'{level}')
    from scipy.stats import chi2
    dof = SIGHTING_DOF * window
    lo, hi = chi2.ppf([(1.0 - level) / 2.0, (1.0 + level) / 2.0], dof)
    return float(lo) / window, float(hi) / window


def _side(mean: float, band: tuple[float, float]) -> int:
    """Return +1 above the band, -1 below, 0 inside."""
    return 1 if mean > band[1] else -1 if mean < band[0] else 0


class NisMonitor:
    """The running self-check of a live filter (module docstring).

    Args:
        window: sightings per window (W).
        alarm_windows: consecutive completed windows outside the band, on one side, that
            raise the alarm.
        level: probability mass of the band.
    """

    def __init__(self, window: int, alarm_windows: int, level: float = LEVEL) -> None:
        """Start with no sightings."""
        if window < 1 or alarm_windows < 1:
            raise ConfigError(f'NisMonitor: window and alarm_windows must be >= 1, got '
                              f'{window}, {alarm_windows}')
        self.window = window
        self.alarm_windows = alarm_windows
        self.band = nis_band(window, level)
        self.reset()

    def reset(self) -> None:
        """Forget every sighting (the filter restarted)."""
        self._recent: deque[float] = deque(maxlen=self.window)
        self._sum = 0.0
        self._in_window = 0
        self._sides: deque[int] = deque(maxlen=self.alarm_windows)
        self.sightings = 0
        self.windows = 0

    def add(self, nis: float) -> None:
        """Count one sighting's NIS (a non-finite value is ignored)."""
        if not math.isfinite(nis) or nis < 0.0:
            return
        self._recent.append(nis)
        self._sum += nis
        self._in_window += 1
        self.sightings += 1
        if self._in_window == self.window:
            self._sides.append(_side(self._sum / self.window, self.band))
            self.windows += 1
            self._sum, self._in_window = 0.0, 0

    @property
    def mean(self) -> float | None:
        """Mean NIS of the last W sightings (None until there are W)."""
        if len(self._recent) < self.window:
            return None
        return float(sum(self._recent) / self.window)

    @property
    def verdict(self) -> Verdict:
        """Return the alarm state: over- or underconfident when the last windows were outside."""
        if len(self._sides) < self.alarm_windows:
            return Verdict.TOO_FEW
        if all(s > 0 for s in self._sides):
            return Verdict.OVERCONFIDENT
        if all(s < 0 for s in self._sides):
            return Verdict.UNDERCONFIDENT
        return Verdict.CONSISTENT

    def values(self) -> tuple[tuple[str, str], ...]:
        """Return the /diagnostics key-value pairs of the self-check."""
        mean = self.mean
        lo, hi = self.band
        return (('NIS window mean', 'n/a' if mean is None else f'{mean:.2f}'),
                ('NIS band', f'{lo:.2f}..{hi:.2f} ({self.window} sightings, '
                 f'{100 * LEVEL:g}%)'),
                ('NIS self-check', self.verdict.value))


@dataclasses.dataclass(frozen=True, eq=False)
class SelfCheck:
    """The self-check of a whole run (:func:`self_check`).

    Attributes:
        window: sightings per window.
        alarm_windows: consecutive windows outside on one side that make a verdict.
        band: (lo, hi) of a window's mean NIS.
        start_ns, end_ns: (K,) stamps of each window's first and last sighting.
        means: (K,) each window's mean NIS.
        verdict: what the node would have reported (:class:`Verdict`).
        mean: the mean NIS over all sightings, with its own band (all_band).
        all_band: (lo, hi) for the mean of every sighting.
        sightings: sightings counted.
    """

    window: int
    alarm_windows: int
    band: tuple[float, float]
    start_ns: IntArray
    end_ns: IntArray
    means: FloatArray
    verdict: Verdict
    mean: float | None
    all_band: tuple[float, float] | None
    sightings: int

    @property
    def inside(self) -> float | None:
        """Fraction of the windows inside the band (None without a window)."""
        if self.means.size == 0:
            return None
        return float(np.mean((self.means >= self.band[0]) & (self.means <= self.band[1])))

    def as_dict(self, per_window: bool = True) -> dict[str, Any]:
        """Return the JSON form (``relloc eval --json``)."""
        out: dict[str, Any] = {
            'verdict': self.verdict.value, 'window': self.window,
            'alarm_windows': self.alarm_windows, 'band': list(self.band),
            'sightings': self.sightings, 'windows': int(self.means.size),
            'windows_inside': self.inside, 'nis_mean': self.mean,
            'nis_mean_band': None if self.all_band is None else list(self.all_band)}
        if per_window:
            out['per_window'] = [
                {'start_s': s * 1e-9, 'end_s': e * 1e-9, 'nis_mean': m}
                for s, e, m in zip(self.start_ns.tolist(), self.end_ns.tolist(),
                                   self.means.tolist())]
        return out


def _runs(sides: npt.NDArray[np.int64], side: int) -> int:
    """Return the longest run of consecutive entries equal to side."""
    best = run = 0
    for s in sides.tolist():
        run = run + 1 if s == side else 0
        best = max(best, run)
    return best


def self_check(stamps_ns: IntArray, nis: FloatArray, window: int, alarm_windows: int,
               level: float = LEVEL) -> SelfCheck:
    """Run the self-check over a recorded run's sightings, in stamp order.

    Args:
        stamps_ns: (M,) stamps of the sightings whose NIS was computed.
        nis: (M,) their NIS (non-finite entries are left out).
        window: sightings per window.
        alarm_windows: consecutive windows outside the band, on one side, that make a verdict.
        level: probability mass of the band.

    Returns:
        Per window values and the verdict: over- or underconfident when the run holds
        ``alarm_windows`` consecutive windows above (below) the band, as the node would have
        warned (both: the side with more windows outside), consistent otherwise, too few
        sightings when there are fewer than ``alarm_windows`` windows.
    """
    if window < 1 or alarm_windows < 1:
        raise ConfigError(f'self_check: window and alarm_windows must be >= 1, got {window}, '
                          f'{alarm_windows}')
    ok = np.isfinite(nis) & (nis >= 0.0)
    order = np.argsort(stamps_ns[ok], kind='stable')
    stamps, values = stamps_ns[ok][order], nis[ok][order]
    k = values.size // window
    band = nis_band(window, level)
    means = values[:k * window].reshape(k, window).mean(axis=1) if k else np.zeros(0)
    starts = stamps[:k * window:window] if k else np.zeros(0, dtype=np.int64)
    ends = stamps[window - 1:k * window:window] if k else np.zeros(0, dtype=np.int64)
    sides = np.array([_side(float(m), band) for m in means], dtype=np.int64)
    if k < alarm_windows:
        verdict = Verdict.TOO_FEW
    else:
        over, under = _runs(sides, 1) >= alarm_windows, _runs(sides, -1) >= alarm_windows
        if over and under:
            over = int(np.sum(sides > 0)) >= int(np.sum(sides < 0))
            under = not over
        verdict = (Verdict.OVERCONFIDENT if over else Verdict.UNDERCONFIDENT if under
                   else Verdict.CONSISTENT)
    return SelfCheck(window, alarm_windows, band, starts, ends, means, verdict,
                     float(values.mean()) if values.size else None,
                     nis_band(int(values.size), level) if values.size else None,
                     int(values.size))


#: Seconds of recent sightings over which the heading's observability is judged.
OBSERVABILITY_WINDOW_S = 10.0
#: Below this fraction of the heading variance's growth removed by the sightings, the heading
#: is not observable.
OBSERVABLE_FRACTION = 0.5
#: Fewest sightings in the window for a judgement.
OBSERVABILITY_MIN_SIGHTINGS = 5


class HeadingObservability:
    """Whether the recent sightings inform the relative heading (module docstring).

    Args:
        window_s: seconds of sightings judged.
        fraction: the least fraction of the heading variance's growth the sightings must
            remove.
    """

    def __init__(self, window_s: float = OBSERVABILITY_WINDOW_S,
                 fraction: float = OBSERVABLE_FRACTION) -> None:
        """Start with no sightings."""
        self.window_ns = int(window_s * 1e9)
        self.window_s = window_s
        self.fraction_needed = fraction
        self.reset()

    def reset(self) -> None:
        """Forget every sighting (a restart, a new state)."""
        self._rows: deque[tuple[int, float, float]] = deque()
        self._last_after: float | None = None

    def add(self, stamp_ns: int, before: float, after: float) -> None:
        """Count one sighting: the heading variance before its update and after it.

        A gated sighting has after == before. The first sighting after a reset only sets the
        baseline.
        """
        if not (math.isfinite(before) and math.isfinite(after)):
            self.reset()
            return
        if self._last_after is not None:
            self._rows.append((stamp_ns, max(before - self._last_after, 0.0),
                               max(before - after, 0.0)))
        self._last_after = after
        while self._rows and self._rows[0][0] < stamp_ns - self.window_ns:
            self._rows.popleft()

    def restart(self, variance: float) -> None:
        """Set a new baseline (the filter started again, or was set) with this variance."""
        self.reset()
        self._last_after = variance if math.isfinite(variance) else None

    @property
    def fraction(self) -> float | None:
        """Return rho over the window (None: too few sightings, or no growth to judge)."""
        if len(self._rows) < OBSERVABILITY_MIN_SIGHTINGS:
            return None
        growth = sum(r[1] for r in self._rows)
        if growth <= 1e-15:
            return None
        return sum(r[2] for r in self._rows) / growth

    @property
    def observable(self) -> bool | None:
        """Whether the heading is observable from the recent sightings (None: undecided)."""
        rho = self.fraction
        return None if rho is None else rho >= self.fraction_needed

    def values(self) -> tuple[tuple[str, str], ...]:
        """Return the /diagnostics key-value pair."""
        rho = self.fraction
        if rho is None:
            text = 'unknown (too few sightings, or a variance that does not grow)'
        else:
            text = (f'{"yes" if rho >= self.fraction_needed else "no"} (the sightings of the '
                    f'last {self.window_s:g} s removed {100 * min(rho, 9.99):.0f}% of the '
                    "heading variance's growth)")
        return (('heading observable', text),)
