"""Evaluation of relative-pose estimates: accuracy, consistency and gain settling.

Pure numpy/scipy; no ROS imports.
"""
from __future__ import annotations

from relloc_ros.eval.metrics import (
    chi2_bounds, fraction_inside, gain_spread, heading_rmse, interpolate_truth, nees,
    position_rmse, state_errors)

__all__ = [
    'chi2_bounds',
    'fraction_inside',
    'gain_spread',
    'heading_rmse',
    'interpolate_truth',
    'nees',
    'position_rmse',
    'state_errors',
]
