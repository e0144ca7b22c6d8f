"""Team mode's compiled rules (estimator.team_engine) against the single-pair engine and numpy.

With one teammate and team_covariance_transport off the team engine must be the single-pair
engine (estimator.engine) to 1e-9 on whole runs: own and reciprocal sightings, gated outliers
and restarts, dropouts, every process-noise mode. With several, its prediction and updates must
be the numpy joint filter's (filters.joint), the cross-covariances included, with and without
the transport; the transport must keep the variance of the team's rotation about L through a
teammate's sighting (which cannot see it); and a teammate started through another one must
carry the covariance first-order propagation gives it.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.errors import ConfigError
from relloc_ros.estimator import engine, team_engine as te
from relloc_ros.filters import joint, kernels
from relloc_ros.filters.kalman import heading_frame, ProcessNoise
from test_estimator_engine import engine_run, make_inputs, ODO, OWN, RECIPROCAL, TOL

FloatArray = npt.NDArray[np.float64]


def team_run(config: EstimatorConfig, inp: dict[str, Any]) -> dict[str, Any]:
    """Run engine_run's inputs through a one-teammate team filter, sampled at each input."""
    f = te.TeamFilter.of(config, 1)
    n = inp['stamps'].size
    codes = {ODO: te.ODOMETRY_INPUT, OWN: engine.MODEL_CODES[config.measurement_model],
             RECIPROCAL: kernels.RANGE_BEARING}
    kinds = np.array([codes[int(k)] for k in inp['kinds']], dtype=np.int64)
    observers = np.where(inp['kinds'] == RECIPROCAL, 0, te.LOCAL).astype(np.int64)
    targets = np.where(inp['kinds'] == RECIPROCAL, te.LOCAL, 0).astype(np.int64)
    noise = np.repeat(config.range_bearing_noise_matrix()[None], n, 0)
    if config.measurement_model is MeasurementModel.POSITION:
        noise[inp['kinds'] == OWN] = config.position_noise_matrix()
    out_stamp = np.empty(n, dtype=np.int64)
    out_x, out_p = np.full((n, 1, 4), np.nan), np.full((n, 1, 4, 4), np.nan)
    started = np.empty((n, 1), dtype=np.int8)
    outcome, nis = np.empty(n, dtype=np.int8), np.empty(n)
    te.run(f.fp, f.ip, f.n, 0, f.fs, f.is_, inp['stamps'].copy(), kinds,
           inp['robots'].astype(np.int64), observers, targets, inp['values'].copy(),
           inp['variances'].copy(), inp['has_variance'].copy(), noise,
           np.arange(1, n + 1, dtype=np.int64), inp['stamps'].copy(), out_stamp, out_x, out_p,
           started, outcome, nis)
    none = out_stamp == engine.NONE
    out_x[none], out_p[none] = np.nan, np.nan
    return {'xs': out_x[:, 0], 'ps': out_p[:, 0], 'outcome': outcome, 'nis': nis}


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    np.testing.assert_array_equal(a['outcome'], b['outcome'])
    np.testing.assert_array_equal(np.isnan(a['xs']), np.isnan(b['xs']))
    np.testing.assert_allclose(a['xs'], b['xs'], atol=TOL, rtol=0)
    np.testing.assert_allclose(a['ps'], b['ps'], atol=TOL, rtol=0)
    np.testing.assert_allclose(a['nis'], b['nis'], atol=TOL, rtol=1e-9)


@pytest.mark.parametrize('name,form', [('iekf', 'converted'), ('iekf', 'direct'),
                                       ('ekf', 'converted')])
