"""``relloc bench --smoke``: the benchmarks run, their output is well formed, the checks hold.

No figure here is compared with a speed: the machine is noisy and CI runs these only so that
the benchmarks keep working. What is checked is the structure of the output and the
correctness checks (our EKF equals filterpy's to 1e-9 after every step).
"""
from __future__ import annotations

import contextlib
import io
import json
import math
from typing import Any

import pytest
from relloc_ros import cli
from relloc_ros.bench import benchmarks
from relloc_ros.core.config import MeasurementModel

ROW_KEYS = {'benchmark', 'case', 'figure', 'unit', 'baseline', 'baseline_label', 'ratio',
            'ratio_label', 'target', 'met', 'note', 'details', 'machine', 'date'}


def _relloc(*args: str) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(list(args))
    return code, out.getvalue()


@pytest.fixture(scope='module')
def smoke() -> dict[str, Any]:
    """One ``relloc bench --smoke --json`` run, shared by the tests of this module."""
    code, text = _relloc('bench', '--smoke', '--json')
    assert code == 0
    result: dict[str, Any] = json.loads(text)
    return result


def test_every_benchmark_gives_rows_with_absolute_figures(smoke: dict[str, Any]) -> None:
    assert smoke['smoke'] is True
    assert {'cpu', 'cores', 'date', 'python', 'numpy'} <= set(smoke['machine'])
    assert smoke['machine']['cores'] >= 1
    names = [r['benchmark'] for r in smoke['rows']]
    assert set(names) == set(benchmarks.BENCHMARK_NAMES)
    for row in smoke['rows']:
        assert set(row) == ROW_KEYS, row
        assert row['machine'] and row['date']
        if row['benchmark'] == 'mrclam_report' and row['note'].startswith('skipped'):
            continue
        assert math.isfinite(row['figure']), row
        # a fitted slope over the smoke run's few and small inputs may come out at or below
        # zero (the eval-vs-length one did: -0.37 s per M over 5 k to 20 k messages, each
        # timed in a new process); every measured figure is positive
        if 'r2' not in row['details']:
            assert row['figure'] > 0.0, row
        if row['baseline'] is not None:
            assert math.isfinite(row['baseline']) and row['baseline'] > 0.0, row
        if row['target']:
            assert row['met'] in (True, False), row


def test_filter_step_rows_cover_both_filters_and_models(smoke: dict[str, Any]) -> None:
    rows = {r['case']: r for r in smoke['rows'] if r['benchmark'] == 'filter_step'}
    assert {'ekf position', 'iekf position', 'ekf range_bearing',
            'iekf range_bearing (converted)', 'iekf range_bearing (direct)'} <= set(rows)
    for case, row in rows.items():
        assert row['baseline_label'] == ('our IEKF step, compiled loop' if 'scheduled' in case
                                         else 'filterpy ExtendedKalmanFilter')
        assert row['ratio'] == pytest.approx(row['baseline'] / row['figure'])
    for model in ('position', 'range_bearing'):
        row = rows[f'iekf_scheduled {model} (compiled steps)']
        assert row['details']['missed_lookups'] == 0
        # it tracks what the IEKF tracks (smoke: 2 s, measured 0.11 m; full: 0.014 and 0.045 m)
        assert row['details']['max_position_gap_m'] < 0.25
        assert 'read at every step' in row['note']
    for case in ('ekf position', 'ekf range_bearing'):
        check = rows[case]['details']['filterpy_check']
        assert check['steps'] == rows[case]['details']['steps'] > 0
        assert check['max_state_diff'] <= benchmarks.FILTERPY_TOLERANCE
        assert check['max_covariance_diff'] <= benchmarks.FILTERPY_TOLERANCE


@pytest.mark.parametrize('model', [MeasurementModel.POSITION, MeasurementModel.RANGE_BEARING])
def test_our_ekf_equals_filterpy_after_every_step(model: MeasurementModel) -> None:
    steps = benchmarks.simulated_steps(3.0, seed=4)
    worst = benchmarks.compare_with_filterpy(benchmarks.step_config('ekf', model, steps), steps)
    assert worst['steps'] == len(steps.dt) == 300
    assert worst['max_state_diff'] <= 1e-9
    assert worst['max_covariance_diff'] <= 1e-9


def test_the_filterpy_check_catches_a_different_filter() -> None:
    """A process noise off by one part in a thousand is caught, so the check is not vacuous."""
    steps = benchmarks.simulated_steps(1.0)
    cfg = benchmarks.step_config('ekf', MeasurementModel.RANGE_BEARING, steps)
    with pytest.raises(benchmarks.BenchmarkCheckError, match='differ at step'):
        benchmarks.compare_with_filterpy(cfg, steps, q_scale=1.001)


