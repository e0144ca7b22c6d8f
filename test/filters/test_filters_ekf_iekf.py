"""EKF and IEKF: linearizations against numerical ones, invariance, update algebra, angles."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core import geometry, models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.filters.ekf import EKF
from relloc_ros.filters.iekf import IEKF
from relloc_ros.filters.kalman import RelativeFilter
from scipy.linalg import expm
from shared_cases import INPUTS, numeric_jacobian, STATES

RB = MeasurementModel.RANGE_BEARING
POS = MeasurementModel.POSITION
REC = MeasurementModel.RECIPROCAL


def invariant_error(x: np.ndarray, x_hat: np.ndarray) -> np.ndarray:
    """Return xi = x_hat^-1 * x: (R(theta_hat)^T (p - p_hat), wrap(theta - theta_hat))."""
    r = geometry.rot_z(x_hat[3])
    return np.r_[r.T @ (x[:3] - x_hat[:3]), geometry.wrap_angle(x[3] - x_hat[3])]


def retract(x_hat: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Return the true state whose invariant error from x_hat is xi."""
    return np.r_[x_hat[:3] + geometry.rot_z(x_hat[3]) @ xi[:3], x_hat[3] + xi[3]]


def invariant_error_rate(xi: np.ndarray, x_hat: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Return d xi / dt when truth and estimate both follow f with the same inputs."""
    x = retract(x_hat, xi)
    r = geometry.rot_z(x_hat[3])
    f, f_hat = models.dynamics(x, u), models.dynamics(x_hat, u)
    theta_hat_dot = f_hat[3]
    p_rate = (-theta_hat_dot * geometry.S_E3 @ (r.T @ (x[:3] - x_hat[:3]))
              + r.T @ (f[:3] - f_hat[:3]))
    return np.r_[p_rate, f[3] - f_hat[3]]


@pytest.mark.parametrize('x_hat', STATES)
@pytest.mark.parametrize('u', INPUTS)
def test_iekf_a_matches_numerical_invariant_error_dynamics(x_hat: np.ndarray,
                                                           u: np.ndarray) -> None:
    numeric = numeric_jacobian(lambda xi: invariant_error_rate(xi, x_hat, u), np.zeros(4))
    np.testing.assert_allclose(IEKF.system_matrix(x_hat, u), numeric, atol=1e-7)


@pytest.mark.parametrize('u', INPUTS)
def test_invariance_iekf_a_is_state_independent_ekf_is_not(u: np.ndarray) -> None:
    a, b = STATES[0], STATES[1]
    num_a = numeric_jacobian(lambda xi: invariant_error_rate(xi, a, u), np.zeros(4))
    num_b = numeric_jacobian(lambda xi: invariant_error_rate(xi, b, u), np.zeros(4))
    np.testing.assert_allclose(num_a, num_b, atol=1e-7)
    np.testing.assert_array_equal(IEKF.system_matrix(a, u), IEKF.system_matrix(b, u))
    assert np.max(np.abs(EKF.system_matrix(a, u) - EKF.system_matrix(b, u))) > 0.1


@pytest.mark.parametrize('u', INPUTS)
def test_iekf_transition_is_expm_of_a(u: np.ndarray) -> None:
    for dt in [1e-3, 0.05, 0.8]:
        np.testing.assert_allclose(IEKF.transition_matrix(u, dt),
                                   expm(IEKF.system_matrix(STATES[0], u) * dt), atol=1e-10)


@pytest.mark.parametrize('x_hat', STATES)
@pytest.mark.parametrize('u', INPUTS)
def test_iekf_transition_matches_discrete_error_propagation(x_hat: np.ndarray,
                                                            u: np.ndarray) -> None:
    """Check xi' = Delta_i^-1 xi Delta_i: linearize the exact discrete error map numerically."""
    dt = 0.4

    def step(xi: np.ndarray) -> np.ndarray:
        x = retract(x_hat, xi)
        return invariant_error(models.propagate(x, u, dt), models.propagate(x_hat, u, dt))
    np.testing.assert_allclose(IEKF.transition_matrix(u, dt), numeric_jacobian(step, np.zeros(4)),
                               atol=1e-8)


def _filter(cls: type[RelativeFilter], x_hat: np.ndarray, **cfg: object) -> RelativeFilter:
    f = cls(EstimatorConfig(**cfg))  # type: ignore[arg-type]
    f.reset(x_hat, np.eye(4))
    return f


@pytest.mark.parametrize('x_hat', STATES)
@pytest.mark.parametrize('model,form', [(POS, 'converted'), (RB, 'converted'), (RB, 'direct')])
def test_iekf_h_matches_numerical_innovation(x_hat: np.ndarray, model: MeasurementModel,
                                             form: str) -> None:
    """The innovation as a function of the invariant error, linearized numerically."""
    f = _filter(IEKF, x_hat, range_bearing_form=form)
    noise = np.diag([0.01, 0.002, 0.003])
    h_true = models.range_bearing if model is RB else (lambda p: p)

    def innovation(xi: np.ndarray) -> np.ndarray:
        z = h_true(retract(x_hat, xi)[:3])
        return f.linearize(model, z, noise)[0]
    nu0, h, _ = f.linearize(model, h_true(x_hat[:3]), noise)
    np.testing.assert_allclose(nu0, 0.0, atol=1e-12)
    np.testing.assert_allclose(h, numeric_jacobian(innovation, np.zeros(4)), atol=1e-7)


def _observe(model: MeasurementModel, x: np.ndarray) -> np.ndarray:
    """Return the noise-free measurement of the true state x."""
    if model is RB:
        return models.range_bearing(x[:3])
    if model is REC:
        return models.range_bearing(models.reciprocal_position(x))
    return x[:3].copy()


@pytest.mark.parametrize('x_hat', STATES)
@pytest.mark.parametrize('model', [POS, RB, REC])
def test_ekf_h_matches_numerical_innovation(x_hat: np.ndarray, model: MeasurementModel) -> None:
    f = _filter(EKF, x_hat)
    noise = np.diag([0.01, 0.002, 0.003])

    def innovation(e: np.ndarray) -> np.ndarray:
        return f.linearize(model, _observe(model, x_hat + e), noise)[0]
    nu0, h, _ = f.linearize(model, _observe(model, x_hat), noise)
    np.testing.assert_allclose(nu0, 0.0, atol=1e-12)
    np.testing.assert_allclose(h, numeric_jacobian(innovation, np.zeros(4)), atol=1e-7)


@pytest.mark.parametrize('x_hat', STATES)
def test_iekf_reciprocal_h_matches_numerical_innovation(x_hat: np.ndarray) -> None:
    f = _filter(IEKF, x_hat)
    noise = np.diag([0.01, 0.002, 0.003])

    def innovation(xi: np.ndarray) -> np.ndarray:
        return f.linearize(REC, _observe(REC, retract(x_hat, xi)), noise)[0]
    nu0, h, _ = f.linearize(REC, _observe(REC, x_hat), noise)
    np.testing.assert_allclose(nu0, 0.0, atol=1e-12)
    np.testing.assert_allclose(h, numeric_jacobian(innovation, np.zeros(4)), atol=1e-7)
    # the heading enters the azimuth with slope -1 (exactly linear)
    assert h[1, 3] == pytest.approx(-1.0)


def test_reciprocal_jacobian_q_x() -> None:
    for x in STATES:
        np.testing.assert_allclose(models.J_q_x(x),
                                   numeric_jacobian(models.reciprocal_position, x), atol=1e-8)


def test_iekf_position_noise_is_rotated_into_the_estimate_frame() -> None:
    x_hat = np.array([1.0, 2.0, 0.0, 0.6])
    f = _filter(IEKF, x_hat)
    noise = np.diag([0.1, 0.01, 0.02])
    _, _, n = f.linearize(POS, x_hat[:3], noise)
    r = geometry.rot_z(0.6)
    np.testing.assert_allclose(n, r.T @ noise @ r)


def test_iekf_covariance_local_frame_roundtrip() -> None:
    x_hat = np.array([1.0, 2.0, 0.0, 1.1])
    p_local = np.diag([0.4, 0.1, 0.2, 0.3])
    p_local[0, 3] = p_local[3, 0] = 0.05
    f = _filter(IEKF, x_hat)
    f.reset(x_hat, p_local)
    np.testing.assert_allclose(f.covariance, p_local, atol=1e-15)
    t = np.eye(4)
    t[:3, :3] = geometry.rot_z(1.1)
    np.testing.assert_allclose(f.error_covariance, t.T @ p_local @ t, atol=1e-15)


@pytest.mark.parametrize('cls', [EKF, IEKF])
def test_update_equals_textbook_kalman_update(cls: type[RelativeFilter]) -> None:
    """Joseph form equals (I - K H) P for the optimal gain; K = P H^T S^-1."""
    x_hat = np.array([2.0, 1.0, 0.3, 0.4])
    f = _filter(cls, x_hat, range_bearing_form='direct')
    p0 = f.error_covariance
    z = np.array([2.3, 0.5, 0.1])
    nu, h, n = f.linearize(RB, z, f.config.range_bearing_noise_matrix())
    res = f.update(RB, z)
    s = h @ p0 @ h.T + n
    k = p0 @ h.T @ np.linalg.inv(s)
    np.testing.assert_allclose(res.gain, k, atol=1e-12)
    np.testing.assert_allclose(res.innovation_covariance, s, atol=1e-12)
    assert res.nis == pytest.approx(float(nu @ np.linalg.solve(s, nu)))
    np.testing.assert_allclose(f.error_covariance, (np.eye(4) - k @ h) @ p0, atol=1e-12)
    assert res.accepted


@pytest.mark.parametrize('cls', [EKF, IEKF])
def test_gate_rejects_outlier_and_leaves_estimate(cls: type[RelativeFilter]) -> None:
    x_hat = np.array([2.0, 1.0, 0.3, 0.4])
    f = _filter(cls, x_hat, gate_threshold=16.0)
    f.reset(x_hat, np.eye(4) * 0.01)
    res = f.update(POS, x_hat[:3] + np.array([3.0, 0.0, 0.0]))
    assert not res.accepted and res.nis > 16.0
    np.testing.assert_array_equal(f.state, x_hat)


@pytest.mark.parametrize('cls', [EKF, IEKF])
def test_heading_crosses_pi(cls: type[RelativeFilter]) -> None:
    f = _filter(cls, np.array([2.0, 0.0, 0.0, math.pi - 0.01]))
    u = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2])
    f.predict(0.5, u)
    assert f.state[3] == pytest.approx(-math.pi + 0.09)


