"""``relloc eval`` and ``relloc record-sim`` from the command line: figures, options, errors.

Error cases run ``python -m relloc_ros.cli`` as a separate process, as a user would, and check
the exit code and that stderr holds one clear message and no traceback.
"""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
import shutil
import subprocess
import sys
import textwrap

import pytest
from relloc_ros import cli
from relloc_ros.dataio import bags
from relloc_ros.dataio.bags import BagReader, BagWriter, SIM_TOPICS

ROOT = Path(__file__).resolve().parents[1]
PERMANENT = ROOT / 'bags' / 'permanent'
FIGURES = ('position_rmse_m', 'heading_rmse_deg', 'nees_mean', 'nees_in_95', 'updates')
#: Sightings in a shipped bag (20 Hz for 30 s); the first initializes the filter.
SIGHTINGS = 600


def relloc(*args: str | Path, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run ``relloc ARGS`` in a new process; return it (stdout, stderr, returncode)."""
    return subprocess.run([sys.executable, '-m', 'relloc_ros.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _copy(out: Path, topics: list[str] | None, extra: int = 0) -> Path:
    """Write a copy of the permanent bag holding only some topics, plus extra /foo Strings."""
    with BagReader(PERMANENT) as reader, BagWriter(out) as writer:
        start = reader.info().start_ns
        for topic, msgtype, t, data in reader.raw(topics):
            writer.write_raw(topic, msgtype, t, data)
        string = writer.store.types['std_msgs/msg/String']
        for k in range(extra):
            writer.write_raw('/foo', 'std_msgs/msg/String', start + k * 10**8,
                             writer.store.serialize_cdr(string(data=f'hello {k}'),
                                                        'std_msgs/msg/String'))
    return out


@pytest.fixture(scope='module')
def default_result():
    """Give the JSON of ``relloc eval bags/permanent --json``, run in this process (shared)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['eval', str(PERMANENT), '--json']) == 0
    return json.loads(out.getvalue())


def test_eval_json_from_a_shell():
    proc = relloc('eval', PERMANENT, '--json')
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ''
    _check_figures(json.loads(proc.stdout))


def _check_figures(result: dict, labels: tuple[str, ...] = ('iekf', 'ekf')) -> None:
    for label in labels:
        r = result[label]
        assert set(FIGURES) <= set(r), r
        assert 0.0 < r['position_rmse_m'] < 0.2, (label, r)
        assert 0.0 < r['heading_rmse_deg'] < 20.0, (label, r)
        assert 2.0 < r['nees_mean'] < 6.0, (label, r)  # 4 dof
        assert 0.85 < r['nees_in_95'] <= 1.0, (label, r)
        assert SIGHTINGS - 5 <= r['updates'] <= SIGHTINGS, (label, r)


def test_eval_json(default_result):
    assert set(default_result) >= {'iekf', 'ekf', 'messages', 'seconds'}
    assert set(default_result) - {'iekf', 'ekf', 'messages', 'seconds'} <= {'has_ground_truth',
                                                                            'window_s'}
    assert default_result['window_s'] == [0.0, None]
    _check_figures(default_result)
    # Odometry of both robots, range-bearing sightings, truth; not /relative_position.
    with BagReader(PERMANENT) as reader:
        info = reader.info()
    assert default_result['messages'] == info.message_count - info.topics[
        '/relative_position'][1]
    assert default_result['seconds'] > 0.0
    assert default_result['has_ground_truth'] is True


def test_eval_table(capsys):
    assert cli.main(['eval', str(PERMANENT), '--filter', 'iekf']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:3] == ['filter', 'pos', 'RMSE']
    assert [line.split()[0] for line in lines[3:]] == ['iekf', 'self-check']
    assert lines[4].startswith('self-check iekf: consistent (NIS consistent over 29 windows of '
                               '20 sightings')
    assert 'P-scale consistent: Z over the last (up to) 1000 sightings' in lines[4]


def test_params_file_with_the_defaults_gives_the_default_figures(default_result, capsys):
    assert cli.main(['eval', str(PERMANENT), '--json', '--params-file',
                     str(ROOT / 'config' / 'estimator.yaml')]) == 0
    result = json.loads(capsys.readouterr().out)
    _check_figures(result)
    for label in ('iekf', 'ekf'):
        for key in FIGURES:
            assert result[label][key] == pytest.approx(default_result[label][key],
                                                       rel=1e-12), (label, key)


