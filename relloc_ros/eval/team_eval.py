"""``relloc eval`` on a team bag: every robot as the observer of every teammate, scored.

Each robot L of the bag runs the team estimator (estimator.team.TeamEstimator, the node's own
time line) over the bag's inputs: every robot's odometry and every sighting between them, taken
in stamp order, with the node's ticks at ``frequency`` (the inputs stamped up to a tick, then
every started teammate's estimate at the tick). Each (L, T) is then scored against the bag's
``/ground_truth/L/T`` as a pair bag is (bag_eval.score: position and heading RMSE, NEES, the
fraction inside the 95% bound), within the scoring window.
"""
from __future__ import annotations

from collections.abc import Mapping
import os
import time
from typing import Any

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio.teambag import read_team_bag, TeamRecording
from relloc_ros.estimator.team import TeamEstimator
from relloc_ros.eval.bag_eval import score, Window
from relloc_ros.eval.tables import cell, text_table

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_ODOMETRY, _SIGHTING = 0, 1
#: What ``relloc eval`` changes in the default configuration for a team bag without a params
#: file: config/team.yaml's gate and restarts.
TEAM_DEFAULTS = {'gate_threshold': 16.27, 'reinit_after_gated': 3}


def team_inputs(recording: TeamRecording) -> list[tuple[int, int, str, str, Any, Any]]:
    """Return every input of the bag in stamp order (ties: odometry first, then by robot).

    Each is (stamp ns, kind, robot or observer, '' or target, values, variances or None).
    """
    rows: list[tuple[int, int, str, str, Any, Any]] = []
    for name, odo in recording.odometry.items():
        known = np.any(odo.variance > 0.0, axis=1)
        for k in range(len(odo)):
            rows.append((int(odo.stamps_ns[k]), _ODOMETRY, name, '', odo.twist[k],
                         odo.variance[k] if known[k] else None))
    for (observer, target), s in recording.sightings.items():
        for k in range(len(s)):
            rows.append((int(s.stamps_ns[k]), _SIGHTING, observer, target, s.z[k], None))
    rows.sort(key=lambda r: (r[0], r[1], r[2], r[3]))
    return rows


def replay_team(recording: TeamRecording, config: EstimatorConfig, local: str,
                tick_hz: float | None = None) -> dict[str, tuple[IntArray, FloatArray,
                                                                 FloatArray]]:
    """Run robot local's team estimator over the recording, with the node's ticks.

    Args:
        recording: the team's inputs.
        config: the estimator configuration.
        local: the observer.
        tick_hz: the rate of the ticks (the inputs up to a tick, then the estimates at it);
            default the node's, ``config.frequency``.

    Returns:
        Per teammate: (stamps (N,), estimates (N, 4), local-frame covariances (N, 4, 4)) at
        the ticks where it had started.
    """
    est = TeamEstimator(config, recording.names, local)
    inputs = team_inputs(recording)
    out: dict[str, list[tuple[int, FloatArray, FloatArray]]] = {t: [] for t in est.targets}
    if not inputs:
        return {t: (np.zeros(0, dtype=np.int64), np.zeros((0, 4)), np.zeros((0, 4, 4)))
                for t in est.targets}
    period = int(round(1e9 / (tick_hz or config.frequency)))
    first, last = inputs[0][0], inputs[-1][0]
    i = 0
    for tick in range(first + period, last + period, period):
        while i < len(inputs) and inputs[i][0] <= tick:
            stamp, kind, who, whom, values, variances = inputs[i]
            if kind == _ODOMETRY:
                est.add_odometry(who, stamp, values, variances)
            else:
                est.add_sighting(who, whom, stamp, values)
            i += 1
        est.advance(tick)
        estimate = est.estimate_at(tick)
        if estimate is None:
            continue
        for j, target in enumerate(est.targets):
            one = estimate.of(j)
            if one is not None:
                out[target].append((one.stamp_ns, one.state, one.covariance))
    result = {}
    for target, rows in out.items():
        result[target] = (np.array([r[0] for r in rows], dtype=np.int64),
                          np.array([r[1] for r in rows]).reshape(-1, 4),
                          np.array([r[2] for r in rows]).reshape(-1, 4, 4))
    return result


