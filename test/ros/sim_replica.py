"""The run a sim_node publishes, simulated again in the test process from the same parameters.

sim_node simulates its whole run at start (relloc_ros.sim, seeded) from its parameters, so a
test that hands the node :func:`ros_args` of a parameter set and calls :func:`replica` on the same
set has the node's truth and inputs without listening to them. With ``clock_speed`` > 0 the node
starts the run at ``clock_start`` exactly (its own /clock), so every stamp it publishes is
:func:`ros_ns` of the replica's.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from relloc_ros.ros.params import SIM_PARAMETERS
from relloc_ros.ros.sim_node import schedule_from, sim_config_from, team_config_from
from relloc_ros.sim import SimResult, simulate
from relloc_ros.sim.team import simulate_team, TeamSimResult


def sim_parameters(**overrides: Any) -> dict[str, Any]:
    """Return every sim_node parameter: its default, or the override (a typo raises KeyError)."""
    params = {name: default for name, (default, _) in SIM_PARAMETERS.items()}
    for name, value in overrides.items():
        if name not in params:
            raise KeyError(f'sim_node has no parameter {name!r}')
        params[name] = value
    return params


def ros_args(params: dict[str, Any]) -> list[str]:
    """Return ``-p name:=value`` for each parameter that differs from sim_node's default."""
    args: list[str] = []
    for name, value in params.items():
        if value != SIM_PARAMETERS[name][0]:
            args += ['-p', f'{name}:={value!r}' if isinstance(value, float) else
                     f'{name}:={value}']
    return args


def replica(params: dict[str, Any]) -> SimResult:
    """Simulate the run sim_node simulates with these parameters."""
    return simulate(schedule_from(params), sim_config_from(params),
                    np.random.default_rng(params['seed']))


def team_replica(params: dict[str, Any]) -> TeamSimResult:
    """Simulate the team sim_node simulates with these parameters (mode 'team')."""
    return simulate_team(team_config_from(params), np.random.default_rng(params['seed']))


def ros_ns(sim: SimResult, stamps_ns: Any, start_ns: int) -> np.ndarray:
    """Map the replica's stamps to the node's, for a run that started at start_ns."""
    return start_ns + (np.asarray(stamps_ns, dtype=np.int64) - sim.config.start_ns)


def clock_start_ns(params: dict[str, Any]) -> int:
    """Return the stamp (ns) at which a clock_speed > 0 run starts."""
    return int(round(params['clock_start'] * 1e9))
