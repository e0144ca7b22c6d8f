"""The filter's self-check from its innovations: windowed NIS, and a score test of P's scale.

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

The scale of P (:func:`pscale_z`)
    The NIS mean moves little when P alone is too large: at high sighting rates the sighting
    noise N dominates ``S = H P H^T + N``. A score test of the scale of P sees it: model each
    innovation as N(0, S(a)), ``S(a) = a M + N`` with ``M = H P H^T`` (in the filter's own
    measurement coordinates, at the prior the update linearized at), and test a = 1. Each
    sighting gives the score and Fisher information of a at 1 (filters.kernels.scale_score)::

        g = (nu^T S^-1 M S^-1 nu - tr(S^-1 M)) / 2,    I = tr(S^-1 M S^-1 M) / 2

    and over sightings ``Z = sum g / sqrt(sum I)`` is about standard normal when the filter is
    consistent, negative when P is too large (underconfident), positive when too small. One
    window of W sightings is far too short for it (on the shipped bags with the process noise
    over-stated 10x, 20 sightings give a median Z of -0.6, all 599 -3.2 to -3.6), so Z is
    taken over its own, longer, window: the last ``pscale_window`` sightings with a score (all
    of them until there are that many; docs/design.md 4.3 says why 1000). It is checked
    whenever a window of W sightings completes; ``alarm_windows`` consecutive checks with Z
    below ``-pscale_bound()`` (the standard normal's (1 - level) / 2 quantile, -2.58 at 0.99)
    say underconfident, above ``+pscale_bound()`` overconfident. Sightings taken on a gain
    table (iekf_scheduled) have no score (no covariance is propagated there); they still count
    for the NIS.

The verdict combines both: overconfident when the NIS says so (its windows above the band) or
the P-scale check does (Z above its bound), else underconfident when either says so (the NIS
below its band, Z below its bound), else consistent; too few sightings before
``alarm_windows`` windows. (Overconfident first: a published covariance that is too small is
the fault that misleads whoever uses it.)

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
from statistics import NormalDist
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
#: Sightings the P-scale statistic is taken over (EstimatorConfig.pscale_window's default).
PSCALE_WINDOW = 1000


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


@functools.lru_cache(maxsize=16)
def pscale_bound(level: float = LEVEL) -> float:
    """Return the bound b of the P-scale Z: ``P(|Z| > b) = 1 - level`` for a standard normal Z.

    Raises:
        ConfigError: level outside (0, 1).
    """
    if not 0.0 < level < 1.0:
        raise ConfigError(f'pscale_bound: level must be in (0, 1), got {level}')
    return NormalDist().inv_cdf((1.0 + level) / 2.0)


def pscale_z(score: FloatArray, information: FloatArray) -> float | None:
    """Return ``Z = sum g / sqrt(sum I)`` over the sightings (module docstring).

    Args:
        score: (M,) each sighting's score g of the scale of H P H^T at 1.
        information: (M,) its Fisher information I.

    Returns:
        Z over the entries where both are finite (and I >= 0); None when there is none, or
        no information.
    """
    g, i = np.asarray(score, dtype=np.float64), np.asarray(information, dtype=np.float64)
    ok = np.isfinite(g) & np.isfinite(i) & (i >= 0.0)
    total = float(np.sum(i[ok]))
    if not total > 0.0:
        return None
    return float(np.sum(g[ok])) / math.sqrt(total)


def _pscale_side(z: float | None, bound: float) -> int:
    """Return +1 above +bound, -1 below -bound, 0 inside (or no Z)."""
    if z is None:
        return 0
    return 1 if z > bound else -1 if z < -bound else 0


def combine(nis: Verdict, pscale: Verdict) -> Verdict:
    """Return the verdict of both checks (module docstring): overconfident first."""
    if Verdict.OVERCONFIDENT in (nis, pscale):
        return Verdict.OVERCONFIDENT
    if Verdict.UNDERCONFIDENT in (nis, pscale):
        return Verdict.UNDERCONFIDENT
    return nis


class NisMonitor:
    """The running self-check of a live filter: NIS and the scale of P (module docstring).

    Args:
        window: sightings per window (W).
        alarm_windows: consecutive completed windows outside the band (or P-scale checks
            beyond the bound), on one side, that raise the alarm.
        level: probability mass of the band (and of the P-scale bound).
        pscale_window: the sightings with a score the P-scale Z is taken over (the last ones).
    """

    def __init__(self, window: int, alarm_windows: int, level: float = LEVEL,
                 pscale_window: int = PSCALE_WINDOW) -> None:
        """Start with no sightings."""
        if window < 1 or alarm_windows < 1 or pscale_window < 1:
            raise ConfigError(f'NisMonitor: window, alarm_windows and pscale_window must be '
                              f'>= 1, got {window}, {alarm_windows}, {pscale_window}')
        self.window = window
        self.alarm_windows = alarm_windows
        self.level = level
        self.band = nis_band(window, level)
        self.pscale_window = pscale_window
        self.pscale_bound = pscale_bound(level)
        self.reset()

    def reset(self) -> None:
        """Forget every sighting (the filter restarted)."""
        self._recent: deque[float] = deque(maxlen=self.window)
        self._sum = 0.0
        self._in_window = 0
        self._sides: deque[int] = deque(maxlen=self.alarm_windows)
        self._scores: deque[tuple[float, float]] = deque(maxlen=self.pscale_window)
        self._pscale_sides: deque[int] = deque(maxlen=self.alarm_windows)
        self.pscale_z: float | None = None
        self.scored = 0
        self.sightings = 0
        self.windows = 0

    def add(self, nis: float, score: float = math.nan, information: float = math.nan) -> None:
        """Count one sighting: its NIS, and its P-scale score and information if it has them.

        A non-finite or negative NIS is ignored (the sighting with it); a NaN score leaves the
        sighting out of the P-scale statistic only. Each completed window of W sightings also
        checks the P-scale Z over the last ``pscale_window`` scores (:attr:`pscale_z`).
        """
        if not math.isfinite(nis) or nis < 0.0:
            return
        self._recent.append(nis)
        self._sum += nis
        self._in_window += 1
        self.sightings += 1
        if math.isfinite(score) and math.isfinite(information) and information >= 0.0:
            self._scores.append((score, information))
            self.scored += 1
        if self._in_window == self.window:
            self._sides.append(_side(self._sum / self.window, self.band))
            self.windows += 1
            self._sum, self._in_window = 0.0, 0
            self.pscale_z = self._current_z()
            self._pscale_sides.append(_pscale_side(self.pscale_z, self.pscale_bound))

    def _current_z(self) -> float | None:
        """Return Z over the kept scores (None without information)."""
        total = sum(i for _, i in self._scores)
        if not total > 0.0:
            return None
        return sum(g for g, _ in self._scores) / math.sqrt(total)

    @property
    def mean(self) -> float | None:
        """Mean NIS of the last W sightings (None until there are W)."""
        if len(self._recent) < self.window:
            return None
        return float(sum(self._recent) / self.window)

    @property
    def nis_verdict(self) -> Verdict:
        """Return the NIS alarm: over- or underconfident when the last windows were outside."""
        return _alarm(self._sides, self.alarm_windows)

    @property
    def pscale_verdict(self) -> Verdict:
        """Return the P-scale alarm: over- or underconfident when the last checks were beyond.

        Too few sightings until ``alarm_windows`` windows have completed, or while no sighting
        has had a score.
        """
        if not self.scored:
            return Verdict.TOO_FEW
        return _alarm(self._pscale_sides, self.alarm_windows)

    @property
    def verdict(self) -> Verdict:
        """Return the alarm state of both checks (:func:`combine`)."""
        return combine(self.nis_verdict, self.pscale_verdict)

    def values(self) -> tuple[tuple[str, str], ...]:
        """Return the /diagnostics key-value pairs of the self-check.

        ``NIS self-check`` and ``P-scale self-check`` are each check's own alarm,
        ``self-check`` the two combined (:func:`combine`); ``P-scale Z`` is the Z of the last
        check (the last completed window).
        """
        mean = self.mean
        lo, hi = self.band
        z = self.pscale_z
        return (('NIS window mean', 'n/a' if mean is None else f'{mean:.2f}'),
                ('NIS band', f'{lo:.2f}..{hi:.2f} ({self.window} sightings, '
                 f'{100 * self.level:g}%)'),
                ('NIS self-check', self.nis_verdict.value),
                ('P-scale Z', 'n/a' if z is None else f'{z:.2f}'),
                ('P-scale bound', f'{-self.pscale_bound:.2f}..{self.pscale_bound:.2f} (last '
                 f'{self.pscale_window} sightings, {100 * self.level:g}%)'),
                ('P-scale self-check', self.pscale_verdict.value),
                ('self-check', self.verdict.value))


def _alarm(sides: deque[int], alarm_windows: int) -> Verdict:
    """Return over- (under)confident when the last alarm_windows sides are all +1 (-1)."""
    if len(sides) < alarm_windows:
        return Verdict.TOO_FEW
    if all(s > 0 for s in sides):
        return Verdict.OVERCONFIDENT
    if all(s < 0 for s in sides):
        return Verdict.UNDERCONFIDENT
    return Verdict.CONSISTENT


@dataclasses.dataclass(frozen=True, eq=False)
class SelfCheck:
    """The self-check of a whole run (:func:`self_check`).

    Attributes:
        window: sightings per window.
        alarm_windows: consecutive windows outside on one side that make a verdict.
        band: (lo, hi) of a window's mean NIS.
        start_ns, end_ns: (K,) stamps of each window's first and last sighting.
        means: (K,) each window's mean NIS.
        verdict: what the node would have reported, both checks combined (:func:`combine`).
        mean: the mean NIS over all sightings, with its own band (all_band).
        all_band: (lo, hi) for the mean of every sighting.
        sightings: sightings counted.
        nis_verdict: the NIS check's own verdict.
        pscale_window: the sightings with a score each P-scale Z is taken over (the last ones).
        pscale_bound: the bound of the P-scale Z (+- that).
        pscale_z: (K,) the P-scale Z checked as each window completed (NaN: no score yet).
        pscale_verdict: the P-scale check's own verdict.
        pscale_all: the P-scale Z over every sighting with a score (None without one).
        scored: the sightings with a score.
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
    nis_verdict: Verdict = Verdict.TOO_FEW
    pscale_window: int = PSCALE_WINDOW
    pscale_bound: float = dataclasses.field(default_factory=pscale_bound)
    pscale_z: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(0))
    pscale_verdict: Verdict = Verdict.TOO_FEW
    pscale_all: float | None = None
    scored: int = 0

    @property
    def inside(self) -> float | None:
        """Fraction of the windows inside the band (None without a window)."""
        if self.means.size == 0:
            return None
        return float(np.mean((self.means >= self.band[0]) & (self.means <= self.band[1])))

    @property
    def pscale_inside(self) -> float | None:
        """Fraction of the P-scale checks with Z inside its bound (None without a check)."""
        z = self.pscale_z[np.isfinite(self.pscale_z)]
        if z.size == 0:
            return None
        return float(np.mean(np.abs(z) <= self.pscale_bound))

    def as_dict(self, per_window: bool = True) -> dict[str, Any]:
        """Return the JSON form (``relloc eval --json``)."""
        out: dict[str, Any] = {
            'verdict': self.verdict.value, 'window': self.window,
            'alarm_windows': self.alarm_windows, 'band': list(self.band),
            'sightings': self.sightings, 'windows': int(self.means.size),
            'windows_inside': self.inside, 'nis_mean': self.mean,
            'nis_mean_band': None if self.all_band is None else list(self.all_band),
            'nis_verdict': self.nis_verdict.value,
            'pscale': {'verdict': self.pscale_verdict.value, 'window': self.pscale_window,
                       'bound': self.pscale_bound, 'z_all': self.pscale_all,
                       'scored': self.scored, 'checks_inside': self.pscale_inside}}
        if per_window:
            out['per_window'] = [
                {'start_s': s * 1e-9, 'end_s': e * 1e-9, 'nis_mean': m,
                 'pscale_z': z if math.isfinite(z) else None}
                for s, e, m, z in zip(self.start_ns.tolist(), self.end_ns.tolist(),
                                      self.means.tolist(), self.pscale_z.tolist())]
        return out


