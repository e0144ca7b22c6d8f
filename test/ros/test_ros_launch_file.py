"""launch/sim_estimator.launch.py: valid Python naming what the package installs.

``launch`` and ``launch_ros`` come only with a ROS 2 install (the PyPI package named ``launch``
is an unrelated tool), so the file is not run by ``ros2 launch`` here. Instead it is checked
statically against setup.py (executables, installed config and launch files), then its
``generate_launch_description()`` is run against small stand-ins for the launch API that record
what they are given, and the result is resolved against the source tree, which mirrors the
installed share directory (config/ and launch/). Last, the parameters it gives for integer
arguments are written as launch_ros writes them and handed to the real nodes, which take an
integer for a double.
"""

import ast
import contextlib
import os
from pathlib import Path
import py_compile
import runpy
import sys
import types
from unittest import mock

from parameter_client import get_parameters
import pytest
from relloc_ros.core.config import EstimatorConfig
import yaml

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = 'relloc_ros'
LAUNCH_FILE = ROOT / 'launch' / 'sim_estimator.launch.py'


@pytest.fixture(scope='module')
def setup_kwargs():
    """Keyword arguments that setup.py passes to setuptools.setup, from running it."""
    captured = {}
    with mock.patch('setuptools.setup', lambda **kwargs: captured.update(kwargs)), \
            contextlib.chdir(ROOT):  # setup.py globs relative to its own directory
        runpy.run_path(str(ROOT / 'setup.py'))
    return captured


@pytest.fixture(scope='module')
def tree():
    """Parse the launch file."""
    return ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))


def console_scripts(setup_kwargs):
    """Names of the console_scripts entry points."""
    return {spec.partition('=')[0].strip()
            for spec in setup_kwargs['entry_points']['console_scripts']}


def installed(setup_kwargs, directory):
    """Source paths that setup.py's data_files install into share/relloc_ros/<directory>."""
    return set(dict(setup_kwargs['data_files']).get(
        os.path.join('share', PACKAGE, directory), []))


def module_constants(tree):
    """Module-level ``NAME = 'string'`` assignments."""
    out = {}
    for node in tree.body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name)
                and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)):
            out[node.targets[0].id] = node.value.value
    return out


def string_value(node, constants):
    """Return the string an argument stands for (a literal or a module constant), or None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.Name) and node.id in constants:
        return constants[node.id]
    return None


def calls(tree, name):
    """Every call of a function or class named name (``Node(...)`` or ``x.Node(...)``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            called = func.id if isinstance(func, ast.Name) else getattr(func, 'attr', None)
            if called == name:
                yield node


def keyword(call, name):
    """Return the expression passed as keyword argument name, or None."""
    return next((k.value for k in call.keywords if k.arg == name), None)


# --- static checks ---

def test_compiles(tmp_path):
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / 'launch.pyc'), doraise=True)


def test_is_installed_by_setup_py(setup_kwargs):
    assert 'launch/sim_estimator.launch.py' in installed(setup_kwargs, 'launch')


def test_uses_the_standard_launch_api(tree):
    imported = {(node.module, alias.name) for node in ast.walk(tree)
                if isinstance(node, ast.ImportFrom) for alias in node.names}
    assert {('launch', 'LaunchDescription'), ('launch.actions', 'DeclareLaunchArgument'),
            ('launch.substitutions', 'LaunchConfiguration'),
            ('launch_ros.actions', 'Node')} <= imported
    assert any(isinstance(node, ast.FunctionDef) and node.name == 'generate_launch_description'
               for node in tree.body)


def test_nodes_are_executables_of_this_package(tree, setup_kwargs):
    constants = module_constants(tree)
    nodes = list(calls(tree, 'Node'))
    executables = set()
    for call in nodes:
        package = keyword(call, 'package')
        assert package is not None, f'line {call.lineno}: Node without package='
        assert string_value(package, constants) == PACKAGE, f'line {call.lineno}'
        executable = string_value(keyword(call, 'executable'), constants)
        assert executable in console_scripts(setup_kwargs), f'line {call.lineno}: {executable}'
        executables.add(executable)
    assert executables == {'sim_node', 'estimator_node'}
    for call in calls(tree, 'FindPackageShare'):
        assert [string_value(a, constants) for a in call.args] == [PACKAGE]


