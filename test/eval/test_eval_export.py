"""``relloc eval --skip/--until`` (scoring windows) and ``--export`` (TUM and CSV files for evo).

The exported files are checked with evo itself: ``evo_ape tum`` on a filter's truth and
estimate files gives ``relloc eval``'s position RMSE, run offline and on a recorded estimate
topic.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from relloc_ros import cli
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio import conversions
from relloc_ros.dataio.bags import BagReader, BagWriter, TOPIC_TYPES
from relloc_ros.estimator.timeline import Estimate
from relloc_ros.eval import export, metrics
from relloc_ros.eval.bag_eval import load_bag, run_on_bag, score, scored_rows, Window

ROOT = Path(__file__).resolve().parents[2]
NON_PERMANENT = ROOT / 'bags' / 'non_permanent'
EVO_APE = Path(sys.executable).with_name('evo_ape')


def _eval_json(*args: str | Path) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['eval', *map(str, args), '--json']) == 0
    return json.loads(out.getvalue())


def _evo_rmse(truth: Path, estimate: Path, home: Path) -> float:
    """Return evo_ape's RMSE of the translation part (no alignment), full precision."""
    results = home / f'{estimate.stem}.zip'
    env = dict(os.environ, HOME=str(home), MPLBACKEND='Agg')
    proc = subprocess.run([str(EVO_APE), 'tum', str(truth), str(estimate), '--save_results',
                           str(results), '--no_warnings'], capture_output=True, text=True,
                          timeout=120, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with zipfile.ZipFile(results) as z:
        return float(json.loads(z.read('stats.json'))['rmse'])


@pytest.fixture(scope='module')
def decoded():
    """Give the non-permanent bag's data and the EKF's offline trace over it."""
    data = load_bag(NON_PERMANENT, EstimatorConfig().measurement_model)
    return data, run_on_bag(data, EstimatorConfig.from_mapping({'filter': 'ekf'}))


# --- TUM and CSV files ---

def test_tum_lines_round_trip_stamps_poses_and_heading():
    stamps = np.array([1_000_000_001, 2_500_000_000, 3_999_999_999], dtype=np.int64)
    poses = np.array([[1.0, -2.0, 0.5, 0.3], [0.1, 0.2, 0.3, -3.0], [1e-9, 5.0, -1.0, 3.1]])
    text = export.tum_text(stamps, poses)
    first = text.splitlines()[0].split()
    assert first[0] == '1.000000001'
    # a rotation about z by theta: (0, 0, sin(theta/2), cos(theta/2)), unit norm
    assert [float(v) for v in first[4:]] == pytest.approx(
        [0.0, 0.0, math.sin(0.15), math.cos(0.15)], abs=1e-15)
    back_ns, back = export.read_tum_text(text)
    assert back_ns.tolist() == stamps.tolist()
    assert back[:, :3].tolist() == poses[:, :3].tolist()  # written with all digits
    assert back[:, 3] == pytest.approx(poses[:, 3], abs=1e-12)


def test_tum_refuses_mismatched_rows():
    with pytest.raises(ConfigError, match='2 stamps for 3 poses'):
        export.tum_text(np.zeros(2, dtype=np.int64), np.zeros((3, 4)))


def test_csv_holds_estimate_truth_and_covariance_row_major():
    cov = np.arange(16.0).reshape(1, 4, 4)
    text = export.csv_text(np.array([7_000_000_000]), np.array([[1.0, 2.0, 3.0, 0.5]]), cov,
                           np.array([[1.5, 2.5, 3.5, 0.25]]))
    head, row = (line.split(',') for line in text.splitlines())
    assert head[:9] == ['stamp_s', 'x', 'y', 'z', 'theta', 'true_x', 'true_y', 'true_z',
                        'true_theta']
    values = dict(zip(head, row))
    assert values['stamp_s'] == '7.000000000'
    assert float(values['cov_x_y']) == 1.0 and float(values['cov_y_x']) == 4.0
    assert float(values['cov_theta_z']) == 14.0 and float(values['true_theta']) == 0.25
    no_truth = export.csv_text(np.array([7]), np.zeros((1, 4)), cov, None)
    assert no_truth.splitlines()[1].split(',')[5:9] == [''] * 4


def test_file_label_of_a_topic():
    assert export.file_label('/robot1/relative_pose') == 'robot1_relative_pose'
    assert export.file_label('iekf') == 'iekf'


# --- the scoring window ---

def test_window_scores_exactly_the_rows_inside_it(decoded):
    data, trace = decoded
    window = Window(5.0, 25.0)
    got = score(trace.stamps_ns, trace.estimate, trace.covariance, data.truth_ns, data.truth,
                window, data.start_ns)
    lo, hi = data.start_ns + 5_000_000_000, data.start_ns + 25_000_000_000
    inside = (trace.stamps_ns >= lo) & (trace.stamps_ns <= hi)
    ref = metrics.interpolate_truth(trace.stamps_ns[inside], data.truth_ns, data.truth)
    err = metrics.state_errors(ref, trace.estimate[inside])
    assert got['scored'] == int(inside.sum()) > 0
    assert got['position_rmse_m'] == pytest.approx(metrics.position_rmse(err), rel=1e-12)
    assert got['nees_mean'] == pytest.approx(
        float(np.mean(metrics.nees(err, trace.covariance[inside]))), rel=1e-12)
    whole = score(trace.stamps_ns, trace.estimate, trace.covariance, data.truth_ns, data.truth)
    assert whole['scored'] > got['scored']
    assert whole['position_rmse_m'] != got['position_rmse_m']


def test_a_window_past_the_run_scores_nothing(decoded):
    data, trace = decoded
    got = score(trace.stamps_ns, trace.estimate, trace.covariance, data.truth_ns, data.truth,
                Window(1000.0), data.start_ns)
    assert got['scored'] == 0 and got['position_rmse_m'] is None


@pytest.mark.parametrize('skip, until, message', [
    (-1.0, None, '--skip must be'), (math.nan, None, '--skip must be'),
    (5.0, 5.0, 'must be after --skip'), (5.0, 2.0, 'must be after --skip')])
def test_window_refuses_bad_bounds(skip, until, message):
    with pytest.raises(ConfigError, match=message):
        Window(skip, until)


def test_skip_leaves_the_convergence_out():
    """The first seconds, started from a coarse sighting, dominate the whole-run NEES."""
    whole = _eval_json(NON_PERMANENT, '--filter', 'ekf')
    later = _eval_json(NON_PERMANENT, '--filter', 'ekf', '--skip', '5')
    assert later['window_s'] == [5.0, None]
    assert later['ekf']['scored'] < whole['ekf']['scored']
    assert later['ekf']['estimates'] == whole['ekf']['estimates']  # the run is the same
    assert later['ekf']['nees_mean'] < whole['ekf']['nees_mean']


def test_until_before_skip_is_a_clear_error():
    proc = subprocess.run([sys.executable, '-m', 'relloc_ros.cli', 'eval', str(NON_PERMANENT),
                           '--skip', '10', '--until', '5'], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.startswith('relloc eval: error: --until (5 s) must be after --skip')


# --- export, checked with evo ---

def test_export_matches_evo_ape(tmp_path):
    result = _eval_json(NON_PERMANENT, '--skip', '2', '--until', '28', '--export',
                        tmp_path / 'out')
    assert sorted(Path(f).name for f in result['exported']) == [
        'ekf.csv', 'ekf.truth.tum', 'ekf.tum', 'iekf.csv', 'iekf.truth.tum', 'iekf.tum']
    for label in ('iekf', 'ekf'):
        out = tmp_path / 'out'
        stamps, est = export.read_tum(out / f'{label}.tum')
        truth_stamps, _ = export.read_tum(out / f'{label}.truth.tum')
        assert truth_stamps.tolist() == stamps.tolist()
        assert stamps.size == result[label]['scored']
        rmse = _evo_rmse(out / f'{label}.truth.tum', out / f'{label}.tum', tmp_path)
        assert abs(rmse - result[label]['position_rmse_m']) < 1e-6, (label, rmse, result)


def _with_recorded_estimates(out: Path, decoded) -> Path:
    """Copy the bag and add the EKF's offline estimates as a recorded /relative_pose topic."""
    _, trace = decoded
    with BagReader(NON_PERMANENT) as reader, BagWriter(out) as writer:
        for topic, msgtype, t, data in reader.raw():
            writer.write_raw(topic, msgtype, t, data)
        for t, x, cov in zip(trace.stamps_ns.tolist(), trace.estimate, trace.covariance):
            writer.write_raw('/relative_pose', TOPIC_TYPES['/relative_pose'], t,
                             conversions.pose_with_covariance_cdr(Estimate(t, x, cov), 'base'))
    return out


def test_export_of_a_recorded_estimate_topic(tmp_path, decoded):
    bag = _with_recorded_estimates(tmp_path / 'recorded', decoded)
    offline = _eval_json(bag, '--filter', 'ekf', '--skip', '3')
    recorded = _eval_json(bag, '--estimate-topic', '/relative_pose', '--skip', '3',
                          '--export', tmp_path / 'out', '--plot', tmp_path / 'live.png')
    figures = recorded['/relative_pose']
    assert figures['scored'] == offline['ekf']['scored']
    # the recorded messages carry the pose as a quaternion and a float64 covariance
    assert figures['position_rmse_m'] == pytest.approx(offline['ekf']['position_rmse_m'],
                                                       rel=1e-12)
    assert figures['nees_mean'] == pytest.approx(offline['ekf']['nees_mean'], rel=1e-9)
    out = tmp_path / 'out'
    rmse = _evo_rmse(out / 'relative_pose.truth.tum', out / 'relative_pose.tum', tmp_path)
    assert abs(rmse - figures['position_rmse_m']) < 1e-6
    assert (tmp_path / 'live.png').stat().st_size > 10_000


def test_export_without_ground_truth_writes_the_estimates(tmp_path, decoded):
    data, trace = decoded
    rows = scored_rows(trace.stamps_ns, trace.estimate, trace.covariance,
                       np.zeros(0, dtype=np.int64), np.zeros((0, 4)), Window(1.0), data.start_ns)
    assert rows.truth is None and rows.stamps_ns.size > 0
    written = export.export_run(tmp_path, 'ekf', rows.stamps_ns, rows.estimate,
                                rows.covariance, rows.truth)
    assert [f.name for f in written] == ['ekf.tum', 'ekf.csv']
    assert export.read_tum(written[0])[0].tolist() == rows.stamps_ns.tolist()
