"""Pieces of the team tests that run each robot's processes apart (kill, separate hosts).

Each robot runs its estimator_node (namespace /R, config/team.yaml) and its own part of the
simulated team: a sim_node with ``publish_robots: [R]`` and the run's shared ``start_time``, so
that the sim_nodes, one per robot, publish one team run between them.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from relloc_ros.eval import metrics

ROOT = Path(__file__).resolve().parents[2]


def estimator_args(robot: str, team: tuple[str, ...], run: dict[str, Any]) -> list[str]:
    """Return the ROS arguments of robot's estimator_node."""
    return ['-r', f'__ns:=/{robot}', '--params-file', str(ROOT / 'config' / 'team.yaml'),
            '-p', f'robot_name:={robot}', '-p', f"team:=[{', '.join(team)}]",
            '-p', f"frequency:={run['frequency']}"]


def sim_args(robot: str, team: tuple[str, ...], run: dict[str, Any], start_s: float) -> list[str]:
    """Return the ROS arguments of the sim_node publishing robot's part of the run."""
    return ['-p', 'mode:=team', '-p', f'team_size:={len(team)}',
            '-p', f"duration:={float(run['duration'])}", '-p', f"odom_rate:={run['odom_rate']}",
            '-p', f"sighting_rate:={run['sighting_rate']}",
            '-p', f"process_noise:={run['process_noise']}",
            '-p', f'publish_robots:=[{robot}]', '-p', f'start_time:={start_s!r}',
            *(a for name in ('field_of_view', 'max_range') if name in run
              for a in ('-p', f'{name}:={float(run[name])!r}'))]


def collect_team(client: Any, team: tuple[str, ...]) -> tuple[list[tuple[str, str]], dict[
        tuple[str, str], Any], dict[tuple[str, str], Any], Any]:
    """Subscribe the test's client to a team's estimates, truth and /diagnostics.

    Returns:
        (the ordered pairs, each pair's estimates, each pair's truth, the statuses), each a
        growing list (RosClient.collect).
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    pairs = [(a, b) for a in team for b in team if a != b]
    estimates = {p: client.collect(PoseWithCovarianceStamped, f'/{p[0]}/relative_pose/{p[1]}')
                 for p in pairs}
    truth = {p: client.collect(PoseStamped, f'/ground_truth/{p[0]}/{p[1]}') for p in pairs}
    return pairs, estimates, truth, client.collect(DiagnosticArray, '/diagnostics')


def sigma_by_phase(stamps_ns: np.ndarray, covariances: np.ndarray, start_ns: int,
                   phases: dict[str, tuple[float, float]]) -> dict[str, float]:
    """Return the median position sigma (sqrt of the position covariance's trace) per phase.

    Args:
        stamps_ns: (N,) the estimates' stamps.
        covariances: (N, 4, 4) their covariances.
        start_ns: the run's time zero.
        phases: name -> (begin, end) s into the run.
    """
    sigma = np.sqrt(np.trace(np.asarray(covariances)[:, :3, :3], axis1=1, axis2=2))
    return {phase: float(np.median(sigma[in_phase(stamps_ns, start_ns, *window)]))
            for phase, window in phases.items()}


def in_phase(stamps_ns: np.ndarray, start_ns: int, begin_s: float, end_s: float) -> np.ndarray:
    """Return which stamps fall in [begin_s, end_s) of the run (s from its time zero)."""
    run = (np.asarray(stamps_ns, dtype=np.int64) - start_ns) * 1e-9
    return (run >= begin_s) & (run < end_s)


def errors(est_ns: np.ndarray, est_x: np.ndarray, truth_ns: np.ndarray, truth_x: np.ndarray,
           within: np.ndarray) -> tuple[float, float, int]:
    """Return position RMSE (m), heading RMSE (rad) and the count of the estimates ``within``."""
    expected = metrics.interpolate_truth(est_ns, truth_ns, truth_x)
    scored = np.isfinite(expected[:, 0]) & within
    if not scored.any():
        return float('nan'), float('nan'), 0
    e = metrics.state_errors(expected[scored], est_x[scored])
    return metrics.position_rmse(e), metrics.heading_rmse(e), int(scored.sum())
