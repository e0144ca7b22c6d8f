"""``relloc mrclam-report``: every ordered pair of an MRCLAM dataset through the estimator.

Each pair (observer L, target I) is replayed through the node's code path
(:func:`relloc_ros.eval.replay.replay`) with inputs arriving at their stamps, sampled every
1 / SAMPLE_HZ seconds over the odometry overlap, and scored against the Vicon relative pose.

Columns, per pair and as medians over the pairs
    after-sighting position / heading error: RMS over the samples within AFTER_SIGHTING_S
        after one of L's sightings of I (what a user sees right after an observation); and the
        median position error over them (``pos after median``: a second of metres after a
        misread sighting weighs on the RMS of a pair, not on its median);
    all-time position / heading error: RMS over every sample with ground truth from L's first
        sighting of I on (where a filter without start_from_reciprocal starts: one started
        earlier, from I's sightings of L, is scored over the same samples); and the
        mean absolute errors over them (``pos all mean``, ``head all mean``: less sensitive
        to the long dead-reckoned stretches, and the statistic some published figures use);
    NEES: of (x, y, heading), dof 3 (the data are planar: z is not scored), mean over the
        after-sighting samples, and the fraction of them inside the 95% chi-square bound;
    used / rejected: L's sightings of I that were applied / refused (gate, stale, invalid);
        reciprocal ones (I's sightings of L) likewise when use_reciprocal is on.

Where the heading error right after a sighting comes from (:func:`heading_budget`): each
after-sighting sample is put in one of three phases by what the estimate knew there, and each
phase's share of the pair's mean square heading error is given, with its RMS:
    ``unknown``: the estimate's heading sigma is HEADING_UNKNOWN_DEG or more (it says it does
        not know the heading: a start or restart before the data picked one, or minutes
        dead-reckoned);
    ``reciprocal``: otherwise, one of I's sightings of L came within RECIPROCAL_RECENT_S
        before (the two bearings give the heading directly);
    ``own``: the rest, the heading carried by L's own sightings of a moving I and by the
        odometry since the last reciprocal sighting.
Over the pairs (:func:`budget_summary`) each pair weighs the same, as in the medians: a phase's
share is the mean over the pairs of its part of the pair's mean square, over the mean of the
pairs' mean squares.

The self-check beside the NEES (:class:`PairCheck`, per pair and configuration): what the
estimator's own check from the innovations says of its covariance (estimator.consistency, as
``relloc eval`` reports it: every sighting of the run, NIS windows and the P-scale Z, combined),
and, where there is ground truth, what the NEES says: ``overconfident`` above NEES_BAND,
``underconfident`` below it, else ``consistent`` (the mean NEES after a sighting, dof 3). The
two agree on a pair when they say the same. A dataset without ground truth (Dataset 1) gets the
self-check alone (:func:`run_checks`).
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
import csv
import dataclasses
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.estimator.consistency import Verdict
from relloc_ros.estimator.timeline import Robot
from relloc_ros.eval import metrics
from relloc_ros.eval.replay import (merge_inputs, ODOMETRY, RECIPROCAL, replay, replay_many,
                                    RunTrace, scored_trace, SIGHTING, Trace)
from relloc_ros.studies.mrclam import Dataset, pair, PairData, ROBOTS

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Rate (Hz) at which the estimate is sampled for scoring.
SAMPLE_HZ = 10.0
#: The window (s) after a sighting that "after-sighting" figures cover.
AFTER_SIGHTING_S = 1.0
#: The dimensions NEES is computed on: x, y, heading.
NEES_DIMS = (0, 1, 3)


def pair_inputs(data: PairData) -> Any:
    """Return the pair's inputs (odometry, sightings, reciprocal ones) arriving at their stamps."""
    nan = np.full((1, 4), np.nan)
    return merge_inputs([
        (data.local_ns, ODOMETRY, int(Robot.LOCAL), data.local_ns, data.local_twist,
         np.repeat(nan, data.local_ns.size, 0)),
        (data.target_ns, ODOMETRY, int(Robot.TARGET), data.target_ns, data.target_twist,
         np.repeat(nan, data.target_ns.size, 0)),
        (data.sighting_ns, SIGHTING, -1, data.sighting_ns, data.sightings,
         np.repeat(nan, data.sighting_ns.size, 0)),
        (data.reciprocal_ns, RECIPROCAL, -1, data.reciprocal_ns, data.reciprocal,
         np.repeat(nan, data.reciprocal_ns.size, 0)),
    ], MeasurementModel.RANGE_BEARING)


