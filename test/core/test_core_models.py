"""Models: every Jacobian against central finite differences; exact propagation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_ros.core import geometry, models
from relloc_ros.core.errors import MeasurementError
from shared_cases import INPUTS, numeric_jacobian, STATES

RNG = np.random.default_rng(1234)


@pytest.mark.parametrize('x', STATES)
@pytest.mark.parametrize('u', INPUTS)
def test_dynamics_jacobians(x: np.ndarray, u: np.ndarray) -> None:
    np.testing.assert_allclose(models.J_f_x(x, u),
                               numeric_jacobian(lambda s: models.dynamics(s, u), x), atol=1e-8)
    np.testing.assert_allclose(models.J_f_u(x, u),
                               numeric_jacobian(lambda v: models.dynamics(x, v), u), atol=1e-8)


@pytest.mark.parametrize('x', STATES)
@pytest.mark.parametrize('u', INPUTS)
def test_propagate_matches_integrated_dynamics(x: np.ndarray, u: np.ndarray) -> None:
    """Exact arcs agree with a fine RK4 integration of the continuous model f."""
    dt, n = 0.7, 2000
    h = dt / n
    s = x.copy()
    for _ in range(n):
        k1 = models.dynamics(s, u)
        k2 = models.dynamics(s + 0.5 * h * k1, u)
        k3 = models.dynamics(s + 0.5 * h * k2, u)
        k4 = models.dynamics(s + h * k3, u)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    out = models.propagate(x, u, dt)
    np.testing.assert_allclose(out[:3], s[:3], atol=1e-9)
    assert abs(geometry.wrap_angle(out[3] - s[3])) < 1e-9


@pytest.mark.parametrize('x', STATES)
@pytest.mark.parametrize('u', INPUTS)
def test_propagate_jacobian(x: np.ndarray, u: np.ndarray) -> None:
    def f(s: np.ndarray) -> np.ndarray:
        out = models.propagate(s, u, 0.3)
        out[3] = geometry.wrap_angle(out[3] - x[3])  # continuous across the seam
        return out
    np.testing.assert_allclose(models.J_propagate_x(x, u, 0.3), numeric_jacobian(f, x),
                               atol=1e-8)


def test_propagate_jacobian_is_first_order_in_a() -> None:
    x, u, dt = STATES[0], INPUTS[0], 1e-5
    np.testing.assert_allclose(models.J_propagate_x(x, u, dt),
                               np.eye(4) + models.J_f_x(x, u) * dt, atol=1e-9)


@pytest.mark.parametrize('p', [s[:3] for s in STATES] + [np.array([-1.0, -1e-3, 0.2])])
def test_range_bearing_jacobian(p: np.ndarray) -> None:
    def h(q: np.ndarray) -> np.ndarray:
        out = models.range_bearing(q)
        out[1] = geometry.wrap_angle(out[1] - models.range_bearing(p)[1])
        return out
    np.testing.assert_allclose(models.J_rb_p(p), numeric_jacobian(h, p, 1e-7), atol=1e-6)


def test_range_bearing_values() -> None:
    z = models.range_bearing(np.array([1.0, 1.0, math.sqrt(2.0)]))
    np.testing.assert_allclose(z, [2.0, math.pi / 4, math.pi / 4])
    assert models.range_bearing(np.array([-1.0, -1e-12, 0.0]))[1] == pytest.approx(-math.pi)


def test_range_bearing_overhead_is_rejected() -> None:
    with pytest.raises(MeasurementError, match='horizontal range'):
        models.J_rb_p(np.array([0.0, 0.0, 2.0]))


@pytest.mark.parametrize('z', [np.array([2.0, 0.3, 0.1]), np.array([5.0, -3.0, -0.5]),
                               np.array([1.0, math.pi - 1e-4, 0.0])])
def test_conversion_roundtrip_and_jacobian(z: np.ndarray) -> None:
    p = models.rb_to_position(z)
    back = models.range_bearing(p)
    np.testing.assert_allclose(back[[0, 2]], z[[0, 2]], atol=1e-12)
    assert abs(geometry.wrap_angle(back[1] - z[1])) < 1e-12
    np.testing.assert_allclose(models.J_position_rb(z), numeric_jacobian(models.rb_to_position, z),
                               atol=1e-8)
    noise = np.diag([0.01, 0.0025, 0.0016])
    y, r_p = models.converted_position(z, noise)
    j = models.J_position_rb(z)
    np.testing.assert_allclose(r_p, j @ noise @ j.T)
    np.testing.assert_allclose(np.linalg.inv(models.J_rb_p(y)), j, atol=1e-9)


def test_arc_increment_small_and_large_turns() -> None:
    for w in [0.0, 1e-9, 1e-4, 0.5, -2.0]:
        twist = np.array([0.7, -0.2, 0.1, w])
        d, psi = geometry.arc_increment(twist, 0.9)
        # reference: fine Euler integration of the body motion
        n, pos, yaw = 20000, np.zeros(3), 0.0
        for _ in range(n):
            pos = pos + geometry.rot_z(yaw + 0.5 * w * 0.9 / n) @ twist[:3] * (0.9 / n)
            yaw += w * 0.9 / n
        np.testing.assert_allclose(d, pos, atol=1e-8)
        assert psi == pytest.approx(w * 0.9)


def test_wrap_angle() -> None:
    assert geometry.wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert geometry.wrap_angle(3 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert geometry.wrap_angle(-0.2) == pytest.approx(-0.2)
    np.testing.assert_allclose(geometry.wrap_angles([7.0, -7.0]),
                               [7.0 - 2 * math.pi, -7.0 + 2 * math.pi])


def test_compose_inverse() -> None:
    p, th = np.array([1.0, 2.0, 0.3]), 2.5
    q, ph = geometry.compose(p, th, *geometry.inverse(p, th))
    np.testing.assert_allclose(q, 0.0, atol=1e-12)
    assert ph == pytest.approx(0.0)
