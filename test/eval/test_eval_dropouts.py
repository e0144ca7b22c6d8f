"""Dropouts of one odometry stream or of the sightings: honest covariance, recovery in 2 s.

The permanent scenario (40 s, seed 0, the default configuration) is run clean and with
inputs removed; the estimate is the node's (estimator.timeline through eval.replay).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import numpy.typing as npt
import pytest
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.eval.replay import InputEvents, ODOMETRY, replay, RunTrace, scored_trace, SIGHTING
from relloc_ros.eval.replay import sim_inputs
from relloc_ros.sim import SimConfig, simulate, VelocitySchedule

#: chi-square 99.9% quantile, 4 dof: no sample's NEES may exceed it while inputs are missing.
CHI2_4_999 = 18.47
#: Error after recovery, relative to the clean run over the same window.
RECOVERED_RATIO = 1.25

Drop = Callable[[InputEvents, npt.NDArray[np.float64]], npt.NDArray[np.bool_]]


def run(drop: Drop) -> tuple[npt.NDArray[np.float64], RunTrace]:
    """Return (seconds since the start, trace) of the run with the dropped inputs removed."""
    sim = simulate(VelocitySchedule.permanent(), SimConfig(duration_s=40.0),
                   np.random.default_rng(0))
    cfg = EstimatorConfig()
    events = sim_inputs(sim, cfg.measurement_model)
    t = (events.stamps_ns - sim.truth_stamps_ns[0]) * 1e-9
    events = events.select(~drop(events, t))
    trace = scored_trace(replay(events, cfg, sim.truth_stamps_ns), sim.truth_stamps_ns,
                         sim.truth)
    return (trace.stamps_ns - sim.truth_stamps_ns[0]) * 1e-9, trace


def window_error(ts: npt.NDArray[np.float64], trace: RunTrace, a: float, b: float) -> float:
    """Mean position error (m) over [a, b) s."""
    m = (ts >= a) & (ts < b)
    return float(np.mean(np.linalg.norm(trace.errors[m, :3], axis=1)))


@pytest.fixture(scope='module')
def clean() -> tuple[npt.NDArray[np.float64], RunTrace]:
    return run(lambda events, t: np.zeros(t.size, dtype=bool))


def test_target_odometry_dropout_is_honest_and_recovers(
        clean: tuple[npt.NDArray[np.float64], RunTrace]) -> None:
    """Target odometry missing over 15-20 s while it keeps driving (sightings go on)."""
    ts, tr = run(lambda ev, t: (ev.kinds == ODOMETRY) & (ev.robots == 1) & (t > 15) & (t < 20))
    during = (ts >= 15.0) & (ts < 20.0)
    assert np.max(tr.nees[during]) < CHI2_4_999
    # the heading is unobservable without the target's twist: its variance grows
    head_var = tr.covariance[:, 3, 3]
    assert head_var[np.searchsorted(ts, 19.9)] > 20.0 * head_var[np.searchsorted(ts, 15.0)]
    assert window_error(ts, tr, 15.0, 20.0) > 2.0 * window_error(*clean, 15.0, 20.0)
    assert window_error(ts, tr, 22.0, 27.0) <= RECOVERED_RATIO * window_error(*clean, 22.0, 27.0)


def test_sighting_dropout_grows_the_covariance_and_recovers_within_2_s(
        clean: tuple[npt.NDArray[np.float64], RunTrace]) -> None:
    """No sightings over 15-25 s: dead reckoning with both odometries."""
    ts, tr = run(lambda ev, t: (ev.kinds == SIGHTING) & (t > 15) & (t < 25))
    during = (ts > 15.1) & (ts < 25.0)
    pos_trace = np.trace(tr.covariance[during, :3, :3], axis1=1, axis2=2)
    assert np.all(np.diff(pos_trace) > 0.0)
    assert np.max(tr.nees[during]) < CHI2_4_999
    assert window_error(ts, tr, 27.0, 32.0) <= RECOVERED_RATIO * window_error(*clean, 27.0, 32.0)