def test_eval_and_scaling_rows_report_their_measurements(smoke: dict[str, Any]) -> None:
    rows = [r for r in smoke['rows'] if r['benchmark'] == 'eval_throughput']
    rate, split = rows
    assert rate['details']['bag_messages'] > 10_000
    assert 0 < rate['details']['eval_messages'] <= rate['details']['bag_messages']
    assert rate['ratio'] == pytest.approx(rate['figure'] / rate['baseline'])
    assert 0.0 < split['ratio'] < 1.0
    fresh, shared = [r for r in smoke['rows'] if r['case'].startswith('eval time vs bag length')]
    for lengths in (fresh, shared):
        assert len(lengths['details']['messages']) == 4  # smoke: 4 lengths, best of 2 each
        assert lengths['details']['repeats'] == 2
        assert lengths['details']['messages'] == sorted(lengths['details']['messages'])
        assert all(s > 0.0 for s in lengths['details']['seconds'])
    # the same bags read in both; the target is on one process per bag (as relloc eval runs)
    assert fresh['details']['messages'] == shared['details']['messages']
    assert fresh['details']['new_process_per_bag'] and fresh['met'] is not None
    assert not shared['details']['new_process_per_bag'] and shared['met'] is None
    targets, = [r for r in smoke['rows'] if r['case'].startswith('targets tracked')]
    assert targets['details']['targets'] == [1, 2, 4, 8, 16]
    assert len(targets['details']['us_per_sample']) == 5
    mc, = [r for r in smoke['rows'] if r['benchmark'] == 'batch_mc']
    assert 'extrapolated' in mc['note']


def test_linear_fit_recovers_a_line() -> None:
    slope, intercept, r2 = benchmarks.linear_fit([1, 2, 4, 8], [3.0, 5.0, 9.0, 17.0])
    assert slope == pytest.approx(2.0)
    assert intercept == pytest.approx(1.0)
    assert r2 == pytest.approx(1.0)


def test_only_runs_the_named_benchmark_and_prints_a_table() -> None:
    code, text = _relloc('bench', '--smoke', '--only', 'batch_mc')
    assert code == 0
    head, table = text.splitlines()[0], text.splitlines()[1:]
    assert 'SMOKE' in head and 'cores' in head
    assert table[0].split()[:2] == ['benchmark', 'case']
    body = [line for line in table[2:] if line.strip() and not line.startswith('batch_mc /')]
    assert len(body) == 1 and body[0].startswith('batch_mc')


def test_an_unknown_benchmark_is_refused() -> None:
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(['bench', '--only', 'nonsense'])
    with pytest.raises(ValueError, match='unknown benchmark'):
        benchmarks.run_benchmarks(['nonsense'], smoke=True)


def test_startup_rows_time_the_three_processes(smoke: dict[str, Any]) -> None:
    rows = {r['case']: r for r in smoke['rows'] if r['benchmark'] == 'startup'}
    target = 'estimator_node, exec to inputs matched (peers announcing every 0.1 s)'
    default = 'estimator_node, exec to inputs matched (peers at the Fast DDS default (3 s))'
    assert 'relloc --help' in rows and target in rows and default in rows
    assert any(case.startswith('relloc eval, 30 s bag') for case in rows)
    for row in rows.values():
        assert row['unit'] == 's' and 0.0 < row['figure'] < 60.0, row
    for case in (target, default):
        assert rows[case]['note'].startswith('median of 2 starts at random phases (0 timed '
                                             'out)'), rows[case]
    assert rows[target]['target'] and not rows[default]['target']


def test_the_team_node_rows_count_every_team_topic(smoke: dict[str, Any]) -> None:
    rows = {r['case']: r for r in smoke['rows'] if r['benchmark'] == 'node'}
    robots, odom_rate, sighting_rate, duration = benchmarks.TEAM_NODE_SMOKE
    name = f'team of {robots} (robot1 tracks {robots - 1})'
    cpu, received = rows[f'{name}: CPU'], rows[f'{name}: messages received']
    assert cpu['baseline_label'] == 'bare rclpy subscriber'
    assert cpu['ratio'] == pytest.approx(cpu['figure'] / cpu['baseline'])
    # every odometry and every sighting topic of the team was published in each run (the
    # node's and the bare subscriber's), and counted
    for counts in (received['details']['received'], received['details']['bare_received']):
        assert set(counts) == {'odometry', 'sightings'}
        published = {k: v[0] for k, v in counts.items()}
        assert published['odometry'] >= robots * odom_rate * duration * 0.5
        assert published['sightings'] >= robots * (robots - 1) * sighting_rate * duration * 0.5


def test_the_heading_bank_rows_time_a_closing_and_an_open_bank(smoke: dict[str, Any]) -> None:
    """The bank against one hypothesis on the same inputs; it closes on a driving target."""
    closes, stays = [r for r in smoke['rows'] if r['benchmark'] == 'heading_bank']
    assert closes['case'].startswith('driving target') and stays['case'].startswith('target st')
    for row in (closes, stays):
        assert row['unit'] == 'ms' and row['ratio_label'] == 'bank/single'
        assert row['ratio'] == pytest.approx(row['figure'] / row['baseline'])
        assert row['details']['inputs'] > 1000
    assert closes['details']['heading_sigma_end_deg'] < 20.0
    assert stays['details']['heading_sigma_end_deg'] > 60.0


def test_the_team_rows_time_the_transport_beside_its_absence(smoke: dict[str, Any]) -> None:
    carried, = [r for r in smoke['rows'] if r['benchmark'] == 'team'
                and r['case'].startswith('the transport')]
    assert carried['unit'] == 'us/input' and carried['ratio_label'] == 'with/without'
    assert carried['ratio'] == pytest.approx(carried['figure'] / carried['baseline'])
    assert carried['details']['teammates'] == 4 and carried['details']['inputs'] > 100