@pytest.mark.parametrize('cls,form', [(EKF, 'direct'), (IEKF, 'direct'), (IEKF, 'converted')])
def test_azimuth_innovation_across_pi(cls: type[RelativeFilter], form: str) -> None:
    """Estimate just above +pi azimuth, sighting just below -pi: a small innovation."""
    x_hat = np.array([-3.0, 0.01, 0.0, 0.2])
    f = _filter(cls, x_hat, range_bearing_form=form)
    z = np.array([3.0, -math.pi + 0.001, 0.0])  # y slightly negative: just across the seam
    nu, _, _ = f.linearize(RB, z, f.config.range_bearing_noise_matrix())
    assert np.max(np.abs(nu)) < 0.05
    f.update(RB, z)
    assert abs(f.state[1]) < 0.05 and f.state[0] < -2.9


@pytest.mark.parametrize('cls', [EKF, IEKF])
def test_odometry_noise_mode_uses_twist_density(cls: type[RelativeFilter]) -> None:
    """G Q_u G^T dt: a local yaw-rate variance moves a far target sideways."""
    x_hat = np.array([10.0, 0.0, 0.0, 0.0])
    f = _filter(cls, x_hat, process_noise_mode='odometry')
    f.reset(x_hat, np.zeros((4, 4)))
    density = np.zeros(8)
    density[3] = 0.01  # local yaw rate
    f.predict(0.01, np.zeros(8), density)
    p = f.covariance
    # theta and y both driven by the local yaw rate error: var(y) = (|p|)^2 q dt
    assert p[1, 1] == pytest.approx(100 * 0.01 * 0.01, rel=1e-6)
    assert p[3, 3] == pytest.approx(0.01 * 0.01, rel=1e-6)
    assert p[0, 0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize('cls', [EKF, IEKF])
def test_fixed_noise_is_target_frame(cls: type[RelativeFilter]) -> None:
    """The paper's Q is noise on the target's twist: rotated by theta into the local frame."""
    x_hat = np.array([1.0, 0.0, 0.0, math.pi / 2])
    f = _filter(cls, x_hat, process_noise=[1.0, 0.0, 0.0, 0.0], process_noise_mode='fixed')
    f.reset(x_hat, np.zeros((4, 4)))
    f.predict(1e-4, np.zeros(8))
    p = f.covariance
    assert p[1, 1] == pytest.approx(1e-4, rel=1e-6) and p[0, 0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('mode', ['fixed', 'odometry', 'auto'])
def test_compiled_predict_equals_the_numpy_models(name: str, mode: str) -> None:
    """filters.kernels.predict against models.propagate, J_propagate_x / Phi and process_noise."""
    from relloc_ros.estimator.timeline import make_filter
    from relloc_ros.filters import ekf, iekf
    from relloc_ros.filters.kalman import ProcessNoise
    rng = np.random.default_rng(11)
    floor = np.array([1e-3, 2e-4, 3e-5, 4e-3])
    q = np.array([5e-3, 1e-3, 1e-5, 2e-2])
    f = make_filter(EstimatorConfig(filter=name, process_noise_mode=mode, process_noise=q,
                                    process_noise_floor=floor))
    for _ in range(50):
        x = np.array([*rng.normal(0.0, 3.0, 3), rng.uniform(-np.pi, np.pi)])
        a = rng.normal(size=(4, 4))
        p0 = a @ a.T + 0.1 * np.eye(4)
        u = rng.normal(0.0, 0.7, 8)
        dt = float(rng.uniform(1e-4, 0.2))
        dens = np.abs(rng.normal(0.0, 0.05, 8))
        if rng.uniform() < 0.3:
            dens[4:8] = 0.0  # auto then uses the fixed density
        drop = np.abs(rng.normal(0.0, 0.2, 8)) * (rng.uniform() < 0.5)
        f.reset(x, p0)
        p_err = f.error_covariance
        f.predict(dt, u, dens, drop)
        np.testing.assert_allclose(f.state, models.propagate(x, u, dt), atol=1e-12)
        if name == 'ekf':
            phi = models.J_propagate_x(x, u, dt)
        else:
            phi = IEKF.transition_matrix(u, dt)
        reference = ekf if name == 'ekf' else iekf
        qd = reference.process_noise(x, u, dt, ProcessNoise.from_config(f.config), dens, drop)
        np.testing.assert_allclose(f.error_covariance, phi @ p_err @ phi.T + qd, atol=1e-12)
