"""The self-check (estimator.consistency): NIS band, P-scale Z, the live monitor, a recorded run.

The band is checked against chi-square quantiles; the monitor and the offline check against
NIS drawn from chi-square (consistent), scaled up (overconfident) and down (underconfident).
The P-scale score against the derivatives of the Gaussian log-likelihood, and its Z on
innovations drawn from a consistent model (about standard normal) and from filters whose P is
ten times too large or too small. ``relloc eval`` reports both for the shipped bags, and flags
a filter told its sensor is four times better than it is (overconfident) and one told a
process noise ten times larger than the bag's (underconfident: the NIS alone does not see it);
so do simulated runs.
"""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from relloc_ros import cli
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.estimator import consistency
from relloc_ros.estimator.consistency import NisMonitor, self_check, Verdict
from relloc_ros.eval.bag_eval import load_bag, run_self_check, tick_times
from relloc_ros.eval.replay import replay, replay_many, sim_inputs
from relloc_ros.filters import kernels
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
PERMANENT = ROOT / 'bags' / 'permanent'
NON_PERMANENT = ROOT / 'bags' / 'non_permanent'
#: The bags' (and the simulator's) sensor noise, told four times too small.
SENSOR_UNDER_STATED = {'measurement_noise': [0.0025, 0.000625, 0.000625]}
#: Their process noise (the paper's Q), told ten times too large.
PROCESS_OVER_STATED = {'process_noise': [0.05, 0.0001, 0.0001, 0.2]}


def test_band_is_the_chi_square_quantiles_of_the_window_mean():
    lo, hi = consistency.nis_band(20)
    assert lo == pytest.approx(stats.chi2.ppf(0.005, 60) / 20)
    assert hi == pytest.approx(stats.chi2.ppf(0.995, 60) / 20)
    assert lo < 3.0 < hi
    lo_wide, hi_wide = consistency.nis_band(5)
    assert lo_wide < lo and hi_wide > hi  # fewer sightings: a wider band
    with pytest.raises(ConfigError):
        consistency.nis_band(0)


