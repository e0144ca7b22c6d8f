"""The package is laid out as colcon and ament_python expect, with the contract's executables."""

import ast
import configparser
import contextlib
from pathlib import Path
import runpy
from unittest import mock
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAME = 'relloc_ros'
#: The contract (docs/design.md section 5), and the lifecycle form of estimator_node.
EXECUTABLES = {'estimator_node', 'estimator_lifecycle_node', 'sim_node', 'relloc'}


@pytest.fixture(scope='module')
def setup_kwargs():
    """Keyword arguments that setup.py passes to setuptools.setup, from running it."""
    captured = {}
    with mock.patch('setuptools.setup', lambda **kwargs: captured.update(kwargs)), \
            contextlib.chdir(ROOT):  # setup.py globs relative to its own directory
        runpy.run_path(str(ROOT / 'setup.py'))
    return captured


def console_scripts(setup_kwargs):
    """Map executable name to (module, function) from entry_points."""
    scripts = {}
    for spec in setup_kwargs['entry_points']['console_scripts']:
        name, _, target = (part.strip() for part in spec.partition('='))
        module, _, function = target.partition(':')
        scripts[name] = (module, function)
    return scripts


def test_package_xml():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == NAME
    assert root.findtext('export/build_type') == 'ament_python'
    assert root.findtext('license') == 'Apache-2.0'
    exec_depends = {e.text for e in root.iter('exec_depend')}
    assert {'rclpy', 'nav_msgs', 'geometry_msgs', 'sensor_msgs', 'diagnostic_msgs', 'std_srvs',
            'std_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'lifecycle_msgs', 'rcl_interfaces',
            'python3-numpy', 'python3-scipy',
            'python3-matplotlib', 'python3-yaml'} <= exec_depends
    assert {'ament_flake8', 'ament_pep257', 'python3-pytest'} <= {
        e.text for e in root.iter('test_depend')}


def test_setup_py_matches_package_xml(setup_kwargs):
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert setup_kwargs['name'] == root.findtext('name')
    assert setup_kwargs['version'] == root.findtext('version')
    assert setup_kwargs['license'] == root.findtext('license')


def test_data_files_exist(setup_kwargs):
    data_files = dict(setup_kwargs['data_files'])
    assert data_files['share/ament_index/resource_index/packages'] == ['resource/' + NAME]
    assert data_files['share/' + NAME] == ['package.xml']
    for files in data_files.values():
        for name in files:
            assert (ROOT / name).is_file(), name


def test_resource_marker():
    assert (ROOT / 'resource' / NAME).is_file()


def test_setup_cfg_installs_executables_where_ros2_run_looks():
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(ROOT / 'setup.cfg')
    assert cfg['develop']['script_dir'] == '$base/lib/' + NAME
    assert cfg['install']['install_scripts'] == '$base/lib/' + NAME


def test_console_scripts_are_the_contract(setup_kwargs):
    assert set(console_scripts(setup_kwargs)) == EXECUTABLES


@pytest.mark.parametrize('executable', sorted(EXECUTABLES))
def test_console_script_target_exists(setup_kwargs, executable):
    module, function = console_scripts(setup_kwargs)[executable]
    path = ROOT.joinpath(*module.split('.')).with_suffix('.py')
    assert path.is_file(), f'{executable}: {module} has no file {path.relative_to(ROOT)}'
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert function in functions, f'{executable}: {path.relative_to(ROOT)} defines no {function}()'
