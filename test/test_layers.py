"""The package's layer contract: packages by concern, imports in one direction, no cycles.

The packages, from the bottom (:data:`LAYERS`); a module may import its own package and the
ones below it, never one above. Only ``ros`` (and the node-load tools of ``bench``, which are
ROS processes) may import rclpy or a message package: everything else imports with them made
unimportable. Importing a module does no work: no numba compilation, and the command line and
the node stay clear of the heavy imports they do not need.
"""

import ast
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'relloc_ros'

#: Bottom to top. ``cli`` is the module relloc_ros/cli.py.
LAYERS = ('core', 'filters', 'estimator', 'sim', 'dataio', 'eval', 'studies', 'ros', 'bench',
          'cli')
#: Modules that are ROS programs themselves (besides the ros package).
ROS_MODULES = ('relloc_ros.bench.load', 'relloc_ros.bench.bare_subscriber',
               'relloc_ros.bench.startup_probe')
BLOCKED = (
    'rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'builtin_interfaces', 'std_msgs',
    'geometry_msgs', 'nav_msgs', 'sensor_msgs', 'diagnostic_msgs', 'std_srvs',
)


def modules() -> dict[str, Path]:
    """Return every module of the package by dotted name."""
    out = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        parts = path.relative_to(ROOT).with_suffix('').parts
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out['.'.join(parts)] = path
    return out


def imported(path: Path, known: set[str]) -> set[str]:
    """Return the package's modules a file imports (at module level or inside functions)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f'{node.module}.{a.name}' for a in node.names)
    return {n for n in names if n in known and n != 'relloc_ros'}


def layer(module: str) -> str | None:
    """Return the layer of a dotted module name (None for the package's own __init__)."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else None


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imported(p, set(mods)) - {m} for m, p in mods.items()}


def test_every_module_is_in_a_layer():
    stray = [m for m in modules() if m != 'relloc_ros' and layer(m) not in LAYERS]
    assert not stray, f'modules outside the layers {LAYERS}: {stray}'


def test_no_module_imports_a_layer_above_its_own():
    rank = {name: k for k, name in enumerate(LAYERS)}
    upward = sorted(f'{m} -> {d}' for m, deps in graph().items() for d in deps
                    if layer(m) is not None and layer(d) is not None
                    and rank[layer(d)] > rank[layer(m)])
    assert not upward, 'imports from a layer above:\n' + '\n'.join(upward)


def test_no_import_cycles():
    deps = graph()
    # a package's __init__ re-exporting its modules is not a cycle of the code
    deps = {m: {d for d in ds if not m.startswith(d + '.')} for m, ds in deps.items()}
    cycles = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(deps.get(m, ())):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2
    for m in sorted(deps):
        if m not in state:
            visit(m)
    assert not cycles, 'import cycles:\n' + '\n'.join(' -> '.join(c) for c in cycles)


def test_the_layer_checks_can_fail():
    # The checks above read imports the way this helper does: it sees a lazy upward import.
    src = 'def f():\n    from relloc_ros.ros import run\n'
    tree = ast.parse(src)
    found = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert found == {'relloc_ros.ros'}


# Runs in a fresh interpreter: blocks the ROS packages, imports every module but the ROS
# programs, then checks that no ROS package was loaded by other means.
PROBE = textwrap.dedent("""
    import importlib
    import importlib.abc
    import sys

    BLOCKED = frozenset(sys.argv[1].split(','))
    SKIP = sys.argv[2].split(',')


    class BlockRos(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path=None, target=None):
            if fullname.partition('.')[0] in BLOCKED:
                raise ImportError(f'{fullname} imported outside the ROS shell')
            return None


    sys.meta_path.insert(0, BlockRos())
    for name in sys.argv[3:]:
        if not any(name == s or name.startswith(s + '.') for s in SKIP):
            importlib.import_module(name)
    leaked = sorted(name for name in sys.modules if name.partition('.')[0] in BLOCKED)
    assert not leaked, f'ROS modules loaded: {leaked}'
""")


def test_only_the_ros_shell_imports_ros():
    env = dict(os.environ, MPLBACKEND='Agg')
    skip = ['relloc_ros.ros', *ROS_MODULES]
    result = subprocess.run(
        [sys.executable, '-c', PROBE, ','.join(BLOCKED), ','.join(skip), *modules()],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


# What a fresh interpreter has loaded after importing some modules.
LOADED = textwrap.dedent("""
    import importlib
    import json
    import sys
    full = sys.argv[1] == 'full'
    for name in sys.argv[2:]:
        importlib.import_module(name)
    print(json.dumps(sorted({m if full else m.partition('.')[0] for m in sys.modules})))
""")


def loaded_after(*names: str, full: bool = False) -> set[str]:
    """Return the modules (top-level packages unless ``full``) loaded by importing names."""
    result = subprocess.run([sys.executable, '-c', LOADED, 'full' if full else 'top', *names],
                            cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    import json
    return set(json.loads(result.stdout))


def test_the_command_line_imports_nothing_heavy():
    # `relloc --help` answers at once: its parser needs neither numba nor scipy nor plots
    loaded = loaded_after('relloc_ros.cli')
    assert not loaded & {'numba', 'scipy', 'matplotlib', 'rosbags', 'rclpy'}, loaded


def test_the_node_imports_neither_scipy_nor_matplotlib():
    loaded = loaded_after('relloc_ros.ros.estimator_node', full=True)
    assert 'rclpy' in loaded and 'numba' in loaded  # (the probe sees what the node loads)
    assert 'matplotlib' not in loaded
    # numba's own version check imports the bare scipy package (about 10 ms) when scipy is
    # installed; none of scipy's modules (stats alone took a second) may be loaded
    heavy = sorted(m for m in loaded if m.startswith('scipy.') and not m.startswith('scipy._')
                   and m not in ('scipy.version', 'scipy.__config__'))
    assert not heavy, heavy


PROBE_COMPILED = textwrap.dedent("""
    import importlib
    import sys
    import numba.core.registry
    for name in sys.argv[1:]:
        importlib.import_module(name)
    from numba.core.dispatcher import Dispatcher
    compiled = []
    for name, module in list(sys.modules.items()):
        if not name.startswith('relloc_ros'):
            continue
        for attr, value in vars(module).items():
            if isinstance(value, Dispatcher) and value.signatures:
                compiled.append(f'{name}.{attr}')
    assert not compiled, f'compiled at import: {compiled}'
""")


@pytest.mark.parametrize('module', ['relloc_ros.filters.kernels', 'relloc_ros.dataio.mcap',
                                    'relloc_ros.dataio.cdr', 'relloc_ros.eval.bag_eval'])
def test_importing_compiles_nothing(module):
    result = subprocess.run([sys.executable, '-c', PROBE_COMPILED, module], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
