"""The paper's properties on its simulated scenario: gain settling, consistency, SPD covariance."""
from __future__ import annotations

import json

import numpy as np
import pytest
from relloc_ros.cli import main
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.estimator.timeline import make_filter
from relloc_ros.eval import metrics
from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
from relloc_ros.studies.montecarlo import initial_config, run_filter, run_study
from scipy.stats import chi2


def _config(filter_name: str, model: str = 'position', **extra: object) -> EstimatorConfig:
    return EstimatorConfig.from_mapping({'filter': filter_name, 'measurement_model': model,
                                         'process_noise_mode': 'fixed', **extra})


def test_gains_settle_for_the_iekf_not_the_ekf() -> None:
    """Paper Fig. 4 on the permanent trajectory, position model.

    The run is 60 s, not 30: the z channel (Q_z = 1e-5, R = 0.05) is a scalar random walk
    whose Riccati transient from P0 decays like R/k for about R/P_inf = 300 updates, then by
    (1 - K_z)^2 = 0.994 per update; that transient is the same in both filters (spread 1.3e-4
    at 30 s), while the IEKF's other entries are constant to 1e-16 by then.
    """
    sim = simulate(VelocitySchedule.permanent(), SimConfig(duration_s=60.0),
                   np.random.default_rng(3))
    spreads = {}
    for name in ('iekf', 'ekf'):
        start = initial_config(_config(name), sim, 'random', np.random.default_rng(4))
        tr = run_filter(sim, start)
        spreads[name] = metrics.gain_spread(tr.gain_stamps_ns, tr.gains, 5.0)
    assert spreads['iekf'] < 1e-5
    assert spreads['ekf'] > 1e-3


def test_iekf_nees_is_consistent_over_50_runs() -> None:
    """Mean NEES (dof 4) of 50 seeded runs inside the two-sided 99% chi-square band."""
    study = run_study([('iekf', _config('iekf'))], VelocitySchedule.permanent(), SimConfig(),
                      runs=50, init='random', seed=11)
    (summary,) = study.summaries
    lo, hi = metrics.chi2_bounds(4, 50, 0.99)
    assert lo < summary.nees_mean < hi, (summary.nees_mean, lo, hi)
    # the per-time average over runs stays in the band too (the last sample)
    last = np.mean([tr.nees[-1] for tr in study.traces['iekf']])
    assert chi2.ppf(0.005, 200) / 50 < last < chi2.ppf(0.995, 200) / 50


@pytest.mark.parametrize('name,model,form', [
    ('ekf', 'position', 'converted'), ('iekf', 'position', 'converted'),
    ('ekf', 'range_bearing', 'direct'), ('iekf', 'range_bearing', 'converted'),
    ('iekf', 'range_bearing', 'direct')])
def test_covariance_spd_after_every_step(name: str, model: str, form: str) -> None:
    sim = simulate(VelocitySchedule.non_permanent(10.0), SimConfig(duration_s=10.0),
                   np.random.default_rng(5))
    f = make_filter(_config(name, model, range_bearing_form=form))
    f.reset(np.asarray(sim.truth[0]) + np.array([0.5, -0.5, 0.2, 0.5]), np.eye(4))
    z_all = sim.position if model == 'position' else sim.range_bearing
    sightings = dict(zip(sim.sighting_stamps_ns.tolist(), z_all))
    grid = sim.grid_stamps_ns
    u = np.zeros(8)
    t_prev = int(grid[0])
    lo_idx = hi_idx = 0
    for j, t in enumerate(grid.tolist()):
        f.predict((t - t_prev) * 1e-9, u)
        t_prev = t
        if t in sightings:
            f.update(MeasurementModel(model), sightings[t])
        for p in (f.covariance, f.error_covariance):
            np.testing.assert_array_equal(p, p.T)
            assert np.linalg.eigvalsh(p).min() > 0.0
        while lo_idx < sim.local_odom.stamps_ns.size and sim.local_odom.stamps_ns[lo_idx] <= t:
            u[0:4] = sim.local_odom.twist[lo_idx]
            lo_idx += 1
        while hi_idx < sim.target_odom.stamps_ns.size and sim.target_odom.stamps_ns[hi_idx] <= t:
            u[4:8] = sim.target_odom.twist[hi_idx]
            hi_idx += 1
        del j


def test_mc_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['mc', '--runs', '3', '--model', 'range_bearing', '--json', '--duration', '8',
                 '--scenario', 'non_permanent']) == 0
    out = json.loads(capsys.readouterr().out)
    labels = [f['label'] for f in out['filters']]
    assert labels == ['ekf', 'iekf', 'iekf-direct']
    for f in out['filters']:
        assert f['runs'] == 3 and 0.0 < f['position_rmse_m'] < 0.5
        assert f['converged'] == 3


def test_mc_command_table_and_plot(tmp_path: object, capsys: pytest.CaptureFixture[str]) -> None:
    from pathlib import Path
    png = Path(str(tmp_path)) / 'fig.png'
    assert main(['mc', '--runs', '2', '--duration', '6', '--plot', str(png)]) == 0
    out = capsys.readouterr().out
    assert 'pos RMSE m' in out and 'iekf' in out
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
