"""run.widen_arguments: the command line a node hands rcl, mixed lists made doubles (no DDS)."""
from __future__ import annotations

from pathlib import Path

from relloc_ros.ros.run import widen_arguments


def test_param_values_are_widened_inside_ros_args_only():
    argv = ['node', '-p', 'x:=[1, 2.0]', '--ros-args', '-p', 'x:=[1, 2.0]',
            '--param', 'y:=[0.5, 0]', '-p', 'z:=50', '-r', '__ns:=/a', '--', '-p', 'w:=[1, 2.0]']
    out, written = widen_arguments(argv)
    assert out == ['node', '-p', 'x:=[1, 2.0]', '--ros-args', '-p', 'x:=[1.0, 2.0]',
                   '--param', 'y:=[0.5, 0.0]', '-p', 'z:=50', '-r', '__ns:=/a', '--', '-p',
                   'w:=[1, 2.0]']
    assert written == []


def test_a_params_file_with_mixed_lists_is_replaced_by_a_widened_copy(tmp_path):
    mixed = tmp_path / 'mixed.yaml'
    mixed.write_text('n:\n  ros__parameters:\n    a: [0.005, 0, 0, 0.02]\n')
    plain = tmp_path / 'plain.yaml'
    plain.write_text('n:\n  ros__parameters:\n    a: [0.005, 0.0]\n')
    absent = tmp_path / 'absent.yaml'
    out, written = widen_arguments(['node', '--ros-args', '--params-file', str(mixed),
                                    '--params-file', str(plain), '--params-file', str(absent)])
    try:
        assert len(written) == 1
        assert out == ['node', '--ros-args', '--params-file', written[0],
                       '--params-file', str(plain), '--params-file', str(absent)]
        assert Path(written[0]).read_text() == \
            'n:\n  ros__parameters:\n    a: [0.005, 0.0, 0.0, 0.02]\n'
        assert mixed.read_text() == 'n:\n  ros__parameters:\n    a: [0.005, 0, 0, 0.02]\n'
    finally:
        for path in written:
            Path(path).unlink()