@pytest.mark.parametrize('model', ['range_bearing', 'position'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry', 'auto'])
def test_one_teammate_is_the_single_pair_engine(name: str, form: str, model: str,
                                                mode: str) -> None:
    cfg = EstimatorConfig(filter=name, range_bearing_form=form, measurement_model=model,
                          process_noise_mode=mode, gate_threshold=16.0,
                          team_covariance_transport=False,
                          initial_state=(1.0, 0.0, 0.0, 0.4), init_heading_variance=0.01,
                          local_twist_variance=(1e-3, 1e-3, 0.0, 1e-3),
                          target_twist_noise_gain=(1e-3, 0.0, 0.0, 1e-3))
    inp = make_inputs(cfg.measurement_model, seed=1)
    single, team = engine_run(cfg, inp), team_run(cfg, inp)
    assert_same(single, team)
    assert np.any(team['outcome'] == te.GATED) and np.any(team['outcome'] == te.ACCEPTED)
    assert np.any(team['outcome'] == te.BEFORE_START)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('lost', [0.0, 1e-3])
def test_one_teammate_restarts_as_the_single_pair_engine(name: str, lost: float) -> None:
    cfg = EstimatorConfig(filter=name, gate_threshold=16.0, reinit_after_gated=2,
                          init_heading_variance=0.01, team_covariance_transport=False,
                          lost_position_sigma=lost)
    inp = make_inputs(cfg.measurement_model, seed=3, outliers=0.5)
    single, team = engine_run(cfg, inp), team_run(cfg, inp)
    assert_same(single, team)
    assert np.any(team['outcome'] == te.REINITIALIZED)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry'])
def test_one_teammate_through_a_dropout(name: str, mode: str) -> None:
    cfg = EstimatorConfig(filter=name, process_noise_mode=mode, sensor_timeout=0.1,
                          team_covariance_transport=False,
                          dropout_twist_variance=(0.3, 0.1, 0.0, 0.2),
                          init_from_first_sighting=False,
                          initial_covariance=(1.0, 1.0, 1.0, 0.01))
    inp = make_inputs(cfg.measurement_model, seed=4, gap=(150, 350))
    assert_same(engine_run(cfg, inp), team_run(cfg, inp))


def test_an_unknown_heading_is_set_from_the_first_reciprocal() -> None:
    """Where the pair engine updates, the team engine sets the heading in closed form."""
    cfg = EstimatorConfig()
    f = te.TeamFilter.of(cfg, 1)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    x = np.array([3.0, 1.0, 0.0, 2.5])
    noise = cfg.range_bearing_noise_matrix()
    code, _ = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1, kernels.RANGE_BEARING, te.LOCAL,
                          0, models.range_bearing(x[:3]), noise, nu, s, k)
    assert code == te.INITIALIZED and f.error_covariance()[3, 3] > te.HEADING_UNKNOWN_VARIANCE
    z = models.range_bearing(models.reciprocal_position(x))
    code, _ = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 2, kernels.RANGE_BEARING, 0,
                          te.LOCAL, z, noise, nu, s, k)
    assert code == te.HEADING_SET
    assert f.state()[3] == pytest.approx(2.5, abs=1e-9)
    # first order: var = g P_pp g^T + the azimuth's, g = [-d_y, d_x] / |d|^2 at d = -p
    p_l = joint.local_covariance(joint.Kind.IEKF, f.state(), f.error_covariance())
    d = -x[:2]
    g = np.array([-d[1], d[0]]) / (d @ d)
    assert p_l[3, 3] == pytest.approx(g @ p_l[:2, :2] @ g + noise[1, 1], rel=1e-6)


# --- several teammates against filters.joint --------------------------------------------------

def _started_filter(cfg: EstimatorConfig, xs: FloatArray, p: FloatArray) -> te.TeamFilter:
    """Return a team filter with every block started at xs (4n,), error covariance p."""
    n = xs.size // 4
    f = te.TeamFilter.of(cfg, n)
    f.fs[:4 * n] = xs
    m = 4 * n
    at = te._p_at(n)
    f.fs[at:at + m * m] = p.ravel()
    f.is_[te.TIME] = f.is_[te.START] = 1_000_000_000
    f.is_[te._started_at(n):te._started_at(n) + n] = 1
    f.is_[te._fix_at(n):te._fix_at(n) + n] = 1_000_000_000
    return f