def _chi2(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.chisquare(3, n)


@pytest.mark.parametrize('scale, verdict', [(1.0, Verdict.CONSISTENT),
                                            (4.0, Verdict.OVERCONFIDENT),
                                            (0.3, Verdict.UNDERCONFIDENT)])
def test_monitor_verdicts(scale, verdict):
    monitor = NisMonitor(window=20, alarm_windows=3)
    rng = np.random.default_rng(1)
    for k, nis in enumerate(scale * _chi2(rng, 60)):
        assert monitor.verdict is Verdict.TOO_FEW  # fewer than three whole windows
        monitor.add(float(nis))
    assert monitor.windows == 3 and monitor.sightings == 60
    assert monitor.verdict is verdict
    assert monitor.mean == pytest.approx(scale * float(np.mean(_chi2(
        np.random.default_rng(1), 60)[-20:])))
    keys = dict(monitor.values())
    assert keys['NIS self-check'] == verdict.value
    monitor.reset()
    assert monitor.verdict is Verdict.TOO_FEW and monitor.mean is None


def test_monitor_needs_every_recent_window_outside():
    monitor = NisMonitor(window=10, alarm_windows=3)
    rng = np.random.default_rng(2)
    for nis in np.concatenate([5.0 * _chi2(rng, 20), _chi2(rng, 10)]):
        monitor.add(float(nis))
    assert monitor.verdict is Verdict.CONSISTENT  # the last window is back inside
    for nis in 5.0 * _chi2(rng, 20):
        monitor.add(float(nis))
    assert monitor.verdict is Verdict.CONSISTENT  # two of the last three windows outside
    for nis in 5.0 * _chi2(rng, 10):
        monitor.add(float(nis))
    assert monitor.verdict is Verdict.OVERCONFIDENT


def test_monitor_ignores_non_finite_values():
    monitor = NisMonitor(window=2, alarm_windows=1)
    for nis in (float('nan'), float('inf'), -1.0, 3.0):
        monitor.add(nis)
    assert monitor.sightings == 1


@pytest.mark.parametrize('scale, verdict', [(1.0, Verdict.CONSISTENT),
                                            (4.0, Verdict.OVERCONFIDENT),
                                            (0.3, Verdict.UNDERCONFIDENT)])
def test_offline_check_applies_the_monitor_rule(scale, verdict):
    rng = np.random.default_rng(3)
    nis = scale * _chi2(rng, 205)
    stamps = np.arange(205, dtype=np.int64) * 50_000_000
    check = self_check(stamps, nis, 20, 3)
    assert check.verdict is verdict
    assert check.means.size == 10 and check.sightings == 205
    np.testing.assert_allclose(check.means, nis[:200].reshape(10, 20).mean(axis=1))
    assert check.start_ns[1] == stamps[20] and check.end_ns[0] == stamps[19]
    monitor = NisMonitor(20, 3)
    for v in nis:
        monitor.add(float(v))
    if verdict is not Verdict.CONSISTENT:  # the live monitor ends in the same alarm
        assert monitor.verdict is verdict
    out = check.as_dict()
    assert out['verdict'] == verdict.value and len(out['per_window']) == 10


def test_offline_check_with_too_few_sightings():
    check = self_check(np.arange(30, dtype=np.int64), np.full(30, 3.0), 20, 3)
    assert check.verdict is Verdict.TOO_FEW and check.means.size == 1


@pytest.mark.parametrize('name', ['nis_window', 'nis_alarm_windows', 'pscale_window'])
@pytest.mark.parametrize('value', [0, -1, 2.5, True, 'ten'])
def test_config_refuses_bad_windows(name, value):
    with pytest.raises(ConfigError, match=name):
        EstimatorConfig.from_mapping({name: value})


def test_fast_and_stepwise_replays_count_the_same_sightings():
    data = load_bag(PERMANENT, EstimatorConfig().measurement_model)
    cfg = EstimatorConfig.from_mapping({'measurement_noise': [0.0025, 0.000625, 0.000625],
                                        'gate_threshold': 16.27})
    ticks = tick_times(data, cfg.frequency)
    fast, step = replay(data.inputs, cfg, ticks), replay(data.inputs, cfg, ticks, fast=False)
    assert fast.rejected > 0  # gated sightings count in the check as well
    assert fast.all_nis.size == fast.updates + fast.rejected
    order_f, order_s = np.argsort(fast.nis_stamps_ns), np.argsort(step.nis_stamps_ns)
    assert fast.nis_stamps_ns[order_f].tolist() == step.nis_stamps_ns[order_s].tolist()
    np.testing.assert_allclose(fast.all_nis[order_f], step.all_nis[order_s], rtol=1e-9)
    # and the same P-scale scores (the live path's and engine.run's), one per sighting
    assert fast.all_score.shape == (fast.all_nis.size, 2)
    assert np.all(np.isfinite(fast.all_score)) and np.all(fast.all_score[:, 1] > 0.0)
    np.testing.assert_allclose(fast.all_score[order_f], step.all_score[order_s], rtol=1e-9,
                               atol=1e-12)


def _eval(*args: str, bag: Path = PERMANENT) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['eval', str(bag), '--json', *args]) == 0
    return json.loads(out.getvalue())


def _params(tmp_path: Path, changes: dict[str, list[float]]) -> str:
    params = tmp_path / 'params.yaml'
    params.write_text('estimator_node:\n  ros__parameters:\n'
                      + ''.join(f'    {k}: {v}\n' for k, v in changes.items()))
    return str(params)


def test_eval_reports_the_self_check(tmp_path):
    right = _eval('--filter', 'iekf')['iekf']['self_check']
    assert right['verdict'] == 'consistent'
    assert right['sightings'] == 599 and right['windows'] == 29
    assert right['nis_mean_band'][0] < right['nis_mean'] < right['nis_mean_band'][1]
    assert right['pscale']['verdict'] == 'consistent' and right['pscale']['scored'] == 599
    assert abs(right['pscale']['z_all']) < 1.0 and right['pscale']['checks_inside'] == 1.0
    assert len(right['per_window']) == 29 and right['per_window'][-1]['pscale_z'] is not None
    params = _params(tmp_path, SENSOR_UNDER_STATED)
    wrong = _eval('--filter', 'iekf', '--params-file', params)['iekf']['self_check']
    assert wrong['verdict'] == 'overconfident' and wrong['nis_verdict'] == 'overconfident'
    assert wrong['windows_inside'] < 0.1
    assert wrong['pscale']['verdict'] == 'overconfident' and wrong['pscale']['z_all'] > 20.0


