"""config/estimator.yaml, config/sim.yaml, config/sim_team.yaml: commented, accepted by the nodes.

The first two are ROS 2 params files holding every parameter at its default; sim_team.yaml holds
the simulator's team-mode parameters (TEAM_MODE_PARAMETERS), at their defaults but for mode. They
are checked against the parameter definitions (FIELD_DOCS and EstimatorConfig for the estimator,
SIM_PARAMETERS for the simulator), then handed to the real nodes with ``--params-file``.
"""

import os
from pathlib import Path
import re
import subprocess
import sys

from node_runs import run_until_line_then_interrupt
import pytest
from rcl_interfaces.msg import ParameterType
from relloc_ros.core.config import EstimatorConfig, FIELD_DOCS
from relloc_ros.ros.params import ros_default, SIM_PARAMETERS, TEAM_MODE_PARAMETERS
from relloc_ros.ros.sim_node import TEAM_FIELDS
import yaml

ROOT = Path(__file__).resolve().parents[1]
ESTIMATOR_YAML = ROOT / 'config' / 'estimator.yaml'
SIM_YAML = ROOT / 'config' / 'sim.yaml'
SIM_TEAM_YAML = ROOT / 'config' / 'sim_team.yaml'
#: ROS_DOMAIN_IDs of the node processes started here (one per test).
ESTIMATOR_DOMAIN, SIM_DOMAIN, SIM_TEAM_DOMAIN = 181, 182, 184


def estimator_defaults():
    """Name -> default of every estimator parameter, as EstimatorConfig holds it."""
    defaults = EstimatorConfig()
    return {name: getattr(defaults, name) for name in EstimatorConfig.field_names()}


def sim_defaults():
    """Name -> default of every simulator parameter."""
    return {name: default for name, (default, _) in SIM_PARAMETERS.items()}


def sim_team_defaults():
    """Name -> default of every simulator parameter team mode reads, mode 'team'."""
    return {**{name: SIM_PARAMETERS[name][0] for name in TEAM_MODE_PARAMETERS}, 'mode': 'team'}


# (file, node name, parameter name -> config default)
FILES = [
    pytest.param(ESTIMATOR_YAML, 'estimator_node', estimator_defaults(), id='estimator'),
    pytest.param(SIM_YAML, 'sim_node', sim_defaults(), id='sim'),
    pytest.param(SIM_TEAM_YAML, 'sim_node', sim_team_defaults(), id='sim_team'),
]


def params_of(path, node):
    """Return the ros__parameters mapping of one node in a params file, checking the nesting."""
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict) and list(data) == [node], f'{path.name}: top level {data!r}'
    assert list(data[node]) == ['ros__parameters'], f'{path.name}: {list(data[node])}'
    params = data[node]['ros__parameters']
    assert isinstance(params, dict)
    return params


def test_estimator_parameter_sets_agree():
    # The two definitions the estimator file is checked against name the same parameters.
    assert set(FIELD_DOCS) == set(EstimatorConfig.field_names())


def test_team_mode_parameters_are_simulator_parameters():
    # every parameter team mode reads is declared, the team config's among them
    assert set(TEAM_MODE_PARAMETERS) <= set(SIM_PARAMETERS)
    assert set(TEAM_FIELDS) <= set(TEAM_MODE_PARAMETERS)
    assert len(set(TEAM_MODE_PARAMETERS)) == len(TEAM_MODE_PARAMETERS)


@pytest.mark.parametrize(('path', 'node', 'defaults'), FILES)
def test_file_has_exactly_the_parameters(path, node, defaults):
    params = params_of(path, node)
    assert sorted(params) == sorted(defaults), (
        f'{path.name}: missing {sorted(set(defaults) - set(params))}, '
        f'unknown {sorted(set(params) - set(defaults))}')


