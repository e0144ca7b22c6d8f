"""The README's set-up (``./dev``) puts the executables and colcon into .venv/bin.

The bin directory checked is that of the interpreter running the tests. Outside a virtual
environment (e.g. ``colcon test`` with the system python of a ROS install) there is no such
set-up to check, and the test is skipped.
"""

import os
from pathlib import Path
import sys

import pytest

BIN = Path(sys.executable).parent


@pytest.mark.skipif(sys.prefix == sys.base_prefix, reason='not running in a virtual environment')
@pytest.mark.parametrize('name', ['estimator_node', 'sim_node', 'relloc', 'colcon'])
def test_venv_bin_holds(name):
    path = BIN / name
    assert path.is_file(), f'{path} is missing: run ./dev test (it installs requirements.txt ' \
        'and the package into .venv)'
    assert os.access(path, os.X_OK), f'{path} is not executable'