def test_config_files_it_names_exist_and_are_installed(tree, setup_kwargs):
    strings = {node.value for node in ast.walk(tree)
               if isinstance(node, ast.Constant) and isinstance(node.value, str)}
    assert 'config' in strings
    yaml_names = {s for s in strings if s.endswith('.yaml')}
    assert yaml_names == {'estimator.yaml', 'sim.yaml'}
    for name in yaml_names:
        assert (ROOT / 'config' / name).is_file(), name
        assert f'config/{name}' in installed(setup_kwargs, 'config'), name


def test_declares_the_arguments_it_uses(tree):
    constants = module_constants(tree)
    declared = {}
    for call in calls(tree, 'DeclareLaunchArgument'):
        name = string_value(call.args[0] if call.args else keyword(call, 'name'), constants)
        declared[name] = string_value(keyword(call, 'default_value'), constants)
    assert declared == {'filter': 'iekf', 'measurement_model': 'range_bearing', 'gain_table': '',
                        'frequency': '50.0', 'duration': '30.0'}
    used = {string_value(call.args[0], constants) for call in calls(tree, 'LaunchConfiguration')}
    assert used <= set(declared)


# --- generate_launch_description() against stand-ins ---
# Fakes standing in for the launch and launch_ros packages, which cannot be installed here.
# Each class only records its constructor arguments; resolve() below plays the part of a launch
# context, evaluating the recorded substitutions with the source tree as the package share.

class _Recorded:
    """Stand-in base: keeps positional and keyword constructor arguments."""

    def __init__(self, *args, **kwargs):
        self.args = args
        self.kwargs = kwargs


class FakeLaunchDescription(_Recorded):
    """Stand-in for launch.LaunchDescription(entities)."""


class FakeDeclareLaunchArgument(_Recorded):
    """Stand-in for launch.actions.DeclareLaunchArgument(name, default_value=...)."""


class FakeLaunchConfiguration(_Recorded):
    """Stand-in for launch.substitutions.LaunchConfiguration(name)."""


class FakePathJoinSubstitution(_Recorded):
    """Stand-in for launch.substitutions.PathJoinSubstitution([parts])."""


class FakeNode(_Recorded):
    """Stand-in for launch_ros.actions.Node(package=, executable=, parameters=, ...)."""


class FakeFindPackageShare(_Recorded):
    """Stand-in for launch_ros.substitutions.FindPackageShare(package)."""


def fake_launch_modules():
    """sys.modules entries for launch and launch_ros, holding the stand-ins."""
    def module(name, **members):
        mod = types.ModuleType(name)
        mod.__dict__.update(members)
        return mod

    return {
        'launch': module('launch', LaunchDescription=FakeLaunchDescription),
        'launch.actions': module('launch.actions',
                                 DeclareLaunchArgument=FakeDeclareLaunchArgument),
        'launch.substitutions': module('launch.substitutions',
                                       LaunchConfiguration=FakeLaunchConfiguration,
                                       PathJoinSubstitution=FakePathJoinSubstitution),
        'launch_ros': module('launch_ros'),
        'launch_ros.actions': module('launch_ros.actions', Node=FakeNode),
        'launch_ros.substitutions': module('launch_ros.substitutions',
                                           FindPackageShare=FakeFindPackageShare),
    }


@pytest.fixture
def description(monkeypatch):
    """Run the launch file's generate_launch_description against the stand-ins."""
    for name, mod in fake_launch_modules().items():
        monkeypatch.setitem(sys.modules, name, mod)
    namespace = runpy.run_path(str(LAUNCH_FILE))
    result = namespace['generate_launch_description']()
    assert isinstance(result, FakeLaunchDescription)
    return result


def entities(description):
    """Return the actions passed to LaunchDescription."""
    (actions,) = description.args
    return list(actions)


def arguments(description):
    """Launch argument name -> default value."""
    return {a.args[0]: a.kwargs['default_value'] for a in entities(description)
            if isinstance(a, FakeDeclareLaunchArgument)}


def node(description, executable):
    """Return the Node action of an executable."""
    (found,) = [a for a in entities(description)
                if isinstance(a, FakeNode) and a.kwargs.get('executable') == executable]
    return found


def resolve(value, launch_args):
    """Evaluate a recorded substitution as a launch context would; the share is ROOT."""
    if isinstance(value, str):
        return value
    if isinstance(value, FakeLaunchConfiguration):
        return launch_args[value.args[0]]
    if isinstance(value, FakeFindPackageShare):
        assert value.args == (PACKAGE,)
        return str(ROOT)  # the source tree has the share directory's config/ and launch/
    if isinstance(value, FakePathJoinSubstitution):
        (parts,) = value.args
        return os.path.join(*(resolve(p, launch_args) for p in parts))
    if isinstance(value, list):
        return ''.join(resolve(v, launch_args) for v in value)
    raise AssertionError(f'unexpected substitution {value!r}')