def _random_spd(rng: np.random.Generator, m: int) -> FloatArray:
    a = rng.normal(size=(m, m)) * 0.2
    return np.asarray(a @ a.T + 0.05 * np.eye(m))


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_joint_prediction_is_the_numpy_filter(name: str) -> None:
    """Three teammates, odometry noise for all: P's off-diagonal blocks from L's noise."""
    cfg = EstimatorConfig(filter=name, process_noise_mode='odometry',
                          local_twist_variance=(1e-3, 2e-3, 0.0, 3e-3),
                          target_twist_variance=(2e-3, 1e-3, 0.0, 1e-3),
                          process_noise_floor=(1e-4, 1e-4, 1e-5, 1e-4))
    rng = np.random.default_rng(2)
    xs = np.array([2.0, 1.0, 0.1, 0.3, -1.0, 3.0, 0.0, -2.0, 4.0, -2.0, 0.2, 1.0])
    p = _random_spd(rng, 12)
    f = _started_filter(cfg, xs, p)
    twists = np.array([[0.3, 0.0, 0.0, 0.2], [0.5, 0.1, 0.0, -0.3], [0.2, 0.0, 0.0, 0.1],
                       [0.4, 0.0, 0.0, 0.0]])
    for r in range(4):
        te.odometry(f.fp, f.ip, f.n, f.fs, f.is_, 1_000_000_000, 1_000_000_000, r, twists[r],
                    np.zeros(4), False)
    dt = 0.05
    te.predict_to(f.fp, f.ip, f.n, f.fs, f.is_, 1_000_000_000 + int(dt * 1e9))
    density = f.fs[te._density_at(3):te._density_at(3) + 16]
    noise = ProcessNoise(np.diag(cfg.process_noise), np.diag(cfg.process_noise_floor),
                         cfg.process_noise_mode)
    kind = joint.Kind.IEKF if name == 'iekf' else joint.Kind.EKF
    x_ref, p_ref = joint.predict(kind, xs, p, twists[0], twists[1:], dt, noise, density)
    np.testing.assert_allclose(f.state(), x_ref, atol=1e-12)
    np.testing.assert_allclose(f.error_covariance(), p_ref, atol=1e-12)
    assert np.abs(f.error_covariance()[0:4, 4:8] - p[0:4, 4:8]).max() > 1e-4


@pytest.mark.parametrize('name,form', [('iekf', 'converted'), ('iekf', 'direct'),
                                       ('ekf', 'converted')])
@pytest.mark.parametrize('pair', [(te.LOCAL, 1), (1, te.LOCAL), (0, 2), (2, 0)])
@pytest.mark.parametrize('carry', [True, False])
def test_joint_update_is_the_numpy_filter(name: str, form: str, pair: tuple[int, int],
                                          carry: bool) -> None:
    cfg = EstimatorConfig(filter=name, range_bearing_form=form,
                          team_covariance_transport=carry)
    rng = np.random.default_rng(5)
    xs = np.array([2.0, 1.0, 0.1, 0.3, -1.0, 3.0, 0.0, -2.0, 4.0, -2.0, 0.2, 1.0])
    p = _random_spd(rng, 12) * 0.1
    f = _started_filter(cfg, xs, p)
    observer, target = pair
    q = joint.relative_position(xs, observer, target)
    z = models.range_bearing(q) + np.array([0.05, -0.02, 0.01])
    noise = cfg.range_bearing_noise_matrix()
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((12, 3))
    code, nis = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1_000_000_000,
                            kernels.RANGE_BEARING, observer, target, z, noise, nu, s, k)
    kind = joint.Kind.IEKF if name == 'iekf' else joint.Kind.EKF
    x_ref, p_ref, res = joint.update(kind, xs, p, observer, target, z, noise, 0.0,
                                     direct=form == 'direct', transport=carry)
    assert code == te.ACCEPTED
    assert nis == pytest.approx(res.nis, rel=1e-10)
    np.testing.assert_allclose(f.state(), x_ref, atol=1e-12)
    np.testing.assert_allclose(f.error_covariance(), p_ref, atol=1e-12)