def test_params_file_with_the_wildcard_form(tmp_path, default_result, capsys):
    params = tmp_path / 'params.yaml'
    params.write_text(textwrap.dedent("""\
        /**:
          ros__parameters:
            measurement_model: position
            filter: ekf
        """))
    assert cli.main(['eval', str(PERMANENT), '--json', '--params-file', str(params)]) == 0
    result = json.loads(capsys.readouterr().out)
    _check_figures(result)
    # The parameters were applied: position sightings give other figures.
    assert result['iekf']['position_rmse_m'] != default_result['iekf']['position_rmse_m']
    # --filter configured runs only the file's filter.
    assert cli.main(['eval', str(PERMANENT), '--json', '--params-file', str(params),
                     '--filter', 'configured']) == 0
    configured = json.loads(capsys.readouterr().out)
    assert set(configured) & {'iekf', 'ekf'} == {'ekf'}
    assert configured['ekf']['position_rmse_m'] == result['ekf']['position_rmse_m']


def test_params_file_for_playback_with_use_sim_time(tmp_path, default_result, capsys):
    # The usual file for a node fed by a bag: use_sim_time for every node, the estimator's own
    # parameters by name. use_sim_time is rclpy's, not the estimator's: offline it is dropped.
    params = tmp_path / 'params.yaml'
    params.write_text(textwrap.dedent("""\
        /**:
          ros__parameters:
            use_sim_time: true
        estimator_node:
          ros__parameters:
            filter: ekf
        """))
    assert cli.main(['eval', str(PERMANENT), '--json', '--params-file', str(params),
                     '--filter', 'configured']) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['ekf']['position_rmse_m'] == default_result['ekf']['position_rmse_m']


def test_plot_writes_a_png(tmp_path, capsys):
    png = tmp_path / 'out.png'
    assert cli.main(['eval', str(PERMANENT), '--plot', str(png)]) == 0
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert png.stat().st_size > 10_000
    assert f'wrote {png}' in capsys.readouterr().err


# --- bags that cannot be evaluated, or only partly ---