def evaluate_team(path: str | os.PathLike[str], configs: Mapping[str, EstimatorConfig],
                  window: Window = Window(),
                  observers: list[str] | None = None) -> dict[str, Any]:
    """Score every (observer, teammate) of a team bag for each configuration.

    Args:
        path: the team bag.
        configs: label -> the estimator configuration (iekf or ekf).
        window: the scoring window, from the bag's first stamp.
        observers: the robots to run as observer (default: every robot of the bag).

    Returns:
        ``{"<label>": {"pairs": {"L->T": figures of bag_eval.score, ...}, "median position
        RMSE m", "median heading RMSE deg", "median NEES"}, "robots": [...], "messages": N,
        "seconds": s, "has_ground_truth": bool, "window_s": [...], "team": true}``.

    Raises:
        BagError: the bag cannot be read as a team bag.
        ConfigError: an observer not in the bag, or a configuration team mode cannot run.
    """
    start = time.perf_counter()
    recording = read_team_bag(path)
    names = list(recording.names)
    chosen = names if observers is None else observers
    stray = [o for o in chosen if o not in names]
    if stray:
        raise ConfigError(f'observer {stray[0]!r} is not a robot of the bag ({names})')
    stamps = [s.stamps_ns[:1] for s in recording.odometry.values()] + \
        [s.stamps_ns[:1] for s in recording.sightings.values()]
    joined = np.concatenate(stamps) if stamps else np.zeros(0, dtype=np.int64)
    start_ns = int(joined.min()) if joined.size else 0
    out: dict[str, Any] = {}
    has_truth = bool(recording.truth)
    for label, cfg in configs.items():
        pairs: dict[str, Any] = {}
        for local in chosen:
            for target, (t, x, p) in replay_team(recording, cfg, local).items():
                truth = recording.truth.get((local, target))
                truth_ns = truth.stamps_ns if truth is not None else np.zeros(0, dtype=np.int64)
                pose = truth.pose if truth is not None else np.zeros((0, 4))
                pairs[f'{local}->{target}'] = {**score(t, x, p, truth_ns, pose, window,
                                                       start_ns), 'estimates': int(t.size)}
        scored = [v for v in pairs.values() if v['position_rmse_m'] is not None]

        def median(key: str) -> float | None:
            return float(np.median([v[key] for v in scored])) if scored else None
        out[label] = {'pairs': pairs, 'median position RMSE m': median('position_rmse_m'),
                      'median heading RMSE deg': median('heading_rmse_deg'),
                      'median NEES': median('nees_mean')}
    out['robots'] = names
    out['messages'] = recording.message_count
    out['seconds'] = time.perf_counter() - start
    out['has_ground_truth'] = has_truth
    out['window_s'] = window.as_list()
    out['team'] = True
    return out


def format_team(result: Mapping[str, Any]) -> str:
    """Return the table ``relloc eval`` prints for a team bag: a row per filter and pair."""
    head = ('filter', 'pair', 'pos RMSE m', 'head RMSE deg', 'NEES mean', 'NEES in 95%',
            'estimates', 'scored')
    rows = []
    for label, r in result.items():
        if not isinstance(r, dict) or 'pairs' not in r:
            continue
        for pair, f in r['pairs'].items():
            rows.append((label, pair, cell(f['position_rmse_m'], '.4f'),
                         cell(f['heading_rmse_deg'], '.3f'), cell(f['nees_mean'], '.3f'),
                         cell(f['nees_in_95'], '.3f'), cell(f['estimates'], 'd'),
                         cell(f['scored'], 'd')))
        rows.append((label, 'median', cell(r['median position RMSE m'], '.4f'),
                     cell(r['median heading RMSE deg'], '.3f'), cell(r['median NEES'], '.3f'),
                     '', '', ''))
    return text_table(head, rows)
