"""The package builds with colcon, as in a ROS 2 workspace, and runs from the install space.

A copy of the source tree (the files git tracks or would track: no .venv, build, install or
log) goes to a fresh workspace, ``<tmp>/ws/src/relloc_ros``, and is built with the colcon of
the interpreter running the tests. colcon's ament_python build runs ``setup.py`` with the
interpreter colcon runs on (sys.executable), so this interpreter's bin directory goes first on
PATH: the build, and the scripts' shebangs, use this venv's python and setuptools. The installed
node is then started by path after sourcing ``install/setup.bash``.
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from node_runs import run_until_line_then_interrupt
import pytest

pytestmark = pytest.mark.colcon

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'relloc_ros'
BIN = Path(sys.executable).parent
COLCON = BIN / 'colcon'
#: ROS_DOMAIN_ID of the node processes started here.
DOMAIN_ID = 183
#: What is never part of the package source.
NOT_SOURCE = ('.git', '.venv', 'build', 'install', 'log', '__pycache__', '*.egg-info',
              '.pytest_cache', '.mypy_cache', '.hypothesis')
STARTUP_LINE = 'iekf filter, range_bearing sightings, 50 Hz'


def source_files():
    """Relative paths of the source tree: tracked plus untracked files git does not ignore."""
    listed = subprocess.run(
        ['git', '-C', str(ROOT), 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
        capture_output=True, check=True).stdout.decode()
    return sorted({p for p in listed.split('\0')
                   if p and (ROOT / p).is_file() and p.split('/')[0] not in NOT_SOURCE})


def copy_source(dest):
    """Copy the package source to dest, leaving out virtualenv, build products and logs."""
    try:
        files = source_files()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: copy, filtered
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(*NOT_SOURCE), symlinks=True)
        return
    for rel in files:
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dest / rel, follow_symlinks=False)


def workspace_env(tmp):
    """Environment of colcon and of the installed nodes: no other workspace, this venv first."""
    env = dict(os.environ)
    for var in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'PYTHONPATH',
                'COLCON_DEFAULTS_FILE', 'ROS_STATIC_PEERS'):
        env.pop(var, None)
    env.update(PATH=str(BIN) + os.pathsep + env.get('PATH', ''),
               COLCON_HOME=str(tmp / 'colcon_home'),  # no user defaults.yaml
               ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    return env


def sourced(command):
    """Return a bash command line running command after sourcing install/setup.bash."""
    return ['bash', '-c', f'source install/setup.bash && exec {command}']


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build the package in a fresh workspace; give (workspace path, environment)."""
    if not COLCON.is_file():
        pytest.skip(f'no colcon next to {sys.executable}')
    tmp = tmp_path_factory.mktemp('colcon')
    ws = tmp / 'ws'
    copy_source(ws / 'src' / PACKAGE)
    env = workspace_env(tmp)
    build = subprocess.run(
        [str(COLCON), 'build', '--base-paths', 'src', '--build-base', 'build',
         '--install-base', 'install', '--event-handlers', 'console_direct+'],
        cwd=ws, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=180)
    assert build.returncode == 0, f'colcon build failed:\n{build.stdout}\n{build.stderr}'
    assert f'Finished <<< {PACKAGE}' in build.stdout, build.stdout
    # The install space holds its own copy of the compiled kernels' source: compile them into
    # numba's cache once here (what a user's first run after a build does), not inside the
    # timed runs below. (From nothing: 125 s on an idle machine with the team engine's
    # kernels, 247 s beside a second test worker; the pair engine's alone took 56 s.)
    warm = subprocess.run(sourced('relloc warm-up'), cwd=ws, env=env,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=600)
    assert warm.returncode == 0, warm.stderr
    return ws, env


def test_executables_are_installed_where_ros2_run_looks(workspace):
    ws, _ = workspace
    for name in ('estimator_node', 'estimator_lifecycle_node', 'sim_node', 'relloc'):
        script = ws / 'install' / PACKAGE / 'lib' / PACKAGE / name
        assert script.is_file(), script
        assert os.access(script, os.X_OK), script
        # Built by this interpreter (the venv's python, hence its setuptools).
        shebang = script.read_text().splitlines()[0]
        assert shebang.startswith('#!')
        assert Path(shebang[2:].split()[0]).resolve() == Path(sys.executable).resolve(), shebang


def test_share_files_are_installed(workspace):
    ws, _ = workspace
    prefix = ws / 'install' / PACKAGE
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    share = prefix / 'share' / PACKAGE
    for rel in ('package.xml', 'config/estimator.yaml', 'config/sim.yaml',
                'config/foxglove_layout.json', 'launch/sim_estimator.launch.py'):
        assert (share / rel).is_file(), rel
        assert (share / rel).read_bytes() == (ROOT / rel).read_bytes(), rel


def test_sourced_environment_imports_the_install_space(workspace):
    ws, env = workspace
    probe = ('import json, relloc_ros; from relloc_ros.dataio.paths import share_file; '
             "print(json.dumps([relloc_ros.__file__, str(share_file('config/estimator.yaml'))]))")
    done = subprocess.run(sourced(f'python -c "{probe}"'), cwd=ws, env=env,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    module_file, config = json.loads(done.stdout.strip().splitlines()[-1])
    install = (ws / 'install').resolve()
    assert Path(module_file).resolve().is_relative_to(install), module_file
    assert Path(config).resolve() == (
        install / PACKAGE / 'share' / PACKAGE / 'config' / 'estimator.yaml')


def test_installed_estimator_uses_the_installed_package(workspace):
    # The installed script run as itself, with a hook that reports where relloc_ros came from.
    ws, env = workspace
    script = f'install/{PACKAGE}/lib/{PACKAGE}/estimator_node'
    probe = ('import atexit, runpy, sys; '
             "atexit.register(lambda: print('FROM', sys.modules['relloc_ros'].__file__)); "
             f"sys.argv = ['{script}', '--ros-args', '-p', 'filter:=bogus']; "
             f"runpy.run_path('{script}', run_name='__main__')")
    done = subprocess.run(sourced(f'python -c "{probe}"'), cwd=ws, env=env,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stdout + done.stderr
    (line,) = [x for x in done.stdout.splitlines() if x.startswith('FROM ')]
    assert Path(line[5:]).resolve().is_relative_to((ws / 'install').resolve()), line


def test_installed_estimator_rejects_a_bad_parameter(workspace):
    ws, env = workspace
    done = subprocess.run(
        sourced(f'install/{PACKAGE}/lib/{PACKAGE}/estimator_node --ros-args -p filter:=bogus'),
        cwd=ws, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "estimator_node: parameter filter: 'bogus' is not one of 'iekf', 'ekf'" \
        in done.stderr, done.stderr


def test_installed_lifecycle_estimator_runs_until_interrupted(workspace):
    ws, env = workspace
    rc, output = run_until_line_then_interrupt(
        sourced(f'install/{PACKAGE}/lib/{PACKAGE}/estimator_lifecycle_node'), env,
        'unconfigured: configure, then activate', cwd=ws, up_s=0.5)
    assert rc == 0, output


def test_installed_estimator_runs_until_interrupted(workspace):
    ws, env = workspace
    # exec: the node is the process itself, so the SIGINT reaches it, not bash.
    rc, output = run_until_line_then_interrupt(
        sourced(f'install/{PACKAGE}/lib/{PACKAGE}/estimator_node'), env, STARTUP_LINE, cwd=ws)
    assert rc == 0, output
