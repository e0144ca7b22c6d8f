"""sim_node's team config from its parameters (no DDS): fields set, errors named by parameter."""
from __future__ import annotations

import math

import pytest
from relloc_ros.core.errors import ConfigError
from relloc_ros.ros.sim_node import team_config_from, TEAM_FIELDS
import sim_replica


def test_every_team_field_comes_from_its_parameter():
    params = sim_replica.sim_parameters(
        mode='team', team_size=5, duration=12.0, odom_rate=40.0, sighting_rate=8.0,
        field_of_view=math.pi, max_range=9.0, miss_probability=0.5,
        range_bearing_noise=(0.04, 0.01, 0.02), process_noise=(1e-3, 2e-3, 3e-3, 4e-3))
    config = team_config_from(params)
    for name, field in TEAM_FIELDS.items():
        value = params[name]
        assert getattr(config, field) == (tuple(value) if isinstance(value, list) else value)
    assert (config.robots, config.duration_s, config.odom_rate_hz, config.sighting_rate_hz) == \
        (5, 12.0, 40.0, 8.0)


@pytest.mark.parametrize(('changes', 'message'), [
    ({'sighting_rate': 30.0}, "'sighting_rate' (30) must divide 'odom_rate' (100)"),
    ({'miss_probability': 1.0}, "'miss_probability': in [0, 1)"),
    ({'max_range': 0.0}, "'max_range': a positive number"),
    ({'team_prefix': 'a b'}, "'team_prefix': 'a b' is not a topic namespace"),
    ({'process_noise': [1.0, -1.0, 0.0, 0.0]}, "'process_noise': 4 numbers >= 0"),
])
def test_a_bad_value_is_refused_naming_the_parameter(changes, message):
    with pytest.raises(ConfigError) as info:
        team_config_from(sim_replica.sim_parameters(mode='team', **changes))
    assert message in str(info.value)