def _rotation_variance(kind: joint.Kind, xs: FloatArray, p: FloatArray) -> float:
    """Variance of d where the error is d times the team's rotation about L (local frame)."""
    x = xs.reshape(-1, 4)
    v = np.concatenate([[-xj[1], xj[0], 0.0, 1.0] for xj in x])  # (S(e3) p_j, 1)
    p_l = joint.local_covariance(kind, xs, p)
    return float(1.0 / (v @ np.linalg.solve(p_l, v)))


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('pair', [(1, te.LOCAL), (0, 2), (2, 0)])
def test_a_teammates_sighting_keeps_the_rotation_about_l_as_uncertain(
        name: str, pair: tuple[int, int]) -> None:
    """The team turned about L looks the same to a teammate's sighting: its variance stays.

    Without the transport the corrected estimate's rotation looks better known than before (the
    information the covariance gained along the old estimate's orbit); with it, the variance
    along the new estimate's orbit is the old one's to 1e-9. L's own sighting sees the rotation
    and is not carried.
    """
    kind = joint.Kind.IEKF if name == 'iekf' else joint.Kind.EKF
    rng = np.random.default_rng(7)
    xs = np.array([2.0, 1.0, 0.0, 0.3, -1.0, 3.0, 0.0, -2.0, 4.0, -2.0, 0.0, 1.0])
    # tight relative positions, a loose common rotation: what many teammate sightings leave
    v = np.concatenate([[-xs[4 * j + 1], xs[4 * j], 0.0, 1.0] for j in range(3)])
    p_l = _random_spd(rng, 12) * 0.01 + 0.05 * np.outer(v, v)
    t = np.zeros((12, 12))
    for j in range(3):
        t[4 * j:4 * j + 4, 4 * j:4 * j + 4] = np.eye(4) if name == 'ekf' else \
            heading_frame(xs[4 * j + 3])
    p = t.T @ p_l @ t
    before = _rotation_variance(kind, xs, p)
    observer, target = pair
    q = joint.relative_position(xs, observer, target)
    z = models.range_bearing(q) + np.array([0.3, 0.1, 0.0])
    noise = EstimatorConfig().range_bearing_noise_matrix()
    cfg = EstimatorConfig(filter=name)
    direct = cfg.range_bearing_form.value == 'direct'
    moved, plain, _ = joint.update(kind, xs, p, observer, target, z, noise, 0.0,
                                   direct=direct, transport=False)
    _, carried, _ = joint.update(kind, xs, p, observer, target, z, noise, 0.0, direct=direct)
    assert np.abs(moved - xs).max() > 0.01
    assert _rotation_variance(kind, moved, plain) < 0.9 * before
    assert _rotation_variance(kind, moved, carried) == pytest.approx(before, rel=1e-9)
    # the engine carries it the same way
    f = _started_filter(cfg, xs, p)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((12, 3))
    te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1_000_000_000, kernels.RANGE_BEARING,
                observer, target, z, noise, nu, s, k)
    np.testing.assert_allclose(f.error_covariance(), carried, atol=1e-12)
    # L's own sighting: no transport
    own_z = models.range_bearing(joint.relative_position(xs, te.LOCAL, 1))
    _, own_plain, _ = joint.update(kind, xs, p, te.LOCAL, 1, own_z, noise, 0.0,
                                   direct=direct, transport=False)
    _, own_carried, _ = joint.update(kind, xs, p, te.LOCAL, 1, own_z, noise, 0.0,
                                     direct=direct)
    np.testing.assert_array_equal(own_plain, own_carried)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_a_teammate_started_through_another_carries_the_first_order_covariance(
        name: str) -> None:
    """Monte Carlo of p_j = p_k + R(theta_k) polar(z) against the block and its cross terms."""
    cfg = EstimatorConfig(filter=name, init_heading_variance=0.5,
                          initial_state=(1.0, 0.0, 0.0, 0.7))
    rng = np.random.default_rng(8)
    xs = np.array([2.0, 1.0, 0.1, 0.3, 0.0, 0.0, 0.0, 0.0])
    p = np.zeros((8, 8))
    p[:4, :4] = _random_spd(rng, 4) * 0.01
    f = _started_filter(cfg, xs, p)
    f.is_[te._started_at(2) + 1] = 0
    z = np.array([2.5, 0.4, 0.05])
    noise = cfg.range_bearing_noise_matrix()
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((8, 3))
    code, _ = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1_000_000_000,
                          kernels.RANGE_BEARING, 0, 1, z, noise, nu, s, k)
    assert code == te.INITIALIZED
    x_new, p_new = f.state(), f.error_covariance()
    assert x_new[7] == pytest.approx(0.7)
    # sample the observer's error and the sighting; the new block's error in its coordinates
    kind = joint.Kind.IEKF if name == 'iekf' else joint.Kind.EKF
    draws = 200_000
    e_k = rng.multivariate_normal(np.zeros(4), p[:4, :4], draws)
    dz = rng.multivariate_normal(np.zeros(3), noise, draws)
    th_k = xs[3] + e_k[:, 3]
    if kind is joint.Kind.IEKF:
        c, s_ = np.cos(xs[3]), np.sin(xs[3])
        p_k = xs[:3] + np.stack([c * e_k[:, 0] - s_ * e_k[:, 1], s_ * e_k[:, 0] + c * e_k[:, 1],
                                 e_k[:, 2]], axis=1)
    else:
        p_k = xs[:3] + e_k[:, :3]
    zz = z + dz
    y = zz[:, :1] * np.stack([np.cos(zz[:, 2]) * np.cos(zz[:, 1]),
                              np.cos(zz[:, 2]) * np.sin(zz[:, 1]), np.sin(zz[:, 2])], axis=1)
    p_j = p_k + np.stack([np.cos(th_k) * y[:, 0] - np.sin(th_k) * y[:, 1],
                          np.sin(th_k) * y[:, 0] + np.cos(th_k) * y[:, 1], y[:, 2]], axis=1)
    d = p_j - x_new[4:7]
    if kind is joint.Kind.IEKF:
        c, s_ = np.cos(x_new[7]), np.sin(x_new[7])
        d = np.stack([c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=0.01)
    np.testing.assert_allclose(np.cov(d.T), p_new[4:7, 4:7], atol=3e-3, rtol=0.05)
    cross = (d - d.mean(axis=0)).T @ (e_k - e_k.mean(axis=0)) / draws
    np.testing.assert_allclose(cross, p_new[4:7, 0:4], atol=2e-3)
    assert p_new[7, 7] == pytest.approx(0.5)
    assert np.all(p_new[7, :7] == 0.0)


def test_a_lost_teammate_is_restarted_and_an_untracked_observer_refused() -> None:
    cfg = EstimatorConfig(target_lost_timeout=5.0, init_heading_variance=0.01)
    f = te.TeamFilter.of(cfg, 2)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((8, 3))
    noise = cfg.range_bearing_noise_matrix()
    z = np.array([2.0, 0.3, 0.0])
    t0 = 1_000_000_000

    def sight(t: int, o: int, g: int) -> int:
        return int(te.sighting(f.fp, f.ip, f.n, f.lost_ns, f.fs, f.is_, t,
                               kernels.RANGE_BEARING, o, g, z, noise, nu, s, k)[0])

    assert sight(t0, 1, te.LOCAL) == te.BEFORE_START
    assert sight(t0, 1, 0) == te.OBSERVER_UNKNOWN
    assert sight(t0, te.LOCAL, 0) == te.INITIALIZED
    f.fs[te._p_at(2) + 3 * 8 + 3] = te.START_HEADING_VARIANCE * 1.01  # P[3, 3]
    assert sight(t0 + 5, 0, 1) == te.OBSERVER_UNKNOWN  # its heading not known well enough
    f.fs[te._p_at(2) + 3 * 8 + 3] = 0.01
    assert sight(t0 + 10, 0, 1) == te.INITIALIZED
    assert f.started(1) and not f.lost(0)
    for r in range(3):
        te.odometry(f.fp, f.ip, f.n, f.fs, f.is_, t0 + 20, t0 + 20, r, np.zeros(4),
                    np.zeros(4), False)
    te.predict_to(f.fp, f.ip, f.n, f.fs, f.is_, t0 + 6_000_000_000)
    assert f.lost(0) and f.lost(1)
    assert sight(t0 + 6_000_000_000, 0, 1) == te.OBSERVER_UNKNOWN
    assert sight(t0 + 6_000_000_001, te.LOCAL, 0) == te.RESTARTED
    assert not f.lost(0) and f.lost(1)
    assert sight(t0 + 6_000_000_002, 0, 1) == te.RESTARTED
    assert not f.lost(1)


def test_bad_teams_are_refused() -> None:
    with pytest.raises(ConfigError, match='at least one'):
        te.TeamFilter.of(EstimatorConfig(), 0)
    with pytest.raises(ConfigError, match='iekf_scheduled'):
        te.team_settings(EstimatorConfig(filter='iekf_scheduled', gain_table=''))
    f = te.TeamFilter.of(EstimatorConfig(), 2)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((8, 3))
    for o, g in ((0, 0), (te.LOCAL, 2), (5, te.LOCAL), (-2, 0)):
        code, nis = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1, kernels.RANGE_BEARING, o,
                                g, np.array([1.0, 0.0, 0.0]), np.eye(3), nu, s, k)
        assert code == te.INVALID and np.isnan(nis)
    code, _ = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1, kernels.RANGE_BEARING, te.LOCAL,
                          0, np.array([np.nan, 0.0, 0.0]), np.eye(3), nu, s, k)
    assert code == te.INVALID


def test_measurement_model_reaches_own_sightings_only() -> None:
    """Own position sightings start and update the block; the others stay range-bearing."""
    cfg = EstimatorConfig(measurement_model=MeasurementModel.POSITION)
    f = te.TeamFilter.of(cfg, 1)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    code, _ = te.sighting(f.fp, f.ip, f.n, 0, f.fs, f.is_, 1, kernels.POSITION, te.LOCAL, 0,
                          np.array([2.0, 1.0, 0.0]), cfg.position_noise_matrix(), nu, s, k)
    assert code == te.INITIALIZED
    np.testing.assert_allclose(f.state()[:3], [2.0, 1.0, 0.0])
