"""Simulation of two robots in 2.5D: truth, odometry and sightings, from a seeded Generator.

Pure numpy; no ROS imports. See :mod:`relloc_ros.sim.simulate` for the frames, the time model
and the noise model.
"""
from __future__ import annotations

from relloc_ros.sim.scenarios import ROW_COLUMNS, SCENARIO_NAMES, VelocitySchedule
from relloc_ros.sim.simulate import (
    integrate_twist, OdomSeries, range_bearing_of, relative_pose, SimConfig, SimResult,
    simulate, simulate_runs)

__all__ = [
    'OdomSeries',
    'ROW_COLUMNS',
    'SCENARIO_NAMES',
    'SimConfig',
    'SimResult',
    'VelocitySchedule',
    'integrate_twist',
    'range_bearing_of',
    'relative_pose',
    'simulate',
    'simulate_runs',
]