def _runs(sides: npt.NDArray[np.int64], side: int) -> int:
    """Return the longest run of consecutive entries equal to side."""
    best = run = 0
    for s in sides.tolist():
        run = run + 1 if s == side else 0
        best = max(best, run)
    return best


def _run_verdict(sides: npt.NDArray[np.int64], alarm_windows: int) -> Verdict:
    """Return the verdict of a run's sides: a run of alarm_windows on one side (module doc).

    Both sides: the one with more entries outside. Fewer than alarm_windows sides: too few.
    """
    if sides.size < alarm_windows:
        return Verdict.TOO_FEW
    over, under = _runs(sides, 1) >= alarm_windows, _runs(sides, -1) >= alarm_windows
    if over and under:
        over = int(np.sum(sides > 0)) >= int(np.sum(sides < 0))
        under = not over
    return (Verdict.OVERCONFIDENT if over else Verdict.UNDERCONFIDENT if under
            else Verdict.CONSISTENT)


def pscale_checks(scores: FloatArray, window: int, pscale_window: int) -> FloatArray:
    """Return the P-scale Z a live monitor checks as each window of sightings completes.

    Args:
        scores: (M, 2) each sighting's score and information, in the order taken (NaN: none).
        window: sightings per window (W).
        pscale_window: the sightings with a score each Z is taken over (the last ones).

    Returns:
        (M // W,) Z after sightings W, 2W, ...: over the last pscale_window sightings with a
        score among them (NaN where none has one).
    """
    sc = np.asarray(scores, dtype=np.float64).reshape(-1, 2)
    ok = np.isfinite(sc[:, 0]) & np.isfinite(sc[:, 1]) & (sc[:, 1] >= 0.0)
    g, i = np.where(ok, sc[:, 0], 0.0), np.where(ok, sc[:, 1], 0.0)
    cum_g = np.concatenate([[0.0], np.cumsum(g)])
    cum_i = np.concatenate([[0.0], np.cumsum(i)])
    # row r of the scored ones: its position in the run (the window's start is by count)
    where = np.flatnonzero(ok)
    ends = np.arange(window, sc.shape[0] + 1, window)
    out = np.full(ends.size, np.nan)
    for k, n in enumerate(ends.tolist()):
        seen = int(np.searchsorted(where, n))  # scored among the first n
        if seen == 0:
            continue
        first = int(where[max(seen - pscale_window, 0)])  # the oldest kept one
        info = cum_i[n] - cum_i[first]
        if info > 0.0:
            out[k] = (cum_g[n] - cum_g[first]) / math.sqrt(info)
    return out