@pytest.mark.parametrize('bag', [PERMANENT, NON_PERMANENT], ids=['permanent', 'non_permanent'])
def test_eval_flags_a_process_noise_over_stated(tmp_path, bag):
    """Told ten times the bag's process noise: the NIS stays inside its band, the Z does not.

    The sighting noise dominates S at 20 Hz, so the mean NIS moves little; the P-scale Z over
    the run's 599 sightings falls below -2.58 (-3.2 to -3.6 on these bags).
    """
    params = _params(tmp_path, PROCESS_OVER_STATED)
    result = _eval('--filter', 'all', '--params-file', params, bag=bag)
    for label in ('iekf', 'ekf'):
        check = result[label]['self_check']
        assert check['nis_verdict'] == 'consistent', check  # what the NIS alone said
        assert check['pscale']['verdict'] == 'underconfident', check['pscale']
        assert check['verdict'] == 'underconfident'
        assert check['pscale']['z_all'] < -3.0
    right = _eval('--filter', 'all', bag=bag)
    for label in ('iekf', 'ekf'):
        assert right[label]['self_check']['verdict'] == 'consistent'
        assert abs(right[label]['self_check']['pscale']['z_all']) < 1.0


def test_eval_prints_the_p_scale_check(tmp_path):
    out = io.StringIO()
    params = _params(tmp_path, PROCESS_OVER_STATED)
    with contextlib.redirect_stdout(out):
        assert cli.main(['eval', str(PERMANENT), '--filter', 'iekf', '--params-file',
                         params]) == 0
    line = next(t for t in out.getvalue().splitlines() if t.startswith('self-check iekf'))
    assert line.startswith('self-check iekf: underconfident (NIS consistent over 29 windows')
    assert 'P-scale underconfident: Z over the last (up to) 1000 sightings against +-2.58' \
        in line and 'Z of all 599: -3.30' in line


# --- the scale of P: the score test ---

def _gaussian_log_likelihood(nu: np.ndarray, s: np.ndarray) -> float:
    return float(-0.5 * (nu @ np.linalg.solve(s, nu) + np.linalg.slogdet(s)[1]))


def _spd(rng: np.random.Generator, scale: float) -> np.ndarray:
    a = rng.normal(size=(3, 3))
    return scale * (a @ a.T + 0.5 * np.eye(3))


