"""Run the estimator over simulated data and summarize Monte Carlo studies.

A run feeds a :class:`~relloc_ros.sim.SimResult` through :class:`RelativeEstimator` (the node's
code path) and samples the estimate at every ground-truth stamp (the local robot's odometry
stamps and the sighting stamps, after the sighting's update). A study repeats that over seeded
runs for several filter configurations on the same simulated data.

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
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.estimator import Robot
from relloc_ros.eval import metrics
from relloc_ros.eval.replay import (InputEvents, merge_inputs, ODOMETRY, replay, RunTrace,
                                    SIGHTING)
from relloc_ros.sim import SimConfig, SimResult, simulate, simulate_runs, VelocitySchedule
from scipy.stats import chi2

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Position RMSE (m) over the last 5 s below which a run counts as converged.
CONVERGED_POSITION_M = 0.5
#: Heading RMSE (rad) over the last 5 s below which a run counts as converged.
CONVERGED_HEADING_RAD = 0.5
#: Length (s) of the final window for gain spread and convergence.
FINAL_WINDOW_S = 5.0
#: Runs simulated together (sim.simulate_runs), a few at a time to keep the arrays small.
SIM_CHUNK = 32
INIT_MODES = ('random', 'truth', 'sighting')


def sim_inputs(sim: SimResult, model: MeasurementModel) -> InputEvents:
    """Both robots' odometry and the sightings of one model, arriving at their stamps."""
    lo, to = sim.local_odom, sim.target_odom
    nan4 = np.full((1, 4), np.nan)

    def variances(odom: Any) -> FloatArray:
        known = np.any(odom.variance > 0.0)
        return np.repeat(odom.variance.reshape(1, 4) if known else nan4, odom.stamps_ns.size, 0)

    z = sim.position if model is MeasurementModel.POSITION else sim.range_bearing
    m = sim.sighting_stamps_ns.size
    return merge_inputs([
        (lo.stamps_ns, ODOMETRY, int(Robot.LOCAL), lo.stamps_ns, lo.twist, variances(lo)),
        (to.stamps_ns, ODOMETRY, int(Robot.TARGET), to.stamps_ns, to.twist, variances(to)),
        (sim.sighting_stamps_ns, SIGHTING, -1, sim.sighting_stamps_ns, z,
         np.repeat(nan4, m, 0)),
    ], model)


def run_filter(sim: SimResult, config: EstimatorConfig) -> RunTrace:
    """Run one filter configuration over a simulated run, sampled at the truth stamps."""
    tr = replay(sim_inputs(sim, config.measurement_model), config, sim.truth_stamps_ns)
    return RunTrace(tr.stamps_ns, tr.estimate, tr.covariance,
                    np.asarray(sim.truth[tr.sample_index]), tr.gain_stamps_ns, tr.gains,
                    tr.nis, tr.rejected)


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


def initial_config(config: EstimatorConfig, sim: SimResult, init: str,
                   rng: np.random.Generator) -> EstimatorConfig:
    """Return the config for one run's start (see :func:`start_state` for ``init``)."""
    x0 = start_state(config, sim.truth[0], init, rng)
    if x0 is None:
        return config.replace(init_from_first_sighting=True)
    return config.replace(init_from_first_sighting=False, initial_state=tuple(x0.tolist()))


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
    q95 = float(chi2.ppf(0.95, 4))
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
    return FilterSummary(
        label=label, runs=n,
        position_rmse_m=float(math.sqrt(np.mean(np.concatenate(sq_p)))),
        heading_rmse_deg=float(math.degrees(math.sqrt(np.mean(np.concatenate(sq_h))))),
        nees_mean=float(np.mean(np.concatenate(nees_half))),
        nees_band_95=metrics.chi2_bounds(4, n, 0.95),
        runs_in_95=final_inside / n,
        gain_spread=float(np.median(spreads)) if spreads else math.nan,
        converged=converged,
        rejected=sum(t.rejected for t in traces))


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """A Monte Carlo study: a summary per filter, and every run's traces for plots.

    ``fallbacks`` names the filters that ran run by run, with the reason the batch path
    (eval.batch_mc) declined; the others ran batched, and their traces are computed when read.
    """

    summaries: list[FilterSummary]
    traces: dict[str, Sequence[RunTrace]]
    sims: list[SimResult]
    fallbacks: dict[str, str] = dataclasses.field(default_factory=dict)


