"""launch/team.launch.py against the launch API's stand-ins (test_ros_launch_file.py's).

The simulator gets the team params file and waits for every estimator; each robot's estimator
runs in its own namespace with its own robot_name, the team's params file and the filter
argument; the params files exist, are installed and name the same team.
"""

from pathlib import Path
import runpy
import sys

import pytest
from test_ros_launch_file import (fake_launch_modules, FakeDeclareLaunchArgument,
                                  FakeLaunchConfiguration, FakeNode)
import yaml

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / 'launch' / 'team.launch.py'


@pytest.fixture
def actions(monkeypatch):
    """Return the entities the launch file's description holds."""
    for name, mod in fake_launch_modules().items():
        monkeypatch.setitem(sys.modules, name, mod)
    namespace = runpy.run_path(str(LAUNCH_FILE))
    (entities,) = namespace['generate_launch_description']().args
    return list(entities), namespace['TEAM']


def files_of(action):
    """Return the params file names a Node action reads."""
    return [p.args[0][-1] for p in action.kwargs['parameters'] if not isinstance(p, dict)]


def test_one_estimator_per_robot_and_the_sim(actions):
    entities, team = actions
    nodes = [a for a in entities if isinstance(a, FakeNode)]
    (sim,) = [n for n in nodes if n.kwargs['executable'] == 'sim_node']
    estimators = [n for n in nodes if n.kwargs['executable'] == 'estimator_node']
    assert files_of(sim) == ['sim_team.yaml']
    (given,) = [p for p in sim.kwargs['parameters'] if isinstance(p, dict)]
    assert given['wait_for_subscribers'] == len(team) == given['team_size']
    assert sorted(n.kwargs['namespace'] for n in estimators) == sorted(team)
    for n in estimators:
        assert files_of(n) == ['team.yaml']
        (own,) = [p for p in n.kwargs['parameters'] if isinstance(p, dict)]
        assert own['robot_name'] == n.kwargs['namespace'] and own['team'] == list(team)
        assert isinstance(own['filter'], FakeLaunchConfiguration)
    declared = {a.args[0] for a in entities if isinstance(a, FakeDeclareLaunchArgument)}
    assert declared == {'filter', 'duration'}


def test_the_params_files_name_the_same_team(actions):
    _, team = actions
    sim = yaml.safe_load((ROOT / 'config' / 'sim_team.yaml').read_text())
    est = yaml.safe_load((ROOT / 'config' / 'team.yaml').read_text())
    assert sim['sim_node']['ros__parameters']['team_size'] == len(team)
    assert est['/**']['ros__parameters']['team'] == list(team)
