"""The figures of one filter over the runs of a Monte Carlo study, and each run's start.

Summary columns (per filter, over the runs)
    position / heading RMSE: over all runs and samples of the second half of the run.
    NEES: of the local-frame error [p - p_hat, wrap(theta - theta_hat)] (dof 4) against the
        published covariance; ``nees_mean`` averages runs and second-half samples; the band is
        the two-sided 95% chi-square band of the mean over the runs.
    runs in 95%: the fraction of runs whose NEES at the final sample lies below the 95%
        chi-square quantile (independent across runs: about 0.95 for a consistent filter).
    gain spread: median over runs of the largest (max - min) of a gain entry over the last 5 s.
    converged: runs whose position RMSE over the last 5 s is below CONVERGED_POSITION_M and
        heading RMSE below CONVERGED_HEADING_RAD.
    The start (:func:`start_figures`, every filter of a study that asks for them): heading
        RMSE over the first START_WINDOW_S of every run, and the time to converge, the median
        over runs of the first time (s from the run's start) from which the heading error
        stays below CONVERGED_HEADING_RAD for SETTLED_S (a run that never does counts its
        whole length).
    The scheduled observer only (RunTrace.mode given): scheduled fraction, the share of the
        second half's samples on the table's gains; first switch, the median time (s from
        the run's start) of each run's first switch to the table; switches back, the mean
        number per run of hand-backs to the full IEKF.
"""
from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.eval import metrics
from relloc_ros.eval.replay import RunTrace

FloatArray = npt.NDArray[np.float64]

#: Position RMSE (m) over the last 5 s below which a run counts as converged.
CONVERGED_POSITION_M = 0.5
#: Heading RMSE (rad) over the last 5 s below which a run counts as converged.
CONVERGED_HEADING_RAD = 0.5
#: Length (s) of the final window for gain spread and convergence.
FINAL_WINDOW_S = 5.0
#: Length (s) of the first window, whose heading RMSE a study reports.
START_WINDOW_S = 10.0
#: How long (s) the heading error stays below CONVERGED_HEADING_RAD once converged.
SETTLED_S = 5.0
INIT_MODES = ('random', 'truth', 'sighting')


def start_state(config: EstimatorConfig, truth0: FloatArray, init: str,
                rng: np.random.Generator) -> FloatArray | None:
    """Return one run's initial estimate (4,), or None when it starts from the first sighting.

    Args:
        config: the filter configuration (its initial_covariance).
        truth0: (4,) the run's true initial state.
        init: 'random' (the truth plus a draw from initial_covariance, so the start is
            consistent), 'truth', or 'sighting' (start from the first sighting).
        rng: draws the random start.
    """
    if init == 'sighting':
        return None
    x0 = np.array(truth0, dtype=np.float64)
    if init == 'random':
        x0 = x0 + rng.normal(0.0, np.sqrt(np.array(config.initial_covariance)))
    elif init != 'truth':
        raise ValueError(f'init: {init!r} is not one of {INIT_MODES}')
    return x0


@dataclasses.dataclass(frozen=True)
class FilterSummary:
    """Monte Carlo figures of one filter configuration (module docstring)."""

    label: str
    runs: int
    position_rmse_m: float
    heading_rmse_deg: float
    nees_mean: float
    nees_band_95: tuple[float, float]
    runs_in_95: float
    gain_spread: float
    converged: int
    rejected: int
    scheduled_fraction: float | None = None
    first_switch_s: float | None = None
    switches_back: float | None = None
    start_heading_rmse_deg: float | None = None
    converge_time_s: float | None = None

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        d = dataclasses.asdict(self)
        d['nees_band_95'] = list(self.nees_band_95)
        return d


