"""mypy --strict passes on the pure core (configuration in mypy.ini)."""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Every package but the ROS shell and the ROS load tools of bench (as mypy.ini says).
PACKAGES = ['relloc_ros/core', 'relloc_ros/filters', 'relloc_ros/estimator', 'relloc_ros/sim',
            'relloc_ros/dataio', 'relloc_ros/eval', 'relloc_ros/studies',
            'relloc_ros/bench/benchmarks.py', 'relloc_ros/bench/nodeload.py']


@pytest.mark.linter
def test_mypy_strict():
    result = subprocess.run(
        [sys.executable, '-m', 'mypy', '--config-file', str(ROOT / 'mypy.ini'), '--strict',
         *PACKAGES],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
