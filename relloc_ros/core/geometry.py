"""Rotations, angle wrapping and constant-twist motion on SE(2) x R (2.5D poses).

A 2.5D pose is (p, theta): a position p in R^3 and a heading theta about the vertical axis
e3 = [0, 0, 1]. ``R(theta)`` is the rotation about e3, ``S(a)`` the skew matrix with
``S(a) b = a x b``. Poses compose as in the paper's eq. 5:

    (p0, theta0) * (p, theta) = (R(theta0) p + p0, theta0 + theta)

and the inverse is ``(-R(theta)^T p, -theta)``.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: ``S(e3)``: the skew matrix of the vertical axis; ``S(e3) a`` turns a's xy part by +90 deg.
S_E3: FloatArray = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
S_E3.setflags(write=False)

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi).

    Args:
        angle: rad.

    Returns:
        The same direction in [-pi, pi) rad; an angle already in range is returned as it is.
        Plain scalar code: the compiled kernels (filters.kernels) compile this same function.
    """
    if -math.pi <= angle < math.pi:
        return angle
    return (angle + math.pi) % _TWO_PI - math.pi


def wrap_angles(angles: npt.ArrayLike) -> FloatArray:
    """Wrap an array of angles element-wise to [-pi, pi) (rad)."""
    a = np.asarray(angles, dtype=np.float64)
    return np.asarray(np.mod(a + math.pi, _TWO_PI) - math.pi, dtype=np.float64)


def rot_z(theta: float) -> FloatArray:
    """Return the 3x3 rotation about the vertical axis by ``theta`` (rad)."""
    c = math.cos(theta)
    s = math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(a: FloatArray) -> FloatArray:
    """Return ``S(a)``, the 3x3 skew matrix with ``S(a) b = a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def arc_increment(twist: FloatArray, dt: float) -> tuple[FloatArray, float]:
    """Motion of a robot holding a constant body twist for ``dt`` seconds.

    With body velocity v and yaw rate w, the position after t in the start frame is
    ``int_0^t R(w s) v ds``; for the xy part this is ``V(w t) v_xy t`` with
    ``V(phi) = [[sin phi / phi, -(1 - cos phi) / phi], [(1 - cos phi) / phi, sin phi / phi]]``,
    and z moves by ``v_z t``.

    Args:
        twist: (4,) body twist [vx, vy, vz, wz] (m/s, rad/s).
        dt: duration (s).

    Returns:
        (d, dpsi): displacement (3,) in the robot's frame at the start (m) and yaw change (rad).
    """
    dx, dy, dz, phi = arc(float(twist[0]), float(twist[1]), float(twist[2]), float(twist[3]),
                          float(dt))
    return np.array([dx, dy, dz]), phi


def arc(vx: float, vy: float, vz: float, w: float,
        dt: float) -> tuple[float, float, float, float]:
    """Return :func:`arc_increment` of the twist (vx, vy, vz, w) as (dx, dy, dz, dpsi).

    With phi = w dt: ``d_xy = V(phi) v_xy dt``, ``sin phi / phi`` and ``(1 - cos phi) / phi``
    by their Taylor series below ``|phi| = 1e-6``, ``d_z = v_z dt``. Plain scalar code, so the
    compiled kernels (filters.kernels) compile this same function.
    """
    phi = w * dt
    if abs(phi) < 1e-6:
        a = 1.0 - phi * phi / 6.0
        b = 0.5 * phi - phi * phi * phi / 24.0
    else:
        a = math.sin(phi) / phi
        b = (1.0 - math.cos(phi)) / phi
    return (a * vx - b * vy) * dt, (b * vx + a * vy) * dt, vz * dt, phi


def compose(p0: FloatArray, theta0: float, p: FloatArray,
            theta: float) -> tuple[FloatArray, float]:
    """Compose two 2.5D poses, ``(p0, theta0) * (p, theta)`` (paper eq. 5); heading wrapped."""
    return rot_z(theta0) @ p + p0, wrap_angle(theta0 + theta)


def inverse(p: FloatArray, theta: float) -> tuple[FloatArray, float]:
    """Invert a 2.5D pose: ``(-R(theta)^T p, -theta)``; heading wrapped."""
    return -(rot_z(theta).T @ p), wrap_angle(-theta)
