"""A start from the target's sighting of the local robot (start_from_reciprocal): a ring."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import ConfigError, EstimatorConfig, MeasurementModel
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.estimator import engine
from relloc_ros.estimator.timeline import RelativeEstimator, Robot, SightingStatus

NS = 1_000_000_000
#: The target 3 m away, heading 0.6 rad relative to the local robot.
TRUTH = np.array([2.5, 1.6, 0.0, 0.6])


def _config(name: str = 'iekf', **more: object) -> EstimatorConfig:
    values: dict[str, object] = {
        'filter': name, 'heading_hypotheses': 12, 'start_from_reciprocal': True,
        'use_reciprocal': True, 'process_noise_mode': 'fixed', 'reinit_after_gated': 3,
        'gate_threshold': 16.27}
    return EstimatorConfig.from_mapping({**values, **more})


def _started(cfg: EstimatorConfig) -> RelativeEstimator:
    """Return an estimator started by one reciprocal sighting of the (still) truth."""
    est = RelativeEstimator(cfg)
    for robot in (Robot.LOCAL, Robot.TARGET):
        assert est.add_odometry(robot, NS, np.zeros(4)) is None
    z = models.range_bearing(models.reciprocal_position(TRUTH))
    assert est.add_sighting(NS + 1, z, MeasurementModel.RECIPROCAL) is None
    out = est.advance(NS + 1)
    assert [o.status for o in out] == [SightingStatus.INITIALIZED]
    return est


def _hypotheses(est: RelativeEstimator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each open hypothesis's x and local-frame covariance, read from the state row."""
    kind = int(est._ip[engine.I_KIND])
    out = []
    for c in range(int(est._is[engine.HYPOTHESES])):
        b = engine._slot(c)
        x = est._fs[b:b + 4].copy()
        pl = np.empty((4, 4))
        engine.local_covariance(kind, x, est._fs[b + engine.P:b + engine.P + 16]
                                .reshape((4, 4)), pl)
        out.append((x, pl))
    return out


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_a_reciprocal_start_is_a_ring_of_hypotheses(name: str) -> None:
    """Hypothesis c at heading 2 pi c / k, on the ring p = -R(theta_c) q, linearized along it.

    Its position covariance is R_c R_q R_c^T plus sigma_c^2 g g^T, with g = dp/dtheta taken
    here by central differences (a sign error in the ring's tangent fails this), and its
    heading-position covariance sigma_c^2 g.
    """
    cfg = _config(name)
    est = _started(cfg)
    q = models.reciprocal_position(TRUTH)
    z = models.range_bearing(q)
    rq = models.J_position_rb(z) @ cfg.range_bearing_noise_matrix() @ \
        models.J_position_rb(z).T
    var_c = (math.pi / 12) ** 2
    hyps = _hypotheses(est)
    assert len(hyps) == 12
    offsets = np.array([wrap_angle(2.0 * math.pi * c / 12) for c in range(12)])
    for (x, pl), theta in zip(hyps, offsets):
        def ring(t: float) -> np.ndarray:
            return -(models.rot_z(t) @ q)
        g = (ring(theta + 1e-6) - ring(theta - 1e-6)) / 2e-6
        np.testing.assert_allclose(x[:3], ring(theta), atol=1e-12)
        assert x[3] == pytest.approx(theta, abs=1e-12)
        rc = models.rot_z(theta)
        np.testing.assert_allclose(pl[:3, :3], rc @ rq @ rc.T + var_c * np.outer(g, g),
                                   atol=1e-8)
        np.testing.assert_allclose(pl[:3, 3], var_c * g, atol=1e-8)
        assert pl[3, 3] == pytest.approx(var_c, rel=1e-12)
        # every point of the ring sees the local robot where the sighting did
        np.testing.assert_allclose(models.range_bearing(models.reciprocal_position(x)), z,
                                   atol=1e-12)
    w = np.exp(-0.5 * offsets ** 2 / cfg.init_heading_variance)
    np.testing.assert_allclose(est.heading_weights, np.sort(w / w.sum())[::-1], rtol=1e-12)


