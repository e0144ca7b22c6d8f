"""Params files offline: integers for doubles taken as doubles, mixed lists widened for rcl.

Pure: PyYAML and the core only (relloc_ros.dataio.paramsfile), plus ``relloc eval
--params-file`` run in this process.
"""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
import textwrap

import pytest
from relloc_ros import cli
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio.paramsfile import node_parameters, widen_mixed_arrays

ROOT = Path(__file__).resolve().parents[2]
PERMANENT = ROOT / 'bags' / 'permanent'


@pytest.mark.parametrize(('text', 'expected'), [
    ('[1, 2.5]', '[1.0, 2.5]'),
    ('[0.005, 0, -3, +4, 2e-5]', '[0.005, 0.0, -3.0, +4.0, 2e-5]'),
    ('a:\n  - 1\n  - 0.5\n', 'a:\n  - 1.0\n  - 0.5\n'),
    ('x: {y: [1, 2.0], z: [3.0, 4]}\n', 'x: {y: [1.0, 2.0], z: [3.0, 4.0]}\n'),
])
def test_mixed_numeric_lists_are_widened_in_place(text, expected):
    assert widen_mixed_arrays(text) == expected


@pytest.mark.parametrize('text', [
    '[1, 2, 3]',                 # an integer array: rcl reads it, the node converts it
    '[1.0, 2.0]',                # a double array
    "['1', 2.0]",                # a quoted string is not a number
    '[1, true]',                 # a bool is not a number: rcl refuses it, as before
    '[1, abc]',
    'frequency: 50',             # a scalar: rcl reads it, the node converts it
    'x: [1, 2.0',                # not YAML: left for rcl to report
    '',
])
def test_other_text_is_left_alone(text):
    assert widen_mixed_arrays(text) == text


def test_comments_and_layout_survive(tmp_path):
    text = textwrap.dedent("""\
        # noise, target frame
        estimator_node:
          ros__parameters:
            process_noise: [0.005, 0, 0, 0.02]  # no lateral noise
            filter: ekf
        """)
    assert widen_mixed_arrays(text) == text.replace('0.005, 0, 0,', '0.005, 0.0, 0.0,')


def _params(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(textwrap.dedent(text))
    return path


def test_integers_for_doubles_make_the_same_config(tmp_path):
    ints = node_parameters(_params(tmp_path, """
        estimator_node:
          ros__parameters:
            frequency: 40
            process_noise: [1, 1, 1, 1]
            initial_state: [1, 0.5, 0, 0]
            gate_threshold: 16
        """))
    config = EstimatorConfig.from_mapping(ints)
    assert config == EstimatorConfig(frequency=40.0, process_noise=(1.0, 1.0, 1.0, 1.0),
                                     initial_state=(1.0, 0.5, 0.0, 0.0), gate_threshold=16.0)
    assert isinstance(config.frequency, float)
    assert all(isinstance(v, float) for v in config.initial_state)


@pytest.mark.parametrize(('entry', 'message'), [
    ('frequency: fast', "frequency: expected a number, got 'fast'"),
    ('frequency: true', 'frequency: expected a number, got True'),
    ('queue_limit: 5.0', 'queue_limit: expected an integer, got 5.0'),
    ('frequency: -5', 'frequency: must be > 0, got -5.0'),
])
def test_other_types_are_still_refused(tmp_path, entry, message):
    params = node_parameters(_params(tmp_path, f"""
        estimator_node:
          ros__parameters:
            {entry}
        """))
    with pytest.raises(ConfigError, match=message):
        EstimatorConfig.from_mapping(params)


def _eval(params_file):
    """Run ``relloc eval --params-file FILE --filter configured``; its figures (not its time)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['eval', str(PERMANENT), '--json', '--params-file', str(params_file),
                         '--filter', 'configured']) == 0
    result = json.loads(out.getvalue())
    result.pop('seconds')
    return result


def test_relloc_eval_takes_integers_for_doubles(tmp_path):
    floats = tmp_path / 'floats.yaml'
    floats.write_text('estimator_node:\n  ros__parameters:\n    filter: ekf\n'
                      '    frequency: 25.0\n    initial_covariance: [1.0, 1.0, 1.0, 2.0]\n')
    ints = tmp_path / 'ints.yaml'
    ints.write_text('estimator_node:\n  ros__parameters:\n    filter: ekf\n'
                    '    frequency: 25\n    initial_covariance: [1, 1, 1, 2]\n')
    assert _eval(ints) == _eval(floats)