def run_study(filters: Sequence[tuple[str, EstimatorConfig]], schedule: VelocitySchedule,
              sim_config: SimConfig, runs: int, init: str = 'random', seed: int = 0,
              keep_sims: int = 1,
              progress: Callable[[int, int], None] | None = None,
              batch: bool = True) -> StudyResult:
    """Run every filter over the same seeded runs.

    Each filter goes through the batch path (eval.batch_mc: all runs at once, the same numbers
    to rounding) where it applies and ``batch`` is set, else through :func:`run_filter` run by
    run; ``StudyResult.fallbacks`` says which and why.

    Args:
        filters: (label, config) pairs; each config names its own measurement model.
        schedule: the robots' commanded twists.
        sim_config: the simulation settings.
        runs: number of runs (>= 1).
        init: start of each run, see :func:`start_state`.
        seed: run r uses ``np.random.default_rng([seed, r])`` for the simulation (the runs are
            simulated SIM_CHUNK at a time, sim.simulate_runs: the same as one by one) and
            ``[seed, r, 1]`` for the random start (the same start for every filter).
        keep_sims: how many simulated runs to keep in the result (for plots).
        progress: called with (done, total) after each run is simulated (and run by the
            per-run filters).
        batch: try the batch path.
    """
    from relloc_ros.eval import batch_mc
    if runs < 1:
        raise ValueError('runs must be >= 1')
    if init not in INIT_MODES:
        raise ValueError(f'init: {init!r} is not one of {INIT_MODES}')

    def start_config(cfg: EstimatorConfig) -> EstimatorConfig:
        return cfg.replace(init_from_first_sighting=init == 'sighting')

    why: dict[str, str | None] = {
        label: batch_mc.config_decline(start_config(cfg)) if batch else 'batch path not asked for'
        for label, cfg in filters}
    traces: dict[str, Sequence[RunTrace]] = {}
    per_run: dict[str, list[RunTrace]] = {label: [] for label, _ in filters
                                          if why[label] is not None}
    stack = batch_mc.RunStack(runs) if len(per_run) < len(filters) else None
    sims: list[SimResult] = []

    def sim_of(r: int) -> SimResult:
        return simulate(schedule, sim_config, np.random.default_rng([seed, r]))

    def run_per_run(label: str, cfg: EstimatorConfig, r: int, sim: SimResult) -> None:
        start = initial_config(cfg, sim, init, np.random.default_rng([seed, r, 1]))
        per_run.setdefault(label, []).append(run_filter(sim, start))

    for first in range(0, runs, SIM_CHUNK):
        chunk = simulate_runs(schedule, sim_config, [np.random.default_rng([seed, r]) for r in
                                                     range(first, min(runs, first + SIM_CHUNK))])
        for r, sim in enumerate(chunk, start=first):
            if len(sims) < keep_sims:
                sims.append(sim)
            if stack is not None:
                stack.add(sim)
            for label, cfg in filters:
                if why[label] is not None:
                    run_per_run(label, cfg, r, sim)
            if progress is not None:
                progress(r + 1, runs)
    summaries: dict[str, FilterSummary] = {}
    declined: list[tuple[str, EstimatorConfig]] = []
    for label, cfg in filters:
        if why[label] is not None:
            continue
        try:
            assert stack is not None
            stacked = stack.result()
            result = batch_mc.run_batch(stacked, start_config(cfg),
                                        batch_mc.study_starts(stacked, cfg, init, seed), label,
                                        sim_config.duration_s, sim_config.start_ns)
        except batch_mc.BatchUnsupported as err:
            why[label] = str(err)
            declined.append((label, cfg))
            continue
        traces[label] = result.traces
        summaries[label] = result.summary
    if declined:  # the batch path declined only once it saw the runs: simulate them again
        for r in range(runs):
            sim = sim_of(r)
            for label, cfg in declined:
                run_per_run(label, cfg, r, sim)
    for label, trs in per_run.items():
        traces[label] = trs
        summaries[label] = summarize(label, trs, sim_config.duration_s, sim_config.start_ns)
    return StudyResult([summaries[label] for label, _ in filters],
                       {label: traces[label] for label, _ in filters}, sims,
                       {label: w for label, w in why.items() if w is not None})
