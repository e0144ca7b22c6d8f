"""Run the estimator over simulated data and summarize Monte Carlo studies.

A run feeds a :class:`~relloc_ros.sim.SimResult` through :class:`RelativeEstimator` (the node's
code path) and samples the estimate at every ground-truth stamp (the local robot's odometry
stamps and the sighting stamps, after the sighting's update). A study repeats that over seeded
runs for several filter configurations on the same simulated data.

The summary columns are defined in studies.summary.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, FilterKind
from relloc_ros.eval.replay import replay, RunTrace, sim_inputs
from relloc_ros.sim import SimConfig, SimResult, simulate, simulate_runs, VelocitySchedule
from relloc_ros.studies import batch_mc
from relloc_ros.studies.summary import FilterSummary, INIT_MODES, start_state, summarize
from relloc_ros.studies.summary import start_figures as summary_start_figures

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Runs simulated together (sim.simulate_runs), a few at a time to keep the arrays small.
SIM_CHUNK = 32


def run_filter(sim: SimResult, config: EstimatorConfig) -> RunTrace:
    """Run one filter configuration over a simulated run, sampled at the truth stamps."""
    tr = replay(sim_inputs(sim, config.measurement_model), config, sim.truth_stamps_ns)
    return RunTrace(tr.stamps_ns, tr.estimate, tr.covariance,
                    np.asarray(sim.truth[tr.sample_index]), tr.gain_stamps_ns, tr.gains,
                    tr.nis, tr.rejected,
                    tr.mode if config.filter is FilterKind.IEKF_SCHEDULED else None)


def initial_config(config: EstimatorConfig, sim: SimResult, init: str,
                   rng: np.random.Generator) -> EstimatorConfig:
    """Return the config for one run's start (see :func:`start_state` for ``init``)."""
    x0 = start_state(config, sim.truth[0], init, rng)
    if x0 is None:
        return config.replace(init_from_first_sighting=True)
    return config.replace(init_from_first_sighting=False, initial_state=tuple(x0.tolist()))


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """A Monte Carlo study: a summary per filter, and every run's traces for plots.

    ``fallbacks`` names the filters that ran run by run, with the reason the batch path
    (studies.batch_mc) declined; the others ran batched, and their traces are computed when read.
    """

    summaries: list[FilterSummary]
    traces: dict[str, Sequence[RunTrace]]
    sims: list[SimResult]
    fallbacks: dict[str, str] = dataclasses.field(default_factory=dict)


def run_study(filters: Sequence[tuple[str, EstimatorConfig]], schedule: VelocitySchedule,
              sim_config: SimConfig, runs: int, init: str = 'random', seed: int = 0,
              keep_sims: int = 1,
              progress: Callable[[int, int], None] | None = None,
              batch: bool = True, start_figures: bool = False) -> StudyResult:
    """Run every filter over the same seeded runs.

    Each filter goes through the batch path (studies.batch_mc: all runs at once, the same numbers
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
        start_figures: also the start's figures (summary.start_figures) of every filter. They
            are read from the runs' traces, which the batch path otherwise never computes:
            for 1000 runs of two batched filters that is 14 s instead of 5 s.
    """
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
    for label, summary in summaries.items() if start_figures else ():
        rmse, converge = summary_start_figures(traces[label], sim_config.start_ns)
        summaries[label] = dataclasses.replace(summary, start_heading_rmse_deg=rmse,
                                               converge_time_s=converge)
    return StudyResult([summaries[label] for label, _ in filters],
                       {label: traces[label] for label, _ in filters}, sims,
                       {label: w for label, w in why.items() if w is not None})