def typed(value, launch_args):
    """Evaluate a dict entry of Node parameters as launch_ros does.

    launch_ros reads a substitution's text as YAML and keeps a scalar result (so ``50`` becomes
    an integer), an empty one as ''.
    """
    if isinstance(value, (bool, int, float)):
        return value
    text = resolve(value, launch_args)
    if isinstance(value, str):
        return text
    loaded = yaml.safe_load(text)
    if loaded is None:
        return ''
    return loaded if isinstance(loaded, (bool, int, float, str)) else text


def node_parameters(action, launch_args):
    """Merge a Node's parameters as launch_ros passes them: files, then dicts, in order."""
    merged = {}
    files = []
    for entry in action.kwargs['parameters']:
        if isinstance(entry, dict):
            merged.update({k: typed(v, launch_args) for k, v in entry.items()})
        else:
            path = Path(resolve(entry, launch_args))
            files.append(path)
            data = yaml.safe_load(path.read_text())
            merged.update(data[action.kwargs['name']]['ros__parameters'])
    return merged, files


def test_declared_arguments_and_defaults(description):
    assert arguments(description) == {'filter': 'iekf', 'measurement_model': 'range_bearing',
                                      'gain_table': '', 'frequency': '50.0', 'duration': '30.0'}


@pytest.mark.parametrize('executable', ['sim_node', 'estimator_node'])
def test_node_actions(description, executable):
    action = node(description, executable)
    assert action.kwargs['package'] == PACKAGE
    assert action.kwargs['name'] == executable  # the key of its params file


@pytest.mark.parametrize(('overrides', 'filter_kind', 'model'), [
    ({}, 'iekf', 'range_bearing'),
    ({'filter': 'ekf'}, 'ekf', 'range_bearing'),
    ({'filter': 'ekf', 'measurement_model': 'position'}, 'ekf', 'position'),
    ({'filter': 'iekf_scheduled', 'gain_table': '/tmp/gains.json'}, 'iekf_scheduled',
     'range_bearing'),
])
def test_estimator_gets_its_file_and_the_arguments(description, overrides, filter_kind, model):
    launch_args = {**arguments(description), **overrides}
    params, files = node_parameters(node(description, 'estimator_node'), launch_args)
    assert files == [ROOT / 'config' / 'estimator.yaml']
    assert params['filter'] == filter_kind
    assert params['measurement_model'] == model
    config = EstimatorConfig.from_mapping(params)
    assert config == EstimatorConfig().replace(filter=filter_kind, measurement_model=model,
                                               gain_table=overrides.get('gain_table', ''))


def test_sim_gets_its_file(description):
    params, files = node_parameters(node(description, 'sim_node'), arguments(description))
    assert files == [ROOT / 'config' / 'sim.yaml']
    assert params['wait_for_subscribers'] == 1  # starts once the estimator listens
    assert params['duration'] == 30.0


def dict_parameters(action, launch_args):
    """Return the evaluated dict entries of a Node's parameters (launch_ros writes a file)."""
    out = {}
    for entry in action.kwargs['parameters']:
        if isinstance(entry, dict):
            out.update({k: typed(v, launch_args) for k, v in entry.items()})
    return out


@pytest.mark.ros
def test_integer_arguments_reach_the_nodes_as_doubles(description, tmp_path, ros_process,
                                                      ros_client):
    launch_args = {**arguments(description), 'frequency': '20', 'duration': '2'}
    started = {}
    for executable, extra in (('estimator_node', ()), ('sim_node', ('-p', 'on_end:=hold'))):
        action = node(description, executable)
        given = dict_parameters(action, launch_args)
        assert isinstance(given.get('frequency', given.get('duration')), int)  # as launch_ros
        # launch_ros passes the files, then its dict entries as a params file of its own
        _, files = node_parameters(action, launch_args)
        own = tmp_path / f'{executable}_launch_params.yaml'
        own.write_text(yaml.safe_dump({'/**': {'ros__parameters': given}}))
        args = [a for f in [*files, own] for a in ('--params-file', str(f))]
        started[executable] = ros_process(executable, *args, *extra)
    values = get_parameters(ros_client, '/estimator_node', ['frequency'])
    assert values == {'frequency': ('double', 20.0)}, started['estimator_node'].report()
    values = get_parameters(ros_client, '/sim_node', ['duration'])
    assert values == {'duration': ('double', 2.0)}, started['sim_node'].report()
