"""``relloc gains`` and the scheduled observer in ``relloc mc`` and ``relloc eval``."""
from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
from relloc_ros import cli
from relloc_ros.filters import scheduled

ROOT = Path(__file__).resolve().parents[1]
PERMANENT = ROOT / 'bags' / 'permanent'
SMALL = ['--vx', '0.25:1:0.25', '--vy=-0.1,0,0.1', '--w=-0.5:0.5:0.25',
         '--periods', '0.04,0.05,0.1']


def test_gains_writes_the_table_the_header_and_a_plot(tmp_path, capsys):
    out = tmp_path / 'gains.json'
    plot = tmp_path / 'gains.png'
    assert cli.main(['gains', '--out', str(out), '--model', 'position', *SMALL,
                     '--plot', str(plot)]) == 0
    text = capsys.readouterr().out
    table = scheduled.load(out)
    assert table.shape == (4, 3, 5, 3, 1) and table.measurement_model == 'position'
    assert table.axis('w') == (-0.5, -0.25, 0.0, 0.25, 0.5)
    assert '#define RELLOC_GAINS_ENTRIES 180' in (tmp_path / 'gains.h').read_text()
    assert plot.stat().st_size > 10_000
    assert 'grid: vx 4 (0.25..1)' in text and '180 entries, 180 with a steady state' in text
    assert 'interpolation error of the gain' in text


def test_gains_takes_the_noise_of_a_params_file(tmp_path, capsys):
    params = tmp_path / 'params.yaml'
    params.write_text(textwrap.dedent("""\
        estimator_node:
          ros__parameters:
            measurement_model: range_bearing
            measurement_noise: [0.02, 0.001, 0.001]
        """))
    out = tmp_path / 'gains.json'
    assert cli.main(['gains', '--out', str(out), '--params-file', str(params), *SMALL,
                     '--ranges', '1,2']) == 0
    table = scheduled.load(out)
    assert table.sensor_noise == (0.02, 0.001, 0.001) and table.axis('range') == (1.0, 2.0)


def test_gains_refuses_what_no_table_covers(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text('estimator_node:\n  ros__parameters:\n    process_noise_mode: odometry\n')
    proc = subprocess.run([sys.executable, '-m', 'relloc_ros.cli', 'gains', '--out',
                           str(tmp_path / 'g.json'), '--params-file', str(params)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    assert 'process_noise_mode odometry' in proc.stderr and 'Traceback' not in proc.stderr
    assert not (tmp_path / 'g.json').exists()
    bad = subprocess.run([sys.executable, '-m', 'relloc_ros.cli', 'gains', '--out', 'x.json',
                          '--vx', '1:0:0.1'], capture_output=True, text=True, timeout=60,
                         cwd=tmp_path)
    assert bad.returncode == 2 and 'LO:HI:STEP' in bad.stderr


def test_mc_runs_the_scheduled_observer_beside_the_iekf(capsys, tmp_path):
    plot = tmp_path / 'fig4.png'
    assert cli.main(['mc', '--filter', 'iekf', 'iekf-scheduled', '--runs', '3',
                     '--duration', '12', '--json', '--plot', str(plot)]) == 0
    assert plot.stat().st_size > 50_000  # Fig. 3 and 4, the scheduled gains over the IEKF's
    rows = {r['label']: r for r in json.loads(capsys.readouterr().out)['filters']}
    assert rows['iekf']['scheduled_fraction'] is None
    sched = rows['iekf-scheduled']
    assert sched['scheduled_fraction'] > 0.9 and 2.0 < sched['first_switch_s'] < 8.0
    assert abs(sched['position_rmse_m'] / rows['iekf']['position_rmse_m'] - 1.0) < 0.05


def test_eval_runs_a_configured_scheduled_observer(tmp_path, capsys):
    """The shipped permanent bag (range-bearing, 20 Hz): the table from relloc gains."""
    table = tmp_path / 'gains.json'
    assert cli.main(['gains', '--out', str(table), '--model', 'range_bearing', *SMALL,
                     '--ranges', '1,2,3,4']) == 0
    capsys.readouterr()
    params = tmp_path / 'params.yaml'
    params.write_text(textwrap.dedent(f"""\
        estimator_node:
          ros__parameters:
            filter: iekf_scheduled
            process_noise_mode: fixed
            gain_table: {table}
        """))
    assert cli.main(['eval', str(PERMANENT), '--json', '--params-file', str(params),
                     '--filter', 'configured']) == 0
    result = json.loads(capsys.readouterr().out)
    figures = result['iekf_scheduled']
    assert np.isfinite(figures['position_rmse_m']) and figures['position_rmse_m'] < 0.2