def test_scale_score_is_the_likelihoods_derivative_in_the_scale():
    """The score is d/da log N(nu; 0, a M + N) at a = 1; I = E[-d2/da2], the variance of g."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        m, n = _spd(rng, 0.3), _spd(rng, 1.0)
        s = m + n
        nu = rng.multivariate_normal(np.zeros(3), s)
        out = np.empty(2)
        assert kernels.scale_score(nu, s, m, out)
        h = 1e-5
        g = (_gaussian_log_likelihood(nu, s + h * m)
             - _gaussian_log_likelihood(nu, s - h * m)) / (2 * h)
        assert out[0] == pytest.approx(g, rel=1e-6, abs=1e-9)
        a = np.linalg.solve(s, m)
        assert out[1] == pytest.approx(0.5 * np.trace(a @ a), rel=1e-12)
    # the Fisher identity, over many innovations of one (M, N)
    m, n = _spd(rng, 0.3), _spd(rng, 1.0)
    nus = rng.multivariate_normal(np.zeros(3), m + n, 20_000)
    scores = np.array([_score(nu, m + n, m) for nu in nus])
    assert abs(scores[:, 0].mean()) < 4 * scores[:, 0].std() / np.sqrt(nus.shape[0])
    assert scores[:, 0].var() == pytest.approx(scores[0, 1], rel=0.05)
    bad = np.empty(2)
    assert not kernels.scale_score(np.ones(3), -np.eye(3), np.eye(3), bad)
    assert np.all(np.isnan(bad))


def _score(nu: np.ndarray, s: np.ndarray, m: np.ndarray) -> np.ndarray:
    out = np.empty(2)
    assert kernels.scale_score(nu, s, m, out)
    return out


def _model_run(rng: np.random.Generator, n: int, p_scale: float) -> np.ndarray:
    """Return (n, 2) scores of a filter whose H P H^T is p_scale times the true one."""
    out = np.empty((n, 2))
    for k in range(n):
        m, noise = _spd(rng, 0.2), _spd(rng, 1.0)
        nu = rng.multivariate_normal(np.zeros(3), m + noise)  # the truth: M + N
        out[k] = _score(nu, p_scale * m + noise, p_scale * m)  # what the filter believes
    return out


@pytest.mark.parametrize('seed', range(5))
def test_pscale_z_of_a_consistent_model_is_about_standard_normal(seed):
    scores = _model_run(np.random.default_rng(seed), 600, 1.0)
    z = consistency.pscale_z(scores[:, 0], scores[:, 1])
    assert z is not None and abs(z) < 3.0


def test_pscale_z_over_seeds_is_standard_normal():
    rng = np.random.default_rng(11)
    zs = np.array([consistency.pscale_z(*_model_run(rng, 100, 1.0).T) for _ in range(200)])
    assert abs(zs.mean()) < 0.25 and zs.std() == pytest.approx(1.0, abs=0.15)
    assert np.mean(np.abs(zs) > consistency.pscale_bound()) < 0.03


@pytest.mark.parametrize('p_scale, sign', [(10.0, -1), (0.1, 1)])
def test_pscale_z_of_a_wrong_p_is_far_outside(p_scale, sign):
    scores = _model_run(np.random.default_rng(3), 600, p_scale)
    z = consistency.pscale_z(scores[:, 0], scores[:, 1])
    assert z is not None and sign * z > 8.0


def test_pscale_bound_and_z_edge_cases():
    assert consistency.pscale_bound() == pytest.approx(stats.norm.ppf(0.995))
    assert consistency.pscale_bound(0.95) == pytest.approx(1.959964, abs=1e-6)
    with pytest.raises(ConfigError):
        consistency.pscale_bound(1.0)
    assert consistency.pscale_z(np.zeros(0), np.zeros(0)) is None
    assert consistency.pscale_z(np.array([np.nan]), np.array([1.0])) is None
    assert consistency.pscale_z(np.array([1.0, np.nan, 2.0]),
                                np.array([4.0, 1.0, 5.0])) == pytest.approx(1.0)


@pytest.mark.parametrize('nis, pscale, combined', [
    (Verdict.CONSISTENT, Verdict.CONSISTENT, Verdict.CONSISTENT),
    (Verdict.CONSISTENT, Verdict.UNDERCONFIDENT, Verdict.UNDERCONFIDENT),
    (Verdict.UNDERCONFIDENT, Verdict.CONSISTENT, Verdict.UNDERCONFIDENT),
    (Verdict.CONSISTENT, Verdict.OVERCONFIDENT, Verdict.OVERCONFIDENT),
    (Verdict.UNDERCONFIDENT, Verdict.OVERCONFIDENT, Verdict.OVERCONFIDENT),
    (Verdict.OVERCONFIDENT, Verdict.UNDERCONFIDENT, Verdict.OVERCONFIDENT),
    (Verdict.TOO_FEW, Verdict.TOO_FEW, Verdict.TOO_FEW),
    (Verdict.CONSISTENT, Verdict.TOO_FEW, Verdict.CONSISTENT)])
def test_the_verdict_combines_both_checks(nis, pscale, combined):
    assert consistency.combine(nis, pscale) is combined


def _nis_and_scores(rng: np.random.Generator, n: int, p_scale: float) -> np.ndarray:
    """Return (n, 3) [NIS, g, I] of a filter whose P is p_scale times too large.

    The sighting noise dominates (M about a tenth of N), as at the bags' 20 Hz: the NIS of a
    P ten times too large still lies in its band.
    """
    out = np.empty((n, 3))
    for k in range(n):
        m, noise = _spd(rng, 0.1), _spd(rng, 1.0)
        nu = rng.multivariate_normal(np.zeros(3), m + noise)
        s = p_scale * m + noise
        out[k, 0] = nu @ np.linalg.solve(s, nu)
        out[k, 1:] = _score(nu, s, p_scale * m)
    return out


def test_monitor_flags_a_p_too_large_that_the_nis_does_not():
    rows = _nis_and_scores(np.random.default_rng(4), 800, 10.0)
    monitor = NisMonitor(window=20, alarm_windows=3)
    for nis, g, i in rows:
        monitor.add(float(nis), float(g), float(i))
    assert monitor.nis_verdict is Verdict.CONSISTENT  # the mean NIS stays in its band
    assert monitor.pscale_verdict is Verdict.UNDERCONFIDENT
    assert monitor.verdict is Verdict.UNDERCONFIDENT
    keys = dict(monitor.values())
    assert keys['NIS self-check'] == 'consistent'
    assert keys['P-scale self-check'] == keys['self-check'] == 'underconfident'
    assert float(keys['P-scale Z']) < -consistency.pscale_bound()
    assert keys['P-scale bound'] == '-2.58..2.58 (last 1000 sightings, 99%)'
    assert monitor.pscale_z == pytest.approx(consistency.pscale_z(rows[:, 1], rows[:, 2]))
    right = NisMonitor(window=20, alarm_windows=3)
    for nis, g, i in _nis_and_scores(np.random.default_rng(4), 800, 1.0):
        right.add(float(nis), float(g), float(i))
    assert right.verdict is Verdict.CONSISTENT and right.pscale_verdict is Verdict.CONSISTENT
    monitor.reset()
    assert monitor.pscale_verdict is Verdict.TOO_FEW and monitor.pscale_z is None


def test_monitor_without_scores_keeps_the_nis_verdict():
    monitor = NisMonitor(window=20, alarm_windows=3)
    for nis in 0.3 * _chi2(np.random.default_rng(3), 60):
        monitor.add(float(nis))  # no score: a sighting taken on a gain table
    assert monitor.pscale_verdict is Verdict.TOO_FEW
    assert monitor.verdict is Verdict.UNDERCONFIDENT is monitor.nis_verdict
    assert dict(monitor.values())['P-scale Z'] == 'n/a'


def test_offline_pscale_checks_are_the_monitors_over_a_sliding_window():
    rng = np.random.default_rng(6)
    rows = _nis_and_scores(rng, 330, 10.0)
    scores = rows[:, 1:].copy()
    scores[rng.uniform(size=330) < 0.2] = np.nan  # some sightings without a score
    stamps = np.arange(330, dtype=np.int64) * 50_000_000
    check = self_check(stamps, rows[:, 0], 20, 3, scores=scores, pscale_window=50)
    monitor = NisMonitor(20, 3, pscale_window=50)
    live = []
    for (nis, _, _), (g, i) in zip(rows, scores):
        before = monitor.windows
        monitor.add(float(nis), float(g), float(i))
        if monitor.windows > before:
            live.append(monitor.pscale_z)
    np.testing.assert_allclose(check.pscale_z, live, rtol=1e-12)
    # the last check: the last 50 sightings with a score, not all of them
    kept = np.flatnonzero(np.isfinite(scores[:320, 0]))[-50:]
    assert check.pscale_z[-1] == pytest.approx(consistency.pscale_z(*scores[kept].T))
    assert check.pscale_verdict is monitor.pscale_verdict
    assert check.verdict is consistency.combine(check.nis_verdict, check.pscale_verdict)
    assert check.scored == int(np.sum(np.isfinite(scores[:, 0])))
    out = check.as_dict()
    assert out['pscale']['window'] == 50 and len(out['per_window']) == 16
    assert out['pscale']['verdict'] == check.pscale_verdict.value
    # without scores the P-scale says nothing and the verdict is the NIS's
    plain = self_check(stamps, rows[:, 0], 20, 3)
    assert plain.pscale_verdict is Verdict.TOO_FEW and plain.verdict is plain.nis_verdict


# --- heading observability ---

def _run_live(target_twist: list[float], model: str = 'range_bearing',
              reciprocal: bool = False) -> list[float | None]:
    """Feed a simulated run to the live estimator; the observability fraction once a second."""
    from relloc_ros.core import models
    from relloc_ros.core.config import MeasurementModel
    from relloc_ros.estimator.timeline import RelativeEstimator, Robot
    from relloc_ros.eval.replay import ODOMETRY, sim_inputs, SIGHTING
    from relloc_ros.sim import simulate, SimConfig, VelocitySchedule
    sched = VelocitySchedule.from_rows([[0.0, 0.4, 0.0, 0.0, 0.2, *target_twist]])
    moving = any(target_twist)
    sim = simulate(sched, SimConfig(duration_s=20.0, process_noise=(
        (5e-3, 1e-5, 1e-5, 2e-2) if moving else (0.0,) * 4)), np.random.default_rng(0))
    cfg = EstimatorConfig.from_mapping({'measurement_model': model,
                                        'use_reciprocal': reciprocal})
    events = sim_inputs(sim, cfg.measurement_model)
    truth = dict(zip(sim.truth_stamps_ns.tolist(), sim.truth))
    rng = np.random.default_rng(1)
    est = RelativeEstimator(cfg)
    fractions: list[float | None] = []
    next_report = int(events.arrival_ns[0])
    for i in range(events.count):
        stamp = int(events.stamps_ns[i])
        if events.kinds[i] == ODOMETRY:
            est.add_odometry(Robot(int(events.robots[i])), stamp, events.values[i])
        elif events.kinds[i] == SIGHTING:
            est.add_sighting(stamp, events.values[i, :3], cfg.measurement_model)
            if reciprocal:  # the target's sighting of the local robot, from the truth
                z = models.range_bearing(models.reciprocal_position(truth[stamp]))
                est.add_sighting(stamp, z + rng.normal(size=3) * np.sqrt(
                    cfg.measurement_noise), MeasurementModel.RECIPROCAL)
        est.advance(int(events.arrival_ns[i]))
        if events.arrival_ns[i] >= next_report:
            fractions.append(est.heading.fraction)
            next_report += 1_000_000_000
    return fractions


@pytest.mark.parametrize('model', ['range_bearing', 'position'])
def test_a_stationary_target_is_flagged_and_a_circling_one_is_not(model):
    still = _run_live([0.0, 0.0, 0.0, 0.0], model)
    circle = _run_live([0.5, 0.0, 0.0, 0.3], model)
    # judged from the first seconds on: nothing removes the stationary target's heading growth
    assert all(f is not None and f < 0.05 for f in still[2:]), still
    # the circling target: converging (above 1) then in a steady state (about 1)
    assert all(f is not None and f > 0.8 for f in circle[2:]), circle
    assert circle[-1] == pytest.approx(1.0, abs=0.15)


def test_reciprocal_sightings_make_a_stationary_target_observable():
    both = _run_live([0.0, 0.0, 0.0, 0.0], reciprocal=True)
    assert all(f is not None and f > 0.8 for f in both[2:]), both


def test_observability_values_and_restart():
    obs = consistency.HeadingObservability(window_s=10.0)
    assert obs.observable is None
    var = 1.0
    for k in range(10):  # every step grows by 0.1; the update takes it back
        obs.add(k * 10**9, var + 0.1, var)
    assert obs.fraction == pytest.approx(1.0)
    assert obs.observable is True
    assert dict(obs.values())['heading observable'].startswith('yes')
    for k in range(10, 30):  # nothing taken back: after 10 s only these count
        var += 0.1
        obs.add(k * 10**9, var, var)
    assert obs.fraction == pytest.approx(0.0)
    assert dict(obs.values())['heading observable'].startswith('no')
    obs.restart(0.5)
    assert obs.fraction is None


def test_simulated_runs_flag_both_wrong_noises():
    """Twenty simulated runs of 300 s, sightings at 2 Hz, the simulator's noise as the bags'.

    Told the right noise, the runs are consistent (a few may be flagged: the test is at 99%
    per check); told a sensor four times better, all overconfident; told ten times the process
    noise, all underconfident by the P-scale Z (median about -9), which the NIS alone flags
    in hardly any.
    """
    from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
    sched = VelocitySchedule.by_name('permanent', 300.0)
    sim_config = SimConfig(duration_s=300.0, odom_rate_hz=50.0, sighting_rate_hz=2.0)
    cases = {'right': {}, 'sensor': SENSOR_UNDER_STATED, 'process': PROCESS_OVER_STATED}
    configs = [EstimatorConfig.from_mapping(c) for c in cases.values()]
    verdicts: dict[str, list[Verdict]] = {c: [] for c in cases}
    nis_alone: dict[str, list[Verdict]] = {c: [] for c in cases}
    zs: dict[str, list[float]] = {c: [] for c in cases}
    for run in range(20):
        sim = simulate(sched, sim_config, np.random.default_rng([7, run]))
        traces = replay_many(sim_inputs(sim, configs[0].measurement_model), configs,
                             sim.truth_stamps_ns)
        for case, cfg, trace in zip(cases, configs, traces):
            check = run_self_check(trace, cfg)
            verdicts[case].append(check.verdict)
            nis_alone[case].append(check.nis_verdict)
            zs[case].append(check.pscale_all)
    assert sum(v is Verdict.CONSISTENT for v in verdicts['right']) >= 18, verdicts['right']
    assert all(v is Verdict.OVERCONFIDENT for v in verdicts['sensor'])
    assert all(v is Verdict.UNDERCONFIDENT for v in verdicts['process']), zs['process']
    assert sum(v is Verdict.UNDERCONFIDENT for v in nis_alone['process']) <= 4
    assert np.median(zs['process']) < -7.0 and abs(np.median(zs['right'])) < 1.0