def summarize(label: str, traces: Sequence[RunTrace], duration_s: float,
              start_ns: int = 0) -> FilterSummary:
    """Summarize runs of one filter (module docstring)."""
    half_ns = start_ns + int(duration_s * 0.5e9)
    sq_p: list[FloatArray] = []
    sq_h: list[FloatArray] = []
    nees_half: list[FloatArray] = []
    final_inside = 0
    spreads: list[float] = []
    converged = 0
    q95 = metrics.chi2_quantile(0.95, 4)
    for tr in traces:
        err = tr.errors
        nees = tr.nees
        half = tr.stamps_ns >= half_ns
        sq_p.append(np.sum(err[half, :3] ** 2, axis=1))
        sq_h.append(err[half, 3] ** 2)
        nees_half.append(nees[half])
        final_inside += int(nees[-1] <= q95)
        last = tr.stamps_ns >= tr.stamps_ns[-1] - int(FINAL_WINDOW_S * 1e9)
        if (metrics.position_rmse(err[last]) < CONVERGED_POSITION_M
                and metrics.heading_rmse(err[last]) < CONVERGED_HEADING_RAD):
            converged += 1
        if tr.gain_stamps_ns.size >= 2:
            spreads.append(metrics.gain_spread(tr.gain_stamps_ns, tr.gains, FINAL_WINDOW_S))
    n = len(traces)
    schedule: dict[str, float | None] = {}
    if traces and all(t.mode is not None for t in traces):
        on, firsts, backs = [], [], []
        for tr in traces:
            assert tr.mode is not None
            half = tr.stamps_ns >= half_ns
            on.append(tr.mode[half])
            entered = np.flatnonzero(tr.mode)
            if entered.size:
                firsts.append((tr.stamps_ns[entered[0]] - start_ns) * 1e-9)
            backs.append(int(np.count_nonzero(np.diff(tr.mode.astype(np.int64)) < 0)))
        schedule = {'scheduled_fraction': float(np.mean(np.concatenate(on))),
                    'first_switch_s': float(np.median(firsts)) if firsts else math.nan,
                    'switches_back': float(np.mean(backs))}
    return FilterSummary(
        label=label, runs=n,
        position_rmse_m=float(math.sqrt(np.mean(np.concatenate(sq_p)))),
        heading_rmse_deg=float(math.degrees(math.sqrt(np.mean(np.concatenate(sq_h))))),
        nees_mean=float(np.mean(np.concatenate(nees_half))),
        nees_band_95=metrics.chi2_bounds(4, n, 0.95),
        runs_in_95=final_inside / n,
        gain_spread=float(np.median(spreads)) if spreads else math.nan,
        converged=converged,
        rejected=sum(t.rejected for t in traces), **schedule)


def converge_time(stamps_ns: npt.NDArray[np.int64], heading_error: FloatArray,
                  start_ns: int) -> float:
    """Return when (s from start_ns) a run's heading error starts to stay small for SETTLED_S.

    The first sample from which every error (rad) up to SETTLED_S later is below
    CONVERGED_HEADING_RAD, with that much of the run left; the run's length when there is none.
    """
    t = (np.asarray(stamps_ns, dtype=np.int64) - start_ns) * 1e-9
    bad = np.abs(heading_error) >= CONVERGED_HEADING_RAD
    # the time of the first bad sample at or after each one (inf: none)
    bad_t = np.where(bad, t, np.inf)
    next_bad = np.minimum.accumulate(bad_t[::-1])[::-1]
    settled = (next_bad > t + SETTLED_S) & (t + SETTLED_S <= t[-1])
    hit = np.flatnonzero(settled)
    return float(t[hit[0]]) if hit.size else float(t[-1])


def start_figures(traces: Sequence[RunTrace], start_ns: int = 0) -> tuple[float, float]:
    """Return (heading RMSE over the first START_WINDOW_S, deg; median time to converge, s)."""
    sq: list[FloatArray] = []
    times = []
    for tr in traces:
        err = tr.errors[:, 3]
        sq.append(err[tr.stamps_ns < start_ns + int(START_WINDOW_S * 1e9)] ** 2)
        times.append(converge_time(tr.stamps_ns, err, start_ns))
    return (float(math.degrees(math.sqrt(np.mean(np.concatenate(sq))))),
            float(np.median(times)))
