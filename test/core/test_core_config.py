"""Configuration: defaults valid, every bad value raises ConfigError naming its field."""
from __future__ import annotations

import math

import pytest

from relloc_ros.core.config import EstimatorConfig, FilterKind, RangeBearingForm
from relloc_ros.core.errors import ConfigError, RellocError


def test_defaults_and_coercion() -> None:
    cfg = EstimatorConfig.from_mapping({'filter': 'ekf', 'process_noise': [1, 2, 3, 4]})
    assert cfg.filter is FilterKind.EKF
    assert cfg.process_noise == (1.0, 2.0, 3.0, 4.0)
    assert EstimatorConfig().range_bearing_form is RangeBearingForm.CONVERTED
    assert EstimatorConfig.from_mapping(cfg.as_dict()) == cfg


@pytest.mark.parametrize('values,field,detail', [
    ({'filter': 'ukf'}, 'filter', "'iekf', 'ekf'"),
    ({'measurement_model': 'lidar'}, 'measurement_model', "'range_bearing', 'position'"),
    ({'range_bearing_form': 'exact'}, 'range_bearing_form', "'converted', 'direct'"),
    ({'process_noise_mode': 'x'}, 'process_noise_mode', "'fixed', 'odometry', 'auto'"),
    ({'process_noise': [1.0, 2.0, 3.0]}, 'process_noise', 'expected 4 values'),
    ({'process_noise': [1.0, -2.0, 3.0, 4.0]}, r'process_noise\[1\]', '>= 0'),
    ({'measurement_noise': [0.1, 0.0, 0.1]}, r'measurement_noise\[1\]', '> 0'),
    ({'position_noise': [0.1, math.nan, 0.1]}, r'position_noise\[1\]', 'finite'),
    ({'initial_state': [0.0, 0.0, math.inf, 0.0]}, r'initial_state\[2\]', 'finite'),
    ({'initial_covariance': 'big'}, 'initial_covariance', 'list of 4'),
    ({'initial_covariance': [1.0, 1.0, 1.0, 'a']}, r'initial_covariance\[3\]', 'number'),
    ({'frequency': 0.0}, 'frequency', '> 0'),
    ({'frequency': True}, 'frequency', 'number'),
    ({'gate_threshold': -1.0}, 'gate_threshold', '>= 0'),
    ({'local_frame': ''}, 'local_frame', 'non-empty'),
    ({'init_from_first_sighting': 'yes'}, 'init_from_first_sighting', 'true or false'),
    ({'odometry_delay': 2.5}, 'odometry_delay', 'must be in -2..2 s'),
    ({'sighting_delay': 2.5}, 'sighting_delay', 'must be in -2..2 s, got 2.5'),
    ({'sighting_delay': -2.01}, 'sighting_delay', 'must be in -2..2 s'),
    ({'sighting_delay': math.nan}, 'sighting_delay', 'finite'),
    ({'sighting_delay': '45 ms'}, 'sighting_delay', 'expected a number'),
    ({'sighting_delay': True}, 'sighting_delay', 'expected a number'),
    ({'bogus': 1}, 'bogus', 'known:'),
])
def test_bad_values_name_the_field(values: dict[str, object], field: str, detail: str) -> None:
    with pytest.raises(ConfigError, match=field) as info:
        EstimatorConfig.from_mapping(values)
    assert detail in str(info.value)
    assert isinstance(info.value, RellocError)


def test_sighting_delay_bounds_are_inclusive() -> None:
    assert EstimatorConfig(sighting_delay=2).sighting_delay == 2.0
    assert EstimatorConfig(sighting_delay=-2.0).sighting_delay == -2.0
    assert EstimatorConfig().sighting_delay == 0.0


def test_config_is_frozen() -> None:
    cfg = EstimatorConfig()
    with pytest.raises(AttributeError):
        cfg.frequency = 3.0  # type: ignore[misc]
    assert cfg.replace(frequency=3.0).frequency == 3.0
    with pytest.raises(ConfigError):
        cfg.replace(frequency=-3.0)