def _fails_cleanly(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode != 0, proc.stdout
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert proc.stderr.startswith('relloc eval: error: '), proc.stderr
    for needle in needles:
        assert needle in proc.stderr, proc.stderr


def test_missing_bag(tmp_path):
    _fails_cleanly(relloc('eval', tmp_path / 'absent', '--json'), 'absent', 'no such bag')


def test_corrupt_bag(tmp_path):
    bag = tmp_path / 'corrupt'
    bag.mkdir()
    (bag / 'corrupt.mcap').write_bytes(b'\x00garbage\xff' * 100)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [garbage\n')
    _fails_cleanly(relloc('eval', bag, '--json'), 'corrupt', 'cannot read bag')


def test_garbage_mcap_with_valid_metadata(tmp_path):
    bag = tmp_path / 'permanent'
    bag.mkdir()
    shutil.copy(PERMANENT / 'metadata.yaml', bag)
    (bag / 'permanent.mcap').write_bytes(b'\x00garbage\xff' * 1000)
    _fails_cleanly(relloc('eval', bag), 'cannot read bag')


def test_truncated_bag(tmp_path):
    bag = tmp_path / 'cut'
    shutil.copytree(PERMANENT, bag)
    mcap = bag / 'permanent.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    _fails_cleanly(relloc('eval', bag, '--json'), 'cut: cannot read bag')


def test_bag_corrupt_in_the_middle(tmp_path):
    # Footer and index intact, so the bag opens; the damage shows while reading messages.
    bag = tmp_path / 'damaged'
    shutil.copytree(PERMANENT, bag)
    mcap = bag / 'permanent.mcap'
    data = bytearray(mcap.read_bytes())
    third = len(data) // 3
    data[third:third + 20000] = b'\xab' * 20000
    mcap.write_bytes(bytes(data))
    _fails_cleanly(relloc('eval', bag, '--json'), 'damaged: bag is corrupt or truncated')


def test_bag_without_ground_truth(tmp_path):
    bag = _copy(tmp_path / 'no_truth',
                ['/local/odom', '/target/odom', '/range_bearing', '/relative_position'])
    proc = relloc('eval', bag)
    assert proc.returncode == 0, proc.stderr
    assert 'no /ground_truth/relative_pose' in proc.stdout
    proc = relloc('eval', bag, '--json')
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result['has_ground_truth'] is False
    for label in ('iekf', 'ekf'):
        r = result[label]
        assert [r[k] for k in FIGURES[:4]] == [None] * 4, r
        # The filters still ran.
        assert SIGHTINGS - 5 <= r['updates'] <= SIGHTINGS and r['estimates'] > 1000, r


def test_unknown_extra_topics_are_ignored(tmp_path, default_result):
    bag = _copy(tmp_path / 'extra', list(SIM_TOPICS), extra=50)
    proc = relloc('eval', bag, '--json')
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result['messages'] == default_result['messages']
    for label in ('iekf', 'ekf'):
        for key in FIGURES:
            assert result[label][key] == default_result[label][key], (label, key)


def test_bag_without_odometry(tmp_path):
    bag = _copy(tmp_path / 'no_odom',
                ['/range_bearing', '/relative_position', '/ground_truth/relative_pose'])
    _fails_cleanly(relloc('eval', bag, '--json'), 'no odometry')


def test_bag_without_sightings(tmp_path):
    bag = _copy(tmp_path / 'no_sightings', ['/local/odom', '/target/odom'])
    _fails_cleanly(relloc('eval', bag), 'no sightings on /range_bearing')


def test_missing_params_file(tmp_path):
    _fails_cleanly(relloc('eval', PERMANENT, '--params-file', tmp_path / 'absent.yaml'),
                   'absent.yaml')


def test_estimate_topic_missing(tmp_path):
    _fails_cleanly(relloc('eval', PERMANENT, '--estimate-topic', '/relative_pose'),
                   'no topic /relative_pose')


# --- record-sim ---

def test_record_sim_refuses_an_existing_path(tmp_path):
    out = tmp_path / 'bag'
    out.mkdir()
    (out / 'mine.txt').write_text('keep me')
    before = (out / 'mine.txt').stat().st_mtime_ns
    proc = relloc('record-sim', out, '--duration', '1')
    assert proc.returncode != 0
    assert 'Traceback' not in proc.stderr
    assert 'exists already' in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']
    assert sorted(p.name for p in out.iterdir()) == ['mine.txt']
    assert (out / 'mine.txt').read_text() == 'keep me'
    assert (out / 'mine.txt').stat().st_mtime_ns == before


@pytest.mark.parametrize('error', [KeyboardInterrupt, RuntimeError])
def test_interrupted_record_sim_leaves_nothing(tmp_path, monkeypatch, error):
    real = bags.sim_messages
    written = []

    def failing(*args, **kwargs):
        for k, item in enumerate(real(*args, **kwargs)):
            if k == 500:
                raise error('interrupted midway')
            written.append(item)
            yield item
    monkeypatch.setattr(bags, 'sim_messages', failing)
    argv = ['record-sim', str(tmp_path / 'bag'), '--duration', '5']
    if error is KeyboardInterrupt:
        assert cli.main(argv) == 130
    else:
        with pytest.raises(RuntimeError, match='midway'):
            cli.main(argv)
    assert len(written) == 500
    assert list(tmp_path.iterdir()) == []


def test_record_sim_writes_a_bag_eval_reads(tmp_path, capsys):
    out = tmp_path / 'short'
    assert cli.main(['record-sim', str(out), '--duration', '5', '--odom-rate', '50',
                     '--seed', '3']) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ['short']
    capsys.readouterr()
    assert cli.main(['eval', str(out), '--json']) == 0
    result = json.loads(capsys.readouterr().out)
    assert 90 <= result['iekf']['updates'] <= 100


def test_record_sim_team_writes_every_robot_sighting_and_truth(tmp_path, capsys):
    import numpy as np
    from relloc_ros.dataio.teambag import read_team_bag
    from relloc_ros.sim.team import simulate_team, TeamSimConfig
    out = tmp_path / 'team'
    assert cli.main(['record-sim', str(out), '--team', '3', '--duration', '4', '--odom-rate',
                     '20', '--truth-rate', '10', '--seed', '5', '--field-of-view', '360',
                     '--max-range', '100', '--miss-probability', '0']) == 0
    printed = capsys.readouterr().out
    rec = read_team_bag(out)
    assert rec.names == ('robot1', 'robot2', 'robot3')
    sim = simulate_team(TeamSimConfig(robots=3, duration_s=4.0, odom_rate_hz=20.0,
                                      field_of_view=2 * np.pi, max_range=100.0,
                                      miss_probability=0.0, start_ns=1000 * 10**9),
                        np.random.default_rng(5))
    for k, name in enumerate(rec.names):
        np.testing.assert_array_equal(rec.odometry[name].stamps_ns,
                                      1000 * 10**9 + 50_000_000 * np.arange(81))
        np.testing.assert_array_equal(rec.odometry[name].twist, sim.odometry[k])
        # the variances of the true twist about it, per sample: density times the rate
        np.testing.assert_allclose(rec.odometry[name].variance,
                                   np.tile(np.array(sim.config.process_noise) * 20.0, (81, 1)))
    assert len(rec.sightings) == len(rec.truth) == 6
    for (a, b), seen in rec.sightings.items():
        # everyone sees everyone at every sighting stamp (5 Hz from 0.2 s to 4 s)
        np.testing.assert_array_equal(seen.stamps_ns, 1000 * 10**9 + 200_000_000 *
                                      np.arange(1, 21))
        o, t = rec.names.index(a), rec.names.index(b)
        np.testing.assert_array_equal(seen.z, sim.z[(sim.observer == o) & (sim.target == t)])
        truth = rec.truth[(a, b)]
        np.testing.assert_array_equal(truth.stamps_ns, sim.stamps_ns[::2])
        np.testing.assert_array_equal(truth.pose[:, :3], sim.relative(o, t)[::2, :3])
        np.testing.assert_allclose(truth.pose[:, 3], sim.relative(o, t)[::2, 3], atol=1e-15)
    assert f'wrote {out}: {rec.message_count} messages, team of 3' in printed
    assert '120 sightings' in printed and 'truth 10 Hz' in printed


@pytest.mark.parametrize('args, message', [
    (['--team', '3', '--scenario', 'permanent'], '--scenario: not with --team'),
    (['--team', '3', '--local-odom-noise', '1', '1', '1', '1'], '--local-odom-noise: not with'),
    (['--max-range', '3'], '--max-range: only with --team'),
    (['--team', '1'], 'a team of 2 to 64 robots'),
    (['--team', '3', '--truth-rate', '30'], 'must divide the odometry rate'),
    (['--team', '3', '--sighting-rate', '7'], 'must divide'),
    (['--team', '3', '--miss-probability', '1'], 'must be in [0, 1)'),
])
def test_record_sim_team_refuses_options_that_do_not_apply(tmp_path, args, message):
    proc = relloc('record-sim', tmp_path / 'bag', '--duration', '1', *args)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    assert message in proc.stderr, proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_eval_takes_several_bags_in_one_process(default_result, tmp_path):
    """One JSON object per bag and line; a bag that cannot be read is reported, the rest run."""
    non_permanent = ROOT / 'bags' / 'non_permanent'
    proc = relloc('eval', PERMANENT, tmp_path / 'missing', non_permanent, '--json')
    assert proc.returncode == 2, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 2
    first, second = (json.loads(line) for line in lines)
    assert first['bag'] == str(PERMANENT) and second['bag'] == str(non_permanent)
    for label in ('iekf', 'ekf'):  # each bag scored as when it is evaluated alone
        assert first[label] == default_result[label]
    assert second['iekf']['position_rmse_m'] != first['iekf']['position_rmse_m']
    assert proc.stderr.count('relloc eval: error:') == 1
    assert f'{tmp_path / "missing"}: no such bag' in proc.stderr
    table = relloc('eval', PERMANENT, non_permanent)
    assert table.returncode == 0, table.stderr
    assert table.stdout.count('relloc eval ') == 2
