"""Motion and measurement models of 2.5D relative localization (De Silva et al. 2014).

Symbols
    x = [x, y, z, theta]      relative state: position p (m) of target i in local robot l's
                              frame, and heading theta (rad) of i relative to l.
    u = [v_l, w_l, v_i, w_i]  inputs (8,): each robot's body velocity (3,) (m/s) in its own
                              frame and yaw rate (rad/s).
    R(theta), S(a), e3        rotation about z, skew matrix, vertical axis (see geometry).

Continuous dynamics (paper eq. 1, noise-free part)::

    p_dot     = R(theta) v_i - v_l - w_l e3 x p
    theta_dot = w_i - w_l

Discrete propagation over dt with both twists held constant is exact: each robot moves along
its arc, ``Delta_l = (d_l, psi_l)``, ``Delta_i = (d_i, psi_i)`` (geometry.arc_increment), and the
relative pose becomes ``x' = Delta_l^-1 * x * Delta_i``::

    p'     = R(-psi_l) (p + R(theta) d_i - d_l)
    theta' = theta + psi_i - psi_l

Measurements
    position (eq. 2):          y = p + nu_p
    range-bearing (eq. 10):    r = |p|, alpha = atan2(y, x), beta = atan2(z, sqrt(x^2 + y^2))
    converted range-bearing:   y_p = r [cos b cos a, cos b sin a, sin b], R_p = J R J^T
    reciprocal:                z = h(q), q = R(theta)^T (-p): the target's range-bearing sighting
                               of the local robot, in the target's frame

Jacobians are named ``J_<out>_<in>``: the derivative of the output with respect to an additive
perturbation of the input (``f(x + dx) = f(x) + J dx + O(dx^2)``).
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from relloc_ros.core.errors import MeasurementError
from relloc_ros.core.geometry import arc_increment, rot_z, S_E3, wrap_angle

FloatArray = npt.NDArray[np.float64]

#: Indices into the state vector x.
IX, IY, IZ, ITHETA = 0, 1, 2, 3
#: Indices into the input vector u: local velocity, local yaw rate, target velocity and yaw rate.
U_VL = slice(0, 3)
U_WL = 3
U_VI = slice(4, 7)
U_WI = 7
#: Indices into a measurement (range, azimuth, elevation).
IRANGE, IAZIMUTH, IELEVATION = 0, 1, 2

#: Below this horizontal distance (m) the azimuth of a sighting is undefined.
MIN_HORIZONTAL_RANGE = 1e-6


def dynamics(x: FloatArray, u: FloatArray) -> FloatArray:
    """Continuous relative dynamics ``x_dot = f(x, u)`` (paper eq. 1, without noise).

    Args:
        x: (4,) relative state [x, y, z, theta] (m, rad), local frame.
        u: (8,) inputs [v_l (3), w_l, v_i (3), w_i], each robot's body frame (m/s, rad/s).

    Returns:
        (4,) time derivative of x.
    """
    p = x[:3]
    p_dot = rot_z(float(x[ITHETA])) @ u[U_VI] - u[U_VL] - u[U_WL] * (S_E3 @ p)
    return np.array([p_dot[0], p_dot[1], p_dot[2], u[U_WI] - u[U_WL]])


def J_f_x(x: FloatArray, u: FloatArray) -> FloatArray:
    """Jacobian of :func:`dynamics` with respect to the state: the EKF's A (paper II-B).

    ``A = [[-w_l S(e3), S(e3) R(theta) v_i], [0, 0]]``.

    Returns:
        (4, 4) matrix.
    """
    a = np.zeros((4, 4))
    a[:3, :3] = -u[U_WL] * S_E3
    a[:3, ITHETA] = S_E3 @ (rot_z(float(x[ITHETA])) @ u[U_VI])
    return a


def J_f_u(x: FloatArray, u: FloatArray) -> FloatArray:
    """Jacobian of :func:`dynamics` with respect to the inputs, ``G = df/du``.

    Columns follow u: ``[-I3, -S(e3) p, R(theta), 0]`` for p_dot and ``[0, -1, 0, 1]`` for
    theta_dot. The ``-S(e3) p`` column is why a yaw-rate error of the local robot moves a far
    target sideways.

    Returns:
        (4, 8) matrix.
    """
    g = np.zeros((4, 8))
    g[:3, U_VL] = -np.eye(3)
    g[:3, U_WL] = -(S_E3 @ x[:3])
    g[:3, U_VI] = rot_z(float(x[ITHETA]))
    g[ITHETA, U_WL] = -1.0
    g[ITHETA, U_WI] = 1.0
    return g


def propagate(x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    """Exact propagation of the relative state over ``dt`` with both twists held constant.

    Args:
        x: (4,) state at the start.
        u: (8,) inputs held over the interval.
        dt: duration (s), >= 0.

    Returns:
        (4,) state after dt, heading wrapped.
    """
    return propagate_with_jacobian(x, u, dt)[0]


def propagate_with_jacobian(x: FloatArray, u: FloatArray,
                            dt: float) -> tuple[FloatArray, FloatArray]:
    """Return :func:`propagate` and :func:`J_propagate_x` together (the arcs computed once)."""
    d_l, psi_l = arc_increment(u[0:4], dt)
    d_i, psi_i = arc_increment(u[4:8], dt)
    r_l = rot_z(-psi_l)
    r_d_i = rot_z(float(x[ITHETA])) @ d_i
    p = r_l @ (x[:3] + r_d_i - d_l)
    f = np.eye(4)
    f[:3, :3] = r_l
    f[:3, ITHETA] = r_l @ (S_E3 @ r_d_i)
    return np.array([p[0], p[1], p[2], wrap_angle(float(x[ITHETA]) + psi_i - psi_l)]), f


def J_propagate_x(x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    """Jacobian of :func:`propagate` with respect to the state: the EKF's discrete F.

    ``F = [[R(-psi_l), R(-psi_l) S(e3) R(theta) d_i], [0, 1]]``; to first order in dt it is
    ``I + A dt`` with A from :func:`J_f_x`.

    Returns:
        (4, 4) matrix.
    """
    return propagate_with_jacobian(x, u, dt)[1]


def range_bearing(p: FloatArray) -> FloatArray:
    """Range, azimuth and elevation of a relative position (paper eq. 10).

    Args:
        p: (3,) position of the target in the observer's frame (m).

    Returns:
        (3,) [range (m), azimuth (rad, CCW from x, in [-pi, pi)), elevation (rad)].
    """
    rho = math.hypot(float(p[0]), float(p[1]))
    return np.array([
        math.sqrt(rho * rho + float(p[2]) ** 2),
        math.atan2(float(p[1]), float(p[0])),
        math.atan2(float(p[2]), rho),
    ])


def J_rb_p(p: FloatArray) -> FloatArray:
    """Jacobian of :func:`range_bearing` with respect to the position.

    With ``rho^2 = x^2 + y^2`` and ``r^2 = rho^2 + z^2``::

        dr/dp     = p^T / r
        dalpha/dp = [-y, x, 0] / rho^2
        dbeta/dp  = [-x z / rho, -y z / rho, rho] / r^2

    Raises:
        MeasurementError: when the horizontal range is below MIN_HORIZONTAL_RANGE (the azimuth
            is undefined directly above or below the observer).

    Returns:
        (3, 3) matrix.
    """
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    rho2 = x * x + y * y
    rho = math.sqrt(rho2)
    if rho < MIN_HORIZONTAL_RANGE:
        raise MeasurementError(
            f'range-bearing undefined at horizontal range {rho:.3g} m (target overhead)')
    r2 = rho2 + z * z
    r = math.sqrt(r2)
    return np.array([
        [x / r, y / r, z / r],
        [-y / rho2, x / rho2, 0.0],
        [-x * z / (rho * r2), -y * z / (rho * r2), rho / r2],
    ])


def rb_to_position(z: FloatArray) -> FloatArray:
    """Convert a range-bearing sighting to a relative position (m).

    ``y_p = r [cos(beta) cos(alpha), cos(beta) sin(alpha), sin(beta)]``.
    """
    r, a, b = float(z[IRANGE]), float(z[IAZIMUTH]), float(z[IELEVATION])
    cb = math.cos(b)
    return np.array([r * cb * math.cos(a), r * cb * math.sin(a), r * math.sin(b)])


def J_position_rb(z: FloatArray) -> FloatArray:
    """Jacobian of :func:`rb_to_position` with respect to (range, azimuth, elevation).

    Columns::

        d/dr     = [cos b cos a, cos b sin a, sin b]
        d/dalpha = [-r cos b sin a, r cos b cos a, 0]
        d/dbeta  = [-r sin b cos a, -r sin b sin a, r cos b]

    Returns:
        (3, 3) matrix.
    """
    r, a, b = float(z[IRANGE]), float(z[IAZIMUTH]), float(z[IELEVATION])
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    return np.array([
        [cb * ca, -r * cb * sa, -r * sb * ca],
        [cb * sa, r * cb * ca, -r * sb * sa],
        [sb, 0.0, r * cb],
    ])


def converted_position(z: FloatArray, noise: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Convert a range-bearing sighting the paper's way: sighting as a position with noise.

    Args:
        z: (3,) [range, azimuth, elevation].
        noise: (3, 3) covariance of z.

    Returns:
        (y_p (3,), R_p (3, 3)) with ``R_p = J R J^T`` (first order, J at the measurement).
    """
    j = J_position_rb(z)
    return rb_to_position(z), j @ noise @ j.T


def reciprocal_position(x: FloatArray) -> FloatArray:
    """Position of the local robot in the target's frame, ``q = R(theta)^T (-p)`` (m)."""
    return -(rot_z(float(x[ITHETA])).T @ x[:3])


def J_q_x(x: FloatArray) -> FloatArray:
    """Jacobian of :func:`reciprocal_position` with respect to the state (linear error).

    ``dq/dp = -R(theta)^T``, ``dq/dtheta = -S(e3) q``, since
    ``d R(-theta) / dtheta = -S(e3) R(-theta)``.

    Returns:
        (3, 4) matrix.
    """
    q = reciprocal_position(x)
    j = np.zeros((3, 4))
    j[:, :3] = -rot_z(float(x[ITHETA])).T
    j[:, ITHETA] = -(S_E3 @ q)
    return j