def sample_times(data: PairData, rate_hz: float = SAMPLE_HZ) -> IntArray:
    """Sample stamps every 1/rate over the overlap of both robots' odometry."""
    start = max(int(data.local_ns[0]), int(data.target_ns[0]))
    end = min(int(data.local_ns[-1]), int(data.target_ns[-1]))
    step = int(round(1e9 / rate_hz))
    return start + step * np.arange(max(0, (end - start) // step + 1), dtype=np.int64)


def after_sighting_mask(stamps_ns: IntArray, sighting_ns: IntArray,
                        window_s: float = AFTER_SIGHTING_S) -> npt.NDArray[np.bool_]:
    """Select the samples at or within window_s after a sighting (stamps ascending)."""
    if sighting_ns.size == 0:
        return np.zeros(stamps_ns.size, dtype=bool)
    idx = np.searchsorted(sighting_ns, stamps_ns, side='right') - 1
    ok = idx >= 0
    out = np.zeros(stamps_ns.size, dtype=bool)
    out[ok] = stamps_ns[ok] - sighting_ns[idx[ok]] <= int(window_s * 1e9)
    return out


#: Heading sigma (degrees) from which an estimate counts as not knowing the heading.
HEADING_UNKNOWN_DEG = 30.0
#: A reciprocal sighting this recent (s) puts a sample in the ``reciprocal`` phase.
RECIPROCAL_RECENT_S = 5.0
#: The phases of :func:`heading_budget`, in the order they are tested.
PHASES = ('unknown', 'reciprocal', 'own')


def heading_phases(stamps_ns: IntArray, covariance: FloatArray,
                   reciprocal_ns: IntArray) -> npt.NDArray[np.int64]:
    """Return each sample's phase (an index into PHASES; module docstring)."""
    sigma = np.degrees(np.sqrt(np.maximum(covariance[:, 3, 3], 0.0)))
    phase = np.full(stamps_ns.size, PHASES.index('own'), dtype=np.int64)
    recent = after_sighting_mask(stamps_ns, np.sort(reciprocal_ns), RECIPROCAL_RECENT_S)
    phase[recent] = PHASES.index('reciprocal')
    phase[sigma >= HEADING_UNKNOWN_DEG] = PHASES.index('unknown')
    return phase


def heading_budget(stamps_ns: IntArray, err: FloatArray, covariance: FloatArray,
                   sighting_ns: IntArray, reciprocal_ns: IntArray) -> dict[str, float]:
    """Split a pair's mean square heading error right after a sighting by phase.

    Returns, for each phase p of PHASES: ``p_fraction``, the fraction of the after-sighting
    samples in it, and ``p_ms_deg2``, its part of their mean square heading error (deg^2: the
    sum of its squared errors over the count of every after-sighting sample, so that the parts
    add up to the square of the pair's ``head_after_deg``). NaN without such samples.
    """
    after = after_sighting_mask(stamps_ns, sighting_ns)
    head2 = np.degrees(err[after, 3]) ** 2
    phase = heading_phases(stamps_ns[after], covariance[after], reciprocal_ns)
    out: dict[str, float] = {}
    n = head2.size
    for k, name in enumerate(PHASES):
        mask = phase == k
        out[f'{name}_fraction'] = float(np.mean(mask)) if n else math.nan
        out[f'{name}_ms_deg2'] = float(np.sum(head2[mask]) / n) if n else math.nan
    return out


def budget_summary(budgets: Sequence[Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Pool pairs' :func:`heading_budget` (each pair weighs the same; module docstring).

    Returns, per phase: ``fraction`` (mean over the pairs), ``share`` (of the mean square) and
    ``rms_deg`` (the RMS heading error of its samples, pooled with the pairs' weights).
    """
    rows = [b for b in budgets if math.isfinite(b[f'{PHASES[0]}_fraction'])]
    total = sum(b[f'{p}_ms_deg2'] for b in rows for p in PHASES)
    out = {}
    for p in PHASES:
        ms = sum(b[f'{p}_ms_deg2'] for b in rows)
        frac = sum(b[f'{p}_fraction'] for b in rows)
        out[p] = {'fraction': frac / len(rows) if rows else math.nan,
                  'share': ms / total if total > 0 else math.nan,
                  'rms_deg': math.sqrt(ms / frac) if frac > 0 else math.nan}
    return out


def _rms(x: FloatArray) -> float:
    return float(math.sqrt(np.mean(x ** 2))) if x.size else math.nan


def score_pair(tr: RunTrace, sighting_ns: IntArray) -> dict[str, float]:
    """Figures of one pair (module docstring)."""
    return score_errors(tr.stamps_ns, tr.errors, tr.covariance, sighting_ns)


def score_errors(stamps_ns: IntArray, err: FloatArray, covariance: FloatArray,
                 sighting_ns: IntArray) -> dict[str, float]:
    """Figures of one pair from its errors (N, 4) and covariances (N, 4, 4) at the stamps."""
    pos = np.linalg.norm(err[:, :2], axis=1)
    head = np.abs(err[:, 3])
    after = after_sighting_mask(stamps_ns, sighting_ns)
    nees = metrics.nees(err, covariance, dims=list(NEES_DIMS))
    q95 = metrics.chi2_quantile(0.95, len(NEES_DIMS))
    return {
        'pos_after_m': _rms(pos[after]),
        'pos_after_median_m': float(np.median(pos[after])) if np.any(after) else math.nan,
        'head_after_deg': math.degrees(_rms(head[after])),
        'pos_all_m': _rms(pos), 'pos_all_mean_m': float(np.mean(pos)) if pos.size else math.nan,
        'head_all_deg': math.degrees(_rms(head)),
        'head_all_mean_deg': math.degrees(float(np.mean(head))) if head.size else math.nan,
        'nees_after': float(np.mean(nees[after])) if np.any(after) else math.nan,
        'in95_after': float(np.mean(nees[after] <= q95)) if np.any(after) else math.nan,
        'samples_after': int(after.sum()),
    }


#: The band of a pair's mean NEES after a sighting (dof 3) that counts as consistent when the
#: self-check is set beside it (the band the project's MRCLAM targets use).
NEES_BAND = (1.5, 4.5)


def nees_verdict(nees_after: float) -> Verdict:
    """Judge a pair's covariance by its mean NEES after a sighting (NEES_BAND)."""
    if not math.isfinite(nees_after):
        return Verdict.TOO_FEW
    if nees_after > NEES_BAND[1]:
        return Verdict.OVERCONFIDENT
    if nees_after < NEES_BAND[0]:
        return Verdict.UNDERCONFIDENT
    return Verdict.CONSISTENT


@dataclasses.dataclass(frozen=True)
class PairCheck:
    """The self-check of one pair's run, beside its NEES verdict where there is truth.

    Attributes:
        sightings: sightings whose innovation was computed (own and reciprocal).
        nis_mean: their mean NIS (None without any).
        nis_verdict, pscale_verdict, verdict: the NIS windows', the P-scale Z's, and both
            combined (what the node's /diagnostics would have said at the end).
        pscale_z: the P-scale Z over every sighting with a score (None without one).
        nees_after: the mean NEES after a sighting (NaN without truth).
        nees_verdict: :func:`nees_verdict` of it (None without truth).
    """

    sightings: int
    nis_mean: float | None
    nis_verdict: Verdict
    pscale_z: float | None
    pscale_verdict: Verdict
    verdict: Verdict
    nees_after: float = math.nan
    nees_verdict: Verdict | None = None

    @property
    def agrees(self) -> bool | None:
        """Whether the self-check says what the NEES says (None: no truth, or too few)."""
        if self.nees_verdict is None or Verdict.TOO_FEW in (self.verdict, self.nees_verdict):
            return None
        return self.verdict is self.nees_verdict


def pair_check(trace: Trace, config: EstimatorConfig,
               nees_after: float | None = None) -> PairCheck:
    """Check a pair's run from its innovations (eval.bag_eval.run_self_check, whole run)."""
    from relloc_ros.eval.bag_eval import run_self_check
    check = run_self_check(trace, config)
    return PairCheck(sightings=check.sightings, nis_mean=check.mean,
                     nis_verdict=check.nis_verdict, pscale_z=check.pscale_all,
                     pscale_verdict=check.pscale_verdict, verdict=check.verdict,
                     nees_after=math.nan if nees_after is None else nees_after,
                     nees_verdict=None if nees_after is None else nees_verdict(nees_after))


def _pair_traces(dataset: Dataset, configs: Mapping[str, EstimatorConfig]
                 ) -> Iterator[tuple[tuple[int, int], PairData, dict[str, Trace]]]:
    """Replay every ordered pair through every configuration; yield (pair, data, traces).

    The configurations of a pair run side by side (replay_many: one bank where they prepare
    the inputs alike).
    """
    labels = list(configs)
    for a, b in ((a, b) for a in ROBOTS for b in ROBOTS if a != b):
        data = pair(dataset, a, b)
        traces = replay_many(pair_inputs(data), [configs[k] for k in labels],
                             sample_times(data, SAMPLE_HZ))
        out: dict[str, Trace] = {}
        for label, trace in zip(labels, traces):
            assert trace is not None  # (replay_many steps where the fast path declines)
            out[label] = trace
        yield (a, b), data, out


#: The ordered pairs of the five robots.
PAIRS = len(ROBOTS) * (len(ROBOTS) - 1)


def run_checks(dataset: Dataset, configs: Mapping[str, EstimatorConfig],
               progress: Callable[[int, int], None] | None = None
               ) -> dict[str, dict[tuple[int, int], PairCheck]]:
    """Run the self-check alone on every pair and configuration (no truth needed)."""
    checks: dict[str, dict[tuple[int, int], PairCheck]] = {k: {} for k in configs}
    for n, (ab, _, traces) in enumerate(_pair_traces(dataset, configs)):
        for label, trace in traces.items():
            checks[label][ab] = pair_check(trace, configs[label])
        if progress is not None:
            progress((n + 1) * len(configs), PAIRS * len(configs))
    return checks


def from_first_sighting(tr: RunTrace, sighting_ns: IntArray) -> RunTrace:
    """Keep the samples of a scored trace at or after the first of L's sightings of I."""
    if sighting_ns.size == 0:
        return tr
    keep = tr.stamps_ns >= int(sighting_ns.min())
    return dataclasses.replace(tr, stamps_ns=tr.stamps_ns[keep], estimate=tr.estimate[keep],
                               covariance=tr.covariance[keep], truth=tr.truth[keep],
                               mode=None if tr.mode is None else tr.mode[keep])


def evaluate_pair(data: PairData, config: EstimatorConfig,
                  rate_hz: float = SAMPLE_HZ) -> tuple[dict[str, float], RunTrace]:
    """Run one configuration on one pair; return its figures and the scored trace."""
    return pair_figures(data, replay(pair_inputs(data), config, sample_times(data, rate_hz)))


def pair_figures(data: PairData, trace: Trace) -> tuple[dict[str, float], RunTrace]:
    """Score one configuration's trace on one pair: its figures and the scored trace."""
    scored = scored_trace(trace, data.truth_ns, data.truth)
    kept = from_first_sighting(scored, data.sighting_ns)
    figures = score_pair(kept, data.sighting_ns)
    figures.update(heading_budget(kept.stamps_ns, kept.errors, kept.covariance,
                                  data.sighting_ns, data.reciprocal_ns))
    figures.update(used=trace.updates, rejected=trace.rejected,
                   reciprocal_used=trace.reciprocal_updates,
                   reciprocal_rejected=trace.reciprocal_rejected)
    return figures, scored


COLUMNS = ('pos_after_m', 'pos_after_median_m', 'head_after_deg', 'pos_all_m',
           'pos_all_mean_m', 'head_all_deg', 'head_all_mean_deg', 'nees_after', 'in95_after',
           'used', 'rejected', 'reciprocal_used', 'reciprocal_rejected')


@dataclasses.dataclass(frozen=True)
class Report:
    """Per configuration: per-pair figures and the medians; traces of the best/worst pair."""

    rows: dict[str, dict[tuple[int, int], dict[str, float]]]
    medians: dict[str, dict[str, float]]
    extremes: dict[str, dict[str, tuple[tuple[int, int], RunTrace]]]
    checks: dict[str, dict[tuple[int, int], PairCheck]] = dataclasses.field(
        default_factory=dict)


def run_report(dataset: Dataset, configs: Mapping[str, EstimatorConfig],
               progress: Callable[[int, int], None] | None = None) -> Report:
    """Every ordered pair through every configuration."""
    rows: dict[str, dict[tuple[int, int], dict[str, float]]] = {k: {} for k in configs}
    traces: dict[str, dict[tuple[int, int], RunTrace]] = {k: {} for k in configs}
    checks: dict[str, dict[tuple[int, int], PairCheck]] = {k: {} for k in configs}
    total = PAIRS * len(configs)
    done = 0
    for ab, data, pair_traces in _pair_traces(dataset, configs):
        for label, trace in pair_traces.items():
            figures, tr = pair_figures(data, trace)
            rows[label][ab] = figures
            traces[label][ab] = tr
            checks[label][ab] = pair_check(trace, configs[label], figures['nees_after'])
            done += 1
            if progress is not None:
                progress(done, total)
    medians = {label: {c: float(np.nanmedian([r[c] for r in rows[label].values()]))
                       for c in COLUMNS} for label in configs}
    extremes = {}
    for label in configs:
        ranked = sorted(rows[label], key=lambda k: rows[label][k]['pos_after_m'])
        extremes[label] = {'best': (ranked[0], traces[label][ranked[0]]),
                           'worst': (ranked[-1], traces[label][ranked[-1]])}
    return Report(rows, medians, extremes, checks)


_HEAD = ('pair', 'pos after m', 'pos after median m', 'head after deg', 'pos all m',
         'pos all mean m', 'head all deg', 'head all mean deg', 'NEES after', 'in 95%', 'used',
         'rejected', 'recip used', 'recip rejected')


def _figure_cells(values: Mapping[str, float]) -> list[str]:
    """Format the error and consistency figures (TEAM_COLUMNS), one cell each."""
    return [f'{values["pos_after_m"]:.3f}', f'{values["pos_after_median_m"]:.3f}',
            f'{values["head_after_deg"]:.1f}',
            f'{values["pos_all_m"]:.3f}', f'{values["pos_all_mean_m"]:.3f}',
            f'{values["head_all_deg"]:.1f}', f'{values["head_all_mean_deg"]:.1f}',
            f'{values["nees_after"]:.2f}',
            f'{100 * values["in95_after"]:.0f}%']


def _cells(values: Mapping[str, float]) -> list[str]:
    return _figure_cells(values) + [
        f'{values["used"]:.0f}', f'{values["rejected"]:.0f}',
        f'{values["reciprocal_used"]:.0f}', f'{values["reciprocal_rejected"]:.0f}']


def markdown(report: Report, title: str) -> str:
    """Format the report as markdown: medians of every configuration, then per-pair tables."""
    out = [f'# {title}', '', '## Medians over the 20 ordered pairs', '',
           '| configuration | ' + ' | '.join(_HEAD[1:]) + ' |',
           '|---' * len(_HEAD) + '|']
    for label, med in report.medians.items():
        out.append(f'| {label} | ' + ' | '.join(_cells(med)) + ' |')
    out += ['', '## Heading right after a sighting, by what the estimate knew', '',
            'Each sample within 1 s after a sighting, by phase: heading sigma of '
            f'{HEADING_UNKNOWN_DEG:g} degrees or more (unknown), else a reciprocal sighting '
            f'in the last {RECIPROCAL_RECENT_S:g} s (reciprocal), else the own sightings and '
            "the odometry (own); each phase's fraction of the samples, its share of the mean "
            'square heading error and its RMS, the pairs weighing the same.', '',
            '| configuration | ' + ' | '.join(
                f'{p}: samples | {p}: share | {p}: RMS deg' for p in PHASES) + ' |',
            '|---' * (1 + 3 * len(PHASES)) + '|']
    for label, rows in report.rows.items():
        summary = budget_summary(list(rows.values()))
        out.append(f'| {label} | ' + ' | '.join(
            f'{100 * summary[p]["fraction"]:.0f}% | {100 * summary[p]["share"]:.0f}% | '
            f'{_num(summary[p]["rms_deg"], 1)}' for p in PHASES) + ' |')
    for label, rows in report.rows.items():
        out += ['', f'## {label}', '', '| ' + ' | '.join(_HEAD) + ' |', '|---' * len(_HEAD) + '|']
        for (a, b), r in rows.items():
            out.append(f'| {a}->{b} | ' + ' | '.join(_cells(r)) + ' |')
    return '\n'.join(out) + '\n'


def _num(value: float | None, digits: int) -> str:
    return '-' if value is None or not math.isfinite(value) else f'{value:.{digits}f}'


def agreement(checks: Mapping[tuple[int, int], PairCheck]) -> tuple[int, int]:
    """Count the pairs whose self-check says what their NEES says, of those with both."""
    said = [c.agrees for c in checks.values() if c.agrees is not None]
    return sum(said), len(said)


def checks_markdown(checks: Mapping[str, Mapping[tuple[int, int], PairCheck]]) -> str:
    """Format the self-check sections: per configuration, each pair's verdicts."""
    out: list[str] = []
    for label, rows in checks.items():
        truth = any(c.nees_verdict is not None for c in rows.values())
        head = ['pair', 'sightings', 'mean NIS', 'NIS windows', 'P-scale Z (all)', 'P-scale',
                'self-check']
        if truth:
            head += ['NEES after', 'NEES', 'agree']
        out += ['', f'## Self-check: {label}', '']
        if truth:
            agree, total = agreement(rows)
            out += [f'The self-check says what the NEES after a sighting says (inside '
                    f'{NEES_BAND[0]}..{NEES_BAND[1]}: consistent) on {agree} of {total} '
                    'pairs.', '']
        counts = Counter(c.verdict.value for c in rows.values())
        out += ['Self-check verdicts: ' + ', '.join(f'{v} {n}' for v, n in sorted(
            counts.items())) + '.', '']
        out += ['| ' + ' | '.join(head) + ' |', '|---' * len(head) + '|']
        for (a, b), c in rows.items():
            cells = [f'{a}->{b}', str(c.sightings), _num(c.nis_mean, 2), c.nis_verdict.value,
                     _num(c.pscale_z, 1), c.pscale_verdict.value, c.verdict.value]
            if truth:
                cells += [_num(c.nees_after, 2),
                          '-' if c.nees_verdict is None else c.nees_verdict.value,
                          {True: 'yes', False: 'no', None: '-'}[c.agrees]]
            out.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(out) + '\n'


def checks_csv(checks: Mapping[str, Mapping[tuple[int, int], PairCheck]]) -> str:
    """Format the self-check of every pair and configuration as CSV."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(['configuration', 'observer', 'target', 'sightings', 'nis_mean', 'nis_verdict',
                'pscale_z', 'pscale_verdict', 'verdict', 'nees_after', 'nees_verdict',
                'agrees'])
    for label, rows in checks.items():
        for (a, b), c in rows.items():
            w.writerow([label, a, b, c.sightings, '' if c.nis_mean is None else c.nis_mean,
                        c.nis_verdict.value, '' if c.pscale_z is None else c.pscale_z,
                        c.pscale_verdict.value, c.verdict.value,
                        '' if not math.isfinite(c.nees_after) else c.nees_after,
                        '' if c.nees_verdict is None else c.nees_verdict.value,
                        '' if c.agrees is None else c.agrees])
    return buf.getvalue()


def write_checks(checks: Mapping[str, Mapping[tuple[int, int], PairCheck]],
                 out_dir: str | os.PathLike[str], title: str) -> list[Path]:
    """Write self_check.md and self_check.csv (a dataset without truth: all there is)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / 'self_check.md', out / 'self_check.csv']
    files[0].write_text(f'# {title}\n' + checks_markdown(checks))
    files[1].write_text(checks_csv(checks))
    return files


def to_csv(report: Report) -> str:
    """Format the per-pair figures of every configuration as CSV."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(['configuration', 'observer', 'target', *COLUMNS])
    for label, rows in report.rows.items():
        for (a, b), r in rows.items():
            w.writerow([label, a, b, *(r[c] for c in COLUMNS)])
    return buf.getvalue()


def write_report(report: Report, out_dir: str | os.PathLike[str], title: str,
                 plot_label: str | None = None) -> list[Path]:
    """Write report.md, report.csv and the best/worst pair plots of one configuration."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / 'report.md', out / 'report.csv']
    files[0].write_text(markdown(report, title))
    files[1].write_text(to_csv(report))
    if report.checks:
        files += write_checks(report.checks, out, f'{title}: self-check')
    label = plot_label or next(iter(report.rows))
    from relloc_ros.eval.plots import plot_errors_and_gains
    for which, ((a, b), tr) in report.extremes[label].items():
        path = out / f'{which}_pair_{a}_{b}.png'
        plot_errors_and_gains({label: tr}, str(path),
                              f'{title}: {which} pair {a} -> {b} ({label})')
        files.append(path)
    return files


#: Columns of the team report (the pair report's, without the sighting counts).
TEAM_COLUMNS = ('pos_after_m', 'pos_after_median_m', 'head_after_deg', 'pos_all_m',
                'pos_all_mean_m', 'head_all_deg', 'head_all_mean_deg', 'nees_after', 'in95_after')


def run_team_report(dataset: Dataset, config: EstimatorConfig,
                    progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Every robot as observer of all its teammates in one joint filter (team mode).

    The whole team's inputs (studies.mrclam.team: every odometry, every sighting between the
    robots) run through each observer's team estimator (eval.team_eval.replay_team, the node's
    time line), sampled at SAMPLE_HZ; each (L, T) is scored as a pair is
    (:func:`score_errors`; "after a sighting": after one of L's own sightings of T), from
    the first estimate of T on.

    Returns:
        ``{"rows": {(L, T): figures}, "medians": {column: median over the 20 pairs}}``.
    """
    from relloc_ros.eval.team_eval import replay_team
    from relloc_ros.studies.mrclam import robot_name, team
    recording = team(dataset).recording
    rows: dict[tuple[int, int], dict[str, float]] = {}
    for k, a in enumerate(ROBOTS):
        out = replay_team(recording, config, robot_name(a), tick_hz=SAMPLE_HZ)
        for b in ROBOTS:
            if b == a:
                continue
            stamps, x, p = out[robot_name(b)]
            truth = recording.truth[(robot_name(a), robot_name(b))]
            sightings = recording.sightings[(robot_name(a), robot_name(b))].stamps_ns
            ref = metrics.interpolate_truth(stamps, truth.stamps_ns, truth.pose)
            ok = np.isfinite(ref[:, 0])
            err = metrics.state_errors(ref[ok], x[ok])
            rows[(a, b)] = score_errors(stamps[ok], err, p[ok], np.sort(sightings))
        if progress is not None:
            progress(k + 1, len(ROBOTS))
    medians = {c: float(np.nanmedian([r[c] for r in rows.values()])) for c in TEAM_COLUMNS}
    return {'rows': rows, 'medians': medians}


def team_markdown(team_reports: Mapping[str, Mapping[str, Any]], pairwise: Report, label: str,
                  title: str) -> str:
    """Format team reports (label -> :func:`run_team_report`) beside the pairwise medians."""
    head = ('', *_HEAD[1:1 + len(TEAM_COLUMNS)])

    def cells(v: Mapping[str, float]) -> str:
        return ' | '.join(_figure_cells(v))
    out = [f'# {title}', '', '## Medians over the 20 ordered pairs', '',
           '| ' + ' | '.join(head) + ' |', '|---' * len(head) + '|',
           f'| pairwise ({label}) | {cells(pairwise.medians[label])} |']
    out += [f'| team ({name}) | {cells(r["medians"])} |' for name, r in team_reports.items()]
    for name, r in team_reports.items():
        out += ['', f'## Team ({name}), per pair', '', '| pair | ' + ' | '.join(head[1:]) + ' |',
                '|---' * len(head) + '|']
        out += [f'| {a}->{b} | {cells(v)} |' for (a, b), v in r['rows'].items()]
    return '\n'.join(out) + '\n'
