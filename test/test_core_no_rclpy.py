"""The pure core (core, sim, eval) imports without ROS: rclpy and message packages unimportable."""

import os
import subprocess
import sys
import textwrap

import pytest

BLOCKED = (
    'rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'builtin_interfaces', 'std_msgs',
    'geometry_msgs', 'nav_msgs', 'sensor_msgs', 'diagnostic_msgs',
)

# Runs in a fresh interpreter: blocks the ROS packages, imports the package and every module
# under it, then checks that no ROS package was already loaded (by a .pth file, say) before the
# blocker went in.
PROBE = textwrap.dedent("""
    import importlib
    import importlib.abc
    import pkgutil
    import sys

    BLOCKED = frozenset(sys.argv[2:])


    class BlockRos(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path=None, target=None):
            if fullname.partition('.')[0] in BLOCKED:
                raise ImportError(f'{fullname} imported: the pure core must not use ROS')
            return None


    sys.meta_path.insert(0, BlockRos())

    def fail(name):
        raise ImportError(f'cannot import {name}')

    package = importlib.import_module(sys.argv[1])
    for module in pkgutil.walk_packages(package.__path__, package.__name__ + '.', onerror=fail):
        importlib.import_module(module.name)
    leaked = sorted(name for name in sys.modules if name.partition('.')[0] in BLOCKED)
    assert not leaked, f'ROS modules loaded: {leaked}'
""")


@pytest.mark.parametrize('package', ['relloc_ros.core', 'relloc_ros.sim', 'relloc_ros.eval'])
def test_imports_without_ros(package):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, MPLBACKEND='Agg')
    result = subprocess.run(
        [sys.executable, '-c', PROBE, package, *BLOCKED],
        cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