@pytest.mark.parametrize('start', [True, False])
def test_a_reciprocal_sighting_without_range_before_the_start(start: bool) -> None:
    """The engine refuses it as invalid with the ring, as before the start without it."""
    cfg = _config() if start else _config(heading_hypotheses=1, start_from_reciprocal=False)
    bank = engine.Bank.of([cfg])
    fp, ip, fs, is_ = bank.fp[0], bank.ip[0], bank.fs[0], bank.is_[0]
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    code, nis = engine.sighting(fp, ip, fs, is_, NS, engine.MODEL_CODES[
        MeasurementModel.RECIPROCAL], False, np.array([0.0, 0.3, 0.0]), np.eye(3), nu, s, k)
    assert code == (engine.INVALID if start else engine.BEFORE_START) and math.isnan(nis)
    assert not is_[engine.STARTED]


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_the_same_reciprocal_sighting_again_leaves_the_ring_weights(name: str) -> None:
    """Without motion a reciprocal sighting cannot tell the ring's points apart."""
    est = _started(_config(name))
    before = est.heading_weights.copy()
    z = models.range_bearing(models.reciprocal_position(TRUTH))
    est.add_sighting(NS + NS // 10, z, MeasurementModel.RECIPROCAL)
    assert [o.status for o in est.advance(NS + NS // 10)] == [SightingStatus.ACCEPTED]
    np.testing.assert_allclose(est.heading_weights, before, rtol=1e-6)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_the_first_own_sighting_picks_the_heading_on_the_ring(name: str) -> None:
    """An own sighting of the truth: the hypothesis nearest 0.6 rad wins, refined to it."""
    est = _started(_config(name))
    est.add_sighting(NS + NS // 5, models.range_bearing(TRUTH[:3]))
    assert [o.status for o in est.advance(NS + NS // 5)] == [SightingStatus.ACCEPTED]
    e = est.estimate()
    assert abs(wrap_angle(float(e.state[3] - TRUTH[3]))) < math.radians(1.0)
    err = TRUTH - e.state
    err[3] = wrap_angle(float(err[3]))
    # inside the estimate's own 99% bound (chi-square, 4 dof); the EKF's one linearized step
    # from the ring's point at 30 deg leaves a few cm along the range
    assert err @ np.linalg.solve(e.covariance, err) < 13.28
    assert np.linalg.norm(err[:3]) < 0.1
    assert math.sqrt(e.covariance[3, 3]) < math.radians(10.0)
    # and the filter started without it knows nothing of the heading yet
    single = RelativeEstimator(_config(name, start_from_reciprocal=False))
    for robot in (Robot.LOCAL, Robot.TARGET):
        single.add_odometry(robot, NS, np.zeros(4))
    single.add_sighting(NS + 1, models.range_bearing(models.reciprocal_position(TRUTH)),
                        MeasurementModel.RECIPROCAL)
    assert [o.status for o in single.advance(NS + 1)] == [SightingStatus.STALE]
    single.add_sighting(NS + NS // 5, models.range_bearing(TRUTH[:3]))
    single.advance(NS + NS // 5)
    assert math.sqrt(single.estimate().covariance[3, 3]) > math.radians(60.0)


@pytest.mark.parametrize('reinit,status', [(3, SightingStatus.INITIALIZED),
                                           (0, SightingStatus.GATED)])
def test_a_ring_restarts_at_the_first_own_sighting_it_refuses(reinit: int,
                                                              status: SightingStatus) -> None:
    """The ring is provisional: one own sighting it gates restarts it (with restarts on)."""
    est = _started(_config(reinit_after_gated=reinit))
    far = np.array([0.8, -0.4, 0.0])  # 0.9 m away: no point of the 3 m ring is near it
    est.add_sighting(NS + NS // 5, models.range_bearing(far))
    assert [o.status for o in est.advance(NS + NS // 5)] == [status]
    if reinit:
        assert est.counters['reinitialized'] == 1
        np.testing.assert_allclose(est.estimate().state[:3], far, atol=0.05)
    # once an own sighting is accepted, a gated one is only counted, as before
    est = _started(_config())
    est.add_sighting(NS + NS // 5, models.range_bearing(TRUTH[:3]))
    est.add_sighting(NS + NS // 4, models.range_bearing(far))
    assert [o.status for o in est.advance(NS + NS // 4)] == [SightingStatus.ACCEPTED,
                                                             SightingStatus.GATED]


@pytest.mark.parametrize('change', [{'heading_hypotheses': 1},
                                    {'init_from_first_sighting': False}])
def test_a_reciprocal_start_needs_a_bank_from_the_first_sighting(change: dict[str, object]
                                                                 ) -> None:
    with pytest.raises(ConfigError, match='start_from_reciprocal'):
        _config(**change)


def test_start_from_reciprocal_must_be_a_bool() -> None:
    with pytest.raises(ConfigError, match='start_from_reciprocal'):
        EstimatorConfig(heading_hypotheses=12, start_from_reciprocal='yes')  # type: ignore
