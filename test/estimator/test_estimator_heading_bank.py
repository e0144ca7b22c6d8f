"""The heading bank (heading_hypotheses > 1): a Gaussian sum over the heading at a (re)start."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import ConfigError, EstimatorConfig, MeasurementModel
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.estimator import engine
from relloc_ros.estimator.timeline import RelativeEstimator, Robot
from relloc_ros.eval.replay import sim_inputs
from relloc_ros.sim import SimConfig, simulate, VelocitySchedule
from relloc_ros.studies import summary

NS = 1_000_000_000
NOISE = np.diag([0.01, 0.0025, 0.0025])


def _feed(est: RelativeEstimator, inputs: list[tuple[str, int, np.ndarray]]) -> list[object]:
    """Give the estimator odometry ('l', 't') and range-bearing sightings ('s'); advance."""
    out: list[object] = []
    for kind, stamp, value in inputs:
        if kind == 's':
            assert est.add_sighting(stamp, value) is None
        else:
            robot = Robot.LOCAL if kind == 'l' else Robot.TARGET
            assert est.add_odometry(robot, stamp, value) is None
        out += est.advance(stamp)
    return out


def _inputs() -> list[tuple[str, int, np.ndarray]]:
    """Return a target 2 m ahead driving forward: a first sighting, odometry, a second sighting."""
    truth = np.array([2.0, 0.5, 0.0, 0.6])
    inputs = [('l', NS, np.zeros(4)), ('t', NS, np.array([0.8, 0.0, 0.0, 0.2])),
              ('s', NS + 1, np.array(models.range_bearing(truth[:3])))]
    moved = truth.copy()
    dt = 0.1
    moved[:2] += dt * 0.8 * np.array([math.cos(truth[3]), math.sin(truth[3])])
    z = np.array(models.range_bearing(moved[:3])) + np.array([0.02, -0.01, 0.0])
    inputs.append(('s', NS + int(dt * NS), z))
    return inputs


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_bank_weights_are_the_prior_times_each_hypothesis_likelihood(name: str) -> None:
    """Each hypothesis is the single filter started at its heading; weights by Bayes' rule.

    Three hypotheses at theta_0 + 0, +-120 deg (heading variance min(pi^2/3, (pi/3)^2)); after
    a second sighting each weight is ``exp(-d^2 / (2 var_0)) N(nu_c; 0, S_c)`` normalized, with
    nu_c, S_c those of a plain filter started at that hypothesis; the published estimate is
    the heaviest hypothesis with the covariance ``sum w_c (P_c + d_c d_c^T)`` about it.
    """
    k = 3
    cfg = EstimatorConfig(filter=name, heading_hypotheses=k, process_noise_mode='fixed')
    bank = RelativeEstimator(cfg)
    outcomes = _feed(bank, _inputs())
    assert [o.status.name for o in outcomes] == ['INITIALIZED', 'ACCEPTED']
    assert bank.heading_hypotheses == k
    var0 = cfg.init_heading_variance
    var_c = min(var0, (math.pi / k) ** 2)
    logw, states, covs = [], [], []
    for c in range(k):
        offset = wrap_angle(2.0 * math.pi * c / k)
        single = RelativeEstimator(cfg.replace(heading_hypotheses=1, init_heading_variance=var_c,
                                               initial_state=(1.0, 0.0, 0.0, offset)))
        second = _feed(single, _inputs())[1]
        s = second.result.innovation_covariance
        logw.append(-0.5 * offset ** 2 / var0
                    - 0.5 * (second.result.nis + math.log(np.linalg.det(s))))
        est = single.estimate()
        states.append(est.state)
        covs.append(est.covariance)
    w = np.exp(np.array(logw) - max(logw))
    w /= w.sum()
    np.testing.assert_allclose(bank.heading_weights, np.sort(w)[::-1], rtol=1e-9, atol=1e-12)
    best = int(np.argmax(w))
    published = bank.estimate()
    np.testing.assert_allclose(published.state, states[best], atol=1e-12)
    cover = np.zeros((4, 4))
    for c in range(k):
        d = states[c] - states[best]
        d[3] = wrap_angle(d[3])
        cover += w[c] * (covs[c] + np.outer(d, d))
    np.testing.assert_allclose(published.covariance, cover, atol=1e-12)


def test_bank_starts_with_prior_weights_and_a_covariance_over_its_spread() -> None:
    """Twelve hypotheses 30 deg apart, weighted by the start's heading density."""
    cfg = EstimatorConfig(heading_hypotheses=12)
    est = RelativeEstimator(cfg)
    assert _feed(est, _inputs()[:3])[0].status.name == 'INITIALIZED'
    offsets = np.array([wrap_angle(2.0 * math.pi * c / 12) for c in range(12)])
    w = np.exp(-0.5 * offsets ** 2 / cfg.init_heading_variance)
    np.testing.assert_allclose(est.heading_weights, np.sort(w / w.sum())[::-1], rtol=1e-12)
    p = est.estimate().covariance
    # the spread about the best hypothesis plus each one's own (pi / 12)^2
    expected = (w / w.sum()) @ (offsets ** 2) + (math.pi / 12) ** 2
    assert p[3, 3] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(p[:3, 3], 0.0, atol=1e-15)