def self_check(stamps_ns: IntArray, nis: FloatArray, window: int, alarm_windows: int,
               level: float = LEVEL, scores: FloatArray | None = None,
               pscale_window: int = PSCALE_WINDOW) -> SelfCheck:
    """Run the self-check over a recorded run's sightings, in stamp order.

    Args:
        stamps_ns: (M,) stamps of the sightings whose NIS was computed.
        nis: (M,) their NIS (non-finite entries are left out, with their scores).
        window: sightings per window.
        alarm_windows: consecutive windows outside the band (P-scale checks beyond the bound),
            on one side, that make a verdict.
        level: probability mass of the band and of the P-scale bound.
        scores: (M, 2) their P-scale score and information (NaN: none), or None (no P-scale
            check: its verdict is too few sightings).
        pscale_window: the sightings with a score the P-scale Z is taken over.

    Returns:
        Per window values and the verdicts. The NIS check's: over- or underconfident when the
        run holds ``alarm_windows`` consecutive windows above (below) the band, as the node
        would have warned (both: the side with more windows outside), consistent otherwise,
        too few sightings when there are fewer than ``alarm_windows`` windows; the P-scale
        check's the same over its checks (:func:`pscale_checks`) beyond +- the bound; the
        verdict both combined (:func:`combine`).
    """
    if window < 1 or alarm_windows < 1 or pscale_window < 1:
        raise ConfigError(f'self_check: window, alarm_windows and pscale_window must be >= 1, '
                          f'got {window}, {alarm_windows}, {pscale_window}')
    ok = np.isfinite(nis) & (nis >= 0.0)
    order = np.argsort(stamps_ns[ok], kind='stable')
    stamps, values = stamps_ns[ok][order], nis[ok][order]
    sc = (np.full((values.size, 2), np.nan) if scores is None
          else np.asarray(scores, dtype=np.float64).reshape(-1, 2)[ok][order])
    k = values.size // window
    band = nis_band(window, level)
    means = values[:k * window].reshape(k, window).mean(axis=1) if k else np.zeros(0)
    starts = stamps[:k * window:window] if k else np.zeros(0, dtype=np.int64)
    ends = stamps[window - 1:k * window:window] if k else np.zeros(0, dtype=np.int64)
    sides = np.array([_side(float(m), band) for m in means], dtype=np.int64)
    nis_verdict = _run_verdict(sides, alarm_windows)
    bound = pscale_bound(level)
    checks = pscale_checks(sc, window, pscale_window)
    pscale_sides = np.array([_pscale_side(None if math.isnan(z) else z, bound)
                             for z in checks.tolist()], dtype=np.int64)
    scored = np.isfinite(sc[:, 0]) & np.isfinite(sc[:, 1])
    pscale_verdict = (_run_verdict(pscale_sides, alarm_windows) if np.any(scored)
                      else Verdict.TOO_FEW)
    return SelfCheck(window, alarm_windows, band, starts, ends, means,
                     combine(nis_verdict, pscale_verdict),
                     float(values.mean()) if values.size else None,
                     nis_band(int(values.size), level) if values.size else None,
                     int(values.size), nis_verdict, pscale_window, bound, checks,
                     pscale_verdict, pscale_z(sc[:, 0], sc[:, 1]), int(np.sum(scored)))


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