@pytest.mark.parametrize(('path', 'node', 'defaults'), FILES)
def test_every_parameter_has_a_comment_with_its_default(path, node, defaults):
    lines = path.read_text().splitlines()
    key_line = re.compile(r'^(\s+)([A-Za-z_]\w*)\s*:')
    seen = set()
    for number, line in enumerate(lines):
        match = key_line.match(line)
        if not match or match.group(2) not in defaults or len(match.group(1)) < 4:
            continue  # the node name and ros__parameters are not parameters
        name = match.group(2)
        seen.add(name)
        comment = []
        if '#' in line:
            comment.append(line.split('#', 1)[1])
        above = number - 1
        while above >= 0 and lines[above].strip().startswith('#'):
            comment.insert(0, lines[above].strip()[1:])
            above -= 1
        text = ' '.join(c.strip() for c in comment)
        assert text, f'{path.name}:{number + 1}: {name} has no comment'
        assert 'Default:' in text, f'{path.name}:{number + 1}: comment of {name} gives no default'
    assert seen == set(defaults), f'{path.name}: key lines not found for {set(defaults) - seen}'


def test_estimator_file_holds_the_defaults():
    params = params_of(ESTIMATOR_YAML, 'estimator_node')
    assert EstimatorConfig.from_mapping(params) == EstimatorConfig()


def _is_type(value, ptype):
    """Whether a YAML value has the type a parameter of ROS type ptype is declared with."""
    if ptype == ParameterType.PARAMETER_STRING:
        return isinstance(value, str)
    if ptype == ParameterType.PARAMETER_BOOL:
        return isinstance(value, bool)
    if ptype == ParameterType.PARAMETER_INTEGER:
        return isinstance(value, int) and not isinstance(value, bool)
    if ptype == ParameterType.PARAMETER_DOUBLE:
        return isinstance(value, float)  # (a node takes an int too; the files show the type)
    if ptype == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return isinstance(value, list) and all(isinstance(v, float) for v in value)
    if ptype == ParameterType.PARAMETER_INTEGER_ARRAY:
        return isinstance(value, list) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value)
    raise AssertionError(f'unexpected parameter type {ptype}')


@pytest.mark.parametrize(('path', 'node', 'defaults'), FILES)
def test_values_are_the_defaults_with_the_declared_types(path, node, defaults):
    params = params_of(path, node)
    for name, default in defaults.items():
        expected, ptype = ros_default(default)
        value = params[name]
        assert _is_type(value, ptype), \
            f'{path.name}: {name}: {value!r} ({type(value).__name__}) for ROS type {ptype}'
        assert value == expected, f'{path.name}: {name} is {value!r}, default {expected!r}'


def test_sim_team_file_gives_team_mode_the_defaults_but_for_mode():
    params = params_of(SIM_TEAM_YAML, 'sim_node')
    differs = {name for name, value in params.items()
               if value != ros_default(SIM_PARAMETERS[name][0])[0]}
    assert differs == {'mode'}


# --- the nodes accept the files ---

def node_command(executable):
    """Return the console script next to this interpreter, or ``python -m`` if there is none."""
    script = Path(sys.executable).parent / executable
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, '-m', f'relloc_ros.ros.{executable}']


def node_env(domain_id):
    """Environment of a node process: its own domain, discovery on this machine only."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    env.pop('ROS_STATIC_PEERS', None)
    return env


@pytest.mark.ros
def test_estimator_node_runs_with_the_params_file():
    command = node_command('estimator_node') + ['--ros-args', '--params-file',
                                                str(ESTIMATOR_YAML)]
    rc, output = run_until_line_then_interrupt(
        command, node_env(ESTIMATOR_DOMAIN),
        'iekf filter, range_bearing sightings, 50 Hz, process noise auto')
    assert rc == 0, output


@pytest.mark.ros
def test_sim_node_runs_with_the_params_file_and_stops_by_itself():
    command = node_command('sim_node') + ['--ros-args', '--params-file', str(SIM_YAML),
                                          '-p', 'duration:=0.5']
    done = subprocess.run(command, env=node_env(SIM_DOMAIN), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=30)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert 'simulating permanent for 0.5 s (seed 0)' in output
    assert 'run finished' in output


@pytest.mark.ros
def test_sim_node_runs_in_team_mode_with_the_team_file_and_stops_by_itself():
    command = node_command('sim_node') + ['--ros-args', '--params-file', str(SIM_TEAM_YAML),
                                          '-p', 'duration:=0.5', '-p', 'team_size:=3']
    done = subprocess.run(command, env=node_env(SIM_TEAM_DOMAIN), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=30)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert 'simulating a team of 3 for 0.5 s (seed 0)' in output
    assert 'run finished' in output