def test_a_narrow_start_heading_needs_no_bank() -> None:
    """A start heading variance below one hypothesis's: the far ones are pruned at once."""
    cfg = EstimatorConfig(heading_hypotheses=12, init_heading_variance=0.01)
    est = RelativeEstimator(cfg)
    _feed(est, _inputs())
    single = RelativeEstimator(cfg.replace(heading_hypotheses=1))
    _feed(single, _inputs())
    assert est.heading_hypotheses == 0
    np.testing.assert_allclose(est.estimate().state, single.estimate().state, atol=1e-12)
    np.testing.assert_allclose(est.estimate().covariance, single.estimate().covariance,
                               atol=1e-12)


def _run(schedule: VelocitySchedule, seconds: float, cfg: EstimatorConfig,
         seed: int = 3) -> RelativeEstimator:
    sim = simulate(schedule, SimConfig(duration_s=seconds, sighting_rate_hz=5.0),
                   np.random.default_rng(seed))
    est = RelativeEstimator(cfg)
    events = sim_inputs(sim, MeasurementModel.RANGE_BEARING)
    for i in np.argsort(events.stamps_ns, kind='stable'):
        stamp = int(events.stamps_ns[i])
        if events.kinds[i] == 0:
            est.add_odometry(Robot(int(events.robots[i])), stamp, events.values[i])
        else:
            est.add_sighting(stamp, events.values[i, :3])
        est.advance(stamp)
    est.truth = sim.truth[-1]  # type: ignore[attr-defined]
    return est


def test_bank_closes_on_a_moving_target_at_a_consistent_estimate() -> None:
    """A target that drives: the data picks a heading, the bank closes within 10 s."""
    est = _run(VelocitySchedule.permanent(), 10.0, EstimatorConfig(heading_hypotheses=12))
    assert est.heading_hypotheses == 0
    e = est.estimate()
    err = wrap_angle(float(est.truth[3] - e.state[3]))  # type: ignore[attr-defined]
    assert abs(err) < 3.0 * math.sqrt(e.covariance[3, 3])
    assert math.sqrt(e.covariance[3, 3]) < math.radians(15)


def test_bank_stays_open_while_the_heading_is_not_observable() -> None:
    """A target that stands still, no reciprocal sightings: no heading is ever picked."""
    still = VelocitySchedule.from_rows([[0.0] * 9])
    est = _run(still, 20.0, EstimatorConfig(heading_hypotheses=12))
    assert est.heading_hypotheses >= 6
    assert math.sqrt(est.estimate().covariance[3, 3]) > math.radians(60)
    values = dict(est.bank_status())
    assert values['heading hypotheses'].startswith(f'{est.heading_hypotheses} open')


def test_bank_beats_the_single_filter_from_random_headings() -> None:
    """Beat the single filter in `relloc mc --init random` from a uniform start heading."""
    from relloc_ros.cli import _mc_filters
    from relloc_ros.studies.montecarlo import run_study
    filters = _mc_filters(['iekf', 'ekf'], 'range_bearing', hypotheses=12,
                          heading_variance=math.pi ** 2 / 3)
    study = run_study(filters, VelocitySchedule.permanent(),
                      SimConfig(duration_s=30.0, sighting_rate_hz=2.0), 40, 'random', 0,
                      keep_sims=0, start_figures=True)
    by = {s.label: s for s in study.summaries}
    for name in ('iekf', 'ekf'):
        single, banked = by[name], by[f'{name} x12']
        assert banked.start_heading_rmse_deg < single.start_heading_rmse_deg
        assert banked.converge_time_s < single.converge_time_s
        # and no worse once converged
        assert banked.heading_rmse_deg <= 1.02 * single.heading_rmse_deg


def test_converge_time_is_the_start_of_the_first_settled_stretch() -> None:
    t = (np.arange(0, 200) * 0.1 * NS).astype(np.int64)
    err = np.full(200, 0.1)
    err[:10] = 1.0  # large for the first second
    err[30] = 0.6  # one more excursion at 3 s
    assert summary.converge_time(t, err, 0) == pytest.approx(3.1)
    err[150:] = 1.0  # never settled for 5 s again after 15 s: still 3.1
    assert summary.converge_time(t, err, 0) == pytest.approx(3.1)
    assert summary.converge_time(t, np.ones(200), 0) == pytest.approx(19.9)


@pytest.mark.parametrize('value', [0, 37, 2.5, True, 'x'])
def test_heading_hypotheses_must_be_an_integer_in_range(value: object) -> None:
    with pytest.raises(ConfigError, match='heading_hypotheses'):
        EstimatorConfig(heading_hypotheses=value)  # type: ignore[arg-type]


def test_bank_width_of_the_state_row() -> None:
    assert engine.state_floats(EstimatorConfig()) == engine.STATE_FLOATS
    assert engine.state_floats(EstimatorConfig(heading_hypotheses=5)) == \
        engine.STATE_FLOATS + 1 + 5 * engine.COMPONENT
